//! The simulated Ouster's configuration: lidar mode, channels, noise, identity, and
//! why a configuration is refused.

use crate::ouster_meta::firmware_sends_crc;
use crate::pose::Pose;
use crate::vlp16::{RangeNoise, DEFAULT_START_EPOCH_NS};

/// Bytes of the STANDARD packet header (§2.2).
pub const OUSTER_PACKET_HEADER_BYTES: usize = 32;
/// Bytes of the packet footer; its last 8 carry the CRC-64 from FW 3.0 (§2.2).
pub const OUSTER_PACKET_FOOTER_BYTES: usize = 32;
/// Bytes of a column header: timestamp, measurement id, status (§2.3).
pub const OUSTER_COLUMN_HEADER_BYTES: usize = 12;
/// Bytes per pixel of profile RNG19_RFL8_SIG16_NIR16 (§2.4).
pub const OUSTER_PIXEL_BYTES: usize = 12;
/// The largest range a 19-bit field carries, mm.
pub const OUSTER_MAX_RANGE_MM: u32 = (1 << 19) - 1;
/// The farthest surface whose range (plus the beam origin offset) still fits, metres.
pub const OUSTER_MAX_ENCODABLE_RANGE_M: f64 = 524.0;
/// Largest UDP payload over IPv4 (65 535 - 20 - 8 bytes): packets must fit one datagram.
pub const MAX_UDP_PAYLOAD_BYTES: usize = 65_507;
/// `packet_type` of a lidar packet (§2.2).
pub const OUSTER_LIDAR_PACKET_TYPE: u16 = 1;

/// Columns per rotation: 1024, the factory lidar mode 1024x10.
pub const DEFAULT_OUSTER_COLUMNS_PER_FRAME: u16 = 1024;
/// Rotations per second: 10, the factory lidar mode 1024x10.
pub const DEFAULT_OUSTER_FPS: u16 = 10;
/// Channels: 64, the OS1-64 this simulator is named after.
pub const DEFAULT_OUSTER_CHANNELS: u16 = 64;
/// Columns per packet: 16, what every OS sensor sends (§2.1).
pub const DEFAULT_OUSTER_COLUMNS_PER_PACKET: u16 = 16;
/// Range noise standard deviation, metres: 1 cm, the order of the OS1 data sheet's
/// range precision (±1-3 cm over 1-120 m).
pub const DEFAULT_OUSTER_RANGE_SIGMA_M: f64 = 0.01;
/// Probability that a return which should be there is missing: one in a hundred, as
/// the VLP-16 simulator, enough to exercise hole handling without thinning the cloud.
pub const DEFAULT_OUSTER_DROPOUT_PROBABILITY: f64 = 0.01;
/// Farthest return, metres: the OS1's specified 120 m (at 80 % reflectivity).
pub const DEFAULT_OUSTER_MAX_RANGE_M: f64 = 120.0;
/// Serial number: twelve digits like a real unit's (992210000957), below 2^40.
pub const DEFAULT_OUSTER_SERIAL_NUMBER: u64 = 992_300_000_064;
/// Initialization id: any u24; a fixed one keeps runs reproducible.
pub const DEFAULT_OUSTER_INIT_ID: u32 = 5_431_300;
/// Firmware build revision: v3.0.1, so packets carry the CRC-64 footer (FW >= 3.0) and
/// the decoder checks it.
pub const DEFAULT_OUSTER_FIRMWARE: &str = "v3.0.1";

/// How the simulated Ouster is set up.
#[derive(Debug, Clone, PartialEq)]
pub struct OusterConfig {
    /// Columns per rotation (W): 512, 1024 or 2048.
    pub columns_per_frame: u16,
    /// Rotations per second: 10 or 20 (2048 columns: 10 only, as on the sensor).
    pub frames_per_second: u16,
    /// Channels, i.e. rows (H): 16, 32, 64 or 128.
    pub channels: u16,
    /// Columns per packet; the sensors send 16.
    pub columns_per_packet: u16,
    /// Timestamp of column 0 of packet 0, ns since the Unix epoch (PTP time).
    pub start_epoch_ns: u64,
    /// Range noise.
    pub range_noise: RangeNoise,
    /// Probability in [0, 1] that a return within range is dropped (range 0).
    pub dropout_probability: f64,
    /// Surfaces beyond this distance give no return, metres (at most
    /// [`OUSTER_MAX_ENCODABLE_RANGE_M`]).
    pub max_range_m: f64,
    /// Seed of the noise and dropout draws.
    pub seed: u64,
    /// Serial number (`prod_sn`, in every packet header), below 2^40.
    pub serial_number: u64,
    /// Initialization id (in every packet header), below 2^24.
    pub init_id: u32,
    /// Firmware build revision (`build_rev`), `vMAJOR.MINOR.PATCH` optionally followed
    /// by `-` or `+` and letters, digits or `.-+_`; from 3.0 packets carry a CRC-64.
    pub firmware: String,
    /// Where the sensor sits on a robot: `None` (the default) makes the trajectory the
    /// sensor's own path; `Some(base_from_sensor)` makes it the path of the robot's base
    /// frame and puts the sensor at this pose in that frame (its origin in metres, its
    /// axes as Z-Y-X angles: the transform a graph node's `mount` gives, see
    /// [`crate::RigSensor`]), so the sensor pose is `base ∘ base_from_sensor`.
    pub base_from_sensor: Option<Pose>,
}

impl Default for OusterConfig {
    fn default() -> Self {
        Self {
            columns_per_frame: DEFAULT_OUSTER_COLUMNS_PER_FRAME,
            frames_per_second: DEFAULT_OUSTER_FPS,
            channels: DEFAULT_OUSTER_CHANNELS,
            columns_per_packet: DEFAULT_OUSTER_COLUMNS_PER_PACKET,
            start_epoch_ns: DEFAULT_START_EPOCH_NS,
            range_noise: RangeNoise::Gaussian {
                sigma_m: DEFAULT_OUSTER_RANGE_SIGMA_M,
            },
            dropout_probability: DEFAULT_OUSTER_DROPOUT_PROBABILITY,
            max_range_m: DEFAULT_OUSTER_MAX_RANGE_M,
            seed: 0,
            serial_number: DEFAULT_OUSTER_SERIAL_NUMBER,
            init_id: DEFAULT_OUSTER_INIT_ID,
            firmware: DEFAULT_OUSTER_FIRMWARE.to_string(),
            base_from_sensor: None,
        }
    }
}

impl OusterConfig {
    /// The lidar mode name, e.g. "1024x10".
    pub fn lidar_mode(&self) -> String {
        format!("{}x{}", self.columns_per_frame, self.frames_per_second)
    }

    /// Bytes of one lidar packet (§2.1: header + columns × (12 + 12 H) + footer).
    pub fn packet_bytes(&self) -> usize {
        OUSTER_PACKET_HEADER_BYTES
            + usize::from(self.columns_per_packet)
                * (OUSTER_COLUMN_HEADER_BYTES + usize::from(self.channels) * OUSTER_PIXEL_BYTES)
            + OUSTER_PACKET_FOOTER_BYTES
    }

    /// Checks that the sensor could be set up this way (see [`OusterConfigError`]).
    pub fn validate(&self) -> Result<(), OusterConfigError> {
        let (w, fps, h, cpp) = (
            self.columns_per_frame,
            self.frames_per_second,
            self.channels,
            self.columns_per_packet,
        );
        if !matches!((w, fps), (512 | 1024, 10 | 20) | (2048, 10)) {
            return Err(OusterConfigError::LidarMode { columns: w, fps });
        }
        if !matches!(h, 16 | 32 | 64 | 128) {
            return Err(OusterConfigError::Channels(h));
        }
        if cpp == 0 || !w.is_multiple_of(cpp) {
            return Err(OusterConfigError::ColumnsPerPacket {
                columns_per_packet: cpp,
                columns_per_frame: w,
            });
        }
        let packet_bytes = self.packet_bytes();
        if packet_bytes > MAX_UDP_PAYLOAD_BYTES {
            return Err(OusterConfigError::PacketTooLarge(packet_bytes));
        }
        if !(0.0..=1.0).contains(&self.dropout_probability) {
            return Err(OusterConfigError::DropoutProbability(
                self.dropout_probability,
            ));
        }
        let width = match self.range_noise {
            RangeNoise::None => 0.0,
            RangeNoise::Uniform { half_width_m } => half_width_m,
            RangeNoise::Gaussian { sigma_m } => sigma_m,
        };
        if !width.is_finite() || width < 0.0 {
            return Err(OusterConfigError::RangeNoise(width));
        }
        if !(self.max_range_m > 0.0 && self.max_range_m <= OUSTER_MAX_ENCODABLE_RANGE_M) {
            return Err(OusterConfigError::MaxRange(self.max_range_m));
        }
        if self.serial_number >= 1 << 40 {
            return Err(OusterConfigError::SerialNumber(self.serial_number));
        }
        if self.init_id >= 1 << 24 {
            return Err(OusterConfigError::InitId(self.init_id));
        }
        if firmware_sends_crc(&self.firmware).is_none() {
            return Err(OusterConfigError::Firmware(self.firmware.clone()));
        }
        if self.base_from_sensor.is_some_and(|m| !m.is_finite()) {
            return Err(OusterConfigError::BaseFromSensor);
        }
        Ok(())
    }
}

/// Why an [`OusterConfig`] was refused.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum OusterConfigError {
    /// Not a lidar mode of the OS sensors (512x10, 512x20, 1024x10, 1024x20, 2048x10).
    #[error("lidar mode {columns}x{fps} is not one of 512x10, 512x20, 1024x10, 1024x20, 2048x10")]
    LidarMode {
        /// Columns per frame asked for.
        columns: u16,
        /// Frames per second asked for.
        fps: u16,
    },
    /// The channel count is not 16, 32, 64 or 128.
    #[error("{0} channels: OS sensors have 16, 32, 64 or 128")]
    Channels(u16),
    /// Columns per packet is 0 or does not divide the columns per frame.
    #[error("{columns_per_packet} columns per packet do not divide {columns_per_frame} columns")]
    ColumnsPerPacket {
        /// Columns per packet asked for.
        columns_per_packet: u16,
        /// Columns per frame.
        columns_per_frame: u16,
    },
    /// The packet would not fit one UDP datagram.
    #[error("packets of {0} bytes exceed the {MAX_UDP_PAYLOAD_BYTES}-byte UDP payload")]
    PacketTooLarge(usize),
    /// The dropout probability is not in [0, 1].
    #[error("dropout probability {0} is not in [0, 1]")]
    DropoutProbability(f64),
    /// The noise width is negative or not finite.
    #[error("range noise {0} m is negative or not finite")]
    RangeNoise(f64),
    /// The maximum range is not in (0, [`OUSTER_MAX_ENCODABLE_RANGE_M`]].
    #[error("maximum range {0} m is not in (0, {OUSTER_MAX_ENCODABLE_RANGE_M}] m")]
    MaxRange(f64),
    /// The serial number does not fit the header's 40 bits.
    #[error("serial number {0} does not fit 40 bits")]
    SerialNumber(u64),
    /// The init id does not fit the header's 24 bits.
    #[error("init id {0} does not fit 24 bits")]
    InitId(u32),
    /// The firmware revision is not `vMAJOR.MINOR.PATCH[-+suffix]`.
    #[error("firmware {0:?} is not vMAJOR.MINOR.PATCH with an optional -/+ suffix")]
    Firmware(String),
    /// A coordinate or angle of [`OusterConfig::base_from_sensor`] is not finite.
    #[error("the sensor's mount is not finite")]
    BaseFromSensor,
}

/// Why [`crate::OusterSimulator::next_packet`] could not write a packet: a buffer of the
/// wrong size (nothing was written).
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
pub enum PacketBufferError {
    /// The packet buffer is not [`crate::OusterSimulator::packet_bytes`] long.
    #[error("packet buffer is {found} bytes; packets are {expected} bytes")]
    Packet {
        /// Bytes a packet has.
        expected: usize,
        /// Bytes the buffer has.
        found: usize,
    },
    /// The truth buffer is not [`crate::OusterSimulator::pixels_per_packet`] long.
    #[error("truth buffer holds {found} entries; a packet has {expected} pixels")]
    Truth {
        /// Pixels a packet has.
        expected: usize,
        /// Entries the buffer has.
        found: usize,
    },
}
