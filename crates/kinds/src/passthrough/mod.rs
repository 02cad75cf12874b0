//! `passthrough`: republish every frame, after optional busy work and sleep (a stand-in
//! stage).

mod params;
pub use params::*;

use std::time::Duration;

use lidarflow_bus::{Frame, FramePublisher};
use lidarflow_graph::{duration_ns, ms_to_duration};
use lidarflow_profile::clock::monotonic_ns;

use crate::Stage;

/// A passthrough stage and its output.
pub struct Passthrough {
    work_ns: u64,
    sleep: Duration,
    publisher: FramePublisher,
}

impl Passthrough {
    /// A passthrough doing `params.work_ms` of busy work, then `params.sleep_ms` of
    /// sleep, per frame.
    pub fn new(params: &PassthroughParams, publisher: FramePublisher) -> Self {
        Self {
            // Saturating conversions: no value can panic here, validated or not.
            work_ns: duration_ns(ms_to_duration(params.work_ms)),
            sleep: ms_to_duration(params.sleep_ms),
            publisher,
        }
    }

    /// Spins for the configured work, sleeps, then forwards the frame.
    pub fn handle(&mut self, stage: &mut Stage<'_>, frame: &Frame, received_ns: u64) {
        // Busy work on purpose: a sleeping stage would not load the CPU the way a real
        // algorithm does, and budget tests want the time spent, not waited.
        while monotonic_ns().saturating_sub(received_ns) < self.work_ns {
            std::hint::spin_loop();
        }
        // A slow stage that is not busy (a GPU, a disk): the overload test's slow
        // consumer, which must not take a core from the stages it is slower than.
        if !self.sleep.is_zero() {
            std::thread::sleep(self.sleep);
        }
        crate::forward(stage, &self.publisher, frame, received_ns);
    }
}

/// Runs a `passthrough` node (its registry entry).
pub(crate) fn start(stage: &mut Stage<'_>) -> anyhow::Result<()> {
    let params = stage.params::<PassthroughParams>()?;
    let publisher = stage.publisher()?;
    let mut handler = Passthrough::new(params, publisher);
    crate::consume(stage, |stage, frame, received_ns| {
        handler.handle(stage, frame, received_ns)
    })
}
