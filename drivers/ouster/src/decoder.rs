//! The packet decoder and frame assembler.

use std::fmt;

use lidarflow_cloud::{Point, PointSink};

use crate::format::{
    ImuProfile, LidarPacket, PacketError, PacketFormat, Profile, IMU_PACKET_BYTES,
};
use crate::frame::FrameFields;
use crate::lut::{xyz_of, LutEntry, XyzLut};
use crate::metadata::{FirmwareVersion, MetadataError, SensorInfo};

/// Default reorder window, packets: a frame stays open until this many packets of the
/// next frame have arrived, so packets reordered across the frame boundary still land
/// in their frame. 4 is the packet cache of ouster-sdk's `FrameBatcher`; a lost packet
/// therefore delays the frame by 4 packets (6 ms at 1024x10).
pub const DEFAULT_REORDER_WINDOW_PACKETS: u32 = 4;
/// Consecutive "late" packets, in frames' worth, after which the decoder assumes the
/// stream restarted (a replay looped, or the frame id jumped back without a new init id)
/// and starts over instead of dropping everything that follows.
pub const LATE_FRAMES_BEFORE_RESET: u32 = 2;
/// A late packet whose columns are this much older than the newest column seen starts
/// the stream over at once (a replay looped to its start), when the metadata gives no
/// frame rate: a packet reordered on the wire is at most a couple of frame periods
/// (0.2 s at 10 Hz) old, never a second.
pub const STREAM_RESTART_BACK_NS: u64 = 1_000_000_000;
/// With a known frame rate, a late packet this many frame periods older than the newest
/// column starts the stream over: past the reorder tolerance of a frame or two, so a
/// replay of a capture as short as half a second loops without losing a packet (one
/// of 1 s used to lose 646 of its 3 846 packets per pass under the fixed second).
pub const STREAM_RESTART_BACK_FRAMES: u64 = 3;
/// First firmware whose lidar packets carry a CRC-64 footer (spec §2.2: verified on
/// FW 3.x; FW 2.x footers are not CRCs).
pub const FIRST_CRC_FIRMWARE: FirmwareVersion = FirmwareVersion {
    major: 3,
    minor: 0,
    patch: 0,
};

/// When to check the packet CRC-64.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum CrcCheck {
    /// When the format has a CRC footer and the metadata's firmware is ≥ 3.0.
    #[default]
    Auto,
    /// Always (refused by [`Decoder::new`] for formats without a CRC footer).
    Always,
    /// Never.
    Never,
}

/// Decoder configuration; `Default` gives the recommended values.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DecoderConfig {
    /// When packets' CRC-64 is checked; failures are counted and the packet dropped.
    pub crc: CrcCheck,
    /// Drop (and count) packets whose serial number is not the metadata's: their beam
    /// angles are another unit's. Skipped when the metadata has no serial.
    pub check_serial: bool,
    /// Packets of the next frame to wait for before closing an incomplete frame
    /// (0: close it at the first packet of a newer frame).
    pub reorder_window_packets: u32,
    /// Where the sensor sits on the robot, applied after the metadata's
    /// `lidar_to_sensor_transform` (folded into the XYZ table, so no cost per point):
    /// points leave the decoder in the robot's frame. `None` keeps ouster-sdk's sensor
    /// frame.
    pub mount: Option<lidarflow_cloud::Mount>,
}

impl Default for DecoderConfig {
    fn default() -> Self {
        DecoderConfig {
            crc: CrcCheck::Auto,
            check_serial: true,
            reorder_window_packets: DEFAULT_REORDER_WINDOW_PACKETS,
            mount: None,
        }
    }
}

/// Why a [`Decoder`] could not be made.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ConfigError {
    /// The sensor info does not validate.
    #[error("sensor info is unusable: {0}")]
    SensorInfo(#[from] MetadataError),
    /// [`CrcCheck::Always`] on a format whose packets carry no CRC.
    #[error("CRC check requested, but {profile} packets with this header carry no CRC")]
    NoCrcInFormat {
        /// The metadata's profile.
        profile: Profile,
    },
    /// The reorder window is not shorter than a frame.
    #[error(
        "reorder_window_packets {value} must be below the {packets_per_frame} packets of a frame"
    )]
    ReorderWindow {
        /// Value given.
        value: u32,
        /// Packets per frame of this sensor.
        packets_per_frame: u32,
    },
}

/// Where the decoder writes points: a [`PointSink`] that also takes each frame's field
/// images and hears when a frame ends. It never blocks: a full sink refuses points.
///
/// Protocol: for each frame, its points one column at a time (columns in measurement
/// id order; within a column row by row, the first return before the second), written
/// into [`spare`](PointSink::spare) room and [`commit`](PointSink::commit)ted when the
/// sink has room for a whole column, else offered with
/// [`push_slice`](PointSink::push_slice); then `fields` with the frame's images; then
/// `finish`. A sink need only implement `push` and `finish`.
pub trait FrameSink: PointSink {
    /// The finished frame's field images (RANGE, SIGNAL, NEAR_IR, …), valid during the
    /// call. The default ignores them.
    fn fields(&mut self, _fields: &FrameFields, _frame: &FrameInfo) {}
    /// The current frame is complete; `frame` describes it.
    fn finish(&mut self, frame: &FrameInfo);
}

/// What closed a frame.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum FrameEnd {
    /// Every expected packet arrived.
    Complete,
    /// Packets of a newer frame filled the reorder window (or a frame beyond it began):
    /// the missing packets are taken as lost.
    NextFrame,
    /// The sensor re-initialized (its init id changed).
    InitIdChanged,
    /// [`Decoder::flush`]: end of input.
    EndOfInput,
}

/// Summary of a finished frame.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct FrameInfo {
    /// Frame sequence number from 0, counting emitted frames.
    pub index: u64,
    /// The sensor's frame id (16 bits, or 32 with the FUSA header).
    pub frame_id: u32,
    /// The sensor's init id (0 for legacy packets, which carry none).
    pub init_id: u32,
    /// Earliest valid column timestamp, ns (sensor clock); `time_offset_ns` counts from it.
    pub first_column_ns: u64,
    /// Latest valid column timestamp, ns.
    pub last_column_ns: u64,
    /// Host time of the frame's first accepted packet, ns (as given to `push_packet`).
    pub first_packet_host_ns: u64,
    /// Host time of the frame's last accepted packet, ns.
    pub last_packet_host_ns: u64,
    /// Points the sink accepted.
    pub points: usize,
    /// Points the sink refused (frame full).
    pub overflow_points: usize,
    /// Returns with range 0 (no return) in valid columns, not emitted.
    pub zero_range_returns: u32,
    /// Packets that contributed.
    pub packets: u32,
    /// Packets a whole frame has within the column window.
    pub expected_packets: u32,
    /// Expected packets that never arrived.
    pub missing_packets: u32,
    /// Columns inside the column window without a valid measurement (lost packet or
    /// invalid status).
    pub missing_columns: u32,
    /// Of those, columns that arrived with the valid bit clear.
    pub invalid_columns: u32,
    /// Some column of the window is missing.
    pub partial: bool,
    /// What closed it.
    pub end: FrameEnd,
}

/// Rejected packets by reason (see [`PacketError`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct RejectCounts {
    /// Neither the metadata's lidar packet size nor an IMU packet.
    pub wrong_length: u64,
    /// Header packet type not 1.
    pub wrong_packet_type: u64,
    /// CRC-64 footer mismatch.
    pub crc_mismatch: u64,
    /// Serial number not the metadata's.
    pub serial_mismatch: u64,
    /// A column's measurement id beyond the metadata's columns per frame.
    pub measurement_id_out_of_range: u64,
}

impl RejectCounts {
    /// All rejected packets.
    pub fn total(&self) -> u64 {
        self.wrong_length
            + self.wrong_packet_type
            + self.crc_mismatch
            + self.serial_mismatch
            + self.measurement_id_out_of_range
    }

    fn count(&mut self, error: PacketError) {
        let slot = match error {
            PacketError::WrongLength { .. } => &mut self.wrong_length,
            PacketError::WrongPacketType { .. } => &mut self.wrong_packet_type,
            PacketError::CrcMismatch { .. } => &mut self.crc_mismatch,
            PacketError::SerialMismatch { .. } => &mut self.serial_mismatch,
            PacketError::MeasurementIdOutOfRange { .. } => &mut self.measurement_id_out_of_range,
        };
        *slot += 1;
    }
}

/// Running totals since the decoder was made.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct Counters {
    /// Lidar packets accepted into frames.
    pub lidar_packets: u64,
    /// IMU packets (48 bytes) seen and skipped.
    pub imu_packets: u64,
    /// Packets rejected, by reason.
    pub rejected: RejectCounts,
    /// Packets whose CRC was checked.
    pub crc_checked: u64,
    /// Packets of a frame already emitted (or older than the open one), dropped.
    pub late_packets: u64,
    /// Packets whose slot of the frame was already filled, dropped.
    pub duplicate_packets: u64,
    /// Sensor re-initializations seen (init id changes).
    pub init_id_changes: u64,
    /// Restarts after a long run of late packets (see [`LATE_FRAMES_BEFORE_RESET`]), or
    /// a late packet from long before (see [`STREAM_RESTART_BACK_NS`]).
    pub stream_resets: u64,
    /// Columns inside the window that arrived with the valid bit clear.
    pub invalid_columns: u64,
    /// Columns inside the window missing from emitted frames (includes invalid ones).
    pub missing_columns: u64,
    /// Packets missing from emitted frames.
    pub missing_packets: u64,
    /// Frames emitted.
    pub frames: u64,
    /// Emitted frames flagged partial.
    pub partial_frames: u64,
    /// Points the sink accepted.
    pub points: u64,
    /// Points the sink refused.
    pub overflow_points: u64,
    /// Returns with range 0 (no return), not emitted.
    pub zero_range_returns: u64,
}

/// Most candidate formats a [`Warning::PacketSizeMismatch`] lists.
pub const MAX_SIZE_CANDIDATES: usize = 4;

/// Something the caller should log once; the decoder goes on.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Warning {
    /// Packets are not the size the metadata implies: the metadata is for another sensor
    /// or configuration. `fits` lists formats (profile, channels) of that size.
    PacketSizeMismatch {
        /// Size the metadata implies, bytes.
        expected_bytes: usize,
        /// Size of the packet, bytes.
        found_bytes: usize,
        /// The metadata's profile.
        profile: Profile,
        /// The metadata's channel count.
        channels: u16,
        /// Formats with 16 columns per packet whose packets have `found_bytes`.
        fits: [Option<(Profile, u16)>; MAX_SIZE_CANDIDATES],
    },
    /// The packets' serial number is not the metadata's.
    SerialMismatch {
        /// Serial in the metadata.
        metadata: u64,
        /// Serial in the packet.
        packet: u64,
    },
    /// The first packet's init id is not the metadata's: the sensor re-initialized after
    /// the metadata was read (harmless if its configuration did not change).
    InitIdDiffers {
        /// Init id in the metadata.
        metadata: u32,
        /// Init id in the packet.
        packet: u32,
    },
    /// A column's measurement id is beyond the metadata's columns per frame: the lidar
    /// mode of the metadata is not the sensor's.
    MeasurementIdOutOfRange {
        /// Measurement id found.
        measurement_id: u16,
        /// Columns per frame in the metadata.
        columns_per_frame: u16,
    },
    /// A packet failed its CRC-64 check (further failures are only counted).
    CrcMismatch {
        /// CRC in the footer.
        stored: u64,
        /// CRC of the packet.
        computed: u64,
    },
    /// A packet of the right size has a packet type other than lidar (1).
    WrongPacketType {
        /// Packet type found.
        found: u16,
    },
}

impl Warning {
    fn kind(&self) -> u8 {
        match self {
            Warning::PacketSizeMismatch { .. } => 0,
            Warning::SerialMismatch { .. } => 1,
            Warning::InitIdDiffers { .. } => 2,
            Warning::MeasurementIdOutOfRange { .. } => 3,
            Warning::CrcMismatch { .. } => 4,
            Warning::WrongPacketType { .. } => 5,
        }
    }
}

impl fmt::Display for Warning {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Warning::PacketSizeMismatch { expected_bytes, found_bytes, profile, channels, fits } => {
                write!(
                    f,
                    "lidar packets are {found_bytes} bytes but the metadata ({profile}, {channels} channels) \
                     implies {expected_bytes}: the metadata does not match this sensor's packets"
                )?;
                let mut candidates = fits.iter().flatten().peekable();
                if candidates.peek().is_some() {
                    f.write_str("; that size fits")?;
                    for (i, (p, h)) in candidates.enumerate() {
                        write!(f, "{} {p} with {h} channels", if i == 0 { "" } else { "," })?;
                    }
                }
                Ok(())
            }
            Warning::SerialMismatch { metadata, packet } => write!(
                f,
                "packets come from sensor {packet} but the metadata is for sensor {metadata}: \
                 dropping them (its beam angles are another unit's; set check_serial = false to decode anyway)"
            ),
            Warning::InitIdDiffers { metadata, packet } => write!(
                f,
                "packets have init id {packet} but the metadata was read at init id {metadata}: \
                 the sensor re-initialized since (fine unless its configuration changed)"
            ),
            Warning::MeasurementIdOutOfRange { measurement_id, columns_per_frame } => write!(
                f,
                "a column has measurement id {measurement_id} but the metadata has {columns_per_frame} \
                 columns per frame: the metadata's lidar mode is not the sensor's; dropping such packets"
            ),
            Warning::CrcMismatch { stored, computed } => write!(
                f,
                "a lidar packet failed its CRC-64 check (footer {stored:#018x}, computed {computed:#018x}): \
                 dropped; further failures are counted in rejected.crc_mismatch"
            ),
            Warning::WrongPacketType { found } => write!(
                f,
                "a packet of lidar size has packet type {found}, not 1: foreign traffic on the lidar port?"
            ),
        }
    }
}

/// Why an accepted-looking packet was not used.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum DropReason {
    /// Its frame was already emitted (or is older than the open frame).
    LateFrame,
    /// Its packet slot of the frame was already filled.
    Duplicate,
}

/// What [`Decoder::push_packet`] did with a payload: `Points` for a lidar packet added
/// to its frame, `Auxiliary` for a 48-byte IMU packet (counted and skipped, see
/// [`crate::decode_imu`]), `Dropped` for a valid lidar packet not used (counted by
/// [`DropReason`]), `Rejected` for one not valid for this metadata (counted by reason).
pub type PacketOutcome = lidarflow_cloud::PacketOutcome<PacketError, DropReason>;

/// One frame being assembled.
#[derive(Debug, Clone)]
struct Slot {
    open: bool,
    frame_id: u32,
    init_id: u32,
    fields: FrameFields,
    packet_seen: Vec<bool>,
    packets: u32,
    expected_seen: u32,
    invalid_columns: u32,
    first_host_ns: u64,
    last_host_ns: u64,
}

impl Slot {
    fn new(info: &SensorInfo, packets_per_frame: usize) -> Slot {
        Slot {
            open: false,
            frame_id: 0,
            init_id: 0,
            fields: FrameFields::new(info),
            packet_seen: vec![false; packets_per_frame],
            packets: 0,
            expected_seen: 0,
            invalid_columns: 0,
            first_host_ns: 0,
            last_host_ns: 0,
        }
    }

    fn start(&mut self, frame_id: u32, init_id: u32, host_ns: u64) {
        self.open = true;
        self.frame_id = frame_id;
        self.init_id = init_id;
        self.fields.reset();
        self.packet_seen.fill(false);
        self.packets = 0;
        self.expected_seen = 0;
        self.invalid_columns = 0;
        self.first_host_ns = host_ns;
        self.last_host_ns = host_ns;
    }
}

/// One column's non-zero returns as points into `out` (at least `2 × rows` long, or
/// `rows` if not `DUAL`), decoded straight from the column's raw pixel bytes (`PB` bytes
/// per pixel; `decode` gives range mm and reflectivity of the first and second return);
/// returns how many. Branch-free compaction: every return is written, and the count only
/// advances for a non-zero range.
///
/// Stores: a `Point` written field by field costs seven stores (perf: most of this
/// loop's time). So the 4 bytes after `z` (intensity, ring, return index) are written as
/// the pieces of one `u32`, and the last 8 (time offset, cluster, label, sensor) as the
/// pieces of one `u64`; LLVM merges the stores of a word's pieces into one store (four
/// per point). The words start from `row_words` (per row: `ring << 16`) and `tail_base`
/// (0), values read at run time, so the compiler cannot fold the constant parts into
/// separate stores again.
#[inline(always)]
fn column_points<const PB: usize, const DUAL: bool>(
    lut: &[LutEntry],
    row_words: &[u32],
    pixels: &[u8],
    decode: impl Fn(&[u8]) -> (u32, u8, u32, u8),
    tail: u64,
    out: &mut [Point],
) -> usize {
    let mut n = 0usize;
    let point = |e: &LutEntry, r: u32, word: u32| {
        let [x, y, z] = xyz_of(e, r);
        Point {
            x,
            y,
            z,
            intensity: word as u16,
            ring: (word >> 16) as u8,
            return_index: (word >> 24) as u8,
            time_offset_ns: tail as u32,
            cluster: (tail >> 32) as u16,
            label: (tail >> 48) as u8,
            sensor: (tail >> 56) as u8,
        }
    };
    for ((e, &row_word), px) in lut.iter().zip(row_words).zip(pixels.chunks_exact(PB)) {
        let (r, refl, r2, refl2) = decode(px);
        let Some(slot) = out.get_mut(n) else {
            break; // unreachable: `out` holds every return of a column
        };
        *slot = point(e, r, row_word | u32::from(refl));
        n += usize::from(r != 0);
        if DUAL {
            let Some(slot) = out.get_mut(n) else {
                break;
            };
            *slot = point(e, r2, row_word | (1 << 24) | u32::from(refl2));
            n += usize::from(r2 != 0);
        }
    }
    n
}

/// Little-endian u32 at byte `i` of a pixel (`px` is a whole pixel, so in bounds).
#[inline(always)]
fn word(px: &[u8], i: usize) -> u32 {
    let mut w = [0u8; 4];
    if let Some(b) = px.get(i..i + 4) {
        w.copy_from_slice(b);
    }
    u32::from_le_bytes(w)
}

/// Points of column `col` of `fields` into `out` (see [`column_points`]).
fn points_of_column(
    fields: &FrameFields,
    lut: &[LutEntry],
    row_words: &[u32],
    col: usize,
    tail: u64,
    out: &mut [Point],
) -> usize {
    let px = fields.column_pixels(col);
    let t = tail;
    let rng15 = |w: u32| ((w & 0x7FFF) << 3, (w >> 16) as u8);
    match fields.profile() {
        Profile::Legacy => column_points::<12, false>(
            lut,
            row_words,
            px,
            |p| (word(p, 0) & 0xF_FFFF, p[4], 0, 0),
            t,
            out,
        ),
        Profile::Rng19Rfl8Sig16Nir16 => column_points::<12, false>(
            lut,
            row_words,
            px,
            |p| (word(p, 0) & 0x7_FFFF, p[4], 0, 0),
            t,
            out,
        ),
        Profile::Rng19Rfl8Sig16Nir16Dual => column_points::<16, true>(
            lut,
            row_words,
            px,
            |p| {
                let (w0, w1) = (word(p, 0), word(p, 4));
                (
                    w0 & 0x7_FFFF,
                    (w0 >> 24) as u8,
                    w1 & 0x7_FFFF,
                    (w1 >> 24) as u8,
                )
            },
            t,
            out,
        ),
        Profile::Rng15Rfl8Nir8 => column_points::<4, false>(
            lut,
            row_words,
            px,
            |p| {
                let (r, refl) = rng15(word(p, 0));
                (r, refl, 0, 0)
            },
            t,
            out,
        ),
        Profile::Rng15Rfl8Nir8Dual | Profile::FusaRng15Rfl8Nir8Dual => column_points::<8, true>(
            lut,
            row_words,
            px,
            |p| {
                let (r, refl) = rng15(word(p, 0));
                let (r2, refl2) = rng15(word(p, 4));
                (r, refl, r2, refl2)
            },
            t,
            out,
        ),
    }
}

/// Running totals of one close call.
#[derive(Default)]
struct Emitted {
    points: u32,
    frames: u32,
}

/// Decodes lidar packets of one sensor into points and assembles frames.
///
/// Pure: bytes and a host time in, points out through a [`FrameSink`]. Frames are
/// assembled by frame id in two reusable image buffers (the open frame and the next),
/// so packets reordered within a frame or across its boundary land where they belong,
/// and the emitted frame is the same whatever the arrival order. After construction it
/// allocates nothing.
#[derive(Debug, Clone)]
pub struct Decoder {
    format: PacketFormat,
    imu_profile: ImuProfile,
    rows: usize,
    columns: usize,
    columns_per_packet: usize,
    check_crc: bool,
    check_serial: bool,
    reorder_window: u32,
    metadata_serial: u64,
    metadata_init_id: u32,
    lut: XyzLut,
    /// One column's points, reused (2 returns × H).
    column_points: Vec<Point>,
    /// Per row, a point's bytes 12..16 before the reflectivity is added: `ring << 16`
    /// (see [`column_points`]).
    row_words: Vec<u32>,
    /// A point's bytes 16..24 before the time offset is added: cluster, label and
    /// sensor, all 0 (kept as data, see [`column_points`]).
    tail_base: u64,
    in_window: Vec<bool>,
    expected_packet: Vec<bool>,
    expected_packets: u32,

    slots: [Slot; 2],
    oldest: usize,
    last_init_id: Option<u32>,
    last_emitted_frame_id: Option<u32>,
    consecutive_late: u32,
    /// How far back in time a late packet's columns must be to restart the stream at
    /// once, ns ([`STREAM_RESTART_BACK_FRAMES`] frame periods).
    restart_back_ns: u64,
    /// The newest column timestamp of an accepted packet, ns (0: none yet).
    newest_column_ns: u64,
    next_index: u64,

    counters: Counters,
    pending_warnings: [Option<Warning>; 6],
    warned: u8,
}

impl Decoder {
    /// Validate `info` and `config`, and build the XYZ table and frame buffers.
    pub fn new(info: &SensorInfo, config: DecoderConfig) -> Result<Decoder, ConfigError> {
        info.validate()?;
        let format = PacketFormat::new(
            info.profile,
            info.header_type,
            usize::from(info.pixels_per_column),
            usize::from(info.columns_per_packet),
        );
        let check_crc = match config.crc {
            CrcCheck::Never => false,
            CrcCheck::Always if !format.has_crc_footer() => {
                return Err(ConfigError::NoCrcInFormat {
                    profile: info.profile,
                })
            }
            CrcCheck::Always => true,
            CrcCheck::Auto => {
                format.has_crc_footer()
                    && info
                        .firmware_version
                        .is_some_and(|v| v >= FIRST_CRC_FIRMWARE)
            }
        };
        let columns = usize::from(info.columns_per_frame);
        let columns_per_packet = usize::from(info.columns_per_packet);
        let packets_per_frame = columns / columns_per_packet;
        if config.reorder_window_packets as usize >= packets_per_frame {
            return Err(ConfigError::ReorderWindow {
                value: config.reorder_window_packets,
                packets_per_frame: packets_per_frame as u32,
            });
        }
        // column_window is inclusive and wraps when first > last.
        let (first, last) = (
            usize::from(info.column_window.0),
            usize::from(info.column_window.1),
        );
        let in_window: Vec<bool> = (0..columns)
            .map(|c| {
                if first <= last {
                    (first..=last).contains(&c)
                } else {
                    c >= first || c <= last
                }
            })
            .collect();
        let expected_packet: Vec<bool> = (0..packets_per_frame)
            .map(|p| {
                in_window[p * columns_per_packet..(p + 1) * columns_per_packet]
                    .iter()
                    .any(|&c| c)
            })
            .collect();
        let expected_packets = expected_packet.iter().filter(|&&e| e).count() as u32;
        Ok(Decoder {
            format,
            imu_profile: info.imu_profile,
            rows: usize::from(info.pixels_per_column),
            columns,
            columns_per_packet,
            check_crc,
            check_serial: config.check_serial,
            reorder_window: config.reorder_window_packets,
            metadata_serial: info.serial_number,
            metadata_init_id: info.init_id,
            lut: XyzLut::new(info).mounted(config.mount.as_ref()),
            column_points: vec![Point::default(); 2 * usize::from(info.pixels_per_column)],
            row_words: (0..u32::from(info.pixels_per_column))
                .rev()
                .map(|ring| (ring & 0xFF) << 16)
                .collect(),
            tail_base: 0,
            in_window,
            expected_packet,
            expected_packets,
            slots: [
                Slot::new(info, packets_per_frame),
                Slot::new(info, packets_per_frame),
            ],
            oldest: 0,
            last_init_id: None,
            last_emitted_frame_id: None,
            consecutive_late: 0,
            newest_column_ns: 0,
            restart_back_ns: info
                .fps()
                .filter(|&fps| fps > 0)
                .map_or(STREAM_RESTART_BACK_NS, |fps| {
                    STREAM_RESTART_BACK_FRAMES * 1_000_000_000 / u64::from(fps)
                }),
            next_index: 0,
            counters: Counters::default(),
            pending_warnings: [None; 6],
            warned: 0,
        })
    }

    /// The lidar packet geometry from the metadata.
    pub fn packet_format(&self) -> &PacketFormat {
        &self.format
    }

    /// The XYZ table.
    pub fn lut(&self) -> &XyzLut {
        &self.lut
    }

    /// Whether packets' CRC-64 is checked.
    pub fn checks_crc(&self) -> bool {
        self.check_crc
    }

    /// Packets a whole frame has within the column window.
    pub fn expected_packets_per_frame(&self) -> u32 {
        self.expected_packets
    }

    /// Totals so far.
    pub fn counters(&self) -> &Counters {
        &self.counters
    }

    /// The next pending warning, oldest first; each kind is raised at most once.
    pub fn take_warning(&mut self) -> Option<Warning> {
        let i = self.pending_warnings.iter().position(Option::is_some)?;
        let w = self.pending_warnings[i].take();
        self.pending_warnings[i..].rotate_left(1);
        w
    }

    fn warn(&mut self, warning: Warning) {
        let bit = 1u8 << warning.kind();
        if self.warned & bit != 0 {
            return;
        }
        self.warned |= bit;
        if let Some(slot) = self.pending_warnings.iter_mut().find(|w| w.is_none()) {
            *slot = Some(warning);
        }
    }

    fn reject(&mut self, error: PacketError) -> PacketOutcome {
        self.counters.rejected.count(error);
        PacketOutcome::Rejected(error)
    }

    fn size_mismatch(&self, found: usize) -> Warning {
        let mut fits = [None; MAX_SIZE_CANDIDATES];
        let mut n = 0;
        for profile in Profile::ALL {
            if profile == Profile::FusaRng15Rfl8Nir8Dual {
                continue; // same size as RNG15_RFL8_NIR8_DUAL
            }
            for h in [16u16, 32, 64, 128] {
                let size = PacketFormat::new(profile, self.format.header_type, usize::from(h), 16)
                    .packet_bytes;
                if size == found && n < MAX_SIZE_CANDIDATES {
                    fits[n] = Some((profile, h));
                    n += 1;
                }
            }
        }
        Warning::PacketSizeMismatch {
            expected_bytes: self.format.packet_bytes,
            found_bytes: found,
            profile: self.format.profile,
            channels: self.rows as u16,
            fits,
        }
    }

    /// Signed distance from frame id `from` to `to`, modulo the id width.
    fn frame_diff(&self, from: u32, to: u32) -> i64 {
        if self.format.frame_id_bits() == 32 {
            i64::from(to.wrapping_sub(from) as i32)
        } else {
            i64::from((to.wrapping_sub(from) & 0xFFFF) as u16 as i16)
        }
    }

    /// Decode one UDP payload (a lidar or IMU packet) received at `host_time_ns`.
    /// Frames it completes are written to `sink`.
    pub fn push_packet(
        &mut self,
        payload: &[u8],
        host_time_ns: u64,
        sink: &mut impl FrameSink,
    ) -> PacketOutcome {
        if payload.len() != self.format.packet_bytes {
            if payload.len() == IMU_PACKET_BYTES && self.imu_profile == ImuProfile::Legacy {
                self.counters.imu_packets += 1;
                return PacketOutcome::Auxiliary;
            }
            let warning = self.size_mismatch(payload.len());
            self.warn(warning);
            return self.reject(PacketError::WrongLength {
                expected: self.format.packet_bytes,
                found: payload.len(),
            });
        }
        let packet = match LidarPacket::parse(&self.format, payload) {
            Ok(p) => p,
            Err(e) => {
                if let PacketError::WrongPacketType { found } = e {
                    self.warn(Warning::WrongPacketType { found });
                }
                return self.reject(e);
            }
        };
        if self.check_crc {
            self.counters.crc_checked += 1;
            if let Err(e) = packet.crc_ok() {
                if let PacketError::CrcMismatch { stored, computed } = e {
                    self.warn(Warning::CrcMismatch { stored, computed });
                }
                return self.reject(e);
            }
        }
        if self.check_serial && self.metadata_serial != 0 {
            if let Some(serial) = packet.serial_number() {
                if serial != self.metadata_serial {
                    self.warn(Warning::SerialMismatch {
                        metadata: self.metadata_serial,
                        packet: serial,
                    });
                    return self.reject(PacketError::SerialMismatch {
                        expected: self.metadata_serial,
                        found: serial,
                    });
                }
            }
        }

        for c in 0..self.columns_per_packet {
            let mid = packet.column(c).map_or(0, |col| col.measurement_id());
            if usize::from(mid) >= self.columns {
                let columns_per_frame = self.columns as u16;
                self.warn(Warning::MeasurementIdOutOfRange {
                    measurement_id: mid,
                    columns_per_frame,
                });
                return self.reject(PacketError::MeasurementIdOutOfRange {
                    measurement_id: mid,
                    columns_per_frame,
                });
            }
        }

        let mut emitted = Emitted::default();
        let init_id = packet.init_id().unwrap_or(0);
        if let Some(init) = packet.init_id() {
            match self.last_init_id {
                None => {
                    if self.metadata_init_id != 0 && init != self.metadata_init_id {
                        self.warn(Warning::InitIdDiffers {
                            metadata: self.metadata_init_id,
                            packet: init,
                        });
                    }
                }
                Some(previous) if previous != init => {
                    self.close_all(FrameEnd::InitIdChanged, sink, &mut emitted);
                    self.last_emitted_frame_id = None;
                    self.newest_column_ns = 0;
                    self.counters.init_id_changes += 1;
                }
                Some(_) => {}
            }
            self.last_init_id = Some(init);
        }

        let frame_id = packet.frame_id();
        // Invalid columns may carry no timestamp: the packet's newest one stands for it.
        let column_ns = (0..self.columns_per_packet)
            .filter_map(|c| packet.column(c))
            .map(|c| c.timestamp_ns())
            .max()
            .unwrap_or(0);
        let slot = match self.route(frame_id, init_id, host_time_ns, sink, &mut emitted) {
            Some(slot) => slot,
            None => {
                self.consecutive_late += 1;
                let limit =
                    LATE_FRAMES_BEFORE_RESET.saturating_mul(self.slots[0].packet_seen.len() as u32);
                let went_back_in_time = column_ns != 0
                    && self.newest_column_ns.saturating_sub(column_ns) > self.restart_back_ns;
                if self.consecutive_late <= limit && !went_back_in_time {
                    self.counters.late_packets += 1;
                    return PacketOutcome::Dropped(DropReason::LateFrame);
                }
                // The stream went back in time for good: start over from this packet.
                self.counters.stream_resets += 1;
                self.newest_column_ns = 0;
                self.close_all(FrameEnd::NextFrame, sink, &mut emitted);
                self.last_emitted_frame_id = None;
                match self.route(frame_id, init_id, host_time_ns, sink, &mut emitted) {
                    Some(slot) => slot,
                    None => return PacketOutcome::Dropped(DropReason::LateFrame),
                }
            }
        };
        self.consecutive_late = 0;
        self.newest_column_ns = self.newest_column_ns.max(column_ns);

        if !self.add_packet(slot, &packet, host_time_ns) {
            return if emitted.frames > 0 {
                PacketOutcome::Points {
                    points: emitted.points,
                    frames_finished: emitted.frames,
                }
            } else {
                PacketOutcome::Dropped(DropReason::Duplicate)
            };
        }
        self.counters.lidar_packets += 1;

        let oldest = self.oldest;
        let newer = 1 - oldest;
        if self.slots[slot].expected_seen >= self.expected_packets {
            if slot == newer {
                // The next frame completed before the open one: that one lost packets.
                self.close(oldest, FrameEnd::NextFrame, sink, &mut emitted);
            }
            self.close(slot, FrameEnd::Complete, sink, &mut emitted);
            if slot == oldest && self.slots[newer].open {
                self.oldest = newer;
            }
        } else if slot == newer && self.slots[newer].packets >= self.reorder_window {
            self.close(oldest, FrameEnd::NextFrame, sink, &mut emitted);
            self.oldest = newer;
        }
        PacketOutcome::Points {
            points: emitted.points,
            frames_finished: emitted.frames,
        }
    }

    /// The slot for a packet of `frame_id`, opening (and closing) frames as needed;
    /// `None` for a late packet.
    fn route(
        &mut self,
        frame_id: u32,
        init_id: u32,
        host_ns: u64,
        sink: &mut impl FrameSink,
        emitted: &mut Emitted,
    ) -> Option<usize> {
        let oldest = self.oldest;
        let newer = 1 - oldest;
        if !self.slots[oldest].open {
            if let Some(last) = self.last_emitted_frame_id {
                if self.frame_diff(last, frame_id) <= 0 {
                    return None;
                }
            }
            self.slots[oldest].start(frame_id, init_id, host_ns);
            return Some(oldest);
        }
        let open_id = self.slots[oldest].frame_id;
        let ahead = self.frame_diff(open_id, frame_id);
        if ahead == 0 {
            return Some(oldest);
        }
        if ahead < 0 {
            return None;
        }
        if !self.slots[newer].open {
            if self.reorder_window == 0 {
                self.close(oldest, FrameEnd::NextFrame, sink, emitted);
                self.slots[oldest].start(frame_id, init_id, host_ns);
                return Some(oldest);
            }
            self.slots[newer].start(frame_id, init_id, host_ns);
            return Some(newer);
        }
        let next_ahead = self.frame_diff(self.slots[newer].frame_id, frame_id);
        if next_ahead == 0 {
            return Some(newer);
        }
        if next_ahead < 0 {
            // Between the open frame and the next: a frame we already gave up on.
            return None;
        }
        // Beyond the next frame: the open one is over; the next becomes the open one.
        self.close(oldest, FrameEnd::NextFrame, sink, emitted);
        self.oldest = newer;
        self.slots[oldest].start(frame_id, init_id, host_ns);
        Some(oldest)
    }

    /// Write the packet's columns into `slot` (measurement ids already checked below W);
    /// `false` if it is a duplicate.
    fn add_packet(&mut self, slot: usize, packet: &LidarPacket<'_>, host_ns: u64) -> bool {
        let w = self.columns;
        let first_mid = packet
            .column(0)
            .map_or(0, |c| usize::from(c.measurement_id()));
        let index =
            (first_mid / self.columns_per_packet).min(self.expected_packet.len().saturating_sub(1));
        let s = &mut self.slots[slot];
        if s.packet_seen[index] {
            self.counters.duplicate_packets += 1;
            return false;
        }
        s.packet_seen[index] = true;
        if self.expected_packet[index] {
            s.expected_seen += 1;
        }
        s.packets += 1;
        s.last_host_ns = host_ns;
        for c in 0..self.columns_per_packet {
            let Some(column) = packet.column(c) else {
                break;
            };
            let mid = usize::from(column.measurement_id());
            if mid >= w {
                continue; // rejected before routing; kept for safety
            }
            let status = column.status();
            if status & 1 == 0 {
                if self.in_window[mid] {
                    s.invalid_columns += 1;
                    self.counters.invalid_columns += 1;
                }
                continue;
            }
            s.fields
                .write_column(mid, column.timestamp_ns(), status, column.pixel_bytes());
        }
        true
    }

    /// Close every open frame, oldest first.
    fn close_all(&mut self, end: FrameEnd, sink: &mut impl FrameSink, emitted: &mut Emitted) {
        let oldest = self.oldest;
        self.close(oldest, end, sink, emitted);
        self.close(1 - oldest, end, sink, emitted);
        self.oldest = 0;
    }

    /// Emit the frame in `slot` (if open): points, fields, summary.
    fn close(
        &mut self,
        slot: usize,
        end: FrameEnd,
        sink: &mut impl FrameSink,
        emitted: &mut Emitted,
    ) {
        let rows = self.rows;
        let s = &mut self.slots[slot];
        if !s.open {
            return;
        }
        s.open = false;
        s.fields.zero_unfilled();
        let fields = &s.fields;

        let mut first_ns = u64::MAX;
        let mut last_ns = 0;
        let mut missing_columns = 0u32;
        for col in 0..self.columns {
            if fields.filled[col] {
                first_ns = first_ns.min(fields.timestamp_ns[col]);
                last_ns = last_ns.max(fields.timestamp_ns[col]);
            } else if self.in_window[col] {
                missing_columns += 1;
            }
        }
        if first_ns == u64::MAX {
            first_ns = 0;
        }

        let mut points = 0usize;
        let mut overflow = 0usize;
        let mut zero = 0u32;
        let lut = self.lut.entries();
        let row_words = &self.row_words;
        let tail_base = self.tail_base;
        let dual = fields.profile().is_dual();
        let buf = &mut self.column_points;
        let per_column = rows * (1 + usize::from(dual));
        for col in 0..self.columns {
            if !fields.filled[col] {
                continue;
            }
            let time_offset_ns = u32::try_from(fields.timestamp_ns[col].saturating_sub(first_ns))
                .unwrap_or(u32::MAX);
            let lut_col = &lut[col * rows..(col + 1) * rows];
            let write = |out: &mut [Point]| {
                let tail = u64::from(time_offset_ns) | tail_base;
                points_of_column(fields, lut_col, row_words, col, tail, out)
            };
            let room = sink.spare();
            let n = if room.len() >= per_column {
                let n = write(room);
                sink.commit(n);
                points += n;
                n
            } else {
                let n = write(buf);
                let taken = sink.push_slice(&buf[..n]).min(n);
                points += taken;
                overflow += n - taken;
                n
            };
            zero += (per_column - n) as u32;
        }

        let missing_packets = self.expected_packets.saturating_sub(s.expected_seen);
        let info = FrameInfo {
            index: self.next_index,
            frame_id: s.frame_id,
            init_id: s.init_id,
            first_column_ns: first_ns,
            last_column_ns: last_ns,
            first_packet_host_ns: s.first_host_ns,
            last_packet_host_ns: s.last_host_ns,
            points,
            overflow_points: overflow,
            zero_range_returns: zero,
            packets: s.packets,
            expected_packets: self.expected_packets,
            missing_packets,
            missing_columns,
            invalid_columns: s.invalid_columns,
            partial: missing_columns > 0 || missing_packets > 0,
            end,
        };
        sink.fields(&s.fields, &info);
        sink.finish(&info);

        self.next_index += 1;
        self.last_emitted_frame_id = Some(s.frame_id);
        let c = &mut self.counters;
        c.frames += 1;
        c.partial_frames += u64::from(info.partial);
        c.points += points as u64;
        c.overflow_points += overflow as u64;
        c.zero_range_returns += u64::from(zero);
        c.missing_columns += u64::from(missing_columns);
        c.missing_packets += u64::from(missing_packets);
        emitted.points = emitted.points.saturating_add(points as u32);
        emitted.frames += 1;
    }

    /// End of input: emit the open frames (flagged partial if incomplete). Returns the
    /// number of frames emitted.
    pub fn flush(&mut self, sink: &mut impl FrameSink) -> u32 {
        let mut emitted = Emitted::default();
        self.close_all(FrameEnd::EndOfInput, sink, &mut emitted);
        emitted.frames
    }
}
