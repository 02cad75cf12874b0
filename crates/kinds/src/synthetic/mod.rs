//! `synthetic`: a simulated spinning LiDAR in a room, publishing frames on its own clock.

mod params;
pub use params::*;

use std::time::Duration;

use lidarflow_cloud::FrameHeader;
use lidarflow_profile::clock::{monotonic_ns, realtime_ns};
use lidarflow_sim::{noisy, Room, Scanner, VLP16_ELEVATION_DEG};

use crate::Stage;
use lidarflow_node::WAKE_CHECK;

/// Publishes `params.frames` frames (or forever) at `params.rate_hz`.
pub fn run(stage: &mut Stage<'_>, params: &SyntheticParams) -> anyhow::Result<()> {
    let publisher = stage.publisher()?;
    let period_ns = lidarflow_graph::period_ns(params.rate_hz);
    let scanner = Scanner {
        rings: params.rings,
        columns: params.columns,
        min_elevation_deg: VLP16_ELEVATION_DEG.0,
        max_elevation_deg: VLP16_ELEVATION_DEG.1,
        period_ns,
    };
    // The room is static: cast it once, then perturb each frame's copy in place.
    let mut base = Vec::with_capacity(scanner.max_points());
    scanner.cast(&Room::default(), &mut base);
    let last_offset_ns = base.last().map_or(0, |p| u64::from(p.time_offset_ns));

    let mut next_ns = monotonic_ns().saturating_add(period_ns);
    let mut sequence = 0u64;
    while params.frames.is_none_or(|n| sequence < n) {
        // Sleep until the revolution completes, waking to check for SIGTERM.
        loop {
            let now = monotonic_ns();
            stage.tick(now);
            if now >= next_ns || stage.stopping() {
                break;
            }
            let nap = Duration::from_nanos(next_ns - now).min(WAKE_CHECK);
            if !stage.nap(nap) {
                break;
            }
        }
        if stage.stopping() {
            break;
        }
        let complete_ns = monotonic_ns();
        let first_point_ns = realtime_ns().saturating_sub(period_ns);
        let header = FrameHeader {
            sequence,
            first_point_ns,
            last_point_ns: first_point_ns + last_offset_ns,
            source_complete_ns: complete_ns,
            ..FrameHeader::default()
        };
        stage.recorder.frame_in(sequence);
        let sent = publisher.publish_fn(&header, complete_ns, base.len(), |i| {
            noisy(&base[i], params.seed, sequence, i, params.range_noise_m)
        });
        match sent {
            Ok(sent) => {
                let done = sent.last_stamp().map_or(complete_ns, |s| s.published_ns);
                stage.frame_done(complete_ns, done, complete_ns);
            }
            Err(e) => stage.frame_failed(&e),
        }
        sequence += 1;
        // Keep the sensor's pace; after a stall, resume from now rather than burst.
        next_ns = next_ns.saturating_add(period_ns).max(monotonic_ns());
    }
    Ok(())
}

/// Runs a `synthetic` node (its registry entry).
pub(crate) fn start(stage: &mut Stage<'_>) -> anyhow::Result<()> {
    let params = stage.params::<SyntheticParams>()?;
    run(stage, params)
}
