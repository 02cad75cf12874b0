//! `passthrough`: republish every frame, after optional busy work and sleep (a stand-in
//! stage).

mod params;
pub use params::*;

use std::time::Duration;

use lidarflow_graph::{duration_ns, ms_to_duration};
use lidarflow_node::{BoxError, Context, Frame, Output, Transform};
use lidarflow_profile::clock::monotonic_ns;

use crate::Stage;

/// A passthrough stage.
pub struct Passthrough {
    work_ns: u64,
    sleep: Duration,
}

impl Passthrough {
    /// A passthrough doing `params.work_ms` of busy work, then `params.sleep_ms` of
    /// sleep, per frame.
    pub fn new(params: &PassthroughParams) -> Self {
        Self {
            // Saturating conversions: no value can panic here, validated or not.
            work_ns: duration_ns(ms_to_duration(params.work_ms)),
            sleep: ms_to_duration(params.sleep_ms),
        }
    }
}

impl Transform for Passthrough {
    /// Spins for the configured work, sleeps, then writes the frame's points unchanged.
    fn process(
        &mut self,
        _ctx: &mut Context,
        input: &Frame,
        output: &mut Output<'_>,
    ) -> Result<(), BoxError> {
        let started_ns = monotonic_ns();
        // Busy work on purpose: a sleeping stage would not load the CPU the way a real
        // algorithm does, and budget tests want the time spent, not waited.
        while monotonic_ns().saturating_sub(started_ns) < self.work_ns {
            std::hint::spin_loop();
        }
        // A slow stage that is not busy (a GPU, a disk): the overload test's slow
        // consumer, which must not take a core from the stages it is slower than.
        if !self.sleep.is_zero() {
            std::thread::sleep(self.sleep);
        }
        let points = input.points();
        let n = points.len().min(output.spare_mut().len());
        output.spare_mut()[..n].copy_from_slice(&points[..n]);
        output.commit(n);
        Ok(())
    }
}

/// Runs a `passthrough` node (its registry entry).
pub(crate) fn start(stage: &mut Stage<'_>) -> anyhow::Result<()> {
    let passthrough = Passthrough::new(stage.params::<PassthroughParams>()?);
    Ok(lidarflow_node::run_transform(stage.as_mut(), passthrough)?)
}
