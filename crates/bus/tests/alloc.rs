//! The hot path allocates nothing of ours: publish, wait, receive in steady state.
//!
//! iceoryx2 0.10 itself allocates exactly one small block per loan (the `Arc` of
//! `ChunkMutSharedState::new`, chunk_mut_shared_state.rs:102), which no public API
//! avoids; this test pins that: one allocation per published frame and none per
//! received one, so any allocation lidarflow adds to the path fails it.
//!
//! The only test in its binary, so the global allocation counter sees nothing else.
#![allow(clippy::unwrap_used, unsafe_code)]

use std::alloc::{GlobalAlloc, Layout, System};
use std::sync::atomic::{AtomicU64, Ordering};
use std::time::Duration;

use lidarflow_bus::{open_node, FramePublisher, FrameSubscriber, TopicSpec};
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
fn steady_state_frames_allocate_nothing() {
    let graph = format!("test-alloc-{}", std::process::id());
    let spec = TopicSpec {
        graph: graph.clone(),
        node: "src".into(),
        max_points: 30_000,
        consumers: 1,
        buffer: 4,
        lossless: false,
    };
    let node = open_node(&graph, "src", false).unwrap();
    let publisher = FramePublisher::create(&node, &spec, 0).unwrap();
    let subscriber = FrameSubscriber::create(&node, &spec, 4).unwrap();
    let points = vec![Point::at(1.0, 2.0, 3.0); 30_000];
    let (mut publishing, mut receiving) = (0, 0);
    let round = |seq: u64| {
        let header = FrameHeader {
            sequence: seq,
            ..FrameHeader::default()
        };
        let start = ALLOCATIONS.load(Ordering::Relaxed);
        publisher.publish_slice(&header, 1, &points).unwrap();
        let published = ALLOCATIONS.load(Ordering::Relaxed);
        subscriber.wait(Duration::from_millis(100)).unwrap();
        let got = subscriber.receive().unwrap().unwrap();
        assert_eq!(got.frame.points().len(), 30_000);
        assert_eq!(got.dropped, 0);
        drop(got);
        let done = ALLOCATIONS.load(Ordering::Relaxed);
        (published - start, done - published)
    };
    for seq in 0..20 {
        round(seq);
    }
    for seq in 20..1020 {
        let (p, r) = round(seq);
        publishing += p;
        receiving += r;
    }
    assert_eq!(receiving, 0, "allocations receiving 1000 frames");
    assert_eq!(
        publishing, 1000,
        "allocations publishing 1000 frames: iceoryx2's one per loan, none of ours"
    );
}
