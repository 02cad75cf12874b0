//! Velodyne VLP-16 / Puck Hi-Res / VLP-32C / HDL-32E packets -> points, and frame assembly.
//!
//! Pure: a UDP payload (`&[u8]`) and the packet's capture or host time go in, [`Point`]s
//! come out through a caller-provided [`FrameSink`] (a [`PointSink`], the point-writing
//! trait shared by every driver, plus `finish` at each frame's end); no sockets, files or
//! clocks, and no allocation per packet. A sink that offers room (`spare` / `commit`, as
//! a loaned iceoryx2 sample does) gets single-return columns computed a column at a time
//! and written in place (about a quarter faster); any other sink, dual returns and an
//! azimuth window get a `push` per point; the points are the same bits either way
//! (`tests/paths.rs`). [`PacketOutcome`] is the shared
//! `lidarflow_cloud::PacketOutcome` with this driver's [`PacketError`]. The byte
//! layout, formulas and pitfalls this follows are `shared/spec/lidar_formats.md` §1;
//! each formula in the code cites its source.
//!
//! ```
//! use lidarflow_velodyne::{Decoder, DecoderConfig, FrameInfo, FrameSink, Model, Point, PointSink};
//!
//! struct Collect(Vec<Point>, Vec<FrameInfo>);
//! impl PointSink for Collect {
//!     fn push(&mut self, p: Point) -> bool { self.0.push(p); true }
//! }
//! impl FrameSink for Collect {
//!     fn finish(&mut self, f: &FrameInfo) { self.1.push(*f) }
//! }
//!
//! let mut decoder = Decoder::new(DecoderConfig::new(Model::Vlp16))?;
//! let mut sink = Collect(Vec::new(), Vec::new());
//! let outcome = decoder.push_packet(&[0u8; 100], 0, &mut sink);
//! assert_eq!(decoder.counters().rejected.wrong_length, 1);
//! # let _ = outcome;
//! decoder.flush(&mut sink);
//! # Ok::<(), lidarflow_velodyne::ConfigError>(())
//! ```
//!
//! Conventions:
//! - Axes: the sensor frame of `lidarflow_cloud::Point`, x forward, y left, z up
//!   (ros-drivers / velodyne_decoder). Velodyne's own frame (manual, VeloView) is
//!   `X = −y` (right), `Y = x` (forward).
//! - `Point::ring`: rank of the laser by elevation, 0 = lowest beam (ros-drivers "ring").
//! - `Point::return_index`: [`RETURN_INDEX_STRONGEST`] (0) for strongest-mode returns,
//!   for a dual pair whose two returns are equal (emitted once), and for the odd
//!   ("strongest") block of a differing dual pair; [`RETURN_INDEX_LAST`] (1) for
//!   last-mode returns and the even ("last") block of a differing dual pair.
//! - `Point::time_offset_ns`: from the frame's first point, whose absolute time is
//!   [`FrameInfo::first_point_ns`].

pub mod azimuth;
pub mod calibration;
mod decoder;
mod direction;
pub mod model;
mod packet;
pub mod time;

pub use calibration::{Calibration, CalibrationError, LaserCalibration};
pub use decoder::{
    AzimuthInterpolation, ConfigError, Counters, Decoder, DecoderConfig, FrameEnd, FrameInfo,
    FrameSink, PacketOutcome, RejectCounts, Warning, DEFAULT_CUT_AZIMUTH_DEG,
    DEFAULT_MAX_FRAME_SPAN_NS, DEFAULT_MAX_RANGE_M, DEFAULT_MIN_RANGE_M, LOST_PACKET_MAX_GAP_NS,
    RETURN_INDEX_LAST, RETURN_INDEX_STRONGEST,
};
pub use lidarflow_cloud::{Mount, Point, PointSink};
pub use model::{Model, ModelSpec, UnknownModel, ALL_MODELS};
pub use packet::{
    parse_position_packet, DataPacket, PacketError, PositionPacket, PpsStatus, ReturnMode,
    DATA_PACKET_LEN, POSITION_PACKET_LEN,
};
pub use time::resolve_top_of_hour;
