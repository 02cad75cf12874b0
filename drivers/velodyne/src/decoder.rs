//! The packet decoder and frame assembler.

use std::fmt;

use lidarflow_cloud::{Mount, Point, PointSink};

use crate::azimuth::{
    crosses_cut, estimate_rotation_rate, forward_cdeg, relative_to_cut, wrap_cdeg, AzimuthWindow,
    FULL_TURN_CDEG,
};
use crate::calibration::{Calibration, LaserCalibration};
use crate::direction::UnitVector;
use crate::model::{Model, ModelSpec, BLOCKS_PER_PACKET, CHANNELS_PER_BLOCK};
use crate::packet::{DataPacket, PacketError, ReturnMode, POSITION_PACKET_LEN};
use crate::time::resolve_top_of_hour;

/// Default cut angle, degrees: the azimuth wrap at 0°, where VeloView and velodyne_decoder
/// split revolutions, so frames match theirs (spec §1.9, §3.1).
pub const DEFAULT_CUT_AZIMUTH_DEG: f32 = 0.0;
/// Default minimum range, metres: keep every measured return. Cropping the robot's own
/// body is the filter stage's job, and the golden checks compare with decoders that keep
/// everything non-zero.
pub const DEFAULT_MIN_RANGE_M: f32 = 0.0;
/// Default maximum range, metres: no limit (the largest raw distance is 65535 × 4 mm =
/// 262 m, so nothing is cut).
pub const DEFAULT_MAX_RANGE_M: f32 = f32::INFINITY;
/// Default longest frame, ns: 0.3 s, the forced cut of velodyne_decoder's ScanBatcher
/// (spec §1.9). The slowest rotation (300 rpm) takes 0.2 s per revolution, so only a
/// stream gap or stall reaches it; it also keeps `time_offset_ns` far from u32 overflow.
pub const DEFAULT_MAX_FRAME_SPAN_NS: u64 = 300_000_000;

/// Longest silence between two data packets still counted as lost packets, ns: 1 s.
/// Loss on a busy link drops a few packets; a longer silence is the sensor or the capture
/// stopping, which shows as a [`FrameEnd::TimeGap`] instead of thousands of "lost" packets.
pub const LOST_PACKET_MAX_GAP_NS: u64 = 1_000_000_000;

/// How each firing's azimuth is found from the block azimuths.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum AzimuthInterpolation {
    /// Every firing gets `Az[block] + rate · (t_firing − t_block)`, with the packet-average
    /// rotation rate robust to field-of-view jumps (velodyne_decoder, spec §1.4). The
    /// accurate choice.
    #[default]
    PerFiring,
    /// VeloView 2014 (the `.test` ground truth, spec §3.1): every return takes its block
    /// azimuth, except the second VLP-16 / Puck firing sequence, which takes
    /// `Az + trunc((Az − Az_previous_block) / 2)`. Use only to reproduce that output.
    VeloView2014,
}

/// Decoder configuration. Build with [`DecoderConfig::new`] and adjust fields.
#[derive(Debug, Clone, PartialEq)]
pub struct DecoderConfig {
    /// Sensor model; always from configuration (the product byte is only a cross-check).
    pub model: Model,
    /// Return mode; `None` takes it from each packet's factory byte (packets with an
    /// unknown byte are then rejected). A configured mode overrides the byte (for firmware
    /// without factory bytes); a known byte that disagrees raises a [`Warning`] once.
    pub return_mode: Option<ReturnMode>,
    /// Azimuth where a frame ends and the next begins, degrees (taken modulo 360).
    pub cut_azimuth_deg: f32,
    /// Keep only points whose azimuth lies in `[min, max]` degrees, clockwise from `min`
    /// (may contain 0°, e.g. `(270, 90)`); `None` keeps all.
    pub fov_deg: Option<(f32, f32)>,
    /// Points closer than this are dropped (counted), metres.
    pub min_range_m: f32,
    /// Points farther than this are dropped (counted), metres.
    pub max_range_m: f32,
    /// A frame spanning more than this (a gap in the stream, a stalled sensor) is closed
    /// and flagged partial, ns. At most `u32::MAX` (points carry a u32 offset).
    pub max_frame_span_ns: u64,
    /// How firing azimuths are interpolated.
    pub azimuth_interpolation: AzimuthInterpolation,
    /// Calibration overriding the model's built-in tables (its lasers 0..model lasers are
    /// used; its distance unit, if given, replaces the model's).
    pub calibration: Option<Calibration>,
    /// Where the sensor sits on the robot: points leave the decoder in the robot's frame
    /// (`lidarflow_cloud::Mount`); `None` keeps them in the sensor's.
    pub mount: Option<Mount>,
}

impl DecoderConfig {
    /// Defaults for `model`: return mode from the packet, cut at 0°, no window, no range
    /// limits, built-in tables, per-firing azimuths.
    pub fn new(model: Model) -> Self {
        Self {
            model,
            return_mode: None,
            cut_azimuth_deg: DEFAULT_CUT_AZIMUTH_DEG,
            fov_deg: None,
            min_range_m: DEFAULT_MIN_RANGE_M,
            max_range_m: DEFAULT_MAX_RANGE_M,
            max_frame_span_ns: DEFAULT_MAX_FRAME_SPAN_NS,
            azimuth_interpolation: AzimuthInterpolation::PerFiring,
            calibration: None,
            mount: None,
        }
    }
}

/// Why a [`DecoderConfig`] was refused.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ConfigError {
    /// The cut angle is NaN or infinite.
    #[error("cut_azimuth_deg {value} is not a finite angle")]
    CutAzimuth {
        /// Value given.
        value: f32,
    },
    /// The field of view has a non-finite bound or is empty (min == max).
    #[error("fov_deg ({min_deg}, {max_deg}) is not a window: bounds must be finite and differ (use (0, 360) for all)")]
    FieldOfView {
        /// Lower bound given, degrees.
        min_deg: f32,
        /// Upper bound given, degrees.
        max_deg: f32,
    },
    /// The range limits are NaN, negative or inverted.
    #[error("range limits {min_m}..{max_m} m are invalid: need 0 <= min_range_m <= max_range_m")]
    RangeLimits {
        /// Minimum given, metres.
        min_m: f32,
        /// Maximum given, metres.
        max_m: f32,
    },
    /// `max_frame_span_ns` is 0 or does not fit a point's u32 time offset.
    #[error("max_frame_span_ns {value} must be in 1..={}", u32::MAX)]
    MaxFrameSpan {
        /// Value given, ns.
        value: u64,
    },
    /// The calibration has fewer lasers than the model.
    #[error("calibration has {found} lasers but the {model} has {needed}")]
    CalibrationLaserCount {
        /// Configured model.
        model: Model,
        /// Lasers the model has.
        needed: usize,
        /// Lasers in the calibration.
        found: usize,
    },
    /// A calibration value is out of range (see [`LaserCalibration::invalid_field`]).
    #[error("calibration of laser {laser}: {field} is out of range")]
    CalibrationValue {
        /// Laser id.
        laser: usize,
        /// Field name of [`LaserCalibration`].
        field: &'static str,
    },
    /// The calibration's distance unit is not in (0, 1] metres.
    #[error("calibration distance unit {value} m is not in (0, 1] m")]
    CalibrationDistanceUnit {
        /// Value given, metres.
        value: f64,
    },
}

/// Where the decoder writes points: a [`PointSink`] that also hears when a frame ends.
/// It never blocks: a full sink refuses points.
///
/// Protocol: the points of the current frame, in firing order, either
/// [`push`](PointSink::push)ed one at a time or, when the sink offers
/// [`spare`](PointSink::spare) room of at least a column (32 points), written there a
/// column at a time and [`commit`](PointSink::commit)ted (single returns without an
/// azimuth window); `finish` ends the frame (with its summary) and the next point
/// belongs to the next frame.
pub trait FrameSink: PointSink {
    /// The current frame is complete; `frame` describes it.
    fn finish(&mut self, frame: &FrameInfo);
}

/// What closed a frame.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum FrameEnd {
    /// The azimuth crossed the cut angle: a complete revolution if it also began there.
    Cut,
    /// [`Decoder::flush`]: end of input.
    EndOfInput,
    /// The stream jumped in time (a gap longer than `max_frame_span_ns`, or backwards).
    TimeGap,
}

/// Summary of a finished frame.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct FrameInfo {
    /// Frame sequence number from 0, counting emitted frames.
    pub index: u64,
    /// Time of the frame's first point, ns since the epoch; points' `time_offset_ns` count
    /// from here.
    pub first_point_ns: u64,
    /// Time of the frame's last accepted point, ns since the epoch.
    pub last_point_ns: u64,
    /// Points the sink accepted.
    pub points: usize,
    /// Points the sink refused (frame full).
    pub overflow_points: usize,
    /// Data packets that contributed at least one firing column.
    pub packets: u32,
    /// Not one whole revolution: it started mid-revolution or did not end at the cut.
    pub partial: bool,
    /// The frame did not begin at the cut (first frame of a stream, or after a gap).
    pub started_mid_revolution: bool,
    /// What closed it.
    pub end: FrameEnd,
}

/// Rejected packets by reason (see [`PacketError`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct RejectCounts {
    /// Payload neither 1206 nor 512 bytes.
    pub wrong_length: u64,
    /// A block flag other than `FF EE`.
    pub bad_block_flag: u64,
    /// A block azimuth above 36000.
    pub azimuth_out_of_range: u64,
    /// Unknown return-mode byte and none configured.
    pub unknown_return_mode: u64,
    /// Timestamp not below one hour.
    pub timestamp_out_of_range: u64,
}

impl RejectCounts {
    /// All rejected packets.
    pub fn total(&self) -> u64 {
        self.wrong_length
            + self.bad_block_flag
            + self.azimuth_out_of_range
            + self.unknown_return_mode
            + self.timestamp_out_of_range
    }

    fn count(&mut self, error: PacketError) {
        let slot = match error {
            PacketError::WrongLength { .. } => &mut self.wrong_length,
            PacketError::BadBlockFlag { .. } => &mut self.bad_block_flag,
            PacketError::AzimuthOutOfRange { .. } => &mut self.azimuth_out_of_range,
            PacketError::UnknownReturnMode { .. } => &mut self.unknown_return_mode,
            PacketError::TimestampOutOfRange { .. } => &mut self.timestamp_out_of_range,
        };
        *slot += 1;
    }
}

/// Running totals since the decoder was made.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct Counters {
    /// Data packets decoded.
    pub data_packets: u64,
    /// Position (512-byte) packets seen and skipped.
    pub position_packets: u64,
    /// Data packets missing in the stream: from each gap between consecutive packet
    /// timestamps, the whole packet periods beyond the first (gaps up to
    /// [`LOST_PACKET_MAX_GAP_NS`]; reordered packets count nothing).
    pub lost_packets: u64,
    /// Packets rejected, by reason.
    pub rejected: RejectCounts,
    /// Points the sink accepted.
    pub points: u64,
    /// Points the sink refused (frame full).
    pub overflow_points: u64,
    /// Points dropped by the field-of-view window.
    pub out_of_fov_points: u64,
    /// Returns with distance 0 (no return); a dual pair with both empty counts once.
    pub zero_range_points: u64,
    /// Points outside `min_range_m..=max_range_m`.
    pub out_of_range_points: u64,
    /// Dual-return firings whose two returns were equal, emitted once.
    pub dual_duplicates: u64,
    /// Frames emitted.
    pub frames: u64,
    /// Emitted frames flagged partial.
    pub partial_frames: u64,
    /// Frames that closed without any point, not emitted.
    pub empty_frames: u64,
    /// Column gaps excluded from the rotation rate as azimuth jumps.
    pub azimuth_jumps: u64,
    /// Packets whose product byte disagreed with the configured model.
    pub product_id_mismatches: u64,
    /// Packets whose return-mode byte disagreed with the configured mode.
    pub return_mode_mismatches: u64,
}

/// Something the caller should log once: the decoder goes on.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Warning {
    /// The packet's product byte is not the configured model's. Decoding follows the
    /// configuration. Early VLP-16 firmware reports `0x21` (the HDL-32E id).
    ProductIdMismatch {
        /// Configured model.
        configured: Model,
        /// Product byte the configured model sends.
        expected_id: u8,
        /// Product byte in the packet.
        packet_id: u8,
    },
    /// The packet's return-mode byte is not the configured mode. Decoding follows the
    /// configuration.
    ReturnModeMismatch {
        /// Configured mode.
        configured: ReturnMode,
        /// Mode the packet states.
        packet: ReturnMode,
    },
}

impl fmt::Display for Warning {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Warning::ProductIdMismatch { configured, expected_id, packet_id } => write!(
                f,
                "packets report product id 0x{packet_id:02X} but the configured model is {configured} (0x{expected_id:02X}); \
                 decoding as {configured} (early VLP-16 firmware reports 0x21, the HDL-32E id)"
            ),
            Warning::ReturnModeMismatch { configured, packet } => write!(
                f,
                "packets report return mode {packet:?} but {configured:?} is configured; decoding as {configured:?}"
            ),
        }
    }
}

/// What [`Decoder::push_packet`] did with a payload: `Points` for a data packet,
/// `Auxiliary` for a 512-byte position packet (counted and skipped, see
/// [`crate::parse_position_packet`]), `Rejected` for an invalid one; never `Dropped`.
pub type PacketOutcome = lidarflow_cloud::PacketOutcome<PacketError>;

/// [`LaserLut`]'s fields per channel slot, one array each (for [`Decoder::emit_column`]).
#[derive(Debug, Clone)]
struct ChannelLut {
    sin_elevation: [f64; CHANNELS_PER_BLOCK],
    cos_elevation: [f64; CHANNELS_PER_BLOCK],
    vertical_offset_m: [f64; CHANNELS_PER_BLOCK],
    horizontal_offset_m: [f64; CHANNELS_PER_BLOCK],
    distance_correction_m: [f64; CHANNELS_PER_BLOCK],
    ring: [u8; CHANNELS_PER_BLOCK],
    /// The channel fires in the block's second sequence (VLP-16, Puck Hi-Res):
    /// `channel_sequence` as one byte per channel, which the vectorised select reads
    /// (reading the usize array instead measured 3-5 % slower).
    second_sequence: [bool; CHANNELS_PER_BLOCK],
}

/// Per-laser values precomputed from the calibration.
#[derive(Debug, Clone, Copy)]
struct LaserLut {
    sin_elevation: f64,
    cos_elevation: f64,
    azimuth_offset_cdeg: f64,
    /// Unit vector of `azimuth_offset_cdeg`: turns a firing's direction into the point's.
    azimuth_offset: UnitVector,
    vertical_offset_m: f64,
    horizontal_offset_m: f64,
    distance_correction_m: f64,
    ring: u8,
}

impl Default for LaserLut {
    fn default() -> Self {
        Self {
            sin_elevation: 0.0,
            cos_elevation: 0.0,
            azimuth_offset_cdeg: 0.0,
            azimuth_offset: UnitVector::IDENTITY,
            vertical_offset_m: 0.0,
            horizontal_offset_m: 0.0,
            distance_correction_m: 0.0,
            ring: 0,
        }
    }
}

#[derive(Debug, Clone, Copy, Default)]
struct FrameState {
    open: bool,
    started_at_cut: bool,
    /// Time of the frame's first firing column, ns.
    start_ns: u64,
    first_point_ns: u64,
    last_point_ns: u64,
    offered: usize,
    points: usize,
    overflow: usize,
    packets: u32,
    last_packet_seq: u64,
}

/// Decodes data packets of one sensor into points and assembles frames.
///
/// Pure: bytes and a reference time in, points out through a [`FrameSink`]. After
/// construction it allocates nothing.
#[derive(Debug, Clone)]
pub struct Decoder {
    spec: &'static ModelSpec,
    mount: Option<Mount>,
    return_mode: Option<ReturnMode>,
    interpolation: AzimuthInterpolation,
    distance_unit_m: f64,
    min_range_m: f64,
    max_range_m: f64,
    max_frame_span_ns: u64,
    cut_cdeg: u16,
    window: Option<AzimuthWindow>,
    lasers: [LaserLut; CHANNELS_PER_BLOCK],
    /// The laser of each channel slot (`lasers[channel_laser[c]]`), one array per field,
    /// for the column-at-a-time path ([`Decoder::emit_column`]).
    by_channel: ChannelLut,
    /// Laser id (index into `lasers`) of each channel slot, from the model's layout.
    channel_laser: [usize; CHANNELS_PER_BLOCK],
    /// Firing sequence (0 or 1) within the block of each channel slot.
    channel_sequence: [usize; CHANNELS_PER_BLOCK],
    /// `[dual as usize][block][channel]` firing offsets from the packet timestamp, ns.
    timing_ns: [[[u32; CHANNELS_PER_BLOCK]; BLOCKS_PER_PACKET]; 2],
    /// `[dual as usize][channel]` time of a channel's firing after the first firing of
    /// its column, ns: the same in every column of every model (see `timing_offset_ns`;
    /// a test checks it), so one table serves the whole packet.
    firing_delay_ns: [[u32; CHANNELS_PER_BLOCK]; 2],

    counters: Counters,
    pending_warnings: [Option<Warning>; 2],
    warned_product: bool,
    warned_return_mode: bool,

    packet_seq: u64,
    previous_toh_us: Option<u32>,
    previous_rate_cdeg_per_ns: Option<f64>,
    previous_column_azimuth: Option<u16>,
    previous_rel_cdeg: Option<u32>,
    next_frame_index: u64,
    frame: FrameState,
}

impl Decoder {
    /// Validate `config` and precompute the tables.
    pub fn new(config: DecoderConfig) -> Result<Self, ConfigError> {
        let spec = config.model.spec();
        if !config.cut_azimuth_deg.is_finite() {
            return Err(ConfigError::CutAzimuth {
                value: config.cut_azimuth_deg,
            });
        }
        let window = match config.fov_deg {
            None => None,
            Some((min_deg, max_deg)) => Some(
                AzimuthWindow::new(min_deg, max_deg)
                    .ok_or(ConfigError::FieldOfView { min_deg, max_deg })?,
            ),
        };
        let (min_m, max_m) = (config.min_range_m, config.max_range_m);
        if !(min_m >= 0.0 && max_m >= min_m) {
            return Err(ConfigError::RangeLimits { min_m, max_m });
        }
        if config.max_frame_span_ns == 0 || config.max_frame_span_ns > u64::from(u32::MAX) {
            return Err(ConfigError::MaxFrameSpan {
                value: config.max_frame_span_ns,
            });
        }
        let calibration = config
            .calibration
            .unwrap_or_else(|| Calibration::builtin(config.model));
        if calibration.lasers.len() < spec.lasers {
            return Err(ConfigError::CalibrationLaserCount {
                model: config.model,
                needed: spec.lasers,
                found: calibration.lasers.len(),
            });
        }
        let distance_unit_m = calibration.distance_unit_m.unwrap_or(spec.distance_unit_m);
        if !(distance_unit_m.is_finite() && distance_unit_m > 0.0 && distance_unit_m <= 1.0) {
            return Err(ConfigError::CalibrationDistanceUnit {
                value: distance_unit_m,
            });
        }
        let used: &[LaserCalibration] = &calibration.lasers[..spec.lasers];
        if let Some((laser, field)) = used
            .iter()
            .enumerate()
            .find_map(|(i, l)| l.invalid_field().map(|f| (i, f)))
        {
            return Err(ConfigError::CalibrationValue { laser, field });
        }
        let elevations: Vec<f64> = used.iter().map(|l| l.elevation_deg).collect();
        let rings = crate::model::rings_by_elevation(&elevations);
        let mut lasers = [LaserLut::default(); CHANNELS_PER_BLOCK];
        for ((lut, cal), ring) in lasers.iter_mut().zip(used).zip(rings) {
            let (sin_elevation, cos_elevation) = cal.elevation_deg.to_radians().sin_cos();
            let azimuth_offset_cdeg = cal.azimuth_offset_deg * 100.0;
            *lut = LaserLut {
                sin_elevation,
                cos_elevation,
                azimuth_offset_cdeg,
                // sin_cos(0) is exactly (0, 1): a zero offset (VLP-16, HDL-32E) turns
                // nothing, bit for bit.
                azimuth_offset: UnitVector::from_cdeg(azimuth_offset_cdeg),
                vertical_offset_m: cal.vertical_offset_m,
                horizontal_offset_m: cal.horizontal_offset_m,
                distance_correction_m: cal.distance_correction_m,
                ring,
            };
        }
        let mut timing_ns = [[[0u32; CHANNELS_PER_BLOCK]; BLOCKS_PER_PACKET]; 2];
        for (dual, table) in timing_ns.iter_mut().enumerate() {
            for (block, row) in table.iter_mut().enumerate() {
                for (channel, t) in row.iter_mut().enumerate() {
                    *t = spec.timing_offset_ns(dual == 1, block, channel);
                }
            }
        }
        let mut firing_delay_ns = [[0u32; CHANNELS_PER_BLOCK]; 2];
        for (delays, table) in firing_delay_ns.iter_mut().zip(&timing_ns) {
            for (delay, &t) in delays.iter_mut().zip(&table[0]) {
                *delay = t.saturating_sub(table[0][0]);
            }
        }
        let cut_cdeg = (f64::from(config.cut_azimuth_deg) * 100.0)
            .round()
            .rem_euclid(f64::from(FULL_TURN_CDEG)) as u16;
        let channel_laser: [usize; CHANNELS_PER_BLOCK] =
            std::array::from_fn(|channel| spec.laser_of_channel(channel));
        let of = |f: fn(&LaserLut) -> f64| std::array::from_fn(|c| f(&lasers[channel_laser[c]]));
        let by_channel = ChannelLut {
            sin_elevation: of(|l| l.sin_elevation),
            cos_elevation: of(|l| l.cos_elevation),
            vertical_offset_m: of(|l| l.vertical_offset_m),
            horizontal_offset_m: of(|l| l.horizontal_offset_m),
            distance_correction_m: of(|l| l.distance_correction_m),
            ring: std::array::from_fn(|c| lasers[channel_laser[c]].ring),
            second_sequence: std::array::from_fn(|c| spec.sequence_of_channel(c) & 1 == 1),
        };
        Ok(Self {
            spec,
            mount: config.mount,
            return_mode: config.return_mode,
            interpolation: config.azimuth_interpolation,
            distance_unit_m,
            min_range_m: f64::from(min_m),
            max_range_m: f64::from(max_m),
            max_frame_span_ns: config.max_frame_span_ns,
            cut_cdeg,
            window,
            lasers,
            by_channel,
            channel_laser,
            channel_sequence: std::array::from_fn(|channel| spec.sequence_of_channel(channel)),
            timing_ns,
            firing_delay_ns,
            counters: Counters::default(),
            pending_warnings: [None; 2],
            warned_product: false,
            warned_return_mode: false,
            packet_seq: 0,
            previous_toh_us: None,
            previous_rate_cdeg_per_ns: None,
            previous_column_azimuth: None,
            previous_rel_cdeg: None,
            next_frame_index: 0,
            frame: FrameState::default(),
        })
    }

    /// The configured model.
    pub fn model(&self) -> Model {
        self.spec.model
    }

    /// Running totals.
    pub fn counters(&self) -> &Counters {
        &self.counters
    }

    /// The next pending warning, each kind reported once per decoder.
    pub fn take_warning(&mut self) -> Option<Warning> {
        self.pending_warnings.iter_mut().find_map(Option::take)
    }

    /// Decode one UDP payload. `host_time_ns`: capture or host receive time of the packet,
    /// ns since the epoch; it supplies the hour of the packet's µs-past-the-hour stamp.
    /// Points go to `sink`; frames closed by this packet are `finish`ed on it.
    /// Never panics; invalid payloads are counted and skipped.
    pub fn push_packet<S: FrameSink + ?Sized>(
        &mut self,
        payload: &[u8],
        host_time_ns: u64,
        sink: &mut S,
    ) -> PacketOutcome {
        if payload.len() == POSITION_PACKET_LEN {
            self.counters.position_packets += 1;
            return PacketOutcome::Auxiliary;
        }
        let packet = match DataPacket::parse(payload) {
            Ok(packet) => packet,
            Err(error) => return self.reject(error),
        };
        let packet_mode = ReturnMode::from_byte(packet.return_mode_byte);
        let mode = match (self.return_mode, packet_mode) {
            (Some(configured), Some(stated)) if configured != stated => {
                self.counters.return_mode_mismatches += 1;
                if !self.warned_return_mode {
                    self.warned_return_mode = true;
                    self.queue_warning(Warning::ReturnModeMismatch {
                        configured,
                        packet: stated,
                    });
                }
                configured
            }
            (Some(configured), _) => configured,
            (None, Some(stated)) => stated,
            (None, None) => {
                return self.reject(PacketError::UnknownReturnMode {
                    byte: packet.return_mode_byte,
                })
            }
        };
        if packet.product_id != self.spec.product_id {
            self.counters.product_id_mismatches += 1;
            if !self.warned_product {
                self.warned_product = true;
                self.queue_warning(Warning::ProductIdMismatch {
                    configured: self.spec.model,
                    expected_id: self.spec.product_id,
                    packet_id: packet.product_id,
                });
            }
        }
        self.counters.data_packets += 1;
        self.packet_seq += 1;
        self.count_lost_packets(packet.toh_us, mode == ReturnMode::Dual);
        let packet_ns = resolve_top_of_hour(packet.toh_us, host_time_ns);
        lidarflow_cloud::simd::run(DecodeKernel {
            decoder: self,
            packet: &packet,
            mode,
            packet_ns,
            sink,
        })
    }

    /// End of input: emit the open frame (flagged partial) and forget the stream's
    /// azimuth and rate history, so the next packet starts a new stream.
    pub fn flush<S: FrameSink + ?Sized>(&mut self, sink: &mut S) -> Option<FrameInfo> {
        let info = if self.frame.open {
            self.close_frame(FrameEnd::EndOfInput, sink)
        } else {
            None
        };
        self.previous_toh_us = None;
        self.previous_rate_cdeg_per_ns = None;
        self.previous_column_azimuth = None;
        self.previous_rel_cdeg = None;
        info
    }

    /// Count the packets missing between the previous data packet and one stamped
    /// `toh_us`: the gap in whole packet periods (spec §1.3: 1327.104 µs VLP-16 single,
    /// 552.96 µs HDL-32E, …; timestamps are truncated to µs, so round), minus one. A
    /// packet up to 1 s older than the previous one arrived out of order: it counts
    /// nothing and the newer stamp is kept. Any other jump restarts the count.
    fn count_lost_packets(&mut self, toh_us: u32, dual: bool) {
        const HOUR_NS: u64 = crate::packet::MICROS_PER_HOUR as u64 * 1_000;
        if let Some(previous) = self.previous_toh_us {
            let gap_ns =
                (u64::from(toh_us) * 1_000 + HOUR_NS - u64::from(previous) * 1_000) % HOUR_NS;
            if gap_ns >= HOUR_NS - LOST_PACKET_MAX_GAP_NS {
                return;
            }
            let period_ns = u64::from(self.spec.packet_period_ns(dual));
            if gap_ns <= LOST_PACKET_MAX_GAP_NS && period_ns > 0 {
                let periods = (gap_ns + period_ns / 2) / period_ns;
                self.counters.lost_packets += periods.saturating_sub(1);
            }
        }
        self.previous_toh_us = Some(toh_us);
    }

    fn reject(&mut self, error: PacketError) -> PacketOutcome {
        self.counters.rejected.count(error);
        PacketOutcome::Rejected(error)
    }

    fn queue_warning(&mut self, warning: Warning) {
        if let Some(slot) = self.pending_warnings.iter_mut().find(|w| w.is_none()) {
            *slot = Some(warning);
        }
    }

    #[inline(always)]
    fn decode<S: FrameSink + ?Sized>(
        &mut self,
        packet: &DataPacket<'_>,
        mode: ReturnMode,
        packet_ns: u64,
        sink: &mut S,
    ) -> PacketOutcome {
        let dual = mode == ReturnMode::Dual;
        let columns = ModelSpec::columns_per_packet(dual);
        let blocks_per_column = if dual { 2 } else { 1 };
        let mut column_azimuth = [0u16; BLOCKS_PER_PACKET];
        for (k, az) in column_azimuth.iter_mut().take(columns).enumerate() {
            *az = packet.azimuth_cdeg[k * blocks_per_column];
        }
        let rate = match self.interpolation {
            AzimuthInterpolation::PerFiring => {
                let estimate = estimate_rotation_rate(
                    &column_azimuth[..columns],
                    self.spec.column_period_ns(),
                );
                self.counters.azimuth_jumps += u64::from(estimate.jumps);
                if estimate.gaps_used > 0 {
                    self.previous_rate_cdeg_per_ns = Some(estimate.rate_cdeg_per_ns);
                    estimate.rate_cdeg_per_ns
                } else {
                    self.previous_rate_cdeg_per_ns.unwrap_or(0.0)
                }
            }
            AzimuthInterpolation::VeloView2014 => 0.0,
        };
        let table = usize::from(dual);
        let single_index = match mode {
            ReturnMode::Last => RETURN_INDEX_LAST,
            ReturnMode::Strongest | ReturnMode::Dual => RETURN_INDEX_STRONGEST,
        };
        // Directions without a `sin_cos` per point (crate::direction): a point's azimuth is
        // block azimuth + step(channel) + laser offset, so its unit vector is the block's
        // (one `sin_cos` per column) turned by `turn[channel]`, found here once per packet:
        // the per-firing step `rate · firing_delay` (spec §1.4) composed with the laser's
        // offset. VeloView 2014 steps by whole columns instead (below), so only the
        // offset is left here.
        let mut turn = [UnitVector::IDENTITY; CHANNELS_PER_BLOCK];
        for (channel, t) in turn.iter_mut().enumerate() {
            let offset = self.lasers[self.channel_laser[channel]].azimuth_offset;
            *t = match self.interpolation {
                AzimuthInterpolation::PerFiring => {
                    let step_cdeg = rate * f64::from(self.firing_delay_ns[table][channel]);
                    UnitVector::from_small_cdeg(step_cdeg).turned_by(offset)
                }
                AzimuthInterpolation::VeloView2014 => offset,
            };
        }
        let two_sequences = self.spec.sequences_per_block() == 2;
        let mut previous_block: Option<(u16, UnitVector)> = None;
        let (mut points, mut frames) = (0u32, 0u32);
        for (k, &azimuth) in column_azimuth.iter().take(columns).enumerate() {
            let block = k * blocks_per_column;
            let column_offset_ns = self.timing_ns[table][block][0];
            let column_ns = packet_ns.saturating_add(u64::from(column_offset_ns));
            frames += self.advance_frame(azimuth, column_ns, sink);
            // VeloView 2014: half the gap from the previous block (spec §3.1).
            let half_gap_cdeg = match self.previous_column_azimuth {
                Some(previous) => f64::from(forward_cdeg(previous, azimuth) / 2),
                None => 0.0,
            };
            self.previous_column_azimuth = Some(azimuth);
            // Unit vector of each firing sequence's base azimuth: the block azimuth, and
            // for VeloView 2014's second sequence the block azimuth plus half the gap. The
            // packet's first block takes a `sin_cos`; each next one turns the previous by
            // the (whole-count) gap between them, a short series for the usual ≤ 0.8°
            // (a jump takes the gap's `sin_cos`): 11 turns at most, ~1e-15 rad each.
            let block_direction = match previous_block {
                Some((previous, direction)) => direction.turned_by(UnitVector::from_small_cdeg(
                    f64::from(forward_cdeg(previous, azimuth)),
                )),
                None => UnitVector::from_cdeg(f64::from(azimuth)),
            };
            previous_block = Some((azimuth, block_direction));
            let sequence_direction = [
                block_direction,
                if self.interpolation == AzimuthInterpolation::VeloView2014 && two_sequences {
                    block_direction.turned_by(UnitVector::from_small_cdeg(half_gap_cdeg))
                } else {
                    block_direction
                },
            ];
            // The usual case, single return and no azimuth window, a column at a time
            // into the sink's room: the same arithmetic, vectorised ([`Self::emit_column`]).
            if !dual && self.window.is_none() {
                if let Some(room) = sink.spare().get_mut(..CHANNELS_PER_BLOCK) {
                    let n = self.emit_column(
                        packet,
                        block,
                        sequence_direction,
                        &turn,
                        packet_ns,
                        single_index,
                        room,
                    );
                    sink.commit(n);
                    points += n as u32;
                    continue;
                }
            }
            for (channel, &channel_turn) in turn.iter().enumerate() {
                let offset_ns = self.timing_ns[table][block][channel];
                let sequence = self.channel_sequence[channel];
                let firing_azimuth = match self.interpolation {
                    AzimuthInterpolation::PerFiring => {
                        f64::from(azimuth)
                            + rate * f64::from(offset_ns.saturating_sub(column_offset_ns))
                    }
                    AzimuthInterpolation::VeloView2014 => {
                        if sequence == 1 {
                            f64::from(azimuth) + half_gap_cdeg
                        } else {
                            f64::from(azimuth)
                        }
                    }
                };
                let time_ns = packet_ns.saturating_add(u64::from(offset_ns));
                let firing = Firing {
                    laser: self.channel_laser[channel],
                    azimuth_cdeg: firing_azimuth,
                    direction: sequence_direction[sequence & 1].turned_by(channel_turn),
                    time_ns,
                };
                if dual {
                    // Spec §1.5: even block = last return, odd block = strongest (or
                    // second strongest); equal returns are one return.
                    let last = packet.channel(block, channel);
                    let strongest = packet.channel(block + 1, channel);
                    if last.0 == strongest.0 {
                        if last.0 == 0 {
                            self.counters.zero_range_points += 1;
                        } else {
                            self.counters.dual_duplicates += 1;
                            points += self.emit(&firing, strongest, RETURN_INDEX_STRONGEST, sink);
                        }
                    } else {
                        points += self.emit(&firing, last, RETURN_INDEX_LAST, sink);
                        points += self.emit(&firing, strongest, RETURN_INDEX_STRONGEST, sink);
                    }
                } else {
                    points +=
                        self.emit(&firing, packet.channel(block, channel), single_index, sink);
                }
            }
        }
        PacketOutcome::Points {
            points,
            frames_finished: frames,
        }
    }

    /// Frame bookkeeping before the firing column at `azimuth`, `column_ns`: close the
    /// frame on a cut crossing or a time gap, open one if none is open. Returns the number
    /// of frames finished (0 or 1).
    fn advance_frame<S: FrameSink + ?Sized>(
        &mut self,
        azimuth: u16,
        column_ns: u64,
        sink: &mut S,
    ) -> u32 {
        let rel = relative_to_cut(azimuth, self.cut_cdeg);
        let crossed = self
            .previous_rel_cdeg
            .is_some_and(|previous| crosses_cut(previous, rel));
        self.previous_rel_cdeg = Some(rel);
        let mut finished = 0;
        if self.frame.open {
            let end = if crossed {
                Some(FrameEnd::Cut)
            } else if column_ns < self.frame.start_ns
                || column_ns - self.frame.start_ns > self.max_frame_span_ns
            {
                Some(FrameEnd::TimeGap)
            } else {
                None
            };
            if let Some(end) = end {
                if self.close_frame(end, sink).is_some() {
                    finished = 1;
                }
            }
        }
        if !self.frame.open {
            self.frame = FrameState {
                open: true,
                started_at_cut: crossed,
                start_ns: column_ns,
                ..FrameState::default()
            };
        }
        if self.frame.last_packet_seq != self.packet_seq {
            self.frame.last_packet_seq = self.packet_seq;
            self.frame.packets = self.frame.packets.saturating_add(1);
        }
        finished
    }

    fn close_frame<S: FrameSink + ?Sized>(
        &mut self,
        end: FrameEnd,
        sink: &mut S,
    ) -> Option<FrameInfo> {
        let frame = self.frame;
        self.frame.open = false;
        if frame.offered == 0 {
            self.counters.empty_frames += 1;
            return None;
        }
        let started_mid_revolution = !frame.started_at_cut;
        let info = FrameInfo {
            index: self.next_frame_index,
            first_point_ns: frame.first_point_ns,
            last_point_ns: frame.last_point_ns,
            points: frame.points,
            overflow_points: frame.overflow,
            packets: frame.packets,
            partial: started_mid_revolution || end != FrameEnd::Cut,
            started_mid_revolution,
            end,
        };
        self.next_frame_index += 1;
        self.counters.frames += 1;
        if info.partial {
            self.counters.partial_frames += 1;
        }
        sink.finish(&info);
        Some(info)
    }

    /// One column's single returns as points, written to the front of `room` (a column
    /// of the sink's spare room) for the caller to commit; returns how many. The points,
    /// their order and every count are [`Self::emit`]'s for each channel in turn (a test
    /// compares the two paths), with the arithmetic done for all channels at once (f64
    /// lanes, branch-free compaction) instead of per point. Not for dual returns or an
    /// azimuth window, which take [`Self::emit`].
    #[allow(clippy::too_many_arguments)]
    #[inline(always)]
    fn emit_column(
        &mut self,
        packet: &DataPacket<'_>,
        block: usize,
        sequence_direction: [UnitVector; 2],
        turn: &[UnitVector; CHANNELS_PER_BLOCK],
        packet_ns: u64,
        return_index: u8,
        room: &mut [Point],
    ) -> usize {
        const C: usize = CHANNELS_PER_BLOCK;
        let lut = &self.by_channel;
        let timing = &self.timing_ns[0][block];
        let mut raw = [0u16; C];
        let mut reflectivity = [0u8; C];
        for (c, (r, refl)) in raw.iter_mut().zip(&mut reflectivity).enumerate() {
            (*r, *refl) = packet.channel(block, c);
        }
        let (mut x, mut y, mut z) = ([0f32; C], [0f32; C], [0f32; C]);
        let mut keep = [false; C];
        let (mut zero, mut out_of_range) = (0u64, 0u64);
        for c in 0..C {
            let base = if lut.second_sequence[c] {
                sequence_direction[1]
            } else {
                sequence_direction[0]
            };
            let UnitVector {
                cos: cos_a,
                sin: sin_a,
            } = base.turned_by(turn[c]);
            let distance_m =
                f64::from(raw[c]) * self.distance_unit_m + lut.distance_correction_m[c];
            let in_range = (distance_m >= self.min_range_m) & (distance_m <= self.max_range_m);
            let nonzero = raw[c] != 0;
            zero += u64::from(!nonzero);
            out_of_range += u64::from(nonzero & !in_range);
            keep[c] = nonzero & in_range;
            // As in `emit`: Velodyne frame, then the sensor frame x = Y, y = -X.
            let xy = distance_m * lut.cos_elevation[c];
            let velodyne_x = xy * sin_a - lut.horizontal_offset_m[c] * cos_a;
            let velodyne_y = xy * cos_a + lut.horizontal_offset_m[c] * sin_a;
            x[c] = velodyne_y as f32;
            y[c] = -velodyne_x as f32;
            z[c] = (distance_m * lut.sin_elevation[c] + lut.vertical_offset_m[c]) as f32;
        }
        self.counters.zero_range_points += zero;
        self.counters.out_of_range_points += out_of_range;
        let time_ns = |c: usize| packet_ns.saturating_add(u64::from(timing[c]));
        let (Some(first), Some(last)) =
            (keep.iter().position(|&k| k), keep.iter().rposition(|&k| k))
        else {
            return 0;
        };
        if self.frame.offered == 0 {
            self.frame.first_point_ns = time_ns(first);
        }
        let first_ns = self.frame.first_point_ns;
        // Each point's time after the frame's first, as `emit` computes it (saturating,
        // then clamped to u32). When no firing of the column saturates or clamps (every
        // column but for clocks near the ends of u64 or a frame over 4.29 s) the true
        // offsets lie in 0..=u32::MAX, so u32 arithmetic modulo 2^32 gives them exactly:
        // one add per point.
        let mut time_offset_ns = [0u32; C];
        let (soonest_ns, latest_ns) = timing
            .iter()
            .fold((u32::MAX, 0), |(lo, hi), &t| (lo.min(t), hi.max(t)));
        let no_saturation = packet_ns <= u64::MAX - u64::from(u32::MAX)
            && packet_ns + u64::from(soonest_ns) >= first_ns
            && packet_ns + u64::from(latest_ns) - first_ns <= u64::from(u32::MAX);
        if no_saturation {
            let since_first = packet_ns.wrapping_sub(first_ns) as u32;
            for (t, &offset) in time_offset_ns.iter_mut().zip(timing) {
                *t = since_first.wrapping_add(offset);
            }
        } else {
            for (c, t) in time_offset_ns.iter_mut().enumerate() {
                *t = u32::try_from(time_ns(c).saturating_sub(first_ns)).unwrap_or(u32::MAX);
            }
        }
        let mut n = 0;
        for c in 0..C {
            room[n] = Point {
                x: x[c],
                y: y[c],
                z: z[c],
                intensity: u16::from(reflectivity[c]),
                ring: lut.ring[c],
                return_index,
                time_offset_ns: time_offset_ns[c],
                cluster: 0,
                label: 0,
                sensor: 0,
            };
            n += usize::from(keep[c]);
        }
        if let Some(mount) = &self.mount {
            for point in &mut room[..n] {
                mount.apply(point);
            }
        }
        self.frame.offered += n;
        self.frame.points += n;
        self.frame.last_point_ns = time_ns(last);
        self.counters.points += n as u64;
        n
    }

    /// Turn one return into a point and offer it. Returns 1 if the sink accepted it.
    // Inlined: a call per point (with the firing passed through memory) cost ~15 % of
    // the decode time.
    #[inline(always)]
    fn emit<S: FrameSink + ?Sized>(
        &mut self,
        firing: &Firing,
        (raw_distance, reflectivity): (u16, u8),
        return_index: u8,
        sink: &mut S,
    ) -> u32 {
        if raw_distance == 0 {
            self.counters.zero_range_points += 1;
            return 0;
        }
        let laser = &self.lasers[firing.laser];
        let distance_m =
            f64::from(raw_distance) * self.distance_unit_m + laser.distance_correction_m;
        if !(distance_m >= self.min_range_m && distance_m <= self.max_range_m) {
            self.counters.out_of_range_points += 1;
            return 0;
        }
        // Point azimuth α' = firing azimuth + δ = α − rot_correction (spec §1.2); only the
        // window needs it in degrees, the coordinates take its unit vector.
        if let Some(window) = &self.window {
            let azimuth_cdeg = wrap_cdeg(firing.azimuth_cdeg + laser.azimuth_offset_cdeg);
            if !window.contains(azimuth_cdeg) {
                self.counters.out_of_fov_points += 1;
                return 0;
            }
        }
        // The beam leaves from its origin, `vo` above the sensor origin (VLP-16 manual
        // §9.2 and Table 9-1: "after computing X,Y,Z, apply the vertical correction"; as
        // velodyne_decoder) and `ho` to the side of the beam (ros-drivers `rawdata.cc`),
        // in the direction (ω, α'). Velodyne frame (X right, Y forward, α' clockwise from
        // +Y; spec §1.6):
        //   X = d·cosω·sinα' − ho·cosα';  Y = d·cosω·cosα' + ho·sinα';  Z = d·sinω + vo;
        // then the sensor frame x forward, y left, z up: x = Y, y = −X, z = Z.
        let UnitVector {
            cos: cos_a,
            sin: sin_a,
        } = firing.direction;
        let xy = distance_m * laser.cos_elevation;
        let velodyne_x = xy * sin_a - laser.horizontal_offset_m * cos_a;
        let velodyne_y = xy * cos_a + laser.horizontal_offset_m * sin_a;
        let z = distance_m * laser.sin_elevation + laser.vertical_offset_m;

        if self.frame.offered == 0 {
            self.frame.first_point_ns = firing.time_ns;
            self.frame.last_point_ns = firing.time_ns;
        }
        self.frame.offered += 1;
        let time_offset_ns =
            u32::try_from(firing.time_ns.saturating_sub(self.frame.first_point_ns))
                .unwrap_or(u32::MAX);
        let mut point = Point {
            x: velodyne_y as f32,
            y: -velodyne_x as f32,
            z: z as f32,
            intensity: u16::from(reflectivity),
            ring: laser.ring,
            return_index,
            time_offset_ns,
            cluster: 0,
            label: 0,
            sensor: 0,
        };
        if let Some(mount) = &self.mount {
            mount.apply(&mut point);
        }
        if sink.push(point) {
            self.frame.points += 1;
            self.frame.last_point_ns = firing.time_ns;
            self.counters.points += 1;
            1
        } else {
            self.frame.overflow += 1;
            self.counters.overflow_points += 1;
            0
        }
    }
}

/// `Point::return_index` of a strongest (or only, or both-equal) return.
pub const RETURN_INDEX_STRONGEST: u8 = 0;
/// `Point::return_index` of a last return (last-return mode, or the even block of a dual
/// pair whose returns differ).
pub const RETURN_INDEX_LAST: u8 = 1;

/// One firing of one laser: where it pointed and when.
struct Firing {
    /// Index into `Decoder::lasers`.
    laser: usize,
    /// Firing azimuth before the laser's offset, cdeg (not wrapped).
    azimuth_cdeg: f64,
    /// Unit vector of the point azimuth α' = firing azimuth + laser offset.
    direction: UnitVector,
    time_ns: u64,
}

/// [`Decoder::decode`] as a kernel of [`lidarflow_cloud::simd::run`]: the column path and
/// the per-point loop compiled for the CPU's widest instruction set (with AVX2 the
/// per-point loop measured about 10 % faster).
struct DecodeKernel<'a, 'p, S: FrameSink + ?Sized> {
    decoder: &'a mut Decoder,
    packet: &'a DataPacket<'p>,
    mode: ReturnMode,
    packet_ns: u64,
    sink: &'a mut S,
}

impl<S: FrameSink + ?Sized> lidarflow_cloud::simd::WithSimd for DecodeKernel<'_, '_, S> {
    type Output = PacketOutcome;

    #[inline(always)]
    fn with_simd<V: lidarflow_cloud::simd::Simd>(self, _: V) -> PacketOutcome {
        self.decoder
            .decode(self.packet, self.mode, self.packet_ns, self.sink)
    }
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]

    use super::*;
    use crate::model::ALL_MODELS;
    use crate::packet::{BLOCK_LEN, DATA_PACKET_LEN, PRODUCT_ID_OFFSET, RETURN_MODE_OFFSET};

    /// splitmix64: a fixed-seed generator, so a failure reproduces.
    struct Rng(u64);

    impl Rng {
        fn next_u64(&mut self) -> u64 {
            self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
            let mut z = self.0;
            z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
            z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
            z ^ (z >> 31)
        }

        fn below(&mut self, n: u64) -> u64 {
            self.next_u64() % n
        }

        fn uniform(&mut self, lo: f64, hi: f64) -> f64 {
            lo + (hi - lo) * ((self.next_u64() >> 11) as f64 / (1u64 << 53) as f64)
        }
    }

    struct Collect(Vec<Point>);

    impl PointSink for Collect {
        fn push(&mut self, point: Point) -> bool {
            self.0.push(point);
            true
        }
    }

    impl FrameSink for Collect {
        fn finish(&mut self, _frame: &FrameInfo) {}
    }

    #[test]
    fn a_channels_firing_delay_is_the_same_in_every_column() {
        // `decode` steps every column's azimuth with one per-packet table: that needs
        // t(block, channel) − t(block, 0) to depend on the channel alone.
        for model in ALL_MODELS {
            let decoder = Decoder::new(DecoderConfig::new(model)).unwrap();
            let spec = model.spec();
            for dual in [false, true] {
                let step = if dual { 2 } else { 1 };
                for block in (0..BLOCKS_PER_PACKET).step_by(step) {
                    for channel in 0..CHANNELS_PER_BLOCK {
                        let delay = spec.timing_offset_ns(dual, block, channel)
                            - spec.timing_offset_ns(dual, block, 0);
                        assert_eq!(
                            delay,
                            decoder.firing_delay_ns[usize::from(dual)][channel],
                            "{model} dual {dual} block {block} channel {channel}"
                        );
                    }
                }
            }
        }
    }

    /// A random calibration for `model`: elevations, azimuth offsets anywhere in ±360°,
    /// beam-origin offsets and distance corrections of centimetres.
    fn random_calibration(model: Model, rng: &mut Rng) -> Calibration {
        let lasers = (0..model.spec().lasers)
            .map(|_| LaserCalibration {
                elevation_deg: rng.uniform(-30.0, 30.0),
                azimuth_offset_deg: if rng.below(4) == 0 {
                    0.0
                } else {
                    rng.uniform(-360.0, 360.0)
                },
                vertical_offset_m: rng.uniform(-0.05, 0.05),
                horizontal_offset_m: rng.uniform(-0.05, 0.05),
                distance_correction_m: rng.uniform(-0.1, 0.1),
            })
            .collect();
        Calibration {
            distance_unit_m: None,
            lasers,
        }
    }

    /// `count` consecutive packets turning by a random 0..0.8° per column (±2 counts of
    /// jitter, and now and then a field-of-view jump), random returns of ≥ 0.2 m.
    fn random_packets(model: Model, dual: bool, count: usize, rng: &mut Rng) -> Vec<Vec<u8>> {
        let mut azimuth = rng.below(36_000) as i64;
        let mut toh_us = 1_000_000u32;
        (0..count)
            .map(|_| {
                let mut p = vec![0u8; DATA_PACKET_LEN];
                let gap = rng.below(81) as i64;
                for block in 0..BLOCKS_PER_PACKET {
                    if !dual || block % 2 == 0 {
                        let jump = if rng.below(40) == 0 { 9_000 } else { 0 };
                        let jitter = rng.below(5) as i64 - 2;
                        azimuth = (azimuth + gap + jitter + jump).rem_euclid(36_000);
                    }
                    let base = block * BLOCK_LEN;
                    p[base..base + 2].copy_from_slice(&[0xFF, 0xEE]);
                    p[base + 2..base + 4].copy_from_slice(&(azimuth as u16).to_le_bytes());
                    for channel in 0..CHANNELS_PER_BLOCK {
                        let o = base + 4 + 3 * channel;
                        let same_as_last = dual && block % 2 == 1 && rng.below(3) == 0;
                        let raw = if same_as_last {
                            u16::from_le_bytes([p[o - BLOCK_LEN], p[o - BLOCK_LEN + 1]])
                        } else {
                            100 + rng.below(65_436) as u16
                        };
                        p[o..o + 2].copy_from_slice(&raw.to_le_bytes());
                        p[o + 2] = rng.below(256) as u8;
                    }
                }
                p[1200..1204].copy_from_slice(&toh_us.to_le_bytes());
                toh_us += model.spec().packet_period_ns(dual) / 1_000;
                p[RETURN_MODE_OFFSET] = if dual { 0x39 } else { 0x37 };
                p[PRODUCT_ID_OFFSET] = model.spec().product_id;
                p
            })
            .collect()
    }

    /// The per-point formula the decoder used before directions were composed: the
    /// firing azimuth plus the laser offset, wrapped with `rem_euclid`, then one f64
    /// `sin_cos` per point (spec §1.2, §1.4, §1.6; VeloView 2014 §3.1).
    fn reference_points(config: &DecoderConfig, packets: &[Vec<u8>]) -> Vec<Point> {
        let spec = config.model.spec();
        let calibration = config.calibration.clone().unwrap();
        let unit_m = calibration.distance_unit_m.unwrap_or(spec.distance_unit_m);
        let rings = crate::model::rings_by_elevation(
            &calibration
                .lasers
                .iter()
                .map(|l| l.elevation_deg)
                .collect::<Vec<_>>(),
        );
        let window = config
            .fov_deg
            .map(|(lo, hi)| AzimuthWindow::new(lo, hi).unwrap());
        let full = f64::from(FULL_TURN_CDEG);
        let (mut previous_rate, mut previous_azimuth) = (None::<f64>, None::<u16>);
        let mut out = Vec::new();
        for bytes in packets {
            let packet = DataPacket::parse(bytes).unwrap();
            let dual = packet.return_mode_byte == 0x39;
            let step = if dual { 2 } else { 1 };
            let columns: Vec<u16> = packet.azimuth_cdeg.iter().step_by(step).copied().collect();
            let rate = match config.azimuth_interpolation {
                AzimuthInterpolation::PerFiring => {
                    let e = estimate_rotation_rate(&columns, spec.column_period_ns());
                    if e.gaps_used > 0 {
                        previous_rate = Some(e.rate_cdeg_per_ns);
                    }
                    previous_rate.unwrap_or(0.0)
                }
                AzimuthInterpolation::VeloView2014 => 0.0,
            };
            for (k, &azimuth) in columns.iter().enumerate() {
                let block = k * step;
                let half_gap =
                    previous_azimuth.map_or(0.0, |p| f64::from(forward_cdeg(p, azimuth) / 2));
                previous_azimuth = Some(azimuth);
                for channel in 0..CHANNELS_PER_BLOCK {
                    let id = spec.laser_of_channel(channel);
                    let cal = &calibration.lasers[id];
                    let t = spec.timing_offset_ns(dual, block, channel);
                    let t0 = spec.timing_offset_ns(dual, block, 0);
                    let firing = match config.azimuth_interpolation {
                        AzimuthInterpolation::PerFiring => {
                            f64::from(azimuth) + rate * f64::from(t - t0)
                        }
                        AzimuthInterpolation::VeloView2014 => {
                            f64::from(azimuth)
                                + if spec.sequence_of_channel(channel) == 1 {
                                    half_gap
                                } else {
                                    0.0
                                }
                        }
                    };
                    let az = (firing + cal.azimuth_offset_deg * 100.0).rem_euclid(full);
                    let returns = if dual {
                        let last = packet.channel(block, channel);
                        let strongest = packet.channel(block + 1, channel);
                        if last.0 == strongest.0 {
                            vec![(strongest, RETURN_INDEX_STRONGEST)]
                        } else {
                            vec![
                                (last, RETURN_INDEX_LAST),
                                (strongest, RETURN_INDEX_STRONGEST),
                            ]
                        }
                    } else {
                        vec![(packet.channel(block, channel), RETURN_INDEX_STRONGEST)]
                    };
                    for ((raw, reflectivity), return_index) in returns {
                        if window.is_some_and(|w| !w.contains(az)) {
                            continue;
                        }
                        let d = f64::from(raw) * unit_m + cal.distance_correction_m;
                        let (sin_w, cos_w) = cal.elevation_deg.to_radians().sin_cos();
                        let (sin_a, cos_a) = (az * (std::f64::consts::PI / 18_000.0)).sin_cos();
                        let xy = d * cos_w;
                        let vx = xy * sin_a - cal.horizontal_offset_m * cos_a;
                        let vy = xy * cos_a + cal.horizontal_offset_m * sin_a;
                        out.push(Point {
                            x: vy as f32,
                            y: -vx as f32,
                            z: (d * sin_w + cal.vertical_offset_m) as f32,
                            intensity: u16::from(reflectivity),
                            ring: rings[id],
                            return_index,
                            ..Point::default()
                        });
                    }
                }
            }
        }
        out
    }

    /// One f32 step at `v`: the most two roundings of nearly equal f64 values can differ.
    fn f32_step(v: f32) -> f32 {
        v.abs().max(f32::MIN_POSITIVE) * f32::EPSILON
    }

    #[test]
    fn composed_directions_give_the_points_of_a_per_point_sin_cos() {
        let mut rng = Rng(0x5EED_D1EC);
        let mut compared = 0usize;
        for model in [Model::Vlp16, Model::Vlp32c, Model::Hdl32e] {
            for interpolation in [
                AzimuthInterpolation::PerFiring,
                AzimuthInterpolation::VeloView2014,
            ] {
                for (dual, fov_deg) in [(false, None), (true, None), (false, Some((270.0, 90.0)))] {
                    let mut config = DecoderConfig::new(model);
                    config.azimuth_interpolation = interpolation;
                    config.fov_deg = fov_deg;
                    config.calibration = Some(random_calibration(model, &mut rng));
                    let packets = random_packets(model, dual, 40, &mut rng);
                    let expected = reference_points(&config, &packets);
                    let mut decoder = Decoder::new(config).unwrap();
                    let mut sink = Collect(Vec::new());
                    for p in &packets {
                        decoder.push_packet(p, 0, &mut sink);
                    }
                    decoder.flush(&mut sink);
                    let case = format!("{model} {interpolation:?} dual {dual} fov {fov_deg:?}");
                    assert_eq!(sink.0.len(), expected.len(), "{case}");
                    assert!(!expected.is_empty(), "{case}");
                    for (i, (got, want)) in sink.0.iter().zip(&expected).enumerate() {
                        for (g, w) in [(got.x, want.x), (got.y, want.y), (got.z, want.z)] {
                            assert!(
                                (g - w).abs() <= f32_step(w),
                                "{case} point {i}: {got:?} vs {want:?}"
                            );
                        }
                        assert_eq!(
                            (got.intensity, got.ring, got.return_index),
                            (want.intensity, want.ring, want.return_index),
                            "{case} point {i}"
                        );
                    }
                    compared += expected.len();
                }
            }
        }
        assert!(compared > 200_000, "{compared}");
    }
}
