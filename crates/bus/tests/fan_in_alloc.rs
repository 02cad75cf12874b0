//! A two-input wait ([`with_any_input`]) allocates nothing per wake-up: frames from two
//! producers, waited for in one select(2), drained from both subscribers, 1000 rounds.
//!
//! iceoryx2 0.10 allocates one small block per loan (see `alloc.rs`), so publishing is
//! pinned at exactly one allocation per frame and waiting plus receiving at none. Its own
//! `WaitSet` would add two vectors per wake-up, which this wait exists to avoid.
//!
//! Counted with lidarflow-testkit's allocator, on this thread only.
#![allow(clippy::unwrap_used)]

use std::time::Duration;

use lidarflow_bus::{open_node, with_any_input, FramePublisher, FrameSubscriber, TopicSpec};
use lidarflow_cloud::{FrameHeader, Point};
use lidarflow_testkit::{allocations_in, CountingAllocator};

#[global_allocator]
static GLOBAL: CountingAllocator = CountingAllocator;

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
            let published = allocations_in(|| {
                publishers[which]
                    .publish_slice(&header, 1, &points)
                    .unwrap();
            });
            let mut got = 0;
            let received = allocations_in(|| {
                any.wait(Duration::from_millis(100)).unwrap();
                for subscriber in any.subscribers() {
                    while let Some(received) = subscriber.receive().unwrap() {
                        assert_eq!(received.frame.points().len(), 10_000);
                        got += 1;
                    }
                }
            });
            (published, received, got)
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
