//! `mapper`: LiDAR odometry and mapping. Per frame: register against the local map
//! (`lidarflow-register`'s KISS-ICP-style [`Odometry`]), publish the points (dynamic
//! ones labelled when change detection is on) and the pose, append the pose to the
//! trajectory file; when the node stops, write the whole-drive map.

use std::collections::HashSet;
use std::fs::File;
use std::io::{BufWriter, Write as _};
use std::path::Path;

use anyhow::Context;
use lidarflow_bus::{Frame, FramePublisher, PosePublisher, TopicSpec};
use lidarflow_cloud::{pcd, ply, pose_quality, FrameHeader, FramePose, Point};
use lidarflow_graph::{CloudFormat, MapFile, MapperParams, TrajectoryFormat};
use lidarflow_register::{
    global_register, traj, GlobalConfig, Odometry, Pose, Quality, Registration, VoxelMap,
};

use crate::node::Stage;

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

/// What one frame's place in the initial map does to the vote.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Vote {
    /// It agrees with the last place found: the sensor is there.
    Agreed(Pose),
    /// It is too far from the last place found to be the same one; it replaces it.
    Disagreed {
        moved_m: f64,
        turned_rad: f64,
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
}

impl PlaceVotes {
    /// Takes one frame's place (`None` when registration found none) at `stamp_ns`.
    pub fn offer(&mut self, place: Option<Pose>, stamp_ns: u64) -> Vote {
        let Some(pose) = place else {
            return Vote::Pending;
        };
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
    params: MapperParams,
    publisher: FramePublisher,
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
}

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
    /// Opens the output topics, the trajectory file, and reads `initial_map`.
    pub fn new(
        stage: &Stage<'_>,
        params: &MapperParams,
        publisher: FramePublisher,
    ) -> anyhow::Result<Self> {
        let odometry = Odometry::new(params.odometry)?;
        let spec = TopicSpec::poses_for_node(stage.graph, stage.node.id);
        let poses = PosePublisher::create(&stage.bus, &spec, u32::from(stage.node.id))?;
        let trajectory = match &params.trajectory {
            Some(t) => {
                create_parent(&t.path)?;
                let file = File::create(&t.path).with_context(|| {
                    format!("cannot create the trajectory file {}", t.path.display())
                })?;
                let mut out = BufWriter::new(file);
                if t.format == TrajectoryFormat::Tum {
                    writeln!(out, "# lidarflow mapper `{}`: t x y z qx qy qz qw (map_from_sensor at the frame's last point)", stage.node.name)?;
                }
                Some((out, t.format))
            }
            None => None,
        };
        let drive_map = match &params.map {
            Some(m) => {
                create_parent(&m.path)?;
                Some(DriveMap::new(params.map_voxel_m, MAP_MAX_POINTS))
            }
            None => None,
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
                    "[{}] initial map {}: {} points; localising the first frame in it",
                    stage.node.name,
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
        Ok(Self {
            odometry,
            params: params.clone(),
            publisher,
            poses,
            trajectory,
            drive_map,
            initial,
            static_map,
            attempts: 0,
            votes: PlaceVotes::default(),
            scratch: Vec::new(),
            encoded: Vec::new(),
        })
    }

    /// Registers one frame, publishes its points and pose, logs the pose.
    pub fn handle(&mut self, stage: &mut Stage<'_>, frame: &Frame, received_ns: u64) {
        let header = *frame.header();
        if self.initial.is_some() && header.is_partial() {
            // A cut-short scan (a stream's first frame starts mid-revolution) is a poor
            // fingerprint: wait for a whole revolution to localise in the initial map.
            stage.log_limited(&format_args!(
                "frame {} is partial; localising in the initial map from the first whole frame",
                header.sequence
            ));
            self.forward_unregistered(stage, frame, received_ns);
            return;
        }
        if let Some(initial) = self.initial.take() {
            self.attempts += 1;
            let place = self.localise(stage, frame.points(), &initial);
            let agreed = match self.votes.offer(place, header.last_point_ns) {
                Vote::Agreed(pose) => Some(pose),
                Vote::Disagreed {
                    moved_m,
                    turned_rad,
                    apart_s,
                } => {
                    tracing::info!(
                        "[{}] frame {} places the sensor {moved_m:.2} m / {:.1} deg from the last place found in the initial map ({apart_s:.2} s apart): not the same place; trying again",
                        stage.node.name,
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
                    "[{}] localised in the initial map at ({x:.2}, {y:.2}, {z:.2}) m, {:.1} deg: two frames agree",
                    stage.node.name,
                    pose.rotation_angle_rad().to_degrees()
                );
                self.odometry.start_in_map(&initial, &pose);
            } else {
                // A place found but not yet confirmed, or none: try the next frame; this
                // one passes on without a pose.
                if self.attempts < LOCALISE_ATTEMPTS {
                    self.initial = Some(initial);
                    self.forward_unregistered(stage, frame, received_ns);
                    return;
                }
                tracing::warn!(
                    "[{}] no two of {LOCALISE_ATTEMPTS} frames agree on a place in the initial map; mapping from scratch in a new map frame",
                    stage.node.name
                );
            }
        }
        let mut writer = match self.publisher.loan_frame() {
            Ok(writer) => writer,
            Err(e) => {
                stage.frame_failed(&e);
                return;
            }
        };
        let (odometry, threshold, static_map) = (
            &mut self.odometry,
            self.params.dynamic_threshold_m,
            self.static_map.as_ref(),
        );
        let mut outcome = None;
        let filled = writer.fill(|out| {
            let input = frame.points();
            let n = input.len().min(out.len());
            out[..n].copy_from_slice(&input[..n]);
            let (start, end) = (header.first_point_ns, header.last_point_ns);
            outcome = Some(match threshold {
                Some(t) => {
                    odometry
                        .register_frame_marking_dynamic(&mut out[..n], start, end, t, static_map)
                        .0
                }
                None => odometry.register_frame(&out[..n], start, end),
            });
            Ok::<_, std::convert::Infallible>(n)
        });
        if let Err(e) = filled {
            stage.frame_failed(&e);
            return;
        }
        let Some(outcome) = outcome else { return };
        if outcome.quality.is_usable() {
            if let Some(map) = &mut self.drive_map {
                map.insert(self.odometry.last_frame_deskewed(), &outcome.pose);
            }
        } else {
            stage.log_limited(&format_args!(
                "frame {}: {:?} ({} points used); the pose is the constant-velocity prediction",
                header.sequence, outcome.quality, outcome.source_points
            ));
        }
        let pose = frame_pose(&outcome, header.last_point_ns);
        if let Err(e) = self.poses.publish_slice(&header, received_ns, &[pose]) {
            stage.frame_failed(&format_args!("poses: {e}"));
        }
        if let Err(e) = append_trajectory(&mut self.trajectory, header.last_point_ns, &outcome.pose)
        {
            stage.frame_failed(&format_args!("cannot write the trajectory: {e}"));
        }
        match writer.send(&header, received_ns) {
            Ok(sent) => {
                let done = sent.last_stamp().map_or(received_ns, |s| s.published_ns);
                stage.frame_done(received_ns, done, sent.source_complete_ns);
            }
            Err(e) => stage.frame_failed(&e),
        }
    }

    /// Publishes a frame's points unchanged, with no pose (while localising).
    fn forward_unregistered(&mut self, stage: &mut Stage<'_>, frame: &Frame, received_ns: u64) {
        match self
            .publisher
            .publish_slice(frame.header(), received_ns, frame.points())
        {
            Ok(sent) => {
                let done = sent.last_stamp().map_or(received_ns, |s| s.published_ns);
                stage.frame_done(received_ns, done, sent.source_complete_ns);
            }
            Err(e) => stage.frame_failed(&e),
        }
    }

    /// Global registration of a frame in the saved map: where the sensor is in it, if
    /// RANSAC found a usable consensus.
    fn localise(&self, stage: &Stage<'_>, scan: &[Point], initial: &[Point]) -> Option<Pose> {
        let config = GlobalConfig::for_voxel_size(self.params.global_voxel_m);
        match global_register(scan, initial, &config) {
            Ok(r) if r.quality.is_usable() => {
                let [x, y, z] = r.pose.translation_m;
                tracing::info!(
                    "[{}] attempt {}: a place in the initial map at ({x:.2}, {y:.2}, {z:.2}) m, {:.1} deg, {} inliers, rmse {:.3} m",
                    stage.node.name,
                    self.attempts,
                    r.pose.rotation_angle_rad().to_degrees(),
                    r.inliers,
                    r.rmse_m
                );
                Some(r.pose)
            }
            Ok(r) => {
                tracing::info!(
                    "[{}] attempt {}: could not localise the frame in the initial map ({:?})",
                    stage.node.name,
                    self.attempts,
                    r.quality
                );
                None
            }
            Err(e) => {
                tracing::warn!("[{}] global registration failed: {e}", stage.node.name);
                None
            }
        }
    }

    /// Writes the whole-drive map to `map` (through a temporary file, so a reader never
    /// sees half a map).
    pub fn save_map(&mut self, stage: &mut Stage<'_>) {
        let (Some(map), Some(file)) = (&self.drive_map, &self.params.map) else {
            return;
        };
        self.scratch.clear();
        self.scratch
            .extend(map.points.iter().map(|&[x, y, z]| Point::at(x, y, z)));
        match file.format {
            CloudFormat::Pcd => {
                let header = FrameHeader {
                    point_count: self.scratch.len() as u32,
                    ..FrameHeader::default()
                };
                pcd::encode_binary(&header, &self.scratch, &mut self.encoded);
            }
            CloudFormat::Ply => ply::encode_binary(&self.scratch, &mut self.encoded),
        }
        let tmp = file.path.with_extension("partial");
        let written =
            std::fs::write(&tmp, &self.encoded).and_then(|()| std::fs::rename(&tmp, &file.path));
        match written {
            Ok(()) => tracing::info!(
                "[{}] map written: {} ({} points, {:.0} MB in memory{})",
                stage.node.name,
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
            Err(e) => stage.frame_failed(&format_args!(
                "cannot write the map {}: {e}",
                file.path.display()
            )),
        }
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

#[cfg(test)]
mod tests {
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
