//! A two-input wait ([`with_any_input`]) allocates nothing per wake-up: frames from two
//! producers, waited for in one select(2), drained from both subscribers, 1000 rounds.
//!
//! iceoryx2 0.10 allocates one small block per loan (see `alloc.rs`), so publishing is
//! pinned at exactly one allocation per frame and waiting plus receiving at none. Its own
//! `WaitSet` would add two vectors per wake-up, which this wait exists to avoid.
//!
//! The only test in its binary, so the global allocation counter sees nothing else.
#![allow(clippy::unwrap_used, unsafe_code)]

use std::alloc::{GlobalAlloc, Layout, System};
use std::sync::atomic::{AtomicU64, Ordering};
use std::time::Duration;

use lidarflow_bus::{open_node, with_any_input, FramePublisher, FrameSubscriber, TopicSpec};
use lidarflow_cloud::{FrameHeader, Point};

static ALLOCATIONS: AtomicU64 = AtomicU64::new(0);

struct Counting;

// SAFETY: forwards every call to the system allocator unchanged; only counts.
unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        ALLOCATIONS.fetch_add(1, Ordering::Relaxed);
        // SAFETY: same contract as our caller's.
        unsafe { System.alloc(layout) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        // SAFETY: `ptr` came from `System.alloc` with this layout.
        unsafe { System.dealloc(ptr, layout) }
    }
    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        ALLOCATIONS.fetch_add(1, Ordering::Relaxed);
        // SAFETY: same contract as our caller's.
        unsafe { System.realloc(ptr, layout, new_size) }
    }
}

#[global_allocator]
static GLOBAL: Counting = Counting;

#[test]
fn a_two_input_wait_allocates_nothing_per_wake_up() {
    let graph = format!("test-fanin-{}", std::process::id());
    let spec = |node: &str| TopicSpec {
        graph: graph.clone(),
        node: node.into(),
        max_points: 10_000,
        consumers: 1,
        buffer: 4,
        lossless: false,
    };
    let node = open_node(&graph, "merge", false).unwrap();
    let (a, b) = (spec("a"), spec("b"));
    let publishers = [
        FramePublisher::create(&node, &a, 0).unwrap(),
        FramePublisher::create(&node, &b, 1).unwrap(),
    ];
    let subscribers = vec![
        FrameSubscriber::create(&node, &a, 4).unwrap(),
        FrameSubscriber::create(&node, &b, 4).unwrap(),
    ];
    let points = vec![Point::at(1.0, 2.0, 3.0); 10_000];
    let (mut publishing, mut receiving, mut frames) = (0, 0, 0);
    with_any_input(&subscribers, |any| {
        let round = |seq: u64, which: usize| {
            let header = FrameHeader {
                sequence: seq,
                ..FrameHeader::default()
            };
            let start = ALLOCATIONS.load(Ordering::Relaxed);
            publishers[which]
                .publish_slice(&header, 1, &points)
                .unwrap();
            let published = ALLOCATIONS.load(Ordering::Relaxed);
            any.wait(Duration::from_millis(100)).unwrap();
            let mut got = 0;
            for subscriber in any.subscribers() {
                while let Some(received) = subscriber.receive().unwrap() {
                    assert_eq!(received.frame.points().len(), 10_000);
                    got += 1;
                }
            }
            let done = ALLOCATIONS.load(Ordering::Relaxed);
            (published - start, done - published, got)
        };
        for seq in 0..20 {
            round(seq, (seq % 2) as usize);
        }
        for seq in 20..1020 {
            // Alternate the inputs, so each wake-up comes from the other listener.
            let (p, r, got) = round(seq, (seq % 2) as usize);
            publishing += p;
            receiving += r;
            frames += got;
        }
    })
    .unwrap();
    assert_eq!(frames, 1000, "every frame of both inputs was received");
    assert_eq!(
        receiving, 0,
        "allocations waiting on two inputs for 1000 frames"
    );
    assert_eq!(
        publishing, 1000,
        "allocations publishing 1000 frames: iceoryx2's one per loan, none of ours"
    );
}
