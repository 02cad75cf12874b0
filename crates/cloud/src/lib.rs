//! Point, FrameHeader and point cloud files: the data every lidarflow stage shares.
//!
//! Both types are `#[repr(C)]` plain old data and `ZeroCopySend`, so they live in
//! iceoryx2 shared memory as they are: a topic carries `[Point]` slices with a
//! [`FrameHeader`] as the user header, and no stage ever serializes either. Side topics
//! carry [`ClusterBox`]es (a clusterer's) and [`FramePose`]s (a mapper's) the same way.
//!
//! Point cloud files (PCD, PLY, XYZ/CSV, LAS/LAZ, KITTI `.bin`) are read and written
//! through one API: a [`Format`], [`read_points`] / [`write_points`] (or [`read_file`] /
//! [`write_file`]), and the buffer-reusing [`Decoder`] / [`Encoder`] that nodes keep;
//! [`pcd`] and [`ply`] also offer their format-specific functions (frame metadata in
//! PCD comments, the mapper's compact PLY maps).

mod boxes;
mod fields;
mod files;
mod frame;
mod kitti;
mod las_io;
mod lzf;
pub mod pcd;
pub mod ply;
mod point;
mod pose;
mod text;

pub use boxes::ClusterBox;
pub use files::{
    count_points, read_file, read_points, write_file, write_points, Decoder, Encoder, FileError,
    Format, KittiError, TextError,
};
pub use frame::{frame_flags, FrameHeader, StageStamp, MAX_STAGES};
pub use point::{label, Point};
pub use pose::{pose_quality, FramePose};
