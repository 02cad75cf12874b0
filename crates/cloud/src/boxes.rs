//! The boxes a clusterer publishes: one per cluster, on its own topic.

#[cfg(feature = "shm")]
use iceoryx2::prelude::ZeroCopySend;

/// One cluster of a frame: its size, where it is, and the box around it, in the sensor
/// frame (metres). 72 bytes.
#[repr(C)]
#[derive(Debug, Clone, Copy, Default, PartialEq)]
#[cfg_attr(
    feature = "shm",
    derive(ZeroCopySend),
    type_name("lidarflow::ClusterBox")
)]
pub struct ClusterBox {
    /// Cluster id, the same as the `cluster` field of its points (1-based; 0 is "none").
    pub id: u32,
    /// Points in the cluster.
    pub point_count: u32,
    /// Mean of the cluster's points, metres.
    pub centroid: [f32; 3],
    /// Minimum corner of the axis-aligned box, metres.
    pub aabb_min: [f32; 3],
    /// Maximum corner of the axis-aligned box, metres.
    pub aabb_max: [f32; 3],
    /// Centre of the oriented box, metres.
    pub obb_center: [f32; 3],
    /// Oriented box extent along its own axes: length (along yaw), width, height, metres.
    pub obb_size: [f32; 3],
    /// Heading of the oriented box's length axis about the ground normal (z), radians,
    /// counter-clockwise from x, in (-pi/2, pi/2].
    pub obb_yaw_rad: f32,
}

#[cfg(test)]
mod tests {
    #[test]
    fn a_box_is_72_bytes_without_padding() {
        assert_eq!(std::mem::size_of::<super::ClusterBox>(), 72);
    }
}
