//! A [`Join`]: a stage that reads several inputs and publishes when it decides (a
//! merge of two LiDARs), and [`run_join`], its loop.
//!
//! Frames arrive one at a time, each with the index of the input it came on, and the
//! stage is handed the frame itself: keeping it until the other inputs' frames are in is
//! zero copy (the sample stays where its producer wrote it). A subscriber may hold
//! [`lidarflow_bus::MAX_BORROWED`] frames at once, so a stage keeps at most one per input
//! and lets the older one go when a newer one arrives. Its output goes through the same
//! [`Frames`] a source writes into. The loop waits on every input's event in one
//! select(2) ([`lidarflow_bus::AnyInput`]) bounded by the stage's own deadline
//! ([`Join::due_ns`], a sync timeout), so a dead input never makes it wait forever.

use std::time::Duration;

use lidarflow_bus::{with_any_input, Frame, FrameSubscriber, ReadyNotifier, TopicSpec};
use lidarflow_profile::clock::monotonic_ns;

use crate::consume::{count_in, MAX_FAILED_WAITS};
use crate::context::WAKE_CHECK;
use crate::failure::{FailureLine, Fatal};
use crate::source::Frames;
use crate::{BoxError, Context, Error};

/// A stage that reads several inputs (`inputs = ["a", "b"]`) and publishes into
/// [`Frames`] when it has what it waits for.
pub trait Join {
    /// A frame arrived on input `input` (its place in the node's `inputs`). Keep it to
    /// use later, at most one per input; send into `frames` when a whole set is in. An
    /// error is counted as a failed frame; a [`Fatal`] one ends the node.
    fn arrived(
        &mut self,
        ctx: &mut Context,
        input: usize,
        frame: Frame,
        frames: &mut Frames<'_>,
    ) -> Result<(), BoxError>;

    /// The monotonic time (ns) at which the stage wants [`Self::due`] called, if any: a
    /// set that must go out even if an input stays silent.
    fn due_ns(&self) -> Option<u64>;

    /// Called once [`Self::due_ns`] has passed.
    fn due(
        &mut self,
        ctx: &mut Context,
        now_ns: u64,
        frames: &mut Frames<'_>,
    ) -> Result<(), BoxError>;

    /// Called once when the node stops: log its totals here.
    fn finish(&mut self, _ctx: &mut Context) {}
}

/// Runs a join node on `ctx` until a stop request or a [`Fatal`] error, then
/// [`Join::finish`].
pub fn run_join<J: Join>(ctx: &mut Context, mut stage: J) -> Result<(), Error> {
    let specs = ctx.spec.inputs.clone();
    if specs.is_empty() {
        return Err(Error::NoInput);
    }
    let publisher = ctx.publisher()?;
    let mut subscribers = Vec::with_capacity(specs.len());
    let mut readies = Vec::with_capacity(specs.len());
    for spec in &specs {
        subscribers.push(FrameSubscriber::create(&ctx.bus, spec, ctx.spec.buffer)?);
        readies.push(ReadyNotifier::create(
            &ctx.bus,
            spec,
            usize::from(ctx.spec.id),
        )?);
    }
    // Input frames are counted in as they arrive; a merged frame is not counted again.
    let mut frames = Frames::new(&publisher).counted_in_by_stage();
    let result = with_any_input(&subscribers, |any| {
        // Tell each producer once connected to it, and again whenever idle (see
        // `consume`).
        let say_ready = |i: usize| {
            if subscribers[i].publishers() > 0 {
                subscribers[i].connect();
                readies[i].signal();
            }
        };
        (0..subscribers.len()).for_each(say_ready);
        let mut failed_waits = 0;
        while !ctx.stopping() {
            let now = monotonic_ns();
            ctx.tick(now);
            let until_due = stage.due_ns().map_or(WAKE_CHECK, |due| {
                Duration::from_nanos(due.saturating_sub(now))
            });
            let nap = ctx
                .until_tick(now)
                .min(until_due)
                .clamp(Duration::from_micros(100), WAKE_CHECK);
            if let Err(e) = any.wait(nap) {
                if ctx.stopping() {
                    break;
                }
                failed_waits += 1;
                if failed_waits > MAX_FAILED_WAITS {
                    return Err(Error::from(e));
                }
            } else {
                failed_waits = 0;
            }
            let got = drain(ctx, &specs, &subscribers, &mut stage, &mut frames)?;
            for (input, count) in got.iter().enumerate().take(subscribers.len()) {
                if *count == 0 {
                    say_ready(input);
                }
            }
            run_due(ctx, &mut stage, &mut frames, monotonic_ns())?;
        }
        Ok(())
    })?;
    stage.finish(ctx);
    result
}

/// Hands every queued frame to the stage, one frame per input per pass, round-robin,
/// until every queue is empty: frames that queued up together reach the stage in the
/// order they were made, not one input's backlog before the other's first frame.
/// Returns how many frames each input had.
pub(crate) fn drain<J: Join>(
    ctx: &mut Context,
    specs: &[TopicSpec],
    subscribers: &[FrameSubscriber],
    stage: &mut J,
    frames: &mut Frames<'_>,
) -> Result<[u32; lidarflow_graph::MAX_INPUTS], Error> {
    let mut got = [0u32; lidarflow_graph::MAX_INPUTS];
    loop {
        let mut any = false;
        for (input, subscriber) in subscribers.iter().enumerate() {
            let received = match subscriber.receive() {
                Ok(Some(received)) => received,
                Ok(None) => continue,
                Err(e) => {
                    ctx.frame_failed(&e);
                    continue;
                }
            };
            any = true;
            if let Some(count) = got.get_mut(input) {
                *count += 1;
            }
            count_in(ctx, &specs[input].node, &received);
            let sequence = received.frame.header().sequence;
            let outcome = stage.arrived(ctx, input, received.frame, frames);
            frames.report(ctx);
            handled(ctx, sequence, outcome)?;
        }
        if !any {
            return Ok(got);
        }
    }
}

/// Calls [`Join::due`] when the stage's deadline has passed by `now_ns`.
pub(crate) fn run_due<J: Join>(
    ctx: &mut Context,
    stage: &mut J,
    frames: &mut Frames<'_>,
    now_ns: u64,
) -> Result<(), Error> {
    if stage.due_ns().is_some_and(|due| due <= now_ns) {
        let outcome = stage.due(ctx, now_ns, frames);
        frames.report(ctx);
        handled(ctx, frames.sent(), outcome)?;
    }
    Ok(())
}

/// A stage's outcome: a [`Fatal`] error ends the node, any other is a failed frame.
fn handled(ctx: &mut Context, sequence: u64, outcome: Result<(), BoxError>) -> Result<(), Error> {
    match outcome {
        Ok(()) => Ok(()),
        Err(e) if e.is::<Fatal>() => Err(Error::Stage(e)),
        Err(e) => {
            ctx.frame_failed(&FailureLine::new(sequence, &e));
            Ok(())
        }
    }
}
