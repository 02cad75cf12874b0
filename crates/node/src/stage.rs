//! The shapes of a stage ([`Transform`], [`Sink`]; [`Source`] in its own module) and
//! [`run`], which turns one into a whole node process.

use std::process::ExitCode;

use lidarflow_bus::{Frame, FramePublisher, FrameWriter};
use lidarflow_cloud::{FrameHeader, Point};
use lidarflow_graph::read::Check;
use lidarflow_profile::clock::monotonic_ns;
use serde::de::DeserializeOwned;

use crate::failure::{FailureLine, Fatal};
use crate::source::{run_source, Source};
use crate::{consume, Context, NodeSpec};

/// A stage's own error: any error type, boxed (only on the failure path).
pub type BoxError = Box<dyn std::error::Error + Send + Sync>;

/// Exit status of a node whose parameters are wrong: the launcher stops the graph
/// (exit status 2 too) instead of restarting the node, which would fail the same way.
pub const EXIT_CONFIG: u8 = 2;

/// A parameter value the stage refuses in [`Transform::new`] (or a source's or sink's),
/// or later when only the data shows it (a source's `produce`: a bag topic of another
/// type): the node exits with status 2 and the launcher stops the graph, as for a
/// mistyped key. `Err(ConfigError::new("min_z_m must be below max_z_m").into())`.
#[derive(Debug, thiserror::Error)]
#[error("{0}")]
pub struct ConfigError(String);

impl ConfigError {
    /// The refusal, as a sentence naming the key and saying what would be right.
    pub fn new(message: impl Into<String>) -> Self {
        Self(message.into())
    }
}

/// How a program's stage is built from its node's table, before the first frame.
/// Separate from what the stage does ([`Transform`], [`Sink`], [`Source`]) because the
/// built-in kinds (`lidarflow-kinds`) run on those same traits with parameters the
/// graph has already read and checked.
pub trait Build: Sized {
    /// The node's parameters: the keys of its table in the graph file besides the ones
    /// every node has. Derive `serde::Deserialize` with `deny_unknown_fields`.
    type Params: DeserializeOwned;

    /// Builds the stage once, before the first frame: allocate here, not per frame.
    fn new(params: Self::Params, ctx: &mut Context) -> Result<Self, BoxError>;

    /// Checks what the parameters' types cannot say (a range, two keys together) with
    /// `check`'s methods, each problem reported at its key's line and column of the
    /// graph file, as the built-in kinds' are; the default checks nothing.
    fn check(_params: &Self::Params, _check: &mut Check<'_, '_, '_, '_>) {}
}

/// A stage that turns each input frame into one output frame, written once, in place,
/// into shared memory (a filter, a detector that labels points, a transform).
pub trait Transform {
    /// Writes the output of one input frame. `input` is the producer's shared-memory
    /// sample, read in place; `output` is a loaned sample that starts empty, with the
    /// input's header. An error drops the output and is counted as a failed frame; a
    /// [`Fatal`] one ends the node.
    fn process(
        &mut self,
        ctx: &mut Context,
        input: &Frame,
        output: &mut Output<'_>,
    ) -> Result<(), BoxError>;

    // SDK addition for a transform that builds something over the run (the mapper's map).
    /// Called once after a stop request (not when the input broke: a restart may resume).
    fn finish(&mut self, _ctx: &mut Context) {}
}

/// A stage that reads frames and publishes nothing in the graph (a recorder, a bridge
/// to another system, a safety check that raises an alarm).
pub trait Sink {
    /// Handles one input frame, read in place in shared memory. An error is counted
    /// as a failed frame (a failed part of it: [`Context::partial_failure`]); a
    /// [`Fatal`] one ends the node.
    fn consume(&mut self, ctx: &mut Context, input: &Frame) -> Result<(), BoxError>;

    /// Called once when the node stops (flush files here).
    fn finish(&mut self, _ctx: &mut Context) {}
}

/// The output frame a stage fills: a loaned shared-memory sample and its header.
pub struct Output<'p> {
    writer: FrameWriter<'p>,
    header: FrameHeader,
}

impl Output<'_> {
    /// Appends a point; false when the frame is full (the topic's `max_points`).
    pub fn push(&mut self, point: Point) -> bool {
        self.writer.push(point)
    }

    /// Points written so far.
    pub fn len(&self) -> usize {
        self.writer.len()
    }

    /// True before the first point.
    pub fn is_empty(&self) -> bool {
        self.writer.is_empty()
    }

    /// The points written so far, to change in place.
    pub fn points_mut(&mut self) -> &mut [Point] {
        self.writer.points_mut()
    }

    /// Every place of the sample after the written points, to write in bulk; then
    /// [`Self::commit`] how many were written. The places hold an earlier frame's
    /// points (the loan does not clear them): write whole points.
    pub fn spare_mut(&mut self) -> &mut [Point] {
        self.writer.spare_mut()
    }

    /// Marks `n` more places (written through [`Self::spare_mut`]) as points.
    pub fn commit(&mut self, n: usize) {
        self.writer.commit(n);
    }

    /// The frame's header (a transform's starts as its input's).
    pub fn header_mut(&mut self) -> &mut FrameHeader {
        &mut self.header
    }
}

/// Runs a transform node on `ctx` until a stop request, then [`Transform::finish`]; a
/// [`Fatal`] error ends it at once.
pub fn run_transform<T: Transform>(ctx: &mut Context, mut stage: T) -> Result<(), crate::Error> {
    let publisher = ctx.publisher()?;
    consume(ctx, |ctx, frame, received_ns| {
        transform_one(ctx, &publisher, &mut stage, frame, received_ns)
    })?;
    stage.finish(ctx);
    Ok(())
}

/// One frame through a transform: loan, process, send, record (also the test
/// harness's). Only a [`Fatal`] error comes back; any other is a failed frame.
pub(crate) fn transform_one<T: Transform>(
    ctx: &mut Context,
    publisher: &FramePublisher,
    stage: &mut T,
    frame: &Frame,
    received_ns: u64,
) -> Result<(), BoxError> {
    let writer = match publisher.loan_frame() {
        Ok(writer) => writer,
        Err(e) => {
            ctx.frame_failed(&e);
            return Ok(());
        }
    };
    let mut output = Output {
        writer,
        header: *frame.header(),
    };
    if let Err(e) = stage.process(ctx, frame, &mut output) {
        return failed(ctx, frame, e);
    }
    let Output { writer, header } = output;
    match writer.send(&header, received_ns) {
        Ok(sent) => {
            let done = sent.last_stamp().map_or(received_ns, |s| s.published_ns);
            ctx.frame_done(received_ns, done, sent.source_complete_ns);
        }
        Err(e) => ctx.frame_failed(&e),
    }
    Ok(())
}

/// A stage's error for `frame`: a [`Fatal`] one is handed back, any other counted.
fn failed(ctx: &mut Context, frame: &Frame, e: BoxError) -> Result<(), BoxError> {
    if e.is::<Fatal>() {
        return Err(e);
    }
    ctx.frame_failed(&FailureLine::new(frame.header().sequence, &e));
    Ok(())
}

/// Runs a sink node on `ctx` until a stop request or a [`Fatal`] error, then
/// [`Sink::finish`].
pub fn run_sink<S: Sink>(ctx: &mut Context, mut stage: S) -> Result<(), crate::Error> {
    let consumed = consume(ctx, |ctx, frame, received_ns| {
        match stage.consume(ctx, frame) {
            Ok(()) => ctx.frame_done(
                received_ns,
                monotonic_ns(),
                frame.header().source_complete_ns,
            ),
            Err(e) => return failed(ctx, frame, e),
        }
        Ok(())
    });
    stage.finish(ctx);
    consumed
}

/// Which of the three a stage is, for [`run`].
pub trait Stage: Sized {
    /// The stage's parameters.
    type Params: DeserializeOwned;
    /// Checks its parameters' values ([`Build::check`]).
    fn check(params: &Self::Params, check: &mut Check<'_, '_, '_, '_>);
    /// Builds it.
    fn build(params: Self::Params, ctx: &mut Context) -> Result<Self, BoxError>;
    /// Runs it until the end or a stop request.
    fn run_on(self, ctx: &mut Context) -> Result<(), crate::Error>;
}

/// The `main` of a node program: reads the node's spec from the launcher, its
/// parameters from the graph file (every problem reported as `file:line:column`, exit
/// status 2), builds the stage, and runs it until the launcher stops it.
///
/// ```no_run
/// # use lidarflow_node as node;
/// # struct Band;
/// # impl node::Build for Band {
/// #     type Params = ();
/// #     fn new(_: (), _: &mut node::Context) -> Result<Self, node::BoxError> { Ok(Band) }
/// # }
/// # impl node::Transform for Band {
/// #     fn process(&mut self, _: &mut node::Context, _: &node::Frame, _: &mut node::Output<'_>)
/// #         -> Result<(), node::BoxError> { Ok(()) }
/// # }
/// fn main() -> std::process::ExitCode {
///     node::run::<node::AsTransform<Band>>()
/// }
/// ```
pub fn run<S: Stage>() -> ExitCode {
    // Before any thread exists: stop requests are read from a descriptor.
    if let Err(e) = crate::stop::install() {
        eprintln!("lidarflow node: cannot set up signal handling: {e}");
        return ExitCode::FAILURE;
    }
    crate::init_logging();
    let spec = match NodeSpec::from_env() {
        Ok(spec) => spec,
        Err(e) => {
            tracing::error!("{e}");
            return ExitCode::from(EXIT_CONFIG);
        }
    };
    let name = spec.name().to_string();
    if let Err(e) = crate::die_with_launcher() {
        tracing::error!("[{name}] {e}");
        return ExitCode::FAILURE;
    }
    let params: S::Params = match lidarflow_graph::read_node_params_checked(
        &spec.graph_file,
        &name,
        lidarflow_graph::EXEC_KEYS,
        |check, params| S::check(params, check),
    ) {
        Ok(params) => params,
        Err(e) => {
            for line in e.to_string().lines() {
                tracing::error!("{line}");
            }
            return ExitCode::from(EXIT_CONFIG);
        }
    };
    let mut ctx = match Context::open(spec) {
        Ok(ctx) => ctx,
        Err(e) => {
            tracing::error!("[{name}] {e}");
            return ExitCode::FAILURE;
        }
    };
    let stage = match S::build(params, &mut ctx) {
        Ok(stage) => stage,
        Err(e) if e.is::<ConfigError>() => {
            tracing::error!("{}: node `{name}`: {e}", ctx.spec.graph_file.display());
            return ExitCode::from(EXIT_CONFIG);
        }
        Err(e) => {
            tracing::error!("[{name}] cannot start: {e}");
            return ExitCode::FAILURE;
        }
    };
    let result = stage.run_on(&mut ctx);
    // A finished source stays up until `run` stops the graph (see `Context::linger`);
    // one started by hand or by systemd just ends.
    if result.is_ok()
        && !ctx.stopping()
        && ctx.spec.inputs.is_empty()
        && std::env::var_os(crate::PARENT_PID_ENV).is_some()
    {
        ctx.linger();
    }
    // The last partial interval, so the launcher's summary counts every frame.
    ctx.send_stats(monotonic_ns());
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            tracing::error!("[{name}] {e}");
            if e.is_config() {
                ExitCode::from(EXIT_CONFIG)
            } else {
                ExitCode::FAILURE
            }
        }
    }
}

/// Runs a [`Transform`] through [`run`].
pub struct AsTransform<T>(T);
/// Runs a [`Sink`] through [`run`].
pub struct AsSink<T>(T);
/// Runs a [`Source`] through [`run`].
pub struct AsSource<T>(T);

impl<T: Transform + Build> Stage for AsTransform<T> {
    type Params = T::Params;
    fn check(params: &T::Params, check: &mut Check<'_, '_, '_, '_>) {
        T::check(params, check);
    }
    fn build(params: T::Params, ctx: &mut Context) -> Result<Self, BoxError> {
        T::new(params, ctx).map(AsTransform)
    }
    fn run_on(self, ctx: &mut Context) -> Result<(), crate::Error> {
        run_transform(ctx, self.0)
    }
}

impl<T: Sink + Build> Stage for AsSink<T> {
    type Params = T::Params;
    fn check(params: &T::Params, check: &mut Check<'_, '_, '_, '_>) {
        T::check(params, check);
    }
    fn build(params: T::Params, ctx: &mut Context) -> Result<Self, BoxError> {
        T::new(params, ctx).map(AsSink)
    }
    fn run_on(self, ctx: &mut Context) -> Result<(), crate::Error> {
        run_sink(ctx, self.0)
    }
}

impl<T: Source + Build> Stage for AsSource<T> {
    type Params = T::Params;
    fn check(params: &T::Params, check: &mut Check<'_, '_, '_, '_>) {
        T::check(params, check);
    }
    fn build(params: T::Params, ctx: &mut Context) -> Result<Self, BoxError> {
        T::new(params, ctx).map(AsSource)
    }
    fn run_on(self, ctx: &mut Context) -> Result<(), crate::Error> {
        run_source(ctx, self.0)
    }
}
