//! Point, FrameHeader, boxes, poses, IMU samples, sensor mounts and the drivers' point sink: the data every lidarflow stage shares.
//!
//! [`sort`] holds the one stable radix sort the ground and cluster stages order their
//! points with (by height, and by the cluster grid's cell), so it lives beside them;
//! [`angle`] the octant reduction of the fast `atan2` both bin bearings with; [`simd`]
//! runs a hot loop compiled for the CPU's widest instruction set, detected at run time.
//!
//! Both types are `#[repr(C)]` plain old data and `ZeroCopySend`, so they live in
//! iceoryx2 shared memory as they are: a topic carries `[Point]` slices with a
//! [`FrameHeader`] as the user header, and no stage ever serializes either. Side topics
//! carry [`ClusterBox`]es (a clusterer's), [`FramePose`]s (a mapper's) and [`ImuSample`]s (a
//! sensor's IMU) the same way.
//!
//! Every sensor driver writes its points through a [`PointSink`] and says what it did
//! with each packet by a [`PacketOutcome`], so a sink is written once for all drivers.
//!
//! Point cloud files are `lidarflow-files`' job; with the `shm` feature (which
//! `lidarflow-bus` turns on) the types are iceoryx2 `ZeroCopySend`, and without it this
//! crate depends only on `pulp` (for [`simd`]), so the algorithm crates build without
//! iceoryx2.

pub mod angle;
mod boxes;
mod frame;
mod imu;
mod mount;
mod point;
mod pose;
pub mod simd;
mod sink;
pub mod sort;

pub use boxes::ClusterBox;
pub use frame::{frame_flags, FrameHeader, StageStamp, MAX_STAGES};
pub use imu::{ImuSample, STANDARD_GRAVITY_MPS2};
pub use mount::Mount;
pub use point::{label, Point};
pub use pose::{pose_quality, FramePose};
pub use sink::{PacketOutcome, PointSink};
