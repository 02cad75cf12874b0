//! The SDK's additions for stages with a side topic: the input frame's receive time on
//! the context, and a transform's `finish` at the stop.

#![allow(clippy::unwrap_used)]

use std::cell::Cell;
use std::rc::Rc;

use lidarflow_node::testing::TransformHarness;
use lidarflow_node::{clock, BoxError, Context, Frame, NodeSpec, Output, Point, Transform};

/// Copies its input and remembers the receive time the context gave it, and how often
/// it was finished.
#[derive(Default)]
struct Stamps {
    seen: Vec<u64>,
    finished: Rc<Cell<u32>>,
}

impl Transform for Stamps {
    fn process(
        &mut self,
        ctx: &mut Context,
        input: &Frame,
        output: &mut Output<'_>,
    ) -> Result<(), BoxError> {
        self.seen.push(ctx.received_ns());
        for &p in input.points() {
            output.push(p);
        }
        Ok(())
    }

    fn finish(&mut self, _ctx: &mut Context) {
        self.finished.set(self.finished.get() + 1);
    }
}

#[test]
fn a_side_topic_is_stamped_with_the_receive_time_of_its_points() {
    let mut harness = TransformHarness::new(8).unwrap();
    let mut stage = Stamps::default();
    assert_eq!(harness.context().received_ns(), 0, "no frame yet");
    for _ in 0..2 {
        harness.send(&[Point::at(1.0, 2.0, 3.0)]).unwrap();
        let before = clock::monotonic_ns();
        assert!(harness.step(&mut stage).unwrap());
        let after = clock::monotonic_ns();
        let seen = *stage.seen.last().unwrap();
        assert!(
            (before..=after).contains(&seen),
            "{before} <= {seen} <= {after}"
        );
        let out = harness.output().unwrap().unwrap();
        assert_eq!(out.header().last_stamp().unwrap().received_ns, seen);
    }
    assert!(stage.seen[0] < stage.seen[1], "each frame's own time");
    assert_eq!(stage.finished.get(), 0, "the harness never stops the stage");
}

#[test]
fn a_transform_finishes_once_after_a_stop_request() {
    lidarflow_node::stop::install().unwrap();
    // This thread blocks SIGTERM (install), so raising it only marks the stop request.
    nix::sys::signal::raise(nix::sys::signal::Signal::SIGTERM).unwrap();
    let topic = |node: &str| lidarflow_bus::TopicSpec {
        graph: format!("test-finish-{}", std::process::id()),
        node: node.to_string(),
        max_points: 8,
        consumers: 0,
        buffer: 4,
        lossless: false,
    };
    let spec = NodeSpec {
        graph_file: std::path::PathBuf::new(),
        id: 1,
        topic: topic("stage"),
        inputs: vec![topic("input")],
        buffer: 4,
        budget_ns: None,
        end_to_end_budget_ns: None,
    };
    let mut ctx = Context::open(spec).unwrap();
    let stage = Stamps::default();
    let finished = Rc::clone(&stage.finished);
    lidarflow_node::run_transform(&mut ctx, stage).unwrap();
    assert_eq!(finished.get(), 1);
}
