//! `synthetic`: a simulated spinning LiDAR in a room, publishing frames on its own clock.

mod params;
pub use params::*;

use std::time::Duration;

use lidarflow_cloud::Point;
use lidarflow_node::{BoxError, Context, Frames, Produced, Source, WAKE_CHECK};
use lidarflow_profile::clock::{monotonic_ns, realtime_ns};
use lidarflow_sim::{noisy, Room, Scanner, VLP16_ELEVATION_DEG};

use crate::Stage;

/// A `synthetic` source: the room cast once, each frame a noisy copy of it.
pub struct Synthetic {
    base: Vec<Point>,
    last_offset_ns: u64,
    period_ns: u64,
    /// When the next revolution completes (monotonic ns); 0 before the first call.
    next_ns: u64,
    /// The node's `frames`: end after this many.
    frame_limit: Option<u64>,
    produced: u64,
    seed: u64,
    range_noise_m: f32,
}

impl Synthetic {
    /// A scanner of `params.rings` x `params.columns` at `params.rate_hz`; its first
    /// revolution completes one period after the first call (once its consumers are
    /// ready).
    pub fn new(params: &SyntheticParams) -> Self {
        let period_ns = lidarflow_graph::period_ns(params.rate_hz);
        let scanner = Scanner {
            rings: params.rings,
            columns: params.columns,
            min_elevation_deg: VLP16_ELEVATION_DEG.0,
            max_elevation_deg: VLP16_ELEVATION_DEG.1,
            period_ns,
        };
        // The room is static: cast it once, then perturb each frame's copy.
        let mut base = Vec::with_capacity(scanner.max_points());
        scanner.cast(&Room::default(), &mut base);
        Self {
            last_offset_ns: base.last().map_or(0, |p| u64::from(p.time_offset_ns)),
            base,
            period_ns,
            next_ns: 0,
            frame_limit: params.frames,
            produced: 0,
            seed: params.seed,
            range_noise_m: params.range_noise_m,
        }
    }
}

impl Source for Synthetic {
    /// Waits (up to the SDK's wake-up check) for the revolution to complete, then
    /// writes it into the loaned frame.
    fn produce(
        &mut self,
        ctx: &mut Context,
        frames: &mut Frames<'_>,
    ) -> Result<Produced, BoxError> {
        if self.frame_limit.is_some_and(|n| self.produced >= n) {
            return Ok(Produced::End);
        }
        let now = monotonic_ns();
        if self.next_ns == 0 {
            self.next_ns = now.saturating_add(self.period_ns);
        }
        if now < self.next_ns {
            ctx.nap(Duration::from_nanos(self.next_ns - now).min(WAKE_CHECK));
            return Ok(Produced::Continue);
        }
        // The revolution is complete now: what follows is the source's own work.
        let complete_ns = now;
        let sequence = frames.header_mut().sequence;
        let spare = frames.spare_mut();
        let n = self.base.len().min(spare.len());
        for (i, (out, point)) in spare.iter_mut().zip(&self.base).enumerate() {
            *out = noisy(point, self.seed, sequence, i, self.range_noise_m);
        }
        frames.commit(n);
        let first_point_ns = realtime_ns().saturating_sub(self.period_ns);
        let header = frames.header_mut();
        header.first_point_ns = first_point_ns;
        header.last_point_ns = first_point_ns + self.last_offset_ns;
        header.source_complete_ns = complete_ns;
        self.produced += 1;
        // Keep the sensor's pace; after a stall, resume from now rather than burst.
        self.next_ns = self
            .next_ns
            .saturating_add(self.period_ns)
            .max(monotonic_ns());
        Ok(Produced::Frame)
    }
}

/// Runs a `synthetic` node (its registry entry).
pub(crate) fn start(stage: &mut Stage<'_>) -> anyhow::Result<()> {
    let synthetic = Synthetic::new(stage.params::<SyntheticParams>()?);
    Ok(lidarflow_node::run_source(stage.as_mut(), synthetic)?)
}
