//! The pose a mapper publishes per frame, on its own topic.

#[cfg(feature = "shm")]
use iceoryx2::prelude::ZeroCopySend;

/// Values of [`FramePose::quality`]: how far to trust the pose.
pub mod pose_quality {
    /// Registered and converged on geometry that pins down all six degrees of freedom.
    pub const GOOD: u8 = 1;
    /// Hit the iteration limit; the pose is the last iterate (usually close).
    pub const NOT_CONVERGED: u8 = 2;
    /// The scan cannot constrain a pose (too few points, one plane); the pose is the
    /// constant-velocity prediction.
    pub const NOT_ENOUGH_STRUCTURE: u8 = 3;
    /// Registration broke down; the pose is the prediction.
    pub const DIVERGED: u8 = 4;
    /// Global registration against an initial map found no consensus.
    pub const NO_CONSENSUS: u8 = 5;
}

/// `map_from_sensor` of one frame, at the sensor time of its last point. 80 bytes.
#[repr(C)]
#[derive(Debug, Clone, Copy, Default, PartialEq)]
#[cfg_attr(
    feature = "shm",
    derive(ZeroCopySend),
    type_name("lidarflow::FramePose")
)]
pub struct FramePose {
    /// Sensor time the pose refers to (the frame's last point), ns since the Unix epoch.
    pub stamp_ns: u64,
    /// Sensor origin in the map frame, metres.
    pub position_m: [f64; 3],
    /// Rotation `map_from_sensor` as a unit quaternion `[x, y, z, w]`, w >= 0.
    pub orientation_xyzw: [f64; 4],
    /// RMS distance of the inlier correspondences, metres.
    pub rmse_m: f32,
    /// Correspondences within the threshold in the last iteration.
    pub inliers: u32,
    /// Points the registration used (after downsampling).
    pub source_points: u32,
    /// Gauss-Newton iterations run.
    pub iterations: u16,
    /// One of [`pose_quality`].
    pub quality: u8,
    /// Reserved, always 0; explicit so the layout has no implicit padding.
    pub reserved: u8,
}

#[cfg(test)]
mod tests {
    #[test]
    fn a_pose_is_80_bytes_without_padding() {
        assert_eq!(std::mem::size_of::<super::FramePose>(), 80);
    }
}
