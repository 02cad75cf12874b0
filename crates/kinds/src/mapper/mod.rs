//! `mapper`: LiDAR odometry and mapping. Per frame: register against the local map
//! (`lidarflow-register`'s KISS-ICP-style [`Odometry`]), publish the points (dynamic
//! ones labelled when change detection is on) and the pose, append the pose to the
//! trajectory file; every `checkpoint_s` (on a background thread) and when the node
//! stops, write the whole-drive map.
//!
//! A drive ends when the node stops cleanly. A node that starts after an unfinished one
//! (a crash, `kill -9`, a hang kill, a power loss: told by the drive marker file
//! `<map>.drive`, or `<trajectory>.drive` without a map) resumes it: it re-localises in
//! the map checkpoint as in an `initial_map`, appends to the trajectory file after a
//! `# gap:` comment line, and keeps building the same map.

mod params;
pub use params::*;

use std::collections::HashSet;
use std::fs::{File, OpenOptions};
use std::io::{BufWriter, Read as _, Seek as _, SeekFrom, Write as _};
use std::path::{Path, PathBuf};
use std::sync::mpsc;
use std::time::{Duration, Instant};

use anyhow::Context as _;
use lidarflow_bus::{FrameError, ImuSubscriber, PosePublisher};
use lidarflow_cloud::{pose_quality, FrameHeader, FramePose, Point};
use lidarflow_files::{pcd, ply};
use lidarflow_node::{BoxError, Context, Frame, Output, Transform};
use lidarflow_profile::clock::monotonic_ns;
use lidarflow_register::{
    global_register, register_pair, traj, GlobalConfig, Odometry, PairConfig, Pose, Quality,
    Registration, VoxelMap,
};

use crate::Stage;

/// Most points of the whole-drive map (one per voxel): 4 M points, about 100 MB
/// (a robot computer's budget for one node); a drive that covers more keeps its first
/// 4 M and the node says how many it left out. Raise `map_voxel_m` to cover more ground.
pub const MAP_MAX_POINTS: usize = 4 << 20;

/// Whole frames global registration tries before the mapper gives up on the initial
/// map: RANSAC over FPFH matches fails on some street scans (a frame facing a blank
/// wall, or one whose features repeat) and succeeds on the next; and a place is taken
/// only when two frames agree on it, so eight frames (0.8 s at 10 Hz) leave room for a
/// few failures and one disagreement.
pub const LOCALISE_ATTEMPTS: u32 = 8;

/// How far two frames' global registrations may disagree and still be the same place:
/// 1 m of registration error plus what the robot can move in between at 20 m/s. A
/// street repeats itself (facades, poles, parked cars), and RANSAC now and then takes
/// a look-alike spot 10-15 m along it with a good score; a second frame rarely takes
/// the same wrong spot, so one agreement rules that out.
pub const LOCALISE_AGREE_M: f64 = 1.0;
/// Robot speed assumed between the two frames that must agree, m/s.
pub const LOCALISE_MAX_SPEED_MPS: f64 = 20.0;
/// Heading two agreeing frames may differ by, plus [`LOCALISE_MAX_YAW_RATE_RADPS`].
pub const LOCALISE_AGREE_RAD: f64 = 0.1;
/// Turn rate assumed between the two frames that must agree, rad/s (about 90 deg/s).
pub const LOCALISE_MAX_YAW_RATE_RADPS: f64 = 1.6;
/// How long a found place waits, in sensor time, for a later frame to agree with it.
/// Frames that find no place in between do not void it: on a 2-core machine RANSAC
/// alternated found / not found on a street drive, so consecutive-only agreement gave
/// up on a place three frames had found. Past 0.5 s the allowance for motion
/// (1 m + 20 m/s x 0.5 s = 11 m) would reach the 13 m look-alike spots seen on the
/// street, so an older place is dropped instead.
pub const LOCALISE_CANDIDATE_MAX_AGE_NS: u64 = 500_000_000;

/// How fast the robot's speed may change while a restarted mapper was down, m/s²: a
/// place found after a restart agrees with where the last two poses before it lead
/// (constant velocity) within [`LOCALISE_AGREE_M`] + ½ a t². Hard braking is ~8 m/s²;
/// a robot rarely brakes like that, and 4 m/s² keeps a 1.5 s gap's allowance (5.5 m)
/// under the 10-15 m look-alike spots of a street.
pub const RESUME_MAX_ACCEL_MPS2: f64 = 4.0;

/// Longest gap over which the poses before a restart predict where the sensor is:
/// past it, a place must be confirmed by two frames as in a new initial map.
pub const RESUME_PRIOR_MAX_GAP_NS: u64 = 3_000_000_000;

/// How far from the last pose before a restart the checkpoint is kept for
/// re-localisation, beyond the sensor's range, m: what a robot covers in the gap (5 s
/// at 10 m/s). The rest of a long drive's map costs time (features are matched against
/// every map feature) and only adds look-alike places.
pub const RESUME_CROP_BEYOND_RANGE_M: f64 = 50.0;

/// Where the poses written before a restart put the sensor: the last one, and the
/// velocity of the last two.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Prior {
    /// `map_from_sensor` of the last pose.
    pub pose: Pose,
    /// Its sensor time.
    pub stamp_ns: u64,
    /// Velocity over the last two poses, map frame, m/s.
    pub velocity_mps: [f64; 3],
    /// The motion between the last two poses (`sensor_from_sensor`), and its seconds.
    pub last_motion: (Pose, f64),
}

impl Prior {
    /// The prior of the last two poses of a trajectory (`None` unless their times rise).
    pub fn from_last_two(before: (u64, Pose), last: (u64, Pose)) -> Option<Self> {
        let dt_s = last.0.checked_sub(before.0).filter(|&d| d > 0)? as f64 / 1e9;
        let v = |i: usize| (last.1.translation_m[i] - before.1.translation_m[i]) / dt_s;
        Some(Self {
            pose: last.1,
            stamp_ns: last.0,
            velocity_mps: [v(0), v(1), v(2)],
            last_motion: (before.1.inverse().compose(&last.1), dt_s),
        })
    }

    /// Where the sensor is at `stamp_ns` at the last velocity, heading unchanged.
    pub fn predict(&self, stamp_ns: u64) -> Pose {
        let t = stamp_ns.saturating_sub(self.stamp_ns) as f64 / 1e9;
        let mut pose = self.pose;
        for i in 0..3 {
            pose.translation_m[i] += self.velocity_mps[i] * t;
        }
        pose
    }

    /// True when `place` at `stamp_ns` is where this prior leads, give or take what a
    /// change of speed at [`RESUME_MAX_ACCEL_MPS2`] moves it.
    pub fn agrees(&self, place: &Pose, stamp_ns: u64) -> bool {
        let Some(gap_ns) = stamp_ns
            .checked_sub(self.stamp_ns)
            .filter(|&g| g <= RESUME_PRIOR_MAX_GAP_NS)
        else {
            return false;
        };
        let t = gap_ns as f64 / 1e9;
        let off: f64 = (0..3)
            .map(|i| {
                let predicted = self.pose.translation_m[i] + self.velocity_mps[i] * t;
                (place.translation_m[i] - predicted).powi(2)
            })
            .sum::<f64>()
            .sqrt();
        let turned = self.pose.inverse().compose(place).rotation_angle_rad();
        off <= LOCALISE_AGREE_M + 0.5 * RESUME_MAX_ACCEL_MPS2 * t * t
            && turned <= LOCALISE_AGREE_RAD + LOCALISE_MAX_YAW_RATE_RADPS * t
    }
}

/// What one frame's place in the initial map does to the vote.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Vote {
    /// It agrees with the last place found: the sensor is there.
    Agreed(Pose),
    /// It is too far from the last place found to be the same one; it replaces it.
    Disagreed {
        /// How far apart the two places are, metres.
        moved_m: f64,
        /// How far their headings differ, radians.
        turned_rad: f64,
        /// How far apart in time the two frames are, seconds.
        apart_s: f64,
    },
    /// No place, or nothing fresh to compare with yet.
    Pending,
}

/// Decides when global registration has found the sensor's place in the initial map:
/// two frames' places must agree, up to what the robot can move between them.
#[derive(Debug, Default)]
pub struct PlaceVotes {
    /// The last place found and its frame's sensor time.
    last: Option<(Pose, u64)>,
    /// After a restart: where the poses before it lead, which counts as a first vote.
    prior: Option<Prior>,
}

impl PlaceVotes {
    /// Votes in which a place where `prior` leads is taken at once (a restart).
    pub fn after(prior: Prior) -> Self {
        Self {
            last: None,
            prior: Some(prior),
        }
    }

    /// Where the poses before a restart lead, if this is a restart.
    pub fn prior(&self) -> Option<Prior> {
        self.prior
    }

    /// Takes one frame's place (`None` when registration found none) at `stamp_ns`.
    pub fn offer(&mut self, place: Option<Pose>, stamp_ns: u64) -> Vote {
        let Some(pose) = place else {
            return Vote::Pending;
        };
        if self.prior.is_some_and(|p| p.agrees(&pose, stamp_ns)) {
            return Vote::Agreed(pose);
        }
        let last = self.last.replace((pose, stamp_ns));
        let Some((before, before_ns)) =
            last.filter(|&(_, t)| stamp_ns.saturating_sub(t) <= LOCALISE_CANDIDATE_MAX_AGE_NS)
        else {
            return Vote::Pending;
        };
        let apart_s = stamp_ns.saturating_sub(before_ns) as f64 / 1e9;
        let apart = before.inverse().compose(&pose);
        let [x, y, z] = apart.translation_m;
        let moved_m = (x * x + y * y + z * z).sqrt();
        let turned_rad = apart.rotation_angle_rad();
        if moved_m <= LOCALISE_AGREE_M + LOCALISE_MAX_SPEED_MPS * apart_s
            && turned_rad <= LOCALISE_AGREE_RAD + LOCALISE_MAX_YAW_RATE_RADPS * apart_s
        {
            Vote::Agreed(pose)
        } else {
            Vote::Disagreed {
                moved_m,
                turned_rad,
                apart_s,
            }
        }
    }
}

/// A mapper node's state.
pub struct Mapper {
    odometry: Odometry,
    /// With `imu = true`: the IMU topic of the Ouster source upstream, fed to the
    /// odometry before each frame.
    imu: Option<ImuSubscriber>,
    params: MapperParams,
    poses: PosePublisher,
    trajectory: Option<(BufWriter<File>, TrajectoryFormat)>,
    /// The whole-drive map written to `params.map`.
    drive_map: Option<DriveMap>,
    /// The saved map, waiting for the first frame to be localised in it.
    initial: Option<Vec<Point>>,
    /// The saved map as the static reference of change detection.
    static_map: Option<VoxelMap>,
    /// Frames global registration has been tried on so far.
    attempts: u32,
    /// The places found in the initial map so far, waiting for two to agree.
    votes: PlaceVotes,
    scratch: Vec<Point>,
    encoded: Vec<u8>,
    /// What the saved map being localised in is (it decides what the gap line says).
    localising_in: MapSource,
    /// An unfinished drive this start resumes, until the first pose after the gap.
    resume: Option<Resume>,
    /// How the first pose after a restart was found, for the gap line.
    gap_note: &'static str,
    /// The background writer of map checkpoints.
    checkpoint: Option<Checkpointer>,
    /// The drive marker: present while a drive is unfinished.
    marker: Option<PathBuf>,
}

/// Where the map the mapper localises in at start came from.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum MapSource {
    /// `initial_map`.
    InitialMap,
    /// The checkpoint of an unfinished drive (`map`).
    Checkpoint,
}

/// What a start found of an earlier, unfinished drive.
#[derive(Debug, Clone, Copy, PartialEq)]
struct Resume {
    /// Sensor time of the last pose in the trajectory file (TUM files only).
    last_pose_ns: Option<u64>,
    /// Where the last two poses in the trajectory file lead (TUM files only).
    prior: Option<Prior>,
    /// Sensor time of the last frame in the map checkpoint, when one was written.
    checkpoint_ns: Option<u64>,
}

/// Suffix of the drive marker, after the map's (or the trajectory's) file name.
const MARKER_SUFFIX: &str = ".drive";

/// The line of the drive marker that names the checkpoint's sensor time.
const MARKER_CHECKPOINT_KEY: &str = "checkpoint_stamp_ns = ";

/// Reads a PCD or PLY point cloud.
pub fn read_cloud(file: &MapFile) -> anyhow::Result<Vec<Point>> {
    let bytes = std::fs::read(&file.path)
        .with_context(|| format!("cannot read {}", file.path.display()))?;
    let points = match file.format {
        CloudFormat::Pcd => pcd::decode(&bytes)
            .map(|c| c.points)
            .map_err(anyhow::Error::from),
        CloudFormat::Ply => ply::decode(&bytes).map_err(anyhow::Error::from),
    };
    points.with_context(|| format!("cannot read the point cloud {}", file.path.display()))
}

impl Mapper {
    /// Opens the pose topic, the trajectory file, and reads `initial_map`.
    pub fn new(stage: &Stage<'_>, params: &MapperParams) -> anyhow::Result<Self> {
        let odometry = Odometry::new(params.odometry)?;
        let spec = lidarflow_node::spec::poses(stage.graph, stage.node.id);
        let poses = PosePublisher::create(&stage.bus, &spec, u32::from(stage.node.id))?;
        let name = &stage.node.name;
        let marker = drive_marker(params);
        let unfinished = marker.as_deref().and_then(read_marker);
        let mut resume = None;
        let trajectory = match &params.trajectory {
            Some(t) => {
                create_parent(&t.path)?;
                let (out, last_two) = match unfinished {
                    Some(_) if t.path.is_file() => append_to_trajectory(t, name)?,
                    _ => (create_trajectory(t, name)?, Vec::new()),
                };
                resume = unfinished.map(|checkpoint_ns| Resume {
                    last_pose_ns: last_two.last().map(|(t, _)| *t),
                    prior: match last_two[..] {
                        [before, last] => Prior::from_last_two(before, last),
                        _ => None,
                    },
                    checkpoint_ns,
                });
                Some((out, t.format))
            }
            None => None,
        };
        let mut drive_map = match &params.map {
            Some(m) => {
                create_parent(&m.path)?;
                Some(DriveMap::new(params.map_voxel_m, MAP_MAX_POINTS))
            }
            None => None,
        };
        let resume = resume.or(unfinished.map(|checkpoint_ns| Resume {
            last_pose_ns: None,
            prior: None,
            checkpoint_ns,
        }));
        // The checkpoint of an unfinished drive: its map, in its map frame.
        let checkpoint_map = match (&params.map, resume.and_then(|r| r.checkpoint_ns)) {
            (Some(file), Some(stamp_ns)) if file.path.is_file() => {
                let points = read_cloud(file)?;
                tracing::info!(
                    "[{name}] resuming an unfinished drive: map checkpoint {} ({} points, sensor time {:.3} s); localising the first frame in it",
                    file.path.display(),
                    points.len(),
                    stamp_ns as f64 / 1e9
                );
                if let Some(map) = &mut drive_map {
                    map.insert_points(&points);
                }
                let mut points = points;
                if let Some(prior) = resume.and_then(|r| r.prior) {
                    let reach_m = params.odometry.max_range_m + RESUME_CROP_BEYOND_RANGE_M;
                    let [x, y, z] = prior.pose.translation_m;
                    points.retain(|p| {
                        let d2 = (f64::from(p.x) - x).powi(2)
                            + (f64::from(p.y) - y).powi(2)
                            + (f64::from(p.z) - z).powi(2);
                        d2 <= reach_m * reach_m
                    });
                    tracing::info!(
                        "[{name}] the last pose before the restart is at ({x:.2}, {y:.2}, {z:.2}) m: {} checkpoint points within {reach_m:.0} m of it are localised in",
                        points.len()
                    );
                }
                Some(points).filter(|p| !p.is_empty())
            }
            _ => {
                if resume.is_some() {
                    tracing::warn!(
                        "[{name}] resuming an unfinished drive with no map checkpoint (none written yet, or no `map`): the trajectory continues after a gap line{}",
                        if params.initial_map.is_some() {
                            ", localised in the initial map again"
                        } else {
                            " in a new map frame"
                        }
                    );
                }
                None
            }
        };
        let (initial, static_map) = match &params.initial_map {
            Some(file) => {
                let points = read_cloud(file)?;
                anyhow::ensure!(
                    !points.is_empty(),
                    "initial_map {} holds no points",
                    file.path.display()
                );
                tracing::info!(
                    "[{name}] initial map {}: {} points; localising the first frame in it",
                    file.path.display(),
                    points.len()
                );
                let static_map = match params.dynamic_threshold_m {
                    Some(_) => {
                        let v = params.odometry.voxel_size_m;
                        let mut map =
                            VoxelMap::new(v, params.odometry.max_points_per_voxel, MAP_MAX_POINTS)?;
                        map.insert_points(&points);
                        Some(map)
                    }
                    None => None,
                };
                (Some(points), static_map)
            }
            None => (None, None),
        };
        let localising_in = if checkpoint_map.is_some() {
            MapSource::Checkpoint
        } else {
            MapSource::InitialMap
        };
        let initial = checkpoint_map.or(initial);
        if let Some(path) = &marker {
            if unfinished.is_none() {
                write_marker(path, name, None)
                    .with_context(|| format!("cannot write the drive marker {}", path.display()))?;
            }
        }
        let checkpoint = match (&params.map, &marker) {
            (Some(file), Some(marker)) if params.checkpoint_s > 0.0 => Some(Checkpointer::start(
                file.clone(),
                marker.clone(),
                name.clone(),
                (params.checkpoint_s * 1e9) as u64,
            )?),
            _ => None,
        };
        let imu = if params.odometry.use_imu {
            Some(imu_upstream(stage)?)
        } else {
            None
        };
        Ok(Self {
            odometry,
            imu,
            params: params.clone(),
            poses,
            trajectory,
            drive_map,
            initial,
            static_map,
            attempts: 0,
            votes: match resume.and_then(|r| r.prior) {
                Some(prior) if localising_in == MapSource::Checkpoint => PlaceVotes::after(prior),
                _ => PlaceVotes::default(),
            },
            scratch: Vec::new(),
            encoded: Vec::new(),
            localising_in,
            resume,
            gap_note: "not re-localised: the poses below are in a new map frame",
            checkpoint,
            marker,
        })
    }
}

impl Transform for Mapper {
    /// Registers one frame into the loaned output (its points, dynamic ones labelled),
    /// publishes its pose (the SDK sends the points after it), logs the pose.
    fn process(
        &mut self,
        ctx: &mut Context,
        frame: &Frame,
        output: &mut Output<'_>,
    ) -> Result<(), BoxError> {
        let header = *frame.header();
        if self.initial.is_some() && header.is_partial() {
            // A cut-short scan (a stream's first frame starts mid-revolution) is a poor
            // fingerprint: wait for a whole revolution to localise in the initial map.
            ctx.log_limited(&format_args!(
                "frame {} is partial; localising in the initial map from the first whole frame",
                header.sequence
            ));
            return forward_unregistered(frame, output);
        }
        if let Some(initial) = self.initial.take() {
            self.attempts += 1;
            let tracked = match self.votes.prior() {
                Some(prior) if self.localising_in == MapSource::Checkpoint => {
                    self.track_from(ctx, frame.points(), &initial, &prior, header.last_point_ns)
                }
                _ => None,
            };
            let vote = match tracked {
                Some(pose) => Vote::Agreed(pose),
                None => {
                    let place = self.localise(ctx, frame.points(), &initial);
                    self.votes.offer(place, header.last_point_ns)
                }
            };
            let agreed = match vote {
                Vote::Agreed(pose) => Some(pose),
                Vote::Disagreed {
                    moved_m,
                    turned_rad,
                    apart_s,
                } => {
                    tracing::info!(
                        "[{}] frame {} places the sensor {moved_m:.2} m / {:.1} deg from the last place found in the initial map ({apart_s:.2} s apart): not the same place; trying again",
                        ctx.name(),
                        header.sequence,
                        turned_rad.to_degrees()
                    );
                    None
                }
                Vote::Pending => None,
            };
            if let Some(pose) = agreed {
                let [x, y, z] = pose.translation_m;
                tracing::info!(
                    "[{}] localised in the {} at ({x:.2}, {y:.2}, {z:.2}) m, {:.1} deg: {}",
                    ctx.name(),
                    match self.localising_in {
                        MapSource::Checkpoint => "map checkpoint",
                        MapSource::InitialMap => "initial map",
                    },
                    pose.rotation_angle_rad().to_degrees(),
                    if tracked.is_some() {
                        "where the poses before the restart lead"
                    } else {
                        "two frames agree"
                    }
                );
                match self.votes.prior() {
                    // Moving on at the speed it had: the frames after the gap are
                    // deskewed and predicted as if the mapper had never stopped.
                    Some(prior) if self.localising_in == MapSource::Checkpoint => {
                        let (motion, motion_s) = prior.last_motion;
                        self.odometry.start_in_map_moving(
                            &initial,
                            &pose,
                            header.last_point_ns,
                            &motion,
                            motion_s,
                        );
                    }
                    _ => self.odometry.start_in_map(&initial, &pose),
                }
                self.gap_note = match self.localising_in {
                    MapSource::Checkpoint => "re-localised in the map checkpoint: same map frame",
                    MapSource::InitialMap => "re-localised in the initial map: same map frame",
                };
            } else {
                // A place found but not yet confirmed, or none: try the next frame; this
                // one passes on without a pose.
                if self.attempts < LOCALISE_ATTEMPTS {
                    self.initial = Some(initial);
                    return forward_unregistered(frame, output);
                }
                tracing::warn!(
                    "[{}] no two of {LOCALISE_ATTEMPTS} frames agree on a place in the {}; mapping from scratch in a new map frame",
                    ctx.name(),
                    match self.localising_in {
                        MapSource::Checkpoint => "map checkpoint",
                        MapSource::InitialMap => "initial map",
                    }
                );
                if self.localising_in == MapSource::Checkpoint {
                    self.set_checkpoint_aside(ctx);
                }
            }
        }
        if let Some(imu) = &self.imu {
            // Every sample that has come, up to this frame's and a little after: the
            // odometry integrates the gyro over the time between two frames' ends.
            while let Ok(Some(received)) = imu.receive() {
                for sample in received.frame.points() {
                    self.odometry.add_imu(sample);
                }
            }
        }
        let (odometry, threshold, static_map) = (
            &mut self.odometry,
            self.params.dynamic_threshold_m,
            self.static_map.as_ref(),
        );
        let input = frame.points();
        let out = output.spare_mut();
        let n = input.len().min(out.len());
        out[..n].copy_from_slice(&input[..n]);
        let (start, end) = (header.first_point_ns, header.last_point_ns);
        let outcome = match threshold {
            Some(t) => {
                odometry
                    .register_frame_marking_dynamic(&mut out[..n], start, end, t, static_map)
                    .0
            }
            None => odometry.register_frame(&out[..n], start, end),
        };
        output.commit(n);
        if outcome.quality.is_usable() {
            if let Some(map) = &mut self.drive_map {
                map.insert(self.odometry.last_frame_deskewed(), &outcome.pose);
            }
        } else {
            ctx.log_limited(&format_args!(
                "frame {}: {:?} ({} points used); the pose is the constant-velocity prediction",
                header.sequence, outcome.quality, outcome.source_points
            ));
        }
        if let Some(checkpoint) = &mut self.checkpoint {
            checkpoint.poll(ctx);
            if let Some(map) = &self.drive_map {
                checkpoint.offer(ctx, &map.points, header.last_point_ns);
            }
        }
        if let Some(resume) = self.resume.take() {
            if let Err(e) = write_gap(
                &mut self.trajectory,
                &resume,
                header.last_point_ns,
                self.gap_note,
            ) {
                ctx.frame_failed(&format_args!("cannot write the trajectory: {e}"));
            }
        }
        let pose = frame_pose(&outcome, header.last_point_ns);
        // The pose goes out before the points (the SDK sends them after `process`); a
        // pose or trajectory line that fails counts against the frame, whose points go on.
        if let Err(e) = self
            .poses
            .publish_slice(&header, ctx.received_ns(), &[pose])
        {
            ctx.frame_failed(&format_args!("poses: {e}"));
        }
        if let Err(e) = append_trajectory(&mut self.trajectory, header.last_point_ns, &outcome.pose)
        {
            ctx.frame_failed(&format_args!("cannot write the trajectory: {e}"));
        }
        Ok(())
    }

    /// Writes the whole-drive map at the stop (see [`Mapper::save_map`]).
    fn finish(&mut self, ctx: &mut Context) {
        if self.imu.is_some() {
            tracing::info!(
                "[{}] {} frames predicted with the IMU's gyro (the others from the last \
                 motion: no IMU samples over their interval)",
                ctx.name(),
                self.odometry.imu_predicted_frames()
            );
        }
        self.save_map(ctx);
    }
}

/// Writes a frame's points unchanged into the output, with no pose (while localising).
fn forward_unregistered(frame: &Frame, output: &mut Output<'_>) -> Result<(), BoxError> {
    let points = frame.points();
    let spare = output.spare_mut();
    if points.len() > spare.len() {
        return Err(FrameError::TooLarge {
            len: points.len(),
            max: spare.len(),
        }
        .into());
    }
    spare[..points.len()].copy_from_slice(points);
    output.commit(points.len());
    Ok(())
}

impl Mapper {
    /// After a restart, registration of a frame in the checkpoint from where the poses
    /// before the restart lead (ICP from that guess: no global search, so a fraction of
    /// a second and no look-alike places); the pose if it converged near the guess.
    fn track_from(
        &self,
        ctx: &mut Context,
        scan: &[Point],
        map: &[Point],
        prior: &Prior,
        stamp_ns: u64,
    ) -> Option<Pose> {
        let guess = prior.predict(stamp_ns);
        let config = PairConfig::default();
        let r = while_ticking(ctx, || register_pair(scan, map, &guess, &config))?;
        let [x, y, z] = guess.translation_m;
        match r {
            Ok(r) if r.quality == Quality::Good && prior.agrees(&r.pose, stamp_ns) => {
                let [ex, ey, ez] = r.pose.translation_m;
                tracing::info!(
                    "[{}] attempt {}: tracked from where the poses before the restart lead ({x:.2}, {y:.2}, {z:.2}) m to ({ex:.2}, {ey:.2}, {ez:.2}) m, {} inliers, rmse {:.3} m",
                    ctx.name(),
                    self.attempts,
                    r.inliers,
                    r.rmse_m
                );
                Some(r.pose)
            }
            Ok(r) => {
                tracing::info!(
                    "[{}] attempt {}: no registration from where the poses before the restart lead ({x:.2}, {y:.2}, {z:.2}) m ({:?}); trying global registration",
                    ctx.name(),
                    self.attempts,
                    r.quality
                );
                None
            }
            Err(e) => {
                tracing::warn!("[{}] registration failed: {e}", ctx.name());
                None
            }
        }
    }

    /// Global registration of a frame in the saved map: where the sensor is in it, if
    /// RANSAC found a usable consensus.
    fn localise(&self, ctx: &mut Context, scan: &[Point], initial: &[Point]) -> Option<Pose> {
        let config = GlobalConfig::for_voxel_size(self.params.global_voxel_m);
        let Some(registered) = while_ticking(ctx, || global_register(scan, initial, &config))
        else {
            tracing::warn!("[{}] the localisation did not finish", ctx.name());
            return None;
        };
        match registered {
            Ok(r) if r.quality.is_usable() => {
                let [x, y, z] = r.pose.translation_m;
                tracing::info!(
                    "[{}] attempt {}: a place in the saved map at ({x:.2}, {y:.2}, {z:.2}) m, {:.1} deg, {} inliers, rmse {:.3} m",
                    ctx.name(),
                    self.attempts,
                    r.pose.rotation_angle_rad().to_degrees(),
                    r.inliers,
                    r.rmse_m
                );
                Some(r.pose)
            }
            Ok(r) => {
                tracing::info!(
                    "[{}] attempt {}: could not localise the frame in the saved map ({:?})",
                    ctx.name(),
                    self.attempts,
                    r.quality
                );
                None
            }
            Err(e) => {
                tracing::warn!("[{}] global registration failed: {e}", ctx.name());
                None
            }
        }
    }

    /// Writes the whole-drive map to `map` (through a temporary file, so a reader never
    /// sees half a map).
    /// A clean stop ends the drive: the drive marker is removed once the map is written,
    /// so the next start begins a new drive.
    pub fn save_map(&mut self, ctx: &mut Context) {
        // A checkpoint still being written must not land over the final map.
        if let Some(checkpoint) = self.checkpoint.take() {
            checkpoint.finish(ctx);
        }
        let (Some(map), Some(file)) = (&self.drive_map, &self.params.map) else {
            self.end_drive(ctx);
            return;
        };
        encode_map(
            &map.points,
            file.format,
            &mut self.scratch,
            &mut self.encoded,
        );
        match write_through_temp(&file.path, &self.encoded) {
            Ok(()) => tracing::info!(
                "[{}] map written: {} ({} points, {:.0} MB in memory{})",
                ctx.name(),
                file.path.display(),
                self.scratch.len(),
                map.memory_bytes() as f64 / 1e6,
                if map.refused > 0 {
                    format!(
                        ", {} points beyond the map's capacity left out",
                        map.refused
                    )
                } else {
                    String::new()
                }
            ),
            Err(e) => {
                // The marker stays: the next start resumes from the last checkpoint.
                ctx.frame_failed(&format_args!(
                    "cannot write the map {}: {e}",
                    file.path.display()
                ));
                return;
            }
        }
        self.end_drive(ctx);
    }

    /// Removes the drive marker.
    fn end_drive(&mut self, ctx: &mut Context) {
        if let Some(marker) = self.marker.take() {
            match std::fs::remove_file(&marker) {
                Ok(()) => {}
                Err(e) if e.kind() == std::io::ErrorKind::NotFound => {}
                Err(e) => ctx.frame_failed(&format_args!(
                    "cannot remove the drive marker {}: {e}",
                    marker.display()
                )),
            }
        }
    }

    /// The checkpoint could not be re-localised in: the drive goes on in a new map frame,
    /// so the old map is kept beside it (`NAME.before-restart.EXT`) and a new one begun.
    fn set_checkpoint_aside(&mut self, ctx: &mut Context) {
        let (Some(file), Some(marker)) = (&self.params.map, &self.marker) else {
            return;
        };
        if let Some(checkpoint) = &mut self.checkpoint {
            checkpoint.wait_idle(ctx);
        }
        let aside = aside_path(&file.path);
        let moved = std::fs::rename(&file.path, &aside)
            .and_then(|()| write_marker(marker, ctx.name(), None));
        match moved {
            Ok(()) => tracing::warn!(
                "[{}] the earlier map is kept as {}; {} is begun anew",
                ctx.name(),
                aside.display(),
                file.path.display()
            ),
            Err(e) => ctx.frame_failed(&format_args!(
                "cannot move the earlier map aside to {}: {e}",
                aside.display()
            )),
        }
        if let Some(map) = &mut self.drive_map {
            map.clear();
        }
    }
}

/// How often a node busy localising sends its stats (well inside the 1 s interval).
const LOCALISE_TICK: Duration = Duration::from_millis(50);

/// Runs `work` (a localisation: seconds in a large map) on a thread while this one keeps
/// sending the stats that tell the launcher the node is alive, so `hang_timeout_ms` need
/// not cover a localisation; `None` if the thread panicked. (In a batch replay the
/// producer waits inside its send meanwhile; the launcher excuses it because this node
/// has frames in and none finished: `run.rs`, `hang_reason`.)
fn while_ticking<T: Send>(ctx: &mut Context, work: impl FnOnce() -> T + Send) -> Option<T> {
    std::thread::scope(|scope| {
        let worker = std::thread::Builder::new()
            .name("localise".into())
            .spawn_scoped(scope, work);
        let worker = match worker {
            Ok(worker) => worker,
            Err(e) => {
                tracing::warn!("[{}] cannot start the localisation thread: {e}", ctx.name());
                return None;
            }
        };
        while !worker.is_finished() {
            ctx.tick(monotonic_ns());
            std::thread::sleep(LOCALISE_TICK);
        }
        worker.join().ok()
    })
}

/// Encodes the whole-drive map's points as a PCD or PLY file into `encoded`.
fn encode_map(
    points: &[[f32; 3]],
    format: CloudFormat,
    scratch: &mut Vec<Point>,
    encoded: &mut Vec<u8>,
) {
    scratch.clear();
    scratch.extend(points.iter().map(|&[x, y, z]| Point::at(x, y, z)));
    match format {
        CloudFormat::Pcd => {
            let header = FrameHeader {
                point_count: scratch.len() as u32,
                ..FrameHeader::default()
            };
            pcd::encode_binary(&header, scratch, encoded);
        }
        CloudFormat::Ply => ply::encode_binary(scratch, encoded),
    }
}

/// Writes `bytes` to `path` through a temporary file and a rename, so a reader (or a
/// restarted mapper) never sees half a map.
fn write_through_temp(path: &Path, bytes: &[u8]) -> std::io::Result<()> {
    let tmp = path.with_extension("partial");
    std::fs::write(&tmp, bytes)?;
    std::fs::rename(&tmp, path)
}

/// Where a map that could not be re-localised in is kept: `map.before-restart.pcd`.
fn aside_path(path: &Path) -> PathBuf {
    let stem = path
        .file_stem()
        .map_or_else(Default::default, |s| s.to_string_lossy().into_owned());
    let ext = path
        .extension()
        .map_or_else(Default::default, |e| e.to_string_lossy().into_owned());
    path.with_file_name(format!("{stem}.before-restart.{ext}"))
}

/// The drive marker's path: beside the map, else beside the trajectory; none without
/// either (nothing written survives the node anyway).
fn drive_marker(params: &MapperParams) -> Option<PathBuf> {
    let file = params
        .map
        .as_ref()
        .map(|m| &m.path)
        .or(params.trajectory.as_ref().map(|t| &t.path))?;
    let mut name = file.file_name()?.to_os_string();
    name.push(MARKER_SUFFIX);
    Some(file.with_file_name(name))
}

/// `None` when there is no marker (the last drive ended cleanly, or none ran); else
/// `Some(the checkpoint's sensor time, if one was written)`.
fn read_marker(path: &Path) -> Option<Option<u64>> {
    let text = std::fs::read_to_string(path).ok()?;
    Some(
        text.lines()
            .find_map(|l| l.strip_prefix(MARKER_CHECKPOINT_KEY)?.trim().parse().ok()),
    )
}

/// Writes the drive marker (through a rename: a kill never leaves half of one).
fn write_marker(path: &Path, node: &str, checkpoint_ns: Option<u64>) -> std::io::Result<()> {
    let mut text = format!(
        "# lidarflow mapper `{node}`: a drive in progress; a start while this file exists resumes it, a clean stop removes it\n"
    );
    if let Some(ns) = checkpoint_ns {
        text.push_str(&format!("{MARKER_CHECKPOINT_KEY}{ns}\n"));
    }
    let tmp = path.with_extension("drive-partial");
    std::fs::write(&tmp, text)?;
    std::fs::rename(&tmp, path)
}

/// Creates (truncates) the trajectory file, with its header line for TUM.
fn create_trajectory(t: &TrajectoryFile, node: &str) -> anyhow::Result<BufWriter<File>> {
    let file = File::create(&t.path)
        .with_context(|| format!("cannot create the trajectory file {}", t.path.display()))?;
    let mut out = BufWriter::new(file);
    if t.format == TrajectoryFormat::Tum {
        writeln!(out, "# lidarflow mapper `{node}`: t x y z qx qy qz qw (map_from_sensor at the frame's last point)")?;
    }
    Ok(out)
}

/// Stamped poses of a trajectory file, sensor time in ns.
type StampedPoses = Vec<(u64, Pose)>;

/// Opens the trajectory of an unfinished drive to append to (a half last line cut
/// back); with the sensor time of its last pose (TUM files carry one).
fn append_to_trajectory(
    t: &TrajectoryFile,
    node: &str,
) -> anyhow::Result<(BufWriter<File>, StampedPoses)> {
    let what = || {
        format!(
            "cannot open the trajectory file {} to append",
            t.path.display()
        )
    };
    let mut file = OpenOptions::new()
        .read(true)
        .write(true)
        .open(&t.path)
        .with_context(what)?;
    let (kept, cut) = crate::record::cut_to_last_line(&mut file).with_context(what)?;
    if cut > 0 {
        tracing::warn!(
            "[{node}] {}: cut {cut} bytes of a half-written last line",
            t.path.display()
        );
    }
    let last_two = match t.format {
        TrajectoryFormat::Tum => last_tum_poses(&mut file, kept).with_context(what)?,
        TrajectoryFormat::Kitti => Vec::new(),
    };
    file.seek(SeekFrom::End(0)).with_context(what)?;
    Ok((BufWriter::new(file), last_two))
}

/// Bytes of a trajectory file's tail read for its last pose (a TUM line is ~100 bytes).
const TRAJECTORY_TAIL_BYTES: u64 = 4096;

/// The last two poses of a TUM file of `len` bytes (fewer when it holds fewer), oldest
/// first; lines that do not parse (none should) are skipped.
fn last_tum_poses(file: &mut File, len: u64) -> std::io::Result<StampedPoses> {
    let start = len.saturating_sub(TRAJECTORY_TAIL_BYTES);
    file.seek(SeekFrom::Start(start))?;
    let mut tail = Vec::new();
    file.take(len - start).read_to_end(&mut tail)?;
    let tail = String::from_utf8_lossy(&tail);
    let mut last: StampedPoses = tail
        .lines()
        .rev()
        .filter_map(|l| traj::parse_tum(l).ok()?.first().copied())
        .take(2)
        .collect();
    last.reverse();
    Ok(last)
}

/// Marks a restart in the trajectory file: one `# gap:` line (TUM and KITTI readers skip
/// `#` lines) before the first pose after it.
fn write_gap(
    trajectory: &mut Option<(BufWriter<File>, TrajectoryFormat)>,
    resume: &Resume,
    stamp_ns: u64,
    note: &str,
) -> std::io::Result<()> {
    let Some((out, _)) = trajectory else {
        return Ok(());
    };
    let s = |ns: u64| ns as f64 / 1e9;
    write!(
        out,
        "# gap: mapper restarted; resumed at t = {:.6} s",
        s(stamp_ns)
    )?;
    if let Some(last) = resume.last_pose_ns {
        write!(
            out,
            ", {:.3} s after the last pose above (t = {:.6} s)",
            s(stamp_ns.saturating_sub(last)),
            s(last)
        )?;
    }
    if let Some(checkpoint) = resume.checkpoint_ns {
        write!(out, "; map checkpoint of t = {:.6} s", s(checkpoint))?;
    }
    writeln!(out, "; {note}")?;
    out.flush()
}

/// A checkpoint for the writer thread: the map's points and the sensor time they reach.
struct Job {
    points: Vec<[f32; 3]>,
    stamp_ns: u64,
}

/// What the writer thread did with a [`Job`]: its buffer back, and how it went.
struct Done {
    points: Vec<[f32; 3]>,
    stamp_ns: u64,
    written: std::io::Result<(Duration, usize)>,
}

/// Writes map checkpoints on a background thread, one at a time: the frame that asks
/// for one only copies the map's points (12 bytes each) into a buffer reused from the
/// last checkpoint; encoding and writing (a whole map each time) happen beside the loop.
struct Checkpointer {
    jobs: Option<mpsc::SyncSender<Job>>,
    done: mpsc::Receiver<Done>,
    thread: Option<std::thread::JoinHandle<()>>,
    /// The points buffer, here while no checkpoint is being written.
    spare: Option<Vec<[f32; 3]>>,
    interval_ns: u64,
    /// Sensor time of the frame the last checkpoint was asked at.
    last_ns: Option<u64>,
    /// Checkpoints written so far.
    written: u64,
    map: PathBuf,
}

impl Checkpointer {
    /// Starts the writer thread for `map`; `marker` is rewritten after each checkpoint.
    fn start(
        map: MapFile,
        marker: PathBuf,
        node: String,
        interval_ns: u64,
    ) -> anyhow::Result<Self> {
        let (jobs, job_rx) = mpsc::sync_channel::<Job>(1);
        let (done_tx, done) = mpsc::channel();
        let path = map.path.clone();
        let thread = std::thread::Builder::new()
            .name("checkpoint".into())
            .spawn(move || {
                let (mut scratch, mut encoded) = (Vec::new(), Vec::new());
                for job in job_rx {
                    let started = Instant::now();
                    encode_map(&job.points, map.format, &mut scratch, &mut encoded);
                    let written = write_through_temp(&map.path, &encoded)
                        .and_then(|()| write_marker(&marker, &node, Some(job.stamp_ns)))
                        .map(|()| (started.elapsed(), encoded.len()));
                    let sent = done_tx.send(Done {
                        points: job.points,
                        stamp_ns: job.stamp_ns,
                        written,
                    });
                    if sent.is_err() {
                        break;
                    }
                }
            })
            .context("cannot start the checkpoint thread")?;
        Ok(Self {
            jobs: Some(jobs),
            done,
            thread: Some(thread),
            spare: Some(Vec::new()),
            interval_ns,
            last_ns: None,
            written: 0,
            map: path,
        })
    }

    /// Hands the map to the writer when a checkpoint is due at sensor time `stamp_ns`
    /// and the last one is done (else it waits for a later frame).
    fn offer(&mut self, ctx: &mut Context, points: &[[f32; 3]], stamp_ns: u64) {
        let last = *self.last_ns.get_or_insert(stamp_ns);
        if stamp_ns.saturating_sub(last) < self.interval_ns {
            return;
        }
        let (Some(mut buffer), Some(jobs)) = (self.spare.take(), &self.jobs) else {
            return;
        };
        buffer.clear();
        buffer.extend_from_slice(points);
        self.last_ns = Some(stamp_ns);
        if jobs
            .send(Job {
                points: buffer,
                stamp_ns,
            })
            .is_err()
        {
            ctx.frame_failed(&"the checkpoint thread is gone; the map is written at the stop only");
            self.jobs = None;
        }
    }

    /// Takes back the buffer of a finished checkpoint, and logs how it went.
    fn poll(&mut self, ctx: &mut Context) {
        while let Ok(done) = self.done.try_recv() {
            self.report(ctx, done);
        }
    }

    /// Waits for a checkpoint being written to finish.
    fn wait_idle(&mut self, ctx: &mut Context) {
        if self.spare.is_none() && self.jobs.is_some() {
            if let Ok(done) = self.done.recv() {
                self.report(ctx, done);
            }
        }
    }

    fn report(&mut self, ctx: &mut Context, done: Done) {
        match done.written {
            Ok((took, bytes)) => {
                self.written += 1;
                let line = format_args!(
                    "[{}] map checkpoint {} written: {} points, {:.1} MB in {:.0} ms (sensor time {:.3} s)",
                    ctx.name(),
                    self.map.display(),
                    done.points.len(),
                    bytes as f64 / 1e6,
                    took.as_secs_f64() * 1e3,
                    done.stamp_ns as f64 / 1e9
                );
                // One line for the first, then at debug level: every 10 s for weeks.
                if self.written == 1 {
                    tracing::info!("{line}");
                } else {
                    tracing::debug!("{line}");
                }
            }
            Err(e) => ctx.frame_failed(&format_args!(
                "cannot write the map checkpoint {}: {e}",
                self.map.display()
            )),
        }
        self.spare = Some(done.points);
    }

    /// Lets a checkpoint being written finish, and stops the thread.
    fn finish(mut self, ctx: &mut Context) {
        self.jobs = None;
        if let Some(thread) = self.thread.take() {
            let _ = thread.join();
        }
        self.poll(ctx);
    }
}

/// The whole-drive map: the first point seen in each `voxel_m` cube, at most
/// `max_points`. A hash set of packed voxel keys (8 bytes) beside the points (12 bytes):
/// about 26 bytes per point, so the 4 M-point default stays near 100 MB; the local map
/// of the odometry (normals and 20 points per voxel) would take several times that.
struct DriveMap {
    inv_voxel_m: f64,
    max_points: usize,
    keys: HashSet<u64>,
    points: Vec<[f32; 3]>,
    refused: u64,
}

impl DriveMap {
    fn new(voxel_m: f64, max_points: usize) -> Self {
        Self {
            inv_voxel_m: 1.0 / voxel_m,
            max_points,
            keys: HashSet::new(),
            points: Vec::new(),
            refused: 0,
        }
    }

    /// Adds sensor-frame points moved by `map_from_sensor`.
    fn insert(&mut self, points: &[[f64; 3]], map_from_sensor: &Pose) {
        for p in points {
            let [qx, qy, qz] = map_from_sensor.transform_point(*p);
            // 21 bits per axis: ±104 km at 0.1 m, far beyond any drive's local frame.
            let cell = |c: f64| ((c * self.inv_voxel_m).floor() as i64 & 0x1f_ffff) as u64;
            let key = cell(qx) | cell(qy) << 21 | cell(qz) << 42;
            if self.keys.contains(&key) {
                continue;
            }
            if self.points.len() >= self.max_points {
                self.refused += 1;
                continue;
            }
            self.keys.insert(key);
            self.points.push([qx as f32, qy as f32, qz as f32]);
        }
    }

    /// Adds points already in the map frame (a checkpoint read back).
    fn insert_points(&mut self, points: &[Point]) {
        let xyz: Vec<[f64; 3]> = points
            .iter()
            .map(|p| [f64::from(p.x), f64::from(p.y), f64::from(p.z)])
            .collect();
        self.insert(&xyz, &Pose::IDENTITY);
    }

    /// Forgets every point.
    fn clear(&mut self) {
        self.keys.clear();
        self.points.clear();
        self.refused = 0;
    }

    /// Bytes its buffers hold.
    fn memory_bytes(&self) -> usize {
        self.keys.capacity() * (std::mem::size_of::<u64>() + 1)
            + self.points.capacity() * std::mem::size_of::<[f32; 3]>()
    }
}

/// Appends one pose to the trajectory file, if there is one.
fn append_trajectory(
    trajectory: &mut Option<(BufWriter<File>, TrajectoryFormat)>,
    stamp_ns: u64,
    pose: &Pose,
) -> std::io::Result<()> {
    let Some((out, format)) = trajectory else {
        return Ok(());
    };
    match format {
        TrajectoryFormat::Tum => traj::write_tum(out, &[(stamp_ns, *pose)])?,
        TrajectoryFormat::Kitti => traj::write_kitti(out, std::slice::from_ref(pose))?,
    }
    // A line per frame reaches the file at once: a crash loses no pose.
    out.flush()
}

/// The pose message of a registration.
fn frame_pose(r: &Registration, stamp_ns: u64) -> FramePose {
    FramePose {
        stamp_ns,
        position_m: r.pose.translation_m,
        orientation_xyzw: r.pose.rotation_xyzw,
        rmse_m: r.rmse_m as f32,
        inliers: u32::try_from(r.inliers).unwrap_or(u32::MAX),
        source_points: u32::try_from(r.source_points).unwrap_or(u32::MAX),
        iterations: u16::try_from(r.iterations).unwrap_or(u16::MAX),
        quality: match r.quality {
            Quality::Good => pose_quality::GOOD,
            Quality::NotConverged => pose_quality::NOT_CONVERGED,
            Quality::NotEnoughStructure => pose_quality::NOT_ENOUGH_STRUCTURE,
            Quality::Diverged => pose_quality::DIVERGED,
            Quality::NoConsensus => pose_quality::NO_CONSENSUS,
        },
        reserved: 0,
    }
}

fn create_parent(path: &Path) -> anyhow::Result<()> {
    match path.parent() {
        Some(dir) if !dir.as_os_str().is_empty() => std::fs::create_dir_all(dir)
            .with_context(|| format!("cannot create the folder {}", dir.display())),
        _ => Ok(()),
    }
}

/// Runs a `mapper` node (its registry entry).
pub(crate) fn start(stage: &mut Stage<'_>) -> anyhow::Result<()> {
    let mapper = Mapper::new(stage, stage.params::<MapperParams>()?)?;
    Ok(lidarflow_node::run_transform(stage.as_mut(), mapper)?)
}

/// The IMU topic of the nearest Ouster source upstream of the mapper (through every
/// input of a merge, the first found), for `imu = true`; an error naming the key when
/// there is none (a Velodyne has no IMU).
fn imu_upstream(stage: &Stage<'_>) -> anyhow::Result<ImuSubscriber> {
    let graph = stage.graph;
    let mut todo = stage.node.inputs.clone();
    let mut seen = vec![false; graph.nodes.len()];
    while let Some(id) = todo.first().copied() {
        todo.remove(0);
        let Some(node) = graph.nodes.get(usize::from(id)) else {
            continue;
        };
        if std::mem::replace(&mut seen[usize::from(id)], true) {
            continue;
        }
        if node.kind.get::<crate::ouster::OusterParams>().is_some() {
            let points = lidarflow_node::spec::points(graph, id);
            let spec = lidarflow_node::spec::imu(&points);
            return Ok(ImuSubscriber::create(&stage.bus, &spec, spec.buffer)?);
        }
        todo.extend(node.inputs.iter().copied());
    }
    Err(lidarflow_node::ConfigError::new(format!(
        "node `{}` sets `imu = true`, but no ouster node upstream publishes an IMU (a \
         Velodyne has none); remove the key",
        stage.node.name
    ))
    .into())
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]
    use super::*;

    const FRAME_NS: u64 = 100_000_000;

    fn at_x(x_m: f64) -> Pose {
        let mut pose = Pose::IDENTITY;
        pose.translation_m[0] = x_m;
        pose
    }

    #[test]
    fn two_nearby_places_agree_and_a_look_alike_does_not() {
        let mut votes = PlaceVotes::default();
        assert_eq!(votes.offer(Some(at_x(55.0)), 0), Vote::Pending);
        // 13.5 m along in 0.1 s: a look-alike spot, not the same place.
        assert!(matches!(
            votes.offer(Some(at_x(41.5)), FRAME_NS),
            Vote::Disagreed { moved_m, .. } if (moved_m - 13.5).abs() < 1e-9
        ));
        assert_eq!(
            votes.offer(Some(at_x(42.0)), 2 * FRAME_NS),
            Vote::Agreed(at_x(42.0))
        );
    }

    #[test]
    fn frames_with_no_place_do_not_void_the_last_place_found() {
        // Found, not found, found, not found, found: what a 2-core CI run gave.
        let mut votes = PlaceVotes::default();
        assert_eq!(votes.offer(Some(at_x(41.9)), 0), Vote::Pending);
        assert_eq!(votes.offer(None, FRAME_NS), Vote::Pending);
        assert_eq!(
            votes.offer(Some(at_x(42.9)), 2 * FRAME_NS),
            Vote::Agreed(at_x(42.9))
        );
    }

    #[test]
    fn a_place_older_than_half_a_second_is_not_compared() {
        let mut votes = PlaceVotes::default();
        assert_eq!(votes.offer(Some(at_x(41.9)), 0), Vote::Pending);
        for i in 1..6 {
            assert_eq!(votes.offer(None, i * FRAME_NS), Vote::Pending);
        }
        // 0.6 s later the allowance would be 13 m: too loose to tell a look-alike.
        assert_eq!(votes.offer(Some(at_x(54.9)), 6 * FRAME_NS), Vote::Pending);
        // But that place is now the one the next frame must agree with.
        assert_eq!(
            votes.offer(Some(at_x(55.4)), 7 * FRAME_NS),
            Vote::Agreed(at_x(55.4))
        );
    }

    #[test]
    fn after_a_restart_a_place_where_the_last_poses_lead_is_taken_at_once() {
        // 5 m/s along x: the last two poses 0.1 s apart.
        let prior = Prior::from_last_two((0, at_x(9.5)), (FRAME_NS, at_x(10.0))).unwrap();
        assert!((prior.velocity_mps[0] - 5.0).abs() < 1e-9);
        assert!((prior.predict(11 * FRAME_NS).translation_m[0] - 15.0).abs() < 1e-9);
        let mut votes = PlaceVotes::after(prior);
        // 1 s later, 5 m on: agreed by itself.
        assert_eq!(
            votes.offer(Some(at_x(15.3)), 11 * FRAME_NS),
            Vote::Agreed(at_x(15.3))
        );
        // A look-alike 13 m further is not where the poses lead (allowance 1 + 2 m).
        let mut votes = PlaceVotes::after(prior);
        assert_eq!(votes.offer(Some(at_x(28.0)), 11 * FRAME_NS), Vote::Pending);
        // Past the longest gap the prior says nothing.
        assert!(!prior.agrees(&at_x(25.0), FRAME_NS + RESUME_PRIOR_MAX_GAP_NS + 1));
        // Poses whose times do not rise give no prior.
        assert!(Prior::from_last_two((FRAME_NS, at_x(1.0)), (FRAME_NS, at_x(2.0))).is_none());
    }

    #[test]
    fn a_turn_beyond_the_yaw_rate_is_not_the_same_place() {
        let mut votes = PlaceVotes::default();
        votes.offer(Some(at_x(0.0)), 0);
        let mut turned = Pose::IDENTITY;
        // 45 deg about z in 0.1 s: beyond 0.1 rad + 1.6 rad/s x 0.1 s.
        let half = std::f64::consts::FRAC_PI_8;
        turned.rotation_xyzw = [0.0, 0.0, half.sin(), half.cos()];
        assert!(matches!(
            votes.offer(Some(turned), FRAME_NS),
            Vote::Disagreed { .. }
        ));
    }
}
