//! Frames across iceoryx2 ports: order, stamps, gap counting, sizing errors.
#![allow(clippy::unwrap_used, clippy::expect_used)]

use std::time::Duration;

use lidarflow_bus::{open_node, FrameError, FramePublisher, FrameSubscriber, TopicSpec};
use lidarflow_cloud::{FrameHeader, Point};

fn spec(graph: &str, max_points: usize, buffer: usize) -> TopicSpec {
    TopicSpec {
        graph: graph.into(),
        node: "src".into(),
        max_points,
        consumers: 2,
        buffer,
        lossless: false,
    }
}

fn unique(name: &str) -> String {
    format!("test-{name}-{}", std::process::id())
}

#[test]
fn frames_arrive_in_order_with_points_and_stamps() {
    let graph = unique("order");
    let spec = spec(&graph, 1000, 4);
    let node = open_node(&graph, "src", false).unwrap();
    let publisher = FramePublisher::create(&node, &spec, 3).unwrap();
    let mut a = FrameSubscriber::create(&node, &spec, 4).unwrap();
    let mut b = FrameSubscriber::create(&node, &spec, 4).unwrap();

    for seq in 0..3u64 {
        let header = FrameHeader {
            sequence: seq,
            source_complete_ns: 5,
            ..FrameHeader::default()
        };
        let len = 10 + seq as usize;
        let sent = publisher
            .publish_fn(&header, 7, len, |i| Point::at(i as f32, seq as f32, 0.0))
            .unwrap();
        assert_eq!(sent.stage_count, 1);
        assert_eq!(sent.stages[0].node_id, 3);
        assert_eq!(sent.stages[0].received_ns, 7);
        assert!(sent.stages[0].published_ns > 7);
    }
    for sub in [&mut a, &mut b] {
        sub.wait(Duration::from_millis(100)).unwrap();
        for seq in 0..3u64 {
            let got = sub.receive().unwrap().expect("a frame is queued");
            assert_eq!(got.dropped, 0);
            let h = got.frame.header();
            assert_eq!(h.sequence, seq);
            assert_eq!(h.point_count as usize, 10 + seq as usize);
            assert_eq!(got.frame.points().len(), 10 + seq as usize);
            assert_eq!(got.frame.points()[4], Point::at(4.0, seq as f32, 0.0));
            assert_eq!(h.stamps().len(), 1);
        }
        assert!(sub.receive().unwrap().is_none());
    }
}

#[test]
fn a_slow_subscriber_loses_the_oldest_frames_and_counts_them() {
    let graph = unique("overflow");
    let spec = spec(&graph, 16, 2);
    let node = open_node(&graph, "src", false).unwrap();
    let publisher = FramePublisher::create(&node, &spec, 0).unwrap();
    let slow = FrameSubscriber::create(&node, &spec, 2).unwrap();
    // Ten frames while the subscriber sleeps: the publisher never blocks, and only the
    // newest two stay queued.
    for seq in 0..10u64 {
        let header = FrameHeader {
            sequence: seq,
            ..FrameHeader::default()
        };
        publisher
            .publish_slice(&header, 0, &[Point::default(); 4])
            .unwrap();
    }
    let first = slow.receive().unwrap().unwrap();
    assert_eq!(first.frame.header().sequence, 8);
    let second = slow.receive().unwrap().unwrap();
    assert_eq!(second.frame.header().sequence, 9);
    assert_eq!(second.dropped, 0);
    drop((first, second));
    // Three more while it sleeps again: the first of them is overwritten.
    for seq in 10..13u64 {
        let header = FrameHeader {
            sequence: seq,
            ..FrameHeader::default()
        };
        publisher.publish_slice(&header, 0, &[]).unwrap();
    }
    let after_gap = slow.receive().unwrap().unwrap();
    assert_eq!(after_gap.frame.header().sequence, 11);
    assert_eq!(after_gap.dropped, 1, "frame 10 was lost on this hop");
    assert_eq!(slow.receive().unwrap().unwrap().dropped, 0);
    drop(after_gap);

    // The producer restarts: its output count starts again from 0.
    drop(publisher);
    let publisher = FramePublisher::create(&node, &spec, 0).unwrap();
    publisher
        .publish_slice(&FrameHeader::default(), 0, &[])
        .unwrap();
    let restarted = slow.receive().unwrap().unwrap();
    assert!(restarted.producer_restarted);
    assert_eq!(restarted.dropped, 0);
}

#[test]
fn gaps_upstream_are_not_counted_again_downstream() {
    let graph = unique("upstream");
    let spec = spec(&graph, 16, 4);
    let node = open_node(&graph, "src", false).unwrap();
    let relay = FramePublisher::create(&node, &spec, 1).unwrap();
    let sub = FrameSubscriber::create(&node, &spec, 4).unwrap();
    // The relay forwards frames 0, 5 and 9 of its source (it lost the others itself).
    for seq in [0u64, 5, 9] {
        let header = FrameHeader {
            sequence: seq,
            ..FrameHeader::default()
        };
        relay.publish_slice(&header, 0, &[]).unwrap();
    }
    for seq in [0u64, 5, 9] {
        let got = sub.receive().unwrap().unwrap();
        assert_eq!(got.frame.header().sequence, seq);
        assert_eq!(got.dropped, 0, "nothing was lost between the relay and us");
    }
}

#[test]
fn an_oversized_frame_is_refused_not_truncated() {
    let graph = unique("oversize");
    let spec = spec(&graph, 8, 2);
    let node = open_node(&graph, "src", false).unwrap();
    let publisher = FramePublisher::create(&node, &spec, 0).unwrap();
    let err = publisher
        .publish_slice(&FrameHeader::default(), 0, &[Point::default(); 9])
        .unwrap_err();
    assert_eq!(err, FrameError::TooLarge { len: 9, max: 8 });
}

#[test]
fn a_frame_filled_point_by_point_carries_only_its_points() {
    let graph = unique("writer");
    let spec = spec(&graph, 8, 2);
    let node = open_node(&graph, "src", false).unwrap();
    let publisher = FramePublisher::create(&node, &spec, 0).unwrap();
    let sub = FrameSubscriber::create(&node, &spec, 2).unwrap();
    let mut writer = publisher.loan_frame().unwrap();
    for i in 0..5 {
        assert!(writer.push(Point::at(i as f32, 0.0, 0.0)));
    }
    writer.points_mut()[0].label = 7;
    assert_eq!(writer.len(), 5);
    writer.send(&FrameHeader::default(), 0).unwrap();
    let got = sub.receive().unwrap().unwrap();
    assert_eq!(got.frame.points().len(), 5);
    assert_eq!(got.frame.points()[4], Point::at(4.0, 0.0, 0.0));
    assert_eq!(got.frame.points()[0].label, 7);
    drop(got);

    let mut full = publisher.loan_frame().unwrap();
    for _ in 0..8 {
        assert!(full.push(Point::default()));
    }
    assert!(!full.push(Point::default()), "a ninth point does not fit");
    assert_eq!(full.len(), 8);
}

#[test]
fn boxes_travel_on_their_own_topic_next_to_the_points() {
    let graph = unique("boxes");
    let spec = spec(&graph, 16, 2);
    assert_eq!(
        spec.service::<lidarflow_cloud::ClusterBox>(),
        format!("lidarflow/{graph}/src/boxes")
    );
    let node = open_node(&graph, "src", false).unwrap();
    let points = FramePublisher::create(&node, &spec, 0).unwrap();
    let boxes = lidarflow_bus::BoxPublisher::create(&node, &spec, 0).unwrap();
    let box_sub = lidarflow_bus::BoxSubscriber::create(&node, &spec, 2).unwrap();
    let point_sub = FrameSubscriber::create(&node, &spec, 2).unwrap();
    let header = FrameHeader {
        sequence: 3,
        ..FrameHeader::default()
    };
    let one = lidarflow_cloud::ClusterBox {
        id: 1,
        point_count: 42,
        ..Default::default()
    };
    boxes.publish_slice(&header, 0, &[one]).unwrap();
    points
        .publish_slice(&header, 0, &[Point::default(); 3])
        .unwrap();
    let got = box_sub.receive().unwrap().unwrap();
    assert_eq!(got.frame.points(), &[one]);
    assert_eq!(got.frame.header().sequence, 3);
    assert_eq!(
        point_sub.receive().unwrap().unwrap().frame.points().len(),
        3
    );
}

#[test]
fn wait_times_out_when_idle_and_wakes_on_a_frame_long_before_its_timeout() {
    use std::time::Instant;
    let graph = unique("wake");
    let spec = spec(&graph, 16, 4);
    let node = open_node(&graph, "sink", false).unwrap();
    let sub = FrameSubscriber::create(&node, &spec, 4).unwrap();

    // Nothing published: the wait lasts its timeout, and a zero timeout does not block.
    let start = Instant::now();
    sub.wait(Duration::from_millis(50)).unwrap();
    let idle = start.elapsed();
    assert!(
        idle >= Duration::from_millis(45),
        "an idle wait returned after {idle:?}"
    );
    let start = Instant::now();
    sub.wait(Duration::ZERO).unwrap();
    assert!(start.elapsed() < Duration::from_millis(20));

    // A frame sent from another thread (its own node: ports are single-threaded) 30 ms
    // in ends a 10-second wait; the producer stays up until the frame is read.
    let (done, finished) = std::sync::mpsc::channel::<()>();
    std::thread::scope(|s| {
        let spec = &spec;
        let graph = &graph;
        s.spawn(move || {
            let node = open_node(graph, "src", false).unwrap();
            let publisher = FramePublisher::create(&node, spec, 0).unwrap();
            std::thread::sleep(Duration::from_millis(30));
            publisher
                .publish_slice(&FrameHeader::default(), 0, &[Point::default(); 2])
                .unwrap();
            let _ = finished.recv_timeout(Duration::from_secs(20));
        });
        let start = Instant::now();
        sub.wait(Duration::from_secs(10)).unwrap();
        let woke = start.elapsed();
        assert!(
            woke < Duration::from_secs(5),
            "the frame did not wake the wait ({woke:?})"
        );
        assert!(sub.receive().unwrap().is_some());
        done.send(()).unwrap();
    });

    // The wake-up consumed its notification: the next wait sleeps its full timeout
    // again instead of returning at once on a stale one.
    let start = Instant::now();
    sub.wait(Duration::from_millis(50)).unwrap();
    assert!(start.elapsed() >= Duration::from_millis(45));
}
