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

use std::time::Duration;

use lidarflow_cloud::{FrameHeader, Point};
use lidarflow_files::Decoder;
use lidarflow_node::{BoxError, Context, Frames, Produced, Source, WAKE_CHECK};
use lidarflow_profile::clock::monotonic_ns;

use crate::sources::Speed;
use crate::Stage;

/// A `file` source: plays the files (once, `frames` of them, or forever with `loop`).
pub struct FilePlayer<'g> {
    params: &'g FileParams,
    decoder: Decoder,
    /// Grown by the files read, not preallocated from `max_points` (up to 100 million).
    points: Vec<Point>,
    period_ns: u64,
    /// Time between frames at `speed` (none: as fast as the graph takes them).
    pace_ns: Option<u64>,
    /// When frame 0 was due (monotonic ns); 0 before the first call.
    start_ns: u64,
    /// The next file to play.
    next_file: usize,
    /// The next frame's number (counting unreadable files too).
    sequence: u64,
    /// Frames published.
    sent: u64,
    unreadable: u64,
    cut_points: u64,
}

impl<'g> FilePlayer<'g> {
    /// The player of a node with `params`.
    pub fn new(params: &'g FileParams) -> Self {
        let period_ns = lidarflow_graph::period_ns(params.rate_hz);
        Self {
            params,
            decoder: Decoder::default(),
            points: Vec::new(),
            period_ns,
            pace_ns: match params.speed {
                Speed::Max => None,
                Speed::Factor(f) => {
                    Some(lidarflow_graph::seconds_to_ns(period_ns as f64 * 1e-9 / f))
                }
            },
            start_ns: 0,
            next_file: 0,
            sequence: 0,
            sent: 0,
            unreadable: 0,
            cut_points: 0,
        }
    }
}

impl Source for FilePlayer<'_> {
    /// Waits (up to the SDK's wake-up check) until the next file is due, then sends it.
    fn produce(
        &mut self,
        ctx: &mut Context,
        frames: &mut Frames<'_>,
    ) -> Result<Produced, BoxError> {
        let params = self.params;
        if params.frames.is_some_and(|n| self.sent >= n) {
            return Ok(Produced::End);
        }
        if self.next_file == params.files.len() {
            if !params.looping {
                return Ok(Produced::End);
            }
            self.next_file = 0;
        }
        if self.start_ns == 0 {
            self.start_ns = monotonic_ns();
        }
        if let Some(pace_ns) = self.pace_ns {
            let due_ns = self
                .start_ns
                .saturating_add(self.sequence.saturating_mul(pace_ns));
            let now = monotonic_ns();
            if now < due_ns {
                ctx.nap(Duration::from_nanos(due_ns - now).min(WAKE_CHECK));
                return Ok(Produced::Continue);
            }
        }
        let received_ns = monotonic_ns();
        let path = &params.files[self.next_file];
        self.next_file += 1;
        let frame = self.sequence;
        self.sequence += 1;
        if let Err(e) = self
            .decoder
            .read_file(path, params.format, &mut self.points)
        {
            self.unreadable += 1;
            ctx.frame_failed(&format_args!("skipped {}: {e}", path.display()));
            return Ok(Produced::Continue);
        }
        let max_points = frames.max_points();
        if self.points.len() > max_points {
            // The file grew since the graph was loaded (or `max_points` is smaller).
            self.cut_points += (self.points.len() - max_points) as u64;
            ctx.log_limited(&format_args!(
                "{} has {} points, the topic holds {max_points}; the rest are dropped (raise max_points)",
                path.display(),
                self.points.len(),
            ));
            self.points.truncate(max_points);
        }
        let first_point_ns = frame.saturating_mul(self.period_ns);
        let last_offset_ns = self
            .points
            .iter()
            .map(|p| p.time_offset_ns)
            .max()
            .unwrap_or(0);
        *frames.header_mut() = FrameHeader {
            sequence: frame,
            first_point_ns,
            last_point_ns: first_point_ns.saturating_add(u64::from(last_offset_ns)),
            ..FrameHeader::default()
        };
        if frames.send_slice(ctx, &self.points, received_ns) {
            self.sent += 1;
        }
        Ok(Produced::Continue)
    }

    /// Logs what was played.
    fn finish(&mut self, ctx: &mut Context) {
        tracing::info!(
            "[{}] {} frames from {} files ({} unreadable, {} points over max_points)",
            ctx.name(),
            self.sent,
            self.params.files.len(),
            self.unreadable,
            self.cut_points
        );
    }
}

/// Runs a `file` node (its registry entry).
pub(crate) fn start(stage: &mut Stage<'_>) -> anyhow::Result<()> {
    let player = FilePlayer::new(stage.params::<FileParams>()?);
    Ok(lidarflow_node::run_source(stage.as_mut(), player)?)
}
