//! Ouster OS0/OS1/OS2 sensor metadata, lidar packets -> points and frames, IMU packets -> samples (pure).
//!
//! - [`SensorInfo::from_json`] reads the sensor metadata JSON, current (FW ≥ 2.x) or legacy
//!   layout, with errors naming the missing or malformed field.
//! - [`Decoder`] takes lidar packets (profiles LEGACY, RNG19_RFL8_SIG16_NIR16 and its DUAL
//!   variant, RNG15_RFL8_NIR8 and RNG15_RFL8_NIR8_DUAL, FUSA_RNG15_RFL8_NIR8_DUAL; STANDARD
//!   or FUSA header; any channel count and lidar mode; `column_window`), checks the CRC-64
//!   where FW ≥ 3.0 sends one, assembles frames by frame id (reordering, init id changes
//!   and the 16-bit wrap tolerated; missing packets and columns counted; partial frames
//!   flagged) and writes [`Point`]s through a [`FrameSink`] (a [`PointSink`], the
//!   point-writing trait shared by every driver, plus `fields` and `finish` at each
//!   frame's end; in place into the sink's storage when it offers [`PointSink::spare`]
//!   room, e.g. a loaned iceoryx2 sample). [`PacketOutcome`] is the shared
//!   `lidarflow_cloud::PacketOutcome` with this driver's [`PacketError`] and
//!   [`DropReason`].
//!   Legacy 48-byte IMU packets are counted and skipped ([`decode_imu`] decodes them).
//!   Metadata that does not fit the packets (size, serial number, lidar mode) is counted
//!   per packet and explained once by a [`Warning`] ([`Decoder::take_warning`]).
//! - XYZ comes from a table built once from the metadata ([`XyzLut`]: beam angles, beam
//!   origin offset, lidar-to-sensor transform), ouster-sdk's `make_xyz_lut` +
//!   `cartesianT` (spec §2.7), so points agree with ouster-sdk's XYZ.
//! - [`FrameFields`] exposes each frame's staggered images (RANGE, REFLECTIVITY, SIGNAL,
//!   NEAR_IR, FLAGS and the second-return fields) and column headers (TIMESTAMP,
//!   MEASUREMENT_ID, STATUS) as ouster-sdk's `LidarFrame` holds them.
//!
//! Point mapping: x, y, z in metres in ouster-sdk's sensor frame (x forward, away from
//! the connector; y left; z up: the lidar frame turned by `lidar_to_sensor_transform`);
//! `intensity` = reflectivity; `ring` = `H − 1 − row` (0 = the lowest beam, since rows run
//! top to bottom); `return_index` 0 first, 1 second return; `time_offset_ns` = column
//! timestamp − the frame's earliest valid column timestamp. Returns with range 0 are not
//! points (counted). Signal and near-IR are in [`FrameFields`] only.
//!
//! # IMU packets
//!
//! [`decode_imu`] turns one legacy IMU packet (UDP port 7503, `udp_profile_imu` LEGACY,
//! 48 bytes, spec §2.8) into a [`lidarflow_cloud::ImuSample`], without allocating:
//!
//! - `stamp_ns` = the accelerometer read time, `gyro_stamp_ns` = the gyroscope read time,
//!   ns on the sensor clock of the lidar column timestamps (`timestamp_mode`: since boot,
//!   or PTP/Unix time). The packet's `sys_ts` is in [`ImuPacket`] only.
//! - `accel_mps2`: the packet's g × 9.80665 ([`STANDARD_GRAVITY_MPS2`]), the specific
//!   force (at rest, z up: about `[0, 0, +9.81]`).
//! - `gyro_radps`: the packet's deg/s in rad/s, right-handed.
//! - Axes: the IMU frame's, which on every Ouster metadata seen (and ouster-sdk's
//!   default) is the sensor frame turned by an identity rotation (x forward, y left,
//!   z up); [`imu_in_sensor_frame`] applies the rotation of
//!   [`SensorInfo::imu_to_sensor_transform`] when a sensor's is not the identity (the
//!   ~15 mm translation, a lever arm, is not applied).
//! - A payload that is not 48 bytes, or holds a NaN or infinite value, is an
//!   [`ImuError`] (a small `Copy` enum), never a panic.
//!
//! The ACCEL32_GYRO32_NMEA profile (FW 3.2+) is not decoded. IMU packets arrive at about
//! 100 Hz (10 per 64 lidar packets at 1024x10); on the real OS2-128 capture the
//! accelerometer stamps are 10 ms apart.
//!
//! ```
//! use lidarflow_ouster::{Decoder, DecoderConfig, FrameInfo, FrameSink, Point, PointSink, SensorInfo};
//!
//! struct Collect(Vec<Point>, usize);
//! impl PointSink for Collect {
//!     fn push(&mut self, p: Point) -> bool { self.0.push(p); true }
//! }
//! impl FrameSink for Collect {
//!     fn finish(&mut self, _frame: &FrameInfo) { self.1 += 1; }
//! }
//!
//! let json = r#"{"beam_altitude_angles": [2.0, 0.0, -2.0, -4.0, 2.0, 0.0, -2.0, -4.0,
//!                                         2.0, 0.0, -2.0, -4.0, 2.0, 0.0, -2.0, -4.0],
//!                "beam_azimuth_angles": [0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0,
//!                                        0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0],
//!                "lidar_mode": "512x10", "prod_line": "OS-1-16-A1"}"#;
//! let info = SensorInfo::from_json(json)?;
//! let mut decoder = Decoder::new(&info, DecoderConfig::default())?;
//! let mut sink = Collect(Vec::new(), 0);
//! let packet = vec![0u8; decoder.packet_format().packet_bytes]; // all columns invalid
//! decoder.push_packet(&packet, 0, &mut sink);
//! decoder.flush(&mut sink);
//! assert_eq!((sink.0.len(), sink.1), (0, 1));
//! assert_eq!(decoder.counters().partial_frames, 1);
//! # Ok::<(), Box<dyn std::error::Error>>(())
//! ```

mod crc;
mod decoder;
mod format;
mod frame;
mod imu;
mod lut;
mod metadata;

pub use crc::crc64_xz;
pub use decoder::{
    ConfigError, Counters, CrcCheck, Decoder, DecoderConfig, DropReason, FrameEnd, FrameInfo,
    FrameSink, PacketOutcome, RejectCounts, Warning, DEFAULT_REORDER_WINDOW_PACKETS,
    FIRST_CRC_FIRMWARE, LATE_FRAMES_BEFORE_RESET, MAX_SIZE_CANDIDATES, STREAM_RESTART_BACK_FRAMES,
    STREAM_RESTART_BACK_NS,
};
pub use format::{
    Column, HeaderType, ImuProfile, LidarPacket, PacketError, PacketFormat, Pixel, Profile,
    IMU_PACKET_BYTES, LIDAR_PACKET_TYPE,
};
pub use frame::{Field, FrameFields};
pub use imu::{decode_imu, imu_in_sensor_frame, ImuError, ImuPacket};
pub use lidarflow_cloud::{ImuSample, Point, PointSink, STANDARD_GRAVITY_MPS2};
pub use lut::{LutEntry, XyzLut};
pub use metadata::{
    default_beam_origin_mm, identity, FirmwareVersion, LidarMode, MetadataError, MetadataLayout,
    SensorInfo, DEFAULT_COLUMNS_PER_PACKET, DEFAULT_GEN1_BEAM_ORIGIN_MM, DEFAULT_IMU_TO_SENSOR,
    DEFAULT_LIDAR_TO_SENSOR, DEFAULT_OS0_BEAM_ORIGIN_MM, DEFAULT_OS1_BEAM_ORIGIN_MM,
    DEFAULT_OS2_BEAM_ORIGIN_MM, MAX_COLUMNS_PER_FRAME, MAX_COLUMNS_PER_PACKET,
    MAX_PIXELS_PER_COLUMN,
};
