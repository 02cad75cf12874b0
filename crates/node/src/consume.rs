//! The consumer loop every stage with an input runs.

use std::time::Duration;

use lidarflow_bus::{Frame, FrameSubscriber, ReadyNotifier, Received};
use lidarflow_profile::clock::monotonic_ns;

use crate::context::WAKE_CHECK;
use crate::{Context, Error};

/// Consecutive failed waits on the input's event before a consumer gives up: one is a
/// signal that interrupted the sleep, many are a broken event channel.
pub(crate) const MAX_FAILED_WAITS: u32 = 3;

/// Sleeps on the input's event, drains every queued frame, hands each to `handle`
/// (which records it as done or failed), and sends stats once a second, until a stop
/// request, or until `handle` returns an error that ends the node ([`crate::Fatal`]).
/// `stage` is the [`Context`] or a stage holding one.
pub fn consume<S: AsMut<Context>>(
    stage: &mut S,
    mut handle: impl FnMut(&mut S, &Frame, u64) -> Result<(), crate::BoxError>,
) -> Result<(), Error> {
    let ctx = stage.as_mut();
    let spec = ctx.spec.input().cloned().ok_or(Error::NoInput)?;
    let subscriber = FrameSubscriber::create(&ctx.bus, &spec, ctx.spec.buffer)?;
    // Tell the producer once connected to it (and again whenever idle, so a restarted
    // producer hears it too); see `lidarflow_bus::ReadyNotifier` and `Context::publisher`.
    let ready = ReadyNotifier::create(&ctx.bus, &spec, usize::from(ctx.spec.id))?;
    let say_ready = |subscriber: &FrameSubscriber| {
        if subscriber.publishers() > 0 {
            subscriber.connect();
            ready.signal();
        }
    };
    say_ready(&subscriber);
    let mut failed_waits = 0;
    while !stage.as_mut().stopping() {
        let now = monotonic_ns();
        let ctx = stage.as_mut();
        ctx.tick(now);
        let nap = ctx
            .until_tick(now)
            .clamp(Duration::from_millis(1), WAKE_CHECK);
        if let Err(e) = subscriber.wait(nap) {
            // A signal interrupts the wait: SIGTERM is the way out; any other caught
            // signal just ends this nap (a SIGUSR1 used to kill the node here). Only a
            // wait that keeps failing is a broken event channel.
            if ctx.stopping() {
                break;
            }
            failed_waits += 1;
            if failed_waits > MAX_FAILED_WAITS {
                return Err(e.into());
            }
        } else {
            failed_waits = 0;
        }
        let mut frames = 0u32;
        loop {
            let received = match subscriber.receive() {
                Ok(Some(received)) => received,
                Ok(None) => {
                    if frames == 0 {
                        say_ready(&subscriber);
                    }
                    break;
                }
                Err(e) => {
                    stage.as_mut().frame_failed(&e);
                    break;
                }
            };
            let received_ns = count_in(stage.as_mut(), &spec.node, &received);
            frames += 1;
            handle(stage, &received.frame, received_ns).map_err(Error::Stage)?;
        }
    }
    Ok(())
}

/// Counts a frame taken from input `input` in (its queueing since the producer sent it,
/// the frames lost on the hop, a restarted producer's log line) and returns when it was
/// received (monotonic), which the context keeps as [`Context::received_ns`].
pub(crate) fn count_in(ctx: &mut Context, input: &str, received: &Received) -> u64 {
    let received_ns = monotonic_ns();
    let header = received.frame.header();
    let published_ns = header.last_stamp().map_or(received_ns, |s| s.published_ns);
    ctx.received_ns = received_ns;
    ctx.recorder
        .frame_received(header.sequence, received_ns.saturating_sub(published_ns));
    ctx.recorder.dropped(received.dropped);
    if received.producer_restarted {
        tracing::info!(
            "[{}] input `{input}` restarted (resumed at frame {})",
            ctx.name(),
            header.sequence
        );
    }
    received_ns
}
