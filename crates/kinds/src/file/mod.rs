//! `file`: play point cloud files (PCD, PLY, XYZ/CSV, LAS/LAZ, KITTI `.bin`) as frames,
//! one file per frame, in name order, at `rate_hz` times `speed` (or, with
//! `speed = "max"`, as fast as the graph takes them: a batch run).
//!
//! Frame `n` (counting on across loops) is stamped with sensor time `n / rate_hz`
//! seconds (`first_point_ns`), its last point that plus the largest point time offset.
//! A file that cannot be read is reported and skipped (its sequence number is left
//! unused, so the stamps of the others do not move). The file buffer and the point
//! buffer are reused from file to file; each file is copied once, into its shared
//! memory sample.

mod params;
pub use params::*;

use lidarflow_cloud::{FrameHeader, Point};
use lidarflow_files::Decoder;
use lidarflow_profile::clock::monotonic_ns;

use crate::sources::{sleep_until, Speed};
use crate::Stage;

/// Plays the files (once, `frames` of them, or forever with `loop`).
pub fn run(stage: &mut Stage<'_>, params: &FileParams) -> anyhow::Result<()> {
    let publisher = stage.publisher()?;
    let period_ns = lidarflow_graph::period_ns(params.rate_hz);
    let pace_ns = match params.speed {
        Speed::Max => None,
        Speed::Factor(f) => Some(lidarflow_graph::seconds_to_ns(period_ns as f64 * 1e-9 / f)),
    };
    let mut decoder = Decoder::default();
    // Grown by the files read, not preallocated from `max_points` (up to 100 million).
    let mut points: Vec<Point> = Vec::new();
    let start_ns = monotonic_ns();
    let (mut sequence, mut sent, mut unreadable, mut cut_points) = (0u64, 0u64, 0u64, 0u64);
    'play: loop {
        for path in &params.files {
            if stage.stopping() || params.frames.is_some_and(|n| sent >= n) {
                break 'play;
            }
            if let Some(pace_ns) = pace_ns {
                let due_ns = start_ns.saturating_add(sequence.saturating_mul(pace_ns));
                if !sleep_until(stage, due_ns) {
                    break 'play;
                }
            }
            let received_ns = monotonic_ns();
            stage.tick(received_ns);
            let frame = sequence;
            sequence += 1;
            if let Err(e) = decoder.read_file(path, params.format, &mut points) {
                unreadable += 1;
                stage.frame_failed(&format_args!("skipped {}: {e}", path.display()));
                continue;
            }
            if points.len() > publisher.max_points() {
                // The file grew since the graph was loaded (or `max_points` is smaller).
                cut_points += (points.len() - publisher.max_points()) as u64;
                stage.log_limited(&format_args!(
                    "{} has {} points, the topic holds {}; the rest are dropped (raise max_points)",
                    path.display(),
                    points.len(),
                    publisher.max_points()
                ));
                points.truncate(publisher.max_points());
            }
            let first_point_ns = frame.saturating_mul(period_ns);
            let last_offset_ns = points.iter().map(|p| p.time_offset_ns).max().unwrap_or(0);
            let complete_ns = monotonic_ns();
            let header = FrameHeader {
                sequence: frame,
                first_point_ns,
                last_point_ns: first_point_ns.saturating_add(u64::from(last_offset_ns)),
                source_complete_ns: complete_ns,
                point_count: points.len() as u32,
                ..FrameHeader::default()
            };
            stage.recorder.frame_in(frame);
            match publisher.publish_slice(&header, received_ns, &points) {
                Ok(header) => {
                    sent += 1;
                    let done = header.last_stamp().map_or(complete_ns, |s| s.published_ns);
                    stage.frame_done(received_ns, done, complete_ns);
                }
                Err(e) => stage.frame_failed(&e),
            }
        }
        if !params.looping {
            break;
        }
    }
    tracing::info!(
        "[{}] {sent} frames from {} files ({unreadable} unreadable, {cut_points} points over max_points)",
        stage.node.name,
        params.files.len()
    );
    Ok(())
}

/// Runs a `file` node (its registry entry).
pub(crate) fn start(stage: &mut Stage<'_>) -> anyhow::Result<()> {
    let params = stage.params::<FileParams>()?;
    run(stage, params)
}
