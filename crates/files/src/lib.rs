//! Point cloud files: PCD, PLY, XYZ/CSV, LAS/LAZ and KITTI `.bin`, read and written through one API.
//!
//! A [`Format`], [`read_points`] / [`write_points`] (or [`read_file`] / [`write_file`]),
//! and the buffer-reusing [`Decoder`] / [`Encoder`] that nodes keep; [`pcd`] and [`ply`]
//! also offer their format-specific functions (frame metadata in PCD comments, the
//! mapper's compact PLY maps). Their own crate, apart from `lidarflow-cloud`'s point
//! types, so that the stages that never touch a file do not build the `las` crate.

mod fields;
mod files;
mod kitti;
mod las_io;
mod lzf;
pub mod pcd;
pub mod ply;
mod text;

pub use files::{
    count_points, read_file, read_points, write_file, write_points, Decoder, Encoder, FileError,
    Format, KittiError, TextError,
};
pub(crate) use lidarflow_cloud::{label, FrameHeader, Point};
