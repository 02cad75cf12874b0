//! Point, FrameHeader, boxes and poses: the data every lidarflow stage shares.
//!
//! Both types are `#[repr(C)]` plain old data and `ZeroCopySend`, so they live in
//! iceoryx2 shared memory as they are: a topic carries `[Point]` slices with a
//! [`FrameHeader`] as the user header, and no stage ever serializes either. Side topics
//! carry [`ClusterBox`]es (a clusterer's) and [`FramePose`]s (a mapper's) the same way.
//!
//! Point cloud files are `lidarflow-files`' job; with the `shm` feature (which
//! `lidarflow-bus` turns on) the types are iceoryx2 `ZeroCopySend`, and without it this
//! crate depends on nothing, so the algorithm crates build without iceoryx2.

mod boxes;
mod frame;
mod point;
mod pose;

pub use boxes::ClusterBox;
pub use frame::{frame_flags, FrameHeader, StageStamp, MAX_STAGES};
pub use point::{label, Point};
pub use pose::{pose_quality, FramePose};
