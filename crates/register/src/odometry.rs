//! Scan-to-map odometry: KISS-ICP's pipeline (Vizzo et al. 2023, Sec. III) with a
//! verdict on every frame.

use lidarflow_cloud::{ImuSample, Point};
use nalgebra::{Isometry3, UnitQuaternion, Vector3};

use crate::icp::{self, IcpSettings, IcpWorkspace, Metric};
use crate::imu::GyroIntegrator;
use crate::map::VoxelMap;
use crate::normals;
use crate::se3::{self, Pose};
use crate::threshold::AdaptiveThreshold;
use crate::voxel::Downsampler;
use crate::{positive, Quality, RegisterError, Registration};

/// Farthest point used, metres: the VLP-16's specified range; KISS-ICP's default.
pub const DEFAULT_MAX_RANGE_M: f64 = 100.0;
/// Nearest point used, metres: KISS-ICP's default 0 keeps everything (set it to drop
/// returns from the vehicle itself).
pub const DEFAULT_MIN_RANGE_M: f64 = 0.0;
/// Map voxel size as a fraction of the maximum range: KISS-ICP's `max_range / 100`
/// (1 m for 100 m), coarse enough that one voxel ring covers the motion-model error.
pub const VOXEL_SIZE_PER_RANGE: f64 = 0.01;
/// Map points per voxel: KISS-ICP's 20.
pub const DEFAULT_MAX_POINTS_PER_VOXEL: usize = 20;
/// Frame points go into the map at half the voxel size (KISS-ICP's α = 0.5, Sec. III-B).
pub const MAP_DOWNSAMPLE_FACTOR: f64 = 0.5;
/// ... and into registration at 1.5 voxels (KISS-ICP's β = 1.5): about 10 times fewer.
pub const REGISTRATION_DOWNSAMPLE_FACTOR: f64 = 1.5;
/// σ before any motion was seen, metres: KISS-ICP's 2 m (a car's worth of prediction
/// error at the start).
pub const DEFAULT_INITIAL_THRESHOLD_M: f64 = 2.0;
/// Prediction errors below this do not update σ, metres: KISS-ICP's 0.1 m.
pub const DEFAULT_MIN_MOTION_M: f64 = 0.1;
/// The correspondence threshold is this many σ (KISS-ICP's τ = 3σ).
pub const THRESHOLD_SIGMAS: f64 = 3.0;
/// Geman-McClure scale κ = this × σ: KISS-ICP 1.x passes σ itself (the paper's Eq. 13
/// writes σ/3; the released code and Python package use σ).
pub const KERNEL_SIGMAS: f64 = 1.0;
/// Gauss-Newton iterations at most: KISS-ICP's 500 (rarely reached; 5-30 is typical).
pub const DEFAULT_MAX_ITERATIONS: u32 = 500;
/// Stop when the update's norm is below this: KISS-ICP's 1e-4 (0.1 mm / 0.1 mrad).
pub const DEFAULT_CONVERGENCE_CRITERION: f64 = 1e-4;
/// Fewer registration points than this is "not enough structure": a frame yields
/// thousands at 1.5 m voxels, and below 50 a few outliers decide the fit.
pub const DEFAULT_MIN_SOURCE_POINTS: usize = 50;
/// Below this [`Registration::structure`] the frame is "not enough structure": one
/// plane scores below 1e-6; frames of the simulated street score 0.005-0.01 under
/// point-to-plane (0.015-0.02 point-to-point), a corridor's free axis 0.
pub const DEFAULT_MIN_STRUCTURE: f64 = 1e-3;
/// Below this fraction of registration points matched within the threshold, the frame
/// diverged: scan-to-map overlap is normally above 80 %.
pub const DEFAULT_MIN_INLIER_FRACTION: f64 = 0.2;
/// Hard cap on map voxels: a VLP-16 street map within 100 m holds about 30 000 (one
/// voxel of 1 m is under 300 bytes, so the cap bounds the map near 300 MB even on
/// pathological input); beyond it new voxels are refused and counted.
pub const DEFAULT_MAX_VOXELS: usize = 1 << 20;
/// Voxels reserved up front so the map does not reallocate while it fills: twice the
/// street working size above.
pub const DEFAULT_RESERVED_VOXELS: usize = 1 << 16;
/// Points of a frame reserved up front: a VLP-16 revolution at 600 rpm has 28 800 firings.
pub const DEFAULT_RESERVED_POINTS: usize = 32_768;
/// The deskew evaluates the motion at each point's time rounded to this fraction of
/// the frame (24 µs at 10 Hz: 0.1 mm at 5 m/s), so consecutive firings share one SE(3)
/// exponential.
const DESKEW_TIME_STEPS: f64 = 4096.0;
/// The IMU is off unless asked for: KISS-ICP uses none, and a gyro in another frame than
/// the points (an unmounted IMU under mounted points) would make the prediction worse.
pub const DEFAULT_USE_IMU: bool = false;
/// A sample older than the newest by more than this, ns, is a clock that went back (a
/// replay looping): the gyro's samples are dropped and it starts over from that one.
const IMU_CLOCK_RESET_NS: u64 = 1_000_000_000;

/// Odometry parameters; [`Default`] gives KISS-ICP's.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct OdometryConfig {
    /// Points farther than this are dropped, metres; also the map's eviction radius and
    /// the lever arm of the rotation error in the adaptive threshold.
    pub max_range_m: f64,
    /// Points nearer than this are dropped, metres.
    pub min_range_m: f64,
    /// Motion-compensate each scan from its per-point times.
    pub deskew: bool,
    /// Map voxel size, metres.
    pub voxel_size_m: f64,
    /// Map points per voxel.
    pub max_points_per_voxel: usize,
    /// Most map voxels.
    pub max_voxels: usize,
    /// Voxels reserved when the odometry is made.
    pub reserved_voxels: usize,
    /// Points per frame reserved when the odometry is made.
    pub reserved_points: usize,
    /// σ until motion is observed, metres.
    pub initial_threshold_m: f64,
    /// Smallest prediction error that updates σ, metres.
    pub min_motion_m: f64,
    /// A fixed σ instead of the adaptive one, metres.
    pub fixed_threshold_m: Option<f64>,
    /// Gauss-Newton iterations at most.
    pub max_iterations: u32,
    /// Update norm below which ICP stops.
    pub convergence_criterion: f64,
    /// Error metric.
    pub metric: Metric,
    /// Fewest registration points for a pose.
    pub min_source_points: usize,
    /// Smallest [`Registration::structure`] for a pose.
    pub min_structure: f64,
    /// Smallest fraction of registration points matched for a pose.
    pub min_inlier_fraction: f64,
    /// Take the rotation of the motion prediction and of the deskew from the gyro
    /// samples given to [`Odometry::add_imu`] wherever they cover the interval (else
    /// constant velocity, as without). Off by default ([`DEFAULT_USE_IMU`]).
    pub use_imu: bool,
}

impl Default for OdometryConfig {
    fn default() -> Self {
        Self::for_max_range(DEFAULT_MAX_RANGE_M)
    }
}

impl OdometryConfig {
    /// KISS-ICP's defaults for a sensor of this range (voxel size `max_range / 100`).
    pub fn for_max_range(max_range_m: f64) -> Self {
        Self {
            max_range_m,
            min_range_m: DEFAULT_MIN_RANGE_M,
            deskew: true,
            voxel_size_m: max_range_m * VOXEL_SIZE_PER_RANGE,
            max_points_per_voxel: DEFAULT_MAX_POINTS_PER_VOXEL,
            max_voxels: DEFAULT_MAX_VOXELS,
            reserved_voxels: DEFAULT_RESERVED_VOXELS,
            reserved_points: DEFAULT_RESERVED_POINTS,
            initial_threshold_m: DEFAULT_INITIAL_THRESHOLD_M,
            min_motion_m: DEFAULT_MIN_MOTION_M,
            fixed_threshold_m: None,
            max_iterations: DEFAULT_MAX_ITERATIONS,
            convergence_criterion: DEFAULT_CONVERGENCE_CRITERION,
            metric: Metric::PointToPlane,
            min_source_points: DEFAULT_MIN_SOURCE_POINTS,
            min_structure: DEFAULT_MIN_STRUCTURE,
            min_inlier_fraction: DEFAULT_MIN_INLIER_FRACTION,
            use_imu: DEFAULT_USE_IMU,
        }
    }

    /// Checks every parameter.
    pub fn validate(&self) -> Result<(), RegisterError> {
        positive("max_range_m", self.max_range_m)?;
        if !(self.min_range_m.is_finite()
            && self.min_range_m >= 0.0
            && self.min_range_m < self.max_range_m)
        {
            return Err(RegisterError::invalid("min_range_m", self.min_range_m));
        }
        positive("voxel_size_m", self.voxel_size_m)?;
        positive("initial_threshold_m", self.initial_threshold_m)?;
        if !(self.min_motion_m.is_finite() && self.min_motion_m >= 0.0) {
            return Err(RegisterError::invalid("min_motion_m", self.min_motion_m));
        }
        if let Some(fixed) = self.fixed_threshold_m {
            positive("fixed_threshold_m", fixed)?;
        }
        if self.max_iterations == 0 {
            return Err(RegisterError::invalid("max_iterations", 0.0));
        }
        positive("convergence_criterion", self.convergence_criterion)?;
        if !(self.min_structure.is_finite() && self.min_structure >= 0.0) {
            return Err(RegisterError::invalid("min_structure", self.min_structure));
        }
        if !(0.0..=1.0).contains(&self.min_inlier_fraction) {
            return Err(RegisterError::invalid(
                "min_inlier_fraction",
                self.min_inlier_fraction,
            ));
        }
        Ok(())
    }
}

/// What [`Odometry::estimate`] hands to [`Odometry::commit`].
#[derive(Debug, Clone, Copy)]
struct Step {
    outcome: Registration,
    prediction: Isometry3<f64>,
    first: bool,
    since_last_s: f64,
}

/// LiDAR odometry: registers each frame against a local map it maintains.
#[derive(Debug, Clone)]
pub struct Odometry {
    config: OdometryConfig,
    map: VoxelMap,
    threshold: AdaptiveThreshold,
    /// `map_from_sensor` at the previous frame's end.
    last_pose: Isometry3<f64>,
    /// Motion over the last registered interval, and that interval's length.
    last_delta: Isometry3<f64>,
    last_delta_s: f64,
    last_end_ns: Option<u64>,
    deskewed: Vec<[f64; 3]>,
    /// Index into the frame's points of each `deskewed` entry.
    deskewed_index: Vec<u32>,
    frame_map: Vec<[f64; 3]>,
    source: Vec<[f64; 3]>,
    downsampler: Downsampler,
    icp: IcpWorkspace,
    /// Gyro samples from [`Self::add_imu`].
    gyro: GyroIntegrator,
    /// Frames whose prediction rotation came from the gyro.
    imu_predicted_frames: u64,
}

impl Odometry {
    /// An odometry with an empty map; the first frame defines the map frame.
    pub fn new(config: OdometryConfig) -> Result<Self, RegisterError> {
        config.validate()?;
        let mut downsampler = Downsampler::default();
        downsampler.reserve(config.reserved_points);
        let mut map = VoxelMap::new(
            config.voxel_size_m,
            config.max_points_per_voxel,
            config.max_voxels,
        )?;
        map.reserve_voxels(config.reserved_voxels);
        let n = config.reserved_points;
        let mut icp = IcpWorkspace::default();
        icp.correspondences.reserve(n);
        Ok(Self {
            threshold: AdaptiveThreshold::new(
                config.initial_threshold_m,
                config.min_motion_m,
                config.max_range_m,
            ),
            config,
            map,
            last_pose: Isometry3::identity(),
            last_delta: Isometry3::identity(),
            last_delta_s: 0.0,
            last_end_ns: None,
            deskewed: Vec::with_capacity(n),
            deskewed_index: Vec::with_capacity(n),
            frame_map: Vec::with_capacity(n),
            source: Vec::with_capacity(n),
            downsampler,
            icp,
            gyro: GyroIntegrator::default(),
            imu_predicted_frames: 0,
        })
    }

    /// Adds one IMU reading (its gyroscope part), in the frame of the points given to
    /// [`Self::register_frame`] and stamped on their clock; used when
    /// [`OdometryConfig::use_imu`] is on. Give every sample up to a frame's end before
    /// that frame (samples up to [`crate::imu::MAX_IMU_EXTRAPOLATION_NS`] short of it
    /// still count). Returns `false` for a sample refused (non-finite, or not newer than
    /// the last); one much older than the last (a replay looping) restarts the history.
    /// Allocates nothing.
    pub fn add_imu(&mut self, sample: &ImuSample) -> bool {
        if self.gyro.push(sample) {
            return true;
        }
        let went_back = self
            .gyro
            .newest_stamp_ns()
            .is_some_and(|newest| sample.gyro_stamp_ns.saturating_add(IMU_CLOCK_RESET_NS) < newest);
        if went_back && sample.is_finite() {
            self.gyro.clear();
            return self.gyro.push(sample);
        }
        false
    }

    /// How many frames so far had their predicted rotation from the gyro.
    pub fn imu_predicted_frames(&self) -> u64 {
        self.imu_predicted_frames
    }

    /// The configuration.
    pub fn config(&self) -> &OdometryConfig {
        &self.config
    }

    /// The local map.
    pub fn map(&self) -> &VoxelMap {
        &self.map
    }

    /// Writes the local map's points (map frame) to `out`.
    pub fn map_points(&self, out: &mut Vec<Point>) {
        self.map.points(out);
    }

    /// `map_from_sensor` after the last frame.
    pub fn last_pose(&self) -> Pose {
        Pose::from_isometry(&self.last_pose)
    }

    /// Forgets the map and the motion; the next frame starts a new map frame (also done
    /// when a frame ends before the previous one: a replay looping back).
    pub fn reset(&mut self) {
        self.map.clear();
        self.threshold = AdaptiveThreshold::new(
            self.config.initial_threshold_m,
            self.config.min_motion_m,
            self.config.max_range_m,
        );
        self.last_pose = Isometry3::identity();
        self.last_delta = Isometry3::identity();
        self.last_delta_s = 0.0;
        self.last_end_ns = None;
    }

    /// Registers one frame (sensor-frame points whose `time_offset_ns` counts from
    /// `frame_start_ns`; both times in ns on one clock) and returns `map_from_sensor` at
    /// `frame_end_ns` with its verdict. A usable frame is added to the map.
    pub fn register_frame(
        &mut self,
        points: &[Point],
        frame_start_ns: u64,
        frame_end_ns: u64,
    ) -> Registration {
        let step = self.estimate(points, frame_start_ns, frame_end_ns);
        self.commit(&step, frame_end_ns);
        step.outcome
    }

    /// [`Self::register_frame`] with change detection: once the frame is registered,
    /// and before it joins the map, every point (deskewed, so a moving sensor does not
    /// smear it) with no point of `static_map` — or, when `None`, of the local map built
    /// from the earlier frames — within `threshold_m` gets
    /// [`crate::LABEL_DYNAMIC`]. Returns the registration and how many points it marked;
    /// a frame that could not be registered marks nothing (no pose to compare with), as
    /// does the first frame against the local map (there is nothing earlier).
    pub fn register_frame_marking_dynamic(
        &mut self,
        points: &mut [Point],
        frame_start_ns: u64,
        frame_end_ns: u64,
        threshold_m: f32,
        static_map: Option<&VoxelMap>,
    ) -> (Registration, usize) {
        let step = self.estimate(points, frame_start_ns, frame_end_ns);
        let mut marked = 0;
        let map = static_map.unwrap_or(&self.map);
        if step.outcome.quality.is_usable() && (static_map.is_some() || !step.first) {
            marked = crate::dynamic::mark_indexed(
                map,
                points,
                &self.deskewed,
                &self.deskewed_index,
                &step.outcome.pose,
                threshold_m,
            );
        }
        self.commit(&step, frame_end_ns);
        (step.outcome, marked)
    }

    /// The last frame's points in range, deskewed to its end (sensor frame, full
    /// resolution): with [`Self::last_pose`], what a whole-drive map is built from.
    pub fn last_frame_deskewed(&self) -> &[[f64; 3]] {
        &self.deskewed
    }

    /// Starts over inside a known map: clears the local map, fills it with
    /// `points_in_map` (e.g. a saved map) and makes `map_from_sensor` the pose the next
    /// frame is registered from (e.g. what [`crate::global_register`] found).
    pub fn start_in_map(&mut self, points_in_map: &[Point], map_from_sensor: &Pose) {
        self.reset();
        self.map.insert_points(points_in_map);
        self.last_pose = map_from_sensor.to_isometry();
    }

    /// [`Self::start_in_map`] for a sensor already moving: `map_from_sensor` at
    /// `stamp_ns`, and its last motion (`sensor_from_sensor` over `motion_s` seconds, e.g.
    /// of the last two poses before a restart), which deskews the next frames and
    /// predicts where they are, as if the odometry had run all along.
    pub fn start_in_map_moving(
        &mut self,
        points_in_map: &[Point],
        map_from_sensor: &Pose,
        stamp_ns: u64,
        last_motion: &Pose,
        motion_s: f64,
    ) {
        self.start_in_map(points_in_map, map_from_sensor);
        if motion_s > 0.0 && motion_s.is_finite() {
            self.last_delta = last_motion.to_isometry();
            self.last_delta_s = motion_s;
            self.last_end_ns = Some(stamp_ns);
        }
    }

    /// Prediction, deskew, downsampling and ICP: everything but the map update.
    fn estimate(&mut self, points: &[Point], frame_start_ns: u64, frame_end_ns: u64) -> Step {
        // Time going backwards is a replay starting over (or a clock reset): what came
        // before does not describe what follows, so start a new map.
        if self.last_end_ns.is_some_and(|last| frame_end_ns < last) {
            self.reset();
        }
        // Eq. 1: the constant-velocity prediction, the last motion scaled to the time
        // since the last frame (frames need not be evenly spaced).
        let since_last_s = match self.last_end_ns {
            Some(last) if frame_end_ns > last => (frame_end_ns - last) as f64 * 1e-9,
            _ => 0.0,
        };
        // With the IMU, the rotation over [last frame end, this frame end] is the gyro's.
        let gyro_rotation = match self.last_end_ns {
            Some(last) if self.config.use_imu && since_last_s > 0.0 => {
                self.gyro.rotation(last, frame_end_ns)
            }
            _ => None,
        };
        if gyro_rotation.is_some() {
            self.imu_predicted_frames += 1;
        }
        let delta_pred = predict_delta(
            &self.last_delta,
            self.last_delta_s,
            since_last_s,
            gyro_rotation.as_ref(),
        );
        let prediction = self.last_pose * delta_pred;

        self.deskew(points, frame_start_ns, frame_end_ns);
        // Sec. III-B: α = 0.5 voxels for the map, β = 1.5 for registration.
        let v = self.config.voxel_size_m;
        self.downsampler.run(
            &self.deskewed,
            v * MAP_DOWNSAMPLE_FACTOR,
            &mut self.frame_map,
        );
        self.downsampler.run(
            &self.frame_map,
            v * REGISTRATION_DOWNSAMPLE_FACTOR,
            &mut self.source,
        );
        let n_source = self.source.len();

        let first = self.map.is_empty();
        let outcome = if n_source < self.config.min_source_points
            || !normals::spans_three_dimensions(&self.source)
        {
            Registration::fallback(
                Pose::from_isometry(&prediction),
                n_source,
                Quality::NotEnoughStructure,
            )
        } else if first {
            self.first_frame(&prediction)
        } else {
            self.track(&prediction)
        };

        Step {
            outcome,
            prediction,
            first,
            since_last_s,
        }
    }

    /// The map update and motion bookkeeping after [`Self::estimate`].
    fn commit(&mut self, step: &Step, frame_end_ns: u64) {
        let Step {
            outcome,
            prediction,
            first,
            since_last_s,
        } = *step;
        let estimate = outcome.pose.to_isometry();
        if outcome.quality.is_usable() && !first {
            self.threshold.update(&(prediction.inverse() * estimate));
            self.map.insert_transformed(&self.frame_map, &estimate);
            let t = estimate.translation.vector;
            self.map
                .remove_far_from([t.x, t.y, t.z], self.config.max_range_m);
        }
        if outcome.quality.is_usable() && since_last_s > 0.0 {
            self.last_delta = self.last_pose.inverse() * estimate;
            self.last_delta_s = since_last_s;
        }
        // A frame that could not be registered keeps the prediction and the velocity.
        self.last_pose = estimate;
        if self.last_end_ns.is_none_or(|last| frame_end_ns > last) {
            self.last_end_ns = Some(frame_end_ns);
        }
    }

    /// Eqs. 2-3: drops non-finite and out-of-range points and moves each to the sensor
    /// pose at `frame_end_ns` under the constant body velocity of the last interval,
    /// `p* = Exp(ξ (t_i - t_end)) p_i` with ξ = Log(ΔT) / Δt (KISS-ICP 1.x also deskews
    /// to the end of the scan).
    fn deskew(&mut self, points: &[Point], frame_start_ns: u64, frame_end_ns: u64) {
        self.deskewed.clear();
        self.deskewed_index.clear();
        let (min2, max2) = (
            self.config.min_range_m.powi(2),
            self.config.max_range_m.powi(2),
        );
        let span_s = frame_end_ns.saturating_sub(frame_start_ns) as f64 * 1e-9;
        // With the IMU, the rotation rate is the gyro's mean over this very frame (one
        // rate per frame: a rate change inside the frame is not followed), the linear
        // velocity the last interval's.
        let gyro_rate = (self.config.deskew && self.config.use_imu && span_s > 0.0)
            .then(|| self.gyro.rotation(frame_start_ns, frame_end_ns))
            .flatten()
            .map(|r| r.scaled_axis() / span_s);
        let twist = if self.config.deskew && self.last_delta_s > 0.0 {
            let (rho, phi) = se3::log_se3(&self.last_delta);
            Some((
                rho / self.last_delta_s,
                gyro_rate.unwrap_or(phi / self.last_delta_s),
            ))
        } else {
            gyro_rate.map(|w| (Vector3::zeros(), w))
        };
        let step_s = (span_s / DESKEW_TIME_STEPS).max(1e-6);
        let mut cached: Option<(i64, Isometry3<f64>)> = None;
        for (i, p) in points.iter().enumerate() {
            let xyz = [f64::from(p.x), f64::from(p.y), f64::from(p.z)];
            let r2 = xyz[0] * xyz[0] + xyz[1] * xyz[1] + xyz[2] * xyz[2];
            // `!(a < b)` style tests also drop NaN.
            if !(r2 < max2 && r2 > min2) {
                continue;
            }
            self.deskewed_index.push(i as u32);
            let Some((rho, phi)) = &twist else {
                self.deskewed.push(xyz);
                continue;
            };
            let t_ns = i128::from(frame_start_ns) + i128::from(p.time_offset_ns)
                - i128::from(frame_end_ns);
            // Truncation quantises as well as rounding (and is no libm call).
            let bucket = (t_ns as f64 * 1e-9 / step_s) as i64;
            let motion = match cached {
                Some((b, m)) if b == bucket => m,
                _ => {
                    let dt = bucket as f64 * step_s;
                    let m = se3::exp_se3(&(rho * dt), &(phi * dt));
                    cached = Some((bucket, m));
                    m
                }
            };
            let q = motion * nalgebra::Point3::from(xyz);
            self.deskewed.push([q.x, q.y, q.z]);
        }
    }

    /// The first frame defines the map frame (it goes into the map whatever its
    /// verdict); the verdict is how well the scan would constrain a pose against itself.
    fn first_frame(&mut self, prediction: &Isometry3<f64>) -> Registration {
        self.map.insert_transformed(&self.frame_map, prediction);
        self.icp.correspondences.clear();
        let r = prediction.rotation.to_rotation_matrix();
        let t = prediction.translation.vector;
        let mut sum2 = 0.0;
        for s in &self.source {
            let m = r * Vector3::from(*s) + t;
            let moved = [m.x, m.y, m.z];
            if let Some(n) = self.map.nearest(moved, self.config.voxel_size_m) {
                sum2 += f64::from(n.dist2);
                self.icp.correspondences.push(icp::Correspondence {
                    moved,
                    target: n.point,
                    slot: n.slot,
                });
            }
        }
        // Judged on every shape the scan has: one scan alone is rings, whose arcs the
        // point-to-plane residuals leave out until later scans fill the planes in.
        let structure = icp::structure_score(
            &mut self.map,
            Metric::PointToPoint,
            &self.icp.correspondences,
            &t,
        );
        let inliers = self.icp.correspondences.len();
        Registration {
            pose: Pose::from_isometry(prediction),
            inliers,
            source_points: self.source.len(),
            rmse_m: if inliers > 0 {
                (sum2 / inliers as f64).sqrt()
            } else {
                0.0
            },
            iterations: 0,
            threshold_m: 0.0,
            structure,
            quality: if structure >= self.config.min_structure {
                Quality::Good
            } else {
                Quality::NotEnoughStructure
            },
        }
    }

    /// Sec. III-C to III-E: ICP against the map from the prediction.
    fn track(&mut self, prediction: &Isometry3<f64>) -> Registration {
        let sigma = self
            .config
            .fixed_threshold_m
            .unwrap_or_else(|| self.threshold.sigma_m());
        let settings = IcpSettings {
            max_iterations: self.config.max_iterations,
            convergence: self.config.convergence_criterion,
            max_correspondence_m: THRESHOLD_SIGMAS * sigma,
            kernel_scale: KERNEL_SIGMAS * sigma,
            metric: self.config.metric,
        };
        let out = icp::align(
            &mut self.map,
            &self.source,
            prediction,
            &settings,
            &mut self.icp,
        );
        let n_source = self.source.len();
        let mut result = Registration {
            pose: Pose::from_isometry(&out.pose),
            inliers: out.inliers,
            source_points: n_source,
            rmse_m: out.rmse_m,
            iterations: out.iterations,
            threshold_m: settings.max_correspondence_m,
            structure: 0.0,
            quality: Quality::Good,
        };
        if out.failed || !se3::is_finite(&out.pose) {
            result.quality = Quality::Diverged;
        } else {
            result.structure = icp::structure_score(
                &mut self.map,
                self.config.metric,
                &self.icp.correspondences,
                &out.pose.translation.vector,
            );
            if result.structure < self.config.min_structure {
                result.quality = Quality::NotEnoughStructure;
            } else if (out.inliers as f64) < self.config.min_inlier_fraction * n_source as f64 {
                result.quality = Quality::Diverged;
            } else if !out.converged {
                result.quality = Quality::NotConverged;
            }
        }
        if !result.quality.is_usable() {
            result.pose = Pose::from_isometry(prediction);
        }
        result
    }
}

/// Eq. 1, the motion from the last frame's end to this one's over `since_last_s`: the
/// last motion `last_delta` (over `last_delta_s`) scaled in time, i.e. its constant twist
/// `ξ = Log(ΔT) / Δt` for `since_last_s`. With `gyro_rotation` (the gyro's
/// `R_last_from_now` over the same interval) the twist's rotation is replaced by the
/// gyro's, `Exp(ρ / Δt · since_last_s, Log(R_gyro))`: the body keeps its linear velocity
/// in its own frame while turning as the gyro says, so the translation bends with the
/// measured turn.
fn predict_delta(
    last_delta: &Isometry3<f64>,
    last_delta_s: f64,
    since_last_s: f64,
    gyro_rotation: Option<&UnitQuaternion<f64>>,
) -> Isometry3<f64> {
    let moving = last_delta_s > 0.0 && since_last_s > 0.0;
    match gyro_rotation {
        Some(rotation) => {
            let rho = if moving {
                se3::log_se3(last_delta).0 * (since_last_s / last_delta_s)
            } else {
                Vector3::zeros()
            };
            se3::exp_se3(&rho, &rotation.scaled_axis())
        }
        None if moving => se3::scale_se3(last_delta, since_last_s / last_delta_s),
        None => Isometry3::identity(),
    }
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]
    use super::*;
    use nalgebra::{Translation3, UnitQuaternion};

    #[test]
    fn deskew_undoes_constant_velocity_motion_within_the_frame() {
        let mut odometry = Odometry::new(OdometryConfig::default()).unwrap();
        // Last interval: 0.5 m forward and 3° of yaw in 0.1 s.
        odometry.last_delta = Isometry3::from_parts(
            Translation3::new(0.5, 0.0, 0.0),
            UnitQuaternion::from_euler_angles(0.0, 0.0, 3f64.to_radians()),
        );
        odometry.last_delta_s = 0.1;
        let (start_ns, end_ns) = (1_000_000_000u64, 1_100_000_000u64);
        // Static points given in the sensor frame at the frame's end...
        let truth: Vec<[f64; 3]> = (0..50)
            .map(|i| {
                let a = f64::from(i) * 0.125;
                [20.0 * a.cos(), 20.0 * a.sin(), -1.0 + 0.05 * f64::from(i)]
            })
            .collect();
        // ... each seen from where the sensor was at its own time.
        let twist = se3::log_se3(&odometry.last_delta);
        let points: Vec<Point> = truth
            .iter()
            .enumerate()
            .map(|(i, p)| {
                let offset_ns = (i as u64) * 2_000_000;
                let dt = (start_ns + offset_ns) as f64 * 1e-9 - end_ns as f64 * 1e-9;
                let at = se3::exp_se3(&(twist.0 / 0.1 * dt), &(twist.1 / 0.1 * dt));
                let q = at.inverse() * nalgebra::Point3::from(*p);
                Point {
                    time_offset_ns: offset_ns as u32,
                    ..Point::at(q.x as f32, q.y as f32, q.z as f32)
                }
            })
            .collect();
        odometry.deskew(&points, start_ns, end_ns);
        assert_eq!(odometry.deskewed.len(), truth.len());
        for (d, t) in odometry.deskewed.iter().zip(&truth) {
            let e = ((d[0] - t[0]).powi(2) + (d[1] - t[1]).powi(2) + (d[2] - t[2]).powi(2)).sqrt();
            // f32 input and the 24 µs time quantisation: well under a millimetre here.
            assert!(e < 1e-3, "{d:?} vs {t:?}");
        }
        // Without a velocity the points pass through (and out-of-range ones drop).
        odometry.last_delta_s = 0.0;
        let mut far = points.clone();
        far.push(Point::at(500.0, 0.0, 0.0));
        far.push(Point::at(f32::NAN, 0.0, 0.0));
        odometry.deskew(&far, start_ns, end_ns);
        assert_eq!(odometry.deskewed.len(), points.len());
        assert!((odometry.deskewed[0][0] - f64::from(points[0].x)).abs() < 1e-9);
    }

    fn gyro_sample(stamp_ns: u64, yaw_rate_radps: f32) -> ImuSample {
        ImuSample {
            stamp_ns,
            gyro_stamp_ns: stamp_ns,
            gyro_radps: [0.0, 0.0, yaw_rate_radps],
            ..ImuSample::default()
        }
    }

    #[test]
    fn the_gyro_prediction_beats_constant_velocity_when_the_yaw_rate_jumps() {
        // Straight at 5 m/s over the last 0.1 s, then the car turns at 0.8 rad/s from
        // the instant the last frame ended.
        let last_delta =
            Isometry3::from_parts(Translation3::new(0.5, 0.0, 0.0), UnitQuaternion::identity());
        let t0_ns = 1_000_000_000u64;
        let truth = se3::exp_se3(&Vector3::new(0.5, 0.0, 0.0), &Vector3::new(0.0, 0.0, 0.08));
        let mut gyro = GyroIntegrator::default();
        for k in (1..=10u64).rev() {
            gyro.push(&gyro_sample(t0_ns - k * 10_000_000, 0.0));
        }
        gyro.push(&gyro_sample(t0_ns - 1, 0.0));
        for k in 0..=10u64 {
            gyro.push(&gyro_sample(t0_ns + k * 10_000_000, 0.8));
        }
        let rotation = gyro.rotation(t0_ns, t0_ns + 100_000_000).unwrap();
        let with_imu = predict_delta(&last_delta, 0.1, 0.1, Some(&rotation));
        let constant_velocity = predict_delta(&last_delta, 0.1, 0.1, None);
        let error = |p: &Isometry3<f64>| {
            let e = p.inverse() * truth;
            (e.translation.vector.norm(), e.rotation.angle())
        };
        let (t_imu, r_imu) = error(&with_imu);
        let (t_cv, r_cv) = error(&constant_velocity);
        assert!((r_cv - 0.08).abs() < 1e-9, "{r_cv}");
        assert!(r_imu < 1e-6, "{r_imu}");
        // The translation bends with the turn: 2 cm of constant velocity's error gone.
        assert!(t_cv > 0.019 && t_imu < 1e-6, "{t_cv} vs {t_imu}");
    }

    #[test]
    fn use_imu_takes_the_predicted_rotation_from_the_gyro() {
        for use_imu in [false, true] {
            let config = OdometryConfig {
                use_imu,
                ..OdometryConfig::default()
            };
            let mut odometry = Odometry::new(config).unwrap();
            for k in 0..=30u64 {
                assert!(odometry.add_imu(&gyro_sample(k * 10_000_000, 1.0)));
            }
            // Empty frames are not registered: their pose is the prediction.
            odometry.register_frame(&[], 0, 100_000_000);
            let r = odometry.register_frame(&[], 100_000_000, 200_000_000);
            let angle = r.pose.rotation_angle_rad();
            if use_imu {
                assert!((angle - 0.1).abs() < 1e-6, "{angle}");
                assert_eq!(odometry.imu_predicted_frames(), 1);
            } else {
                assert!(angle < 1e-12);
                assert_eq!(odometry.imu_predicted_frames(), 0);
            }
            // A replay looping back restarts the gyro's history.
            assert!(!odometry.add_imu(&gyro_sample(300_000_000, 1.0)));
            assert!(odometry.add_imu(&gyro_sample(5_000_000_000, 1.0)));
            assert!(odometry.add_imu(&gyro_sample(0, 1.0)));
        }
    }
}
