//! LiDAR odometry and registration: deskew, voxel-hash local map, robust ICP, global registration (pure).
//!
//! Pure: point slices and parameters in, poses and labels out; no files, sockets or
//! clocks. The odometry follows KISS-ICP (Vizzo, Guadagnino, Mersch, Wiesmann, Behley,
//! Stachniss, "KISS-ICP: In Defense of Point-to-Point ICP – Simple, Accurate, and Robust
//! Registration If Done the Right Way", IEEE RA-L 8(2), 2023), and the code labels its
//! steps by that paper's equation numbers:
//!
//! - [`Odometry::register_frame`]: constant-velocity prediction and deskew of each point
//!   by its own time (Sec. III-A, Eqs. 1-3), voxel downsampling at two resolutions
//!   (III-B), ICP against a [`VoxelMap`] with an adaptive threshold (III-C, III-D) and a
//!   Geman-McClure kernel (III-E, Eqs. 9-13), then the map update and eviction. Its
//!   buffers are reused: no allocation per frame once the map has reached its working
//!   size (a counting-allocator test holds it to that).
//! - With [`OdometryConfig::use_imu`] and gyro samples from [`Odometry::add_imu`], the
//!   prediction's and the deskew's rotation come from the integrated gyro
//!   ([`GyroIntegrator`], [`imu`]) instead of the constant-velocity model.
//! - [`register_pair`]: the same ICP between two clouds, coarse to fine, from a guess.
//! - [`global_register`]: no guess at all: FPFH features (Rusu, Blodow, Beetz, "Fast
//!   Point Feature Histograms (FPFH) for 3D Registration", ICRA 2009), RANSAC over
//!   feature matches (as Open3D's `registration_ransac_based_on_feature_matching`), then
//!   ICP refinement.
//! - [`mark_dynamic`]: change detection against a static map.
//! - [`traj`]: ATE / RPE against ground truth, TUM and KITTI trajectory text.
//!
//! Defaults are named constants, each saying why, in [`odometry`] (KISS-ICP's), [`pair`]
//! and [`global`] (Open3D's tutorial's).
//!
//! Every registration returns a [`Registration`] that says how good it is; inputs that
//! cannot constrain a pose (empty, a few points, one plane) give
//! [`Quality::NotEnoughStructure`] and the predicted pose, never NaN.
//!
//! ```
//! use lidarflow_register::{Odometry, OdometryConfig, Quality};
//! let mut odometry = Odometry::new(OdometryConfig::default())?;
//! let empty = odometry.register_frame(&[], 0, 100_000_000);
//! assert_eq!(empty.quality, Quality::NotEnoughStructure);
//! assert!(empty.pose.is_finite());
//! # Ok::<(), lidarflow_register::RegisterError>(())
//! ```

mod dynamic;
pub mod global;
mod icp;
pub mod imu;
mod map;
mod normals;
pub mod odometry;
pub mod pair;
mod se3;
mod threshold;
pub mod traj;
mod voxel;

pub use dynamic::{mark_dynamic, LABEL_DYNAMIC};
pub use global::{global_register, GlobalConfig};
pub use icp::Metric;
pub use imu::GyroIntegrator;
pub use map::{VoxelMap, MAX_SEARCH_RING_VOXELS};
pub use odometry::{Odometry, OdometryConfig};
pub use pair::{register_pair, PairConfig};
pub use se3::Pose;

/// How far to trust a [`Registration`].
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Quality {
    /// Converged with enough inliers on geometry that constrains all six degrees of
    /// freedom.
    Good,
    /// Hit the iteration limit before the update fell below the convergence threshold;
    /// the pose is the last iterate (usually close) and the odometry still uses it.
    NotConverged,
    /// The input cannot pin a pose down: too few points, or geometry (one plane, a
    /// corridor) along which the scan can slide. The pose is the prediction (odometry)
    /// or the initial guess.
    NotEnoughStructure,
    /// Registration broke down (too few correspondences within the threshold, too few
    /// inliers, or a singular system): the pose is the prediction / initial guess.
    Diverged,
    /// Global registration: no transform that enough feature matches agree on.
    NoConsensus,
}

impl Quality {
    /// Whether the pose is the registration's own estimate (`Good` or `NotConverged`).
    pub fn is_usable(self) -> bool {
        matches!(self, Quality::Good | Quality::NotConverged)
    }
}

/// A registration result: the pose and how good it is.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Registration {
    /// `target_from_source`; for the odometry `map_from_sensor` at the frame's end time.
    pub pose: Pose,
    /// Correspondences within the threshold in the last iteration.
    pub inliers: usize,
    /// Points the registration used (after downsampling).
    pub source_points: usize,
    /// RMS distance of the inlier correspondences, metres.
    pub rmse_m: f64,
    /// Gauss-Newton iterations run (all stages together).
    pub iterations: u32,
    /// Correspondence distance threshold of the last stage, metres.
    pub threshold_m: f64,
    /// How well the matched geometry constrains its weakest direction: the smallest
    /// eigenvalue of the normalised information matrix per correspondence (0 = a direction
    /// is free; frames of the simulated street score about 0.007 point-to-plane).
    pub structure: f64,
    /// The verdict.
    pub quality: Quality,
}

impl Registration {
    /// A result that carries `pose` unchanged with no evidence behind it.
    pub(crate) fn fallback(pose: Pose, source_points: usize, quality: Quality) -> Self {
        Self {
            pose,
            inliers: 0,
            source_points,
            rmse_m: 0.0,
            iterations: 0,
            threshold_m: 0.0,
            structure: 0.0,
            quality,
        }
    }
}

/// Why a registration was refused before it started.
#[derive(Debug, Clone, Copy, PartialEq, thiserror::Error)]
pub enum RegisterError {
    /// A parameter is out of range (non-finite, zero or negative where it must be
    /// positive, or inconsistent with another).
    #[error("parameter {name} = {value} is out of range")]
    InvalidParameter {
        /// Field name.
        name: &'static str,
        /// Value given.
        value: f64,
    },
}

impl RegisterError {
    pub(crate) fn invalid(name: &'static str, value: f64) -> Self {
        Self::InvalidParameter { name, value }
    }
}

/// `value` if it is finite and positive, else the error naming it.
pub(crate) fn positive(name: &'static str, value: f64) -> Result<f64, RegisterError> {
    if value.is_finite() && value > 0.0 {
        Ok(value)
    } else {
        Err(RegisterError::invalid(name, value))
    }
}
