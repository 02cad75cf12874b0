//! `passthrough`: republish every frame, after optional busy work and sleep (a stand-in
//! stage).

use std::time::Duration;

use lidarflow_bus::{Frame, FramePublisher};
use lidarflow_graph::{duration_ns, ms_to_duration, PassthroughParams};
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
