//! Test a stage in one process, through real shared memory: [`TransformHarness`]
//! publishes input frames, runs the stage on the SDK's own path, and reads its output
//! ([`SourceHarness`]: a source on the SDK's source loop; [`JoinHarness`]: a join on
//! its pass over several inputs);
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

use crate::{BoxError, Context, Error, Frame, Frames, Join, NodeSpec, Produced, Source, Transform};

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

/// Frames a harness's topics queue (and its reader holds) before the oldest is dropped.
const HARNESS_BUFFER: usize = 8;

/// The topic `node` of a harness's own graph domain, of `max_points` points.
fn harness_topic(graph: &str, node: &str, max_points: usize) -> TopicSpec {
    TopicSpec {
        graph: graph.to_string(),
        node: node.to_string(),
        max_points,
        consumers: 1,
        buffer: HARNESS_BUFFER,
        lossless: false,
    }
}

/// The context of node `stage` (reading `inputs` topics: `input`, or `input0`,
/// `input1`, ... for several) in a fresh graph domain, and the publisher of its output
/// with a connected reader.
fn harness_stage(
    max_points: usize,
    inputs: usize,
) -> Result<(Context, FramePublisher, FrameSubscriber), Error> {
    static HARNESSES: AtomicU32 = AtomicU32::new(0);
    let graph = format!(
        "test-{}-{}",
        std::process::id(),
        HARNESSES.fetch_add(1, Ordering::Relaxed)
    );
    let spec = NodeSpec {
        graph_file: std::path::PathBuf::new(),
        id: 1,
        topic: harness_topic(&graph, "stage", max_points),
        inputs: (0..inputs)
            .map(|i| {
                let name = if inputs == 1 {
                    "input".to_string()
                } else {
                    format!("input{i}")
                };
                harness_topic(&graph, &name, max_points)
            })
            .collect(),
        buffer: HARNESS_BUFFER,
        budget_ns: None,
        end_to_end_budget_ns: None,
    };
    let ctx = Context::open(spec)?;
    let output = FramePublisher::create(&ctx.bus, &ctx.spec.topic, 1)?;
    let from_output = FrameSubscriber::create(&ctx.bus, &ctx.spec.topic, HARNESS_BUFFER)?;
    output.connect();
    from_output.connect();
    Ok((ctx, output, from_output))
}

/// The next frame `from_output` holds, read in place.
fn next_output(from_output: &mut FrameSubscriber) -> Result<Option<Frame>, Error> {
    let _ = from_output.wait(Duration::from_millis(1));
    Ok(from_output.receive()?.map(|r| r.frame))
}

impl TransformHarness {
    /// A harness whose frames hold up to `max_points` points.
    pub fn new(max_points: usize) -> Result<Self, Error> {
        let (ctx, output, from_output) = harness_stage(max_points, 1)?;
        let input_spec = ctx.spec.input().cloned().ok_or(Error::NoInput)?;
        let input = FramePublisher::create(&ctx.bus, &input_spec, 0)?;
        let from_input = FrameSubscriber::create(&ctx.bus, &input_spec, HARNESS_BUFFER)?;
        input.connect();
        from_input.connect();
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
        )
        .map_err(Error::Stage)?;
        Ok(true)
    }

    /// The next output frame the stage published, read in place.
    pub fn output(&mut self) -> Result<Option<Frame>, Error> {
        next_output(&mut self.from_output)
    }
}

/// A [`Join`] reading several input topics this harness publishes, and an output topic
/// it reads, in its own graph domain.
pub struct JoinHarness {
    ctx: Context,
    inputs: Vec<FramePublisher>,
    from_inputs: Vec<FrameSubscriber>,
    /// The input topics (as `run_join` keeps them).
    specs: Vec<TopicSpec>,
    output: FramePublisher,
    from_output: FrameSubscriber,
    /// The next output frame's sequence.
    next_sequence: u64,
}

impl JoinHarness {
    /// A harness of `inputs` input topics (two or more; one is a transform's, see
    /// [`TransformHarness`]); every topic's frames hold
    /// `max_points` times `inputs` points, so the output holds all inputs' together.
    pub fn new(inputs: usize, max_points: usize) -> Result<Self, Error> {
        let (ctx, output, from_output) = harness_stage(max_points * inputs, inputs)?;
        let mut publishers = Vec::with_capacity(inputs);
        let mut subscribers = Vec::with_capacity(inputs);
        for spec in &ctx.spec.inputs {
            let publisher = FramePublisher::create(&ctx.bus, spec, 0)?;
            let subscriber = FrameSubscriber::create(&ctx.bus, spec, HARNESS_BUFFER)?;
            publisher.connect();
            subscriber.connect();
            publishers.push(publisher);
            subscribers.push(subscriber);
        }
        let specs = ctx.spec.inputs.clone();
        Ok(Self {
            ctx,
            inputs: publishers,
            from_inputs: subscribers,
            specs,
            output,
            from_output,
            next_sequence: 0,
        })
    }

    /// The stage's context (to build the stage with, and read its stats).
    pub fn context(&mut self) -> &mut Context {
        &mut self.ctx
    }

    /// Publishes `points` with `header` (its sweep times, sequence and
    /// `source_complete_ns` as the test sets them) on input `input`.
    pub fn send(
        &mut self,
        input: usize,
        header: &FrameHeader,
        points: &[Point],
    ) -> Result<(), Error> {
        let publisher = self.inputs.get(input).ok_or(Error::NoInput)?;
        publisher.publish_slice(header, monotonic_ns(), points)?;
        Ok(())
    }

    /// Runs the SDK's join pass the way a node does after a wake-up: every queued input
    /// frame handed to `stage` (one per input in turn), then [`Join::due`] if its
    /// deadline has passed by `now_ns`. Returns how many input frames were handed over.
    /// Output frames are numbered on from the last step's; a frame the stage left half
    /// written (not sent) within a step is dropped at its end, unlike in a node.
    pub fn step<J: Join>(&mut self, stage: &mut J, now_ns: u64) -> Result<u32, Error> {
        let mut frames = Frames::new(&self.output)
            .counted_in_by_stage()
            .numbered_from(self.next_sequence);
        let got = crate::join::drain(
            &mut self.ctx,
            &self.specs,
            &self.from_inputs,
            stage,
            &mut frames,
        )?;
        crate::join::run_due(&mut self.ctx, stage, &mut frames, now_ns)?;
        self.next_sequence = frames.header_mut().sequence;
        Ok(got.iter().sum())
    }

    /// The next output frame the stage published, read in place.
    pub fn output(&mut self) -> Result<Option<Frame>, Error> {
        next_output(&mut self.from_output)
    }
}

/// A source publishing to a topic this harness reads, in its own graph domain.
pub struct SourceHarness {
    ctx: Context,
    output: FramePublisher,
    from_output: FrameSubscriber,
}

impl SourceHarness {
    /// A harness whose frames hold up to `max_points` points (it holds the last 8
    /// frames sent).
    pub fn new(max_points: usize) -> Result<Self, Error> {
        let (ctx, output, from_output) = harness_stage(max_points, 0)?;
        Ok(Self {
            ctx,
            output,
            from_output,
        })
    }

    /// The source's context (to build the source with, and read its stats).
    pub fn context(&mut self) -> &mut Context {
        &mut self.ctx
    }

    /// Runs `stage` on the SDK's source loop for up to `calls` calls of `produce`
    /// (fewer when it ends or fails), then `finish`, as at a stop: a frame still
    /// being filled then is dropped. Returns what the last call said. Each run is a
    /// whole run of the node: frames are numbered from 0 again.
    pub fn run<S: Source>(&mut self, stage: &mut S, calls: usize) -> Result<Produced, BoxError> {
        crate::source::drive(&mut self.ctx, &self.output, stage, calls)
    }

    /// The next frame the source published, read in place.
    pub fn output(&mut self) -> Result<Option<Frame>, Error> {
        next_output(&mut self.from_output)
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
