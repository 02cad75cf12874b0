//! Test a stage in one process, through real shared memory: [`TransformHarness`]
//! publishes input frames, runs the stage on the SDK's own path, and reads its output;
//! [`CountingAllocator`] and [`allocations_in`] count what a frame allocates.
//!
//! ```ignore
//! #[global_allocator]
//! static GLOBAL: lidarflow_node::testing::CountingAllocator =
//!     lidarflow_node::testing::CountingAllocator;
//! ```

use std::sync::atomic::{AtomicU32, Ordering};
use std::time::Duration;

use lidarflow_bus::{FramePublisher, FrameSubscriber, TopicSpec};
use lidarflow_cloud::{FrameHeader, Point};
use lidarflow_profile::clock::monotonic_ns;

pub use lidarflow_testkit::{allocations_in, CountingAllocator};

use crate::{Context, Error, Frame, NodeSpec, Transform};

/// A transform between an input topic this harness publishes and an output topic it
/// reads, in its own graph domain.
pub struct TransformHarness {
    ctx: Context,
    input: FramePublisher,
    from_input: FrameSubscriber,
    output: FramePublisher,
    from_output: FrameSubscriber,
    sequence: u64,
}

impl TransformHarness {
    /// A harness whose frames hold up to `max_points` points.
    pub fn new(max_points: usize) -> Result<Self, Error> {
        static HARNESSES: AtomicU32 = AtomicU32::new(0);
        let graph = format!(
            "test-{}-{}",
            std::process::id(),
            HARNESSES.fetch_add(1, Ordering::Relaxed)
        );
        let topic = |node: &str| TopicSpec {
            graph: graph.clone(),
            node: node.to_string(),
            max_points,
            consumers: 1,
            buffer: 4,
            lossless: false,
        };
        let spec = NodeSpec {
            graph_file: std::path::PathBuf::new(),
            id: 1,
            topic: topic("stage"),
            input: Some(topic("input")),
            buffer: 4,
            budget_ns: None,
            end_to_end_budget_ns: None,
        };
        let ctx = Context::open(spec)?;
        let input_spec = topic("input");
        let output_spec = topic("stage");
        let input = FramePublisher::create(&ctx.bus, &input_spec, 0)?;
        let from_input = FrameSubscriber::create(&ctx.bus, &input_spec, 4)?;
        let output = FramePublisher::create(&ctx.bus, &output_spec, 1)?;
        let from_output = FrameSubscriber::create(&ctx.bus, &output_spec, 4)?;
        for (publisher, subscriber) in [(&input, &from_input), (&output, &from_output)] {
            publisher.connect();
            subscriber.connect();
        }
        Ok(Self {
            ctx,
            input,
            from_input,
            output,
            from_output,
            sequence: 0,
        })
    }

    /// The stage's context (to build the stage with).
    pub fn context(&mut self) -> &mut Context {
        &mut self.ctx
    }

    /// Publishes `points` as the next input frame.
    pub fn send(&mut self, points: &[Point]) -> Result<(), Error> {
        let header = FrameHeader {
            sequence: self.sequence,
            source_complete_ns: monotonic_ns(),
            ..FrameHeader::default()
        };
        self.sequence += 1;
        self.input.publish_slice(&header, monotonic_ns(), points)?;
        Ok(())
    }

    /// Receives the next input frame and runs `stage` on it the way a node does (a
    /// loaned output frame, written once, then sent); false when no input was queued.
    pub fn step<T: Transform>(&mut self, stage: &mut T) -> Result<bool, Error> {
        let Some(received) = self.from_input.receive()? else {
            return Ok(false);
        };
        let received_ns = monotonic_ns();
        self.ctx.received_ns = received_ns;
        crate::stage::transform_one(
            &mut self.ctx,
            &self.output,
            stage,
            &received.frame,
            received_ns,
        );
        Ok(true)
    }

    /// The next output frame the stage published, read in place.
    pub fn output(&mut self) -> Result<Option<Frame>, Error> {
        let _ = self.from_output.wait(Duration::from_millis(1));
        Ok(self.from_output.receive()?.map(|r| r.frame))
    }
}

/// True when `address` lies in a mapping of a file under `/dev/shm`: shared memory,
/// not a process's own heap (`/proc/self/maps`).
pub fn in_shared_memory(address: *const u8) -> bool {
    let Ok(maps) = std::fs::read_to_string("/proc/self/maps") else {
        return false;
    };
    let at = address as usize;
    maps.lines().any(|line| {
        let mut fields = line.split_whitespace();
        let Some((start, end)) = fields.next().and_then(|r| r.split_once('-')) else {
            return false;
        };
        let path = fields.nth(4).unwrap_or("");
        let (Ok(start), Ok(end)) = (
            usize::from_str_radix(start, 16),
            usize::from_str_radix(end, 16),
        ) else {
            return false;
        };
        path.starts_with("/dev/shm/") && (start..end).contains(&at)
    })
}
