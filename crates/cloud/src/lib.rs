//! Point, FrameHeader and point cloud files: the data every lidarflow stage shares.
//!
//! Both types are `#[repr(C)]` plain old data and `ZeroCopySend`, so they live in
//! iceoryx2 shared memory as they are: a topic carries `[Point]` slices with a
//! [`FrameHeader`] as the user header, and no stage ever serializes either. Side topics
//! carry [`ClusterBox`]es (a clusterer's) and [`FramePose`]s (a mapper's) the same way.
//! [`pcd`] and [`ply`] read and write point cloud files.

mod boxes;
mod frame;
pub mod pcd;
pub mod ply;
mod point;
mod pose;

pub use boxes::ClusterBox;
pub use frame::{frame_flags, FrameHeader, StageStamp, MAX_STAGES};
pub use point::{label, Point};
pub use pose::{pose_quality, FramePose};
