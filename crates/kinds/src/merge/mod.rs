//! `merge`: joins the latest frame of each input (two LiDARs, each already in the robot
//! frame through its `mount`) into one frame, by a sync policy.
//!
//! A *set* collects at most one frame per input. It goes out as soon as every input
//! that is alive has a frame in it, or `timeout_ms` after its first frame arrived with
//! whatever is in by then. A frame that cannot join the set (its input already has one
//! there, or its time is more than `window_ms` from a frame in it) sends the set first
//! and starts the next: no frame is lost to syncing. A set sent without some input is
//! flagged [`frame_flags::INCOMPLETE`] and counted; that input counts as dead from then
//! on, so the next sets go out without waiting for it, until it sends again (a restarted
//! driver is picked up at its first frame). An input frame older than `max_age_ms` on
//! arrival is dropped and counted.
//!
//! The frames of a set are held as they arrived, in their producers' shared memory, and
//! copied once, into the merged frame's loaned sample: each point gets its input's index
//! in `sensor`, and its `time_offset_ns` counted from the merged frame's first point.
//! The merged header is the oldest input frame's (its stage stamps, so the end-to-end
//! age of a merged frame counts from its oldest input), with the sweep times spanning
//! every input's.

mod params;
pub use params::*;

use lidarflow_cloud::frame_flags;
use lidarflow_graph::{duration_ns, ms_to_duration};
use lidarflow_node::{BoxError, Context, Frame, FrameHeader, Frames, Join};
use lidarflow_profile::clock::monotonic_ns;

use crate::Stage;

/// One input: its name, the frame it has in the set, and its totals.
struct Input {
    name: String,
    held: Option<Frame>,
    /// It missed a set and has sent nothing since: sets do not wait for it.
    dead: bool,
    /// Sets sent without it.
    missed: u64,
    /// Its frames dropped for being older than `max_age_ms`.
    stale: u64,
}

/// A merge stage.
pub struct Merge {
    inputs: Vec<Input>,
    window_ns: u64,
    timeout_ns: u64,
    max_age_ns: u64,
    clock: SyncClock,
    /// When the set's first frame arrived (monotonic); `None` while the set is empty.
    set_started_ns: Option<u64>,
    /// Sets sent with every input.
    complete: u64,
    /// Sets sent without one or more inputs.
    incomplete: u64,
}

impl Merge {
    /// A merge of the inputs named `inputs` (in the node's order).
    pub fn new(params: &MergeParams, inputs: Vec<String>) -> Self {
        let ns = |ms: f64| duration_ns(ms_to_duration(ms));
        Self {
            inputs: inputs
                .into_iter()
                .map(|name| Input {
                    name,
                    held: None,
                    dead: false,
                    missed: 0,
                    stale: 0,
                })
                .collect(),
            window_ns: ns(params.window_ms),
            timeout_ns: ns(params.timeout_ms),
            max_age_ns: ns(params.max_age_ms),
            clock: params.clock,
            set_started_ns: None,
            complete: 0,
            incomplete: 0,
        }
    }

    /// The time the window compares, of a frame's header.
    fn time_ns(&self, header: &FrameHeader) -> u64 {
        match self.clock {
            SyncClock::Sensor => header.last_point_ns,
            SyncClock::Arrival => header.source_complete_ns,
        }
    }

    /// True when a frame of time `t_ns` may join the set: within the window of every
    /// frame in it.
    fn fits(&self, t_ns: u64) -> bool {
        self.inputs
            .iter()
            .filter_map(|i| i.held.as_ref())
            .all(|f| self.time_ns(f.header()).abs_diff(t_ns) <= self.window_ns)
    }

    /// True when every input that is alive has a frame in the set.
    fn ready(&self) -> bool {
        self.inputs.iter().all(|i| i.held.is_some() || i.dead)
    }

    /// Sends the set (if it has any frame) as one frame, received at `now_ns`; the
    /// inputs missing from it count as late, but for `arriving`, whose frame is here
    /// and starts the next set.
    fn send(
        &mut self,
        ctx: &mut Context,
        frames: &mut Frames<'_>,
        now_ns: u64,
        arriving: Option<usize>,
    ) {
        self.set_started_ns = None;
        let held = || self.inputs.iter().filter_map(|i| i.held.as_ref());
        let Some(oldest) = held().min_by_key(|f| f.header().source_complete_ns) else {
            return;
        };
        let first_ns = held().map(|f| f.header().first_point_ns).min().unwrap_or(0);
        let last_ns = held().map(|f| f.header().last_point_ns).max().unwrap_or(0);
        let partial = held().any(|f| f.header().is_partial());
        let robot_frame = held().all(|f| f.header().in_robot_frame());
        if !robot_frame && held().any(|f| f.header().in_robot_frame()) {
            ctx.log_limited(&format_args!(
                "merging frames in different frames: some inputs have a `mount` (robot \
                 frame), some not (their sensor's frame); give every sensor a `mount`"
            ));
        }
        let missing = self.inputs.iter().filter(|i| i.held.is_none()).count();
        let header = frames.header_mut();
        *header = FrameHeader {
            sequence: header.sequence,
            first_point_ns: first_ns,
            last_point_ns: last_ns,
            flags: (if partial { frame_flags::PARTIAL } else { 0 })
                | (if missing > 0 {
                    frame_flags::INCOMPLETE
                } else {
                    0
                })
                | (if robot_frame {
                    frame_flags::ROBOT_FRAME
                } else {
                    0
                }),
            ground_plane: [0.0; 4],
            ..*oldest.header()
        };
        for (index, input) in self.inputs.iter().enumerate() {
            let Some(frame) = &input.held else {
                continue;
            };
            let shift_ns = frame.header().first_point_ns.saturating_sub(first_ns);
            // The places after the points committed so far (the graph sizes a merge's
            // frames for all of its inputs' together).
            let spare = frames.spare_mut();
            let n = frame.points().len().min(spare.len());
            let out = &mut spare[..n];
            out.copy_from_slice(&frame.points()[..n]);
            for p in out.iter_mut() {
                p.sensor = index as u8; // at most MAX_INPUTS (16) inputs
                p.time_offset_ns = p
                    .time_offset_ns
                    .saturating_add(u32::try_from(shift_ns).unwrap_or(u32::MAX));
            }
            frames.commit(n);
        }
        for (index, input) in self.inputs.iter_mut().enumerate() {
            if input.held.take().is_some() || Some(index) == arriving {
                continue;
            }
            input.missed += 1;
            if !input.dead {
                input.dead = true;
                tracing::warn!(
                    "[{}] input `{}` is late: sending without it (frames flagged incomplete) \
                     until it sends again",
                    ctx.name(),
                    input.name
                );
            }
        }
        if missing > 0 {
            self.incomplete += 1;
        } else {
            self.complete += 1;
        }
        frames.send(ctx, now_ns);
    }
}

impl Join for Merge {
    /// Holds the frame in the set, sending the set first when the frame cannot join it
    /// and after it when the set is whole.
    fn arrived(
        &mut self,
        ctx: &mut Context,
        input: usize,
        frame: Frame,
        frames: &mut Frames<'_>,
    ) -> Result<(), BoxError> {
        let now = monotonic_ns();
        let Some(slot) = self.inputs.get_mut(input) else {
            return Ok(()); // the SDK hands only the node's own inputs
        };
        if frame.header().age_ns(now) > self.max_age_ns {
            slot.stale += 1;
            let (name, sequence) = (slot.name.clone(), frame.header().sequence);
            ctx.log_limited(&format_args!(
                "dropped frame {sequence} of input `{name}`: older than max_age_ms on arrival"
            ));
            return Ok(());
        }
        if slot.dead {
            slot.dead = false;
            tracing::info!(
                "[{}] input `{}` sends again: merging it",
                ctx.name(),
                slot.name
            );
        }
        let taken = slot.held.is_some();
        if taken || !self.fits(self.time_ns(frame.header())) {
            self.send(ctx, frames, now, Some(input));
        }
        self.inputs[input].held = Some(frame);
        self.set_started_ns.get_or_insert(now);
        if self.ready() {
            self.send(ctx, frames, now, None);
        }
        Ok(())
    }

    fn due_ns(&self) -> Option<u64> {
        self.set_started_ns
            .map(|t| t.saturating_add(self.timeout_ns))
    }

    /// The set's timeout: sends it without the inputs still missing.
    fn due(
        &mut self,
        ctx: &mut Context,
        now_ns: u64,
        frames: &mut Frames<'_>,
    ) -> Result<(), BoxError> {
        self.send(ctx, frames, now_ns, None);
        Ok(())
    }

    fn finish(&mut self, ctx: &mut Context) {
        let inputs: Vec<String> = self
            .inputs
            .iter()
            .map(|i| format!("`{}` missed {} stale {}", i.name, i.missed, i.stale))
            .collect();
        tracing::info!(
            "[{}] merged {} sets with every input, {} incomplete; {}",
            ctx.name(),
            self.complete,
            self.incomplete,
            inputs.join(", ")
        );
    }
}

/// Runs a `merge` node (its registry entry).
pub(crate) fn start(stage: &mut Stage<'_>) -> anyhow::Result<()> {
    let params = stage.params::<MergeParams>()?;
    let inputs = stage
        .node
        .inputs
        .iter()
        .map(|&id| stage.graph.nodes[usize::from(id)].name.clone())
        .collect();
    let merge = Merge::new(params, inputs);
    Ok(lidarflow_node::run_join(stage.as_mut(), merge)?)
}
