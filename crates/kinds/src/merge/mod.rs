//! `merge`: joins the latest frame of each input (two LiDARs, each already in the robot
//! frame through its `mount`) into one frame, by a sync policy.
//!
//! A *set* collects at most one frame per input. It goes out as soon as every input
//! that is alive has a frame in it, or `timeout_ms` after its first frame arrived with
//! whatever is in by then. A frame that cannot join the set (its input already has one
//! there, or its time is more than `window_ms` from a frame in it) sends the set first
//! and starts the next: no frame is lost to syncing. A set sent without some input is
//! flagged [`frame_flags::INCOMPLETE`] and counted (the input's `missed`). An input a set
//! timed out without (or that another input sent two frames without) counts as dead
//! from then on, so the next sets go out without
//! waiting for it, until it sends again (a restarted driver is picked up at its first
//! frame). An input frame older than `max_age_ms` on arrival is dropped and counted. The
//! SDK hands over queued frames one per input in turn, so frames that queued up together
//! (a stall) meet in their sets. With `clock = "arrival"` the sensors' clocks are not
//! comparable: the set's sweep times are its oldest frame's, and each input's point
//! times stay its own.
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

/// A frame this many windows from the set's is not late: the clocks disagree.
const FAR_CLOCK_WINDOWS: u64 = 10;

/// One input: its name, the frame it has in the set, and its totals.
struct Input {
    name: String,
    held: Option<Frame>,
    /// A set timed out without it and it has sent nothing since: sets do not wait
    /// for it.
    dead: bool,
    /// Sets sent without it (timed out, or its frame did not fit the set's window).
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

    /// Logs (rate-limited) a frame of `input` whose time `time_ns` is far from the
    /// set's: not a late sweep but clocks that disagree, which no window fixes.
    fn note_far_clock(&self, ctx: &mut Context, input: usize, time_ns: u64) {
        let far_ns = self.window_ns.saturating_mul(FAR_CLOCK_WINDOWS);
        let Some(gap_ns) = self
            .inputs
            .iter()
            .filter_map(|i| i.held.as_ref())
            .map(|f| self.time_ns(f.header()).abs_diff(time_ns))
            .max()
            .filter(|&gap| gap > far_ns)
        else {
            return;
        };
        ctx.log_limited(&format_args!(
            "input `{}`'s sweep is {:.2} s from the set's: their clocks disagree (a replay \
             that started over? sensors not on one clock? `clock = \"arrival\"` compares \
             when the frames came in instead); its frames go out alone",
            self.inputs[input].name,
            gap_ns as f64 / 1e9
        ));
    }

    /// True when every input that is alive has a frame in the set.
    fn ready(&self) -> bool {
        self.inputs.iter().all(|i| i.held.is_some() || i.dead)
    }

    /// Sends the set (if it has any frame) as one frame, received at `now_ns`. Each
    /// input missing from it counts as missed; when the others were `late` (the set timed
    /// out, or an input sent a second frame before they sent one) sets stop waiting for
    /// them until they send again.
    fn send(&mut self, ctx: &mut Context, frames: &mut Frames<'_>, now_ns: u64, late: bool) {
        self.set_started_ns = None;
        let held = || self.inputs.iter().filter_map(|i| i.held.as_ref());
        let Some(oldest) = held().min_by_key(|f| f.header().source_complete_ns) else {
            return;
        };
        // Sweep times are comparable on one clock (`clock = "sensor"`); with `"arrival"`
        // the sensors' clocks are not, so the oldest frame's times stand for the set's
        // and each input's point times stay its own.
        let (first_ns, last_ns) = match self.clock {
            SyncClock::Sensor => (
                held().map(|f| f.header().first_point_ns).min().unwrap_or(0),
                held().map(|f| f.header().last_point_ns).max().unwrap_or(0),
            ),
            SyncClock::Arrival => (
                oldest.header().first_point_ns,
                oldest.header().last_point_ns,
            ),
        };
        let shift_times = self.clock == SyncClock::Sensor;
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
            let shift_ns = if shift_times {
                frame.header().first_point_ns.saturating_sub(first_ns)
            } else {
                0
            };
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
        for input in &mut self.inputs {
            if input.held.take().is_some() {
                continue;
            }
            input.missed += 1;
            if late && !input.dead {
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
            ctx.log_limited(&format_args!(
                "dropped frame {} of input `{}`: older than max_age_ms on arrival",
                frame.header().sequence,
                slot.name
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
        let time_ns = self.time_ns(frame.header());
        let fits = self.fits(time_ns);
        if !fits {
            self.note_far_clock(ctx, input, time_ns);
        }
        if taken || !fits {
            // A second frame of this input while others sent none: they are late (the
            // SDK hands queued frames over in turn, so this is not a backlog's order).
            // A frame outside the window: the others are not late, the sweeps differ.
            self.send(ctx, frames, now, taken);
        }
        self.inputs[input].held = Some(frame);
        self.set_started_ns.get_or_insert(now);
        if self.ready() {
            self.send(ctx, frames, now, false);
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
        self.send(ctx, frames, now_ns, true);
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
