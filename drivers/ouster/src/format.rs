//! Packet layouts: profiles, headers, columns and pixels (spec §2.1–2.4, ouster-sdk
//! `parsing.cpp`), as borrowed views over the UDP payload.

use std::fmt;

use crate::crc::crc64_xz;

/// Lidar packet profile (`udp_profile_lidar`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Profile {
    /// FW ≤ 2.1 layout: no packet header, 16-byte column header, 4-byte column status footer.
    Legacy,
    /// Single return, 12 bytes per pixel (FW ≥ 2.2 default).
    Rng19Rfl8Sig16Nir16,
    /// Two returns, 16 bytes per pixel.
    Rng19Rfl8Sig16Nir16Dual,
    /// Low data rate, single return, 4 bytes per pixel (range in 8 mm steps).
    Rng15Rfl8Nir8,
    /// Low data rate, two returns, 8 bytes per pixel.
    Rng15Rfl8Nir8Dual,
    /// The functional-safety variant of [`Profile::Rng15Rfl8Nir8Dual`] (FUSA header).
    FusaRng15Rfl8Nir8Dual,
}

impl Profile {
    /// Every supported profile.
    pub const ALL: [Profile; 6] = [
        Profile::Legacy,
        Profile::Rng19Rfl8Sig16Nir16,
        Profile::Rng19Rfl8Sig16Nir16Dual,
        Profile::Rng15Rfl8Nir8,
        Profile::Rng15Rfl8Nir8Dual,
        Profile::FusaRng15Rfl8Nir8Dual,
    ];

    /// The metadata name, e.g. "RNG19_RFL8_SIG16_NIR16".
    pub fn name(self) -> &'static str {
        match self {
            Profile::Legacy => "LEGACY",
            Profile::Rng19Rfl8Sig16Nir16 => "RNG19_RFL8_SIG16_NIR16",
            Profile::Rng19Rfl8Sig16Nir16Dual => "RNG19_RFL8_SIG16_NIR16_DUAL",
            Profile::Rng15Rfl8Nir8 => "RNG15_RFL8_NIR8",
            Profile::Rng15Rfl8Nir8Dual => "RNG15_RFL8_NIR8_DUAL",
            Profile::FusaRng15Rfl8Nir8Dual => "FUSA_RNG15_RFL8_NIR8_DUAL",
        }
    }

    /// The profile with metadata name `name`.
    pub fn from_name(name: &str) -> Option<Profile> {
        Profile::ALL.into_iter().find(|p| p.name() == name)
    }

    /// Bytes per pixel (channel data block).
    pub fn pixel_bytes(self) -> usize {
        match self {
            Profile::Legacy | Profile::Rng19Rfl8Sig16Nir16 => 12,
            Profile::Rng19Rfl8Sig16Nir16Dual => 16,
            Profile::Rng15Rfl8Nir8 => 4,
            Profile::Rng15Rfl8Nir8Dual | Profile::FusaRng15Rfl8Nir8Dual => 8,
        }
    }

    /// Whether pixels carry a second return.
    pub fn is_dual(self) -> bool {
        matches!(
            self,
            Profile::Rng19Rfl8Sig16Nir16Dual
                | Profile::Rng15Rfl8Nir8Dual
                | Profile::FusaRng15Rfl8Nir8Dual
        )
    }

    /// Whether pixels carry SIGNAL (the low-data-rate profiles do not).
    pub fn has_signal(self) -> bool {
        matches!(
            self,
            Profile::Legacy | Profile::Rng19Rfl8Sig16Nir16 | Profile::Rng19Rfl8Sig16Nir16Dual
        )
    }

    /// Decode pixel bytes (at least [`pixel_bytes`](Self::pixel_bytes) long; shorter is
    /// read as zero-padded) into field values, upshifts applied (spec §2.4).
    pub fn decode_pixel(self, bytes: &[u8]) -> Pixel {
        let mut b = [0u8; 16];
        let n = bytes.len().min(16);
        b[..n].copy_from_slice(&bytes[..n]);
        let w0 = u32::from_le_bytes([b[0], b[1], b[2], b[3]]);
        let w1 = u32::from_le_bytes([b[4], b[5], b[6], b[7]]);
        let u16_at = |i: usize| u16::from_le_bytes([b[i], b[i + 1]]);
        let mut p = Pixel::default();
        match self {
            Profile::Legacy => {
                p.range_mm = w0 & 0xF_FFFF;
                p.flags = (w0 >> 28) as u8;
                p.reflectivity = b[4];
                p.signal = u16_at(6);
                p.near_ir = u16_at(8);
            }
            Profile::Rng19Rfl8Sig16Nir16 => {
                p.range_mm = w0 & 0x7_FFFF;
                p.flags = ((w0 >> 19) & 0x1F) as u8;
                p.reflectivity = b[4];
                p.signal = u16_at(6);
                p.near_ir = u16_at(8);
            }
            Profile::Rng19Rfl8Sig16Nir16Dual => {
                p.range_mm = w0 & 0x7_FFFF;
                p.flags = ((w0 >> 19) & 0x1F) as u8;
                p.reflectivity = (w0 >> 24) as u8;
                p.range2_mm = w1 & 0x7_FFFF;
                p.flags2 = ((w1 >> 19) & 0x1F) as u8;
                p.reflectivity2 = (w1 >> 24) as u8;
                p.signal = u16_at(8);
                p.signal2 = u16_at(10);
                p.near_ir = u16_at(12);
            }
            Profile::Rng15Rfl8Nir8 => {
                p.range_mm = (w0 & 0x7FFF) << 3;
                p.flags = ((w0 >> 15) & 1) as u8;
                p.reflectivity = (w0 >> 16) as u8;
                p.near_ir = ((w0 >> 24) as u16) << 4;
            }
            Profile::Rng15Rfl8Nir8Dual | Profile::FusaRng15Rfl8Nir8Dual => {
                p.range_mm = (w0 & 0x7FFF) << 3;
                p.flags = ((w0 >> 15) & 1) as u8;
                p.reflectivity = (w0 >> 16) as u8;
                p.near_ir = ((w0 >> 24) as u16) << 4;
                p.range2_mm = (w1 & 0x7FFF) << 3;
                p.flags2 = ((w1 >> 15) & 1) as u8;
                p.reflectivity2 = (w1 >> 16) as u8;
            }
        }
        p
    }
}

impl fmt::Display for Profile {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

/// One pixel's fields, as ouster-sdk stores them (range in mm after any upshift).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct Pixel {
    /// First (strongest) return range, mm; 0 = no return.
    pub range_mm: u32,
    /// First return reflectivity (calibrated, 0..=255).
    pub reflectivity: u8,
    /// First return signal, photons.
    pub signal: u16,
    /// Ambient near-infrared, photons (×16 in low-data-rate profiles, as the SDK stores it).
    pub near_ir: u16,
    /// First return flags.
    pub flags: u8,
    /// Second return range, mm (dual profiles).
    pub range2_mm: u32,
    /// Second return reflectivity.
    pub reflectivity2: u8,
    /// Second return signal.
    pub signal2: u16,
    /// Second return flags.
    pub flags2: u8,
}

/// IMU packet profile (`udp_profile_imu`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum ImuProfile {
    /// 48-byte packets (spec §2.8).
    Legacy,
    /// Header + NMEA + measurements (FW 3.2+). Not recognized by the decoder: such
    /// packets count as `wrong_length`, so filter IMU packets by port (7503) first.
    Accel32Gyro32Nmea,
}

/// Lidar packet header layout.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum HeaderType {
    /// u16 packet type, u16 frame id, u24 init id, u40 serial (FW 2.2–3.1 default).
    Standard,
    /// u8 packet type, u24 init id, u32 frame id, serial at byte 11 (functional safety).
    Fusa,
}

/// Payload length of a legacy IMU packet, bytes.
pub const IMU_PACKET_BYTES: usize = 48;
/// `packet_type` of lidar packets in non-legacy headers.
pub const LIDAR_PACKET_TYPE: u16 = 1;

/// Byte geometry of lidar packets of one configuration (spec §2.1).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct PacketFormat {
    /// Pixel layout.
    pub profile: Profile,
    /// Header layout (ignored for [`Profile::Legacy`], which has no packet header).
    pub header_type: HeaderType,
    /// Rows (H).
    pub pixels_per_column: usize,
    /// Columns per packet.
    pub columns_per_packet: usize,
    /// Packet header, bytes (0 legacy, 32 otherwise).
    pub packet_header_bytes: usize,
    /// Column header, bytes (16 legacy, 12 otherwise).
    pub column_header_bytes: usize,
    /// Column footer, bytes (4 legacy: the status word; 0 otherwise).
    pub column_footer_bytes: usize,
    /// Packet footer, bytes (0 legacy, 32 otherwise).
    pub packet_footer_bytes: usize,
    /// One column, bytes.
    pub column_bytes: usize,
    /// The whole packet, bytes.
    pub packet_bytes: usize,
}

impl PacketFormat {
    /// Geometry for `profile` with `pixels_per_column` rows and `columns_per_packet` columns.
    pub fn new(
        profile: Profile,
        header_type: HeaderType,
        pixels_per_column: usize,
        columns_per_packet: usize,
    ) -> PacketFormat {
        let legacy = profile == Profile::Legacy;
        let packet_header_bytes = if legacy { 0 } else { 32 };
        let column_header_bytes = if legacy { 16 } else { 12 };
        let column_footer_bytes = if legacy { 4 } else { 0 };
        let packet_footer_bytes = if legacy { 0 } else { 32 };
        let column_bytes =
            column_header_bytes + pixels_per_column * profile.pixel_bytes() + column_footer_bytes;
        PacketFormat {
            profile,
            header_type,
            pixels_per_column,
            columns_per_packet,
            packet_header_bytes,
            column_header_bytes,
            column_footer_bytes,
            packet_footer_bytes,
            column_bytes,
            packet_bytes: packet_header_bytes
                + columns_per_packet * column_bytes
                + packet_footer_bytes,
        }
    }

    /// Whether the frame id is 32 bits wide (FUSA header) rather than 16.
    pub fn frame_id_bits(&self) -> u32 {
        if self.profile != Profile::Legacy && self.header_type == HeaderType::Fusa {
            32
        } else {
            16
        }
    }

    /// Whether packets of this format can carry a CRC-64 footer: every non-legacy,
    /// non-FUSA format (parsing.cpp `PacketFormat::crc`); FW ≥ 3.0 fills it.
    pub fn has_crc_footer(&self) -> bool {
        self.profile != Profile::Legacy
            && self.profile != Profile::FusaRng15Rfl8Nir8Dual
            && self.header_type != HeaderType::Fusa
    }
}

/// Why a payload was not accepted as a lidar packet.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
pub enum PacketError {
    /// Length is neither the configured lidar packet size nor an IMU packet.
    #[error("payload is {found} bytes; lidar packets of this sensor are {expected} bytes")]
    WrongLength {
        /// Configured lidar packet size.
        expected: usize,
        /// Payload length.
        found: usize,
    },
    /// The header's packet type is not a lidar packet's (1).
    #[error("packet type {found} is not a lidar packet (1)")]
    WrongPacketType {
        /// Packet type found.
        found: u16,
    },
    /// The CRC-64 footer does not match the packet.
    #[error("CRC-64 mismatch: footer says {stored:#018x}, packet hashes to {computed:#018x}")]
    CrcMismatch {
        /// CRC in the footer.
        stored: u64,
        /// CRC computed over the packet.
        computed: u64,
    },
    /// A column's measurement id is beyond the metadata's columns per frame.
    #[error("measurement id {measurement_id} is beyond the {columns_per_frame} columns per frame of the metadata")]
    MeasurementIdOutOfRange {
        /// Measurement id found.
        measurement_id: u16,
        /// Columns per frame in the metadata.
        columns_per_frame: u16,
    },
    /// The packet's serial number is not the metadata's.
    #[error("packet is from sensor {found}, the metadata is for sensor {expected}")]
    SerialMismatch {
        /// Serial number in the metadata.
        expected: u64,
        /// Serial number in the packet.
        found: u64,
    },
}

fn u16_at(b: &[u8], i: usize) -> u16 {
    u16::from_le_bytes([b[i], b[i + 1]])
}

fn u32_at(b: &[u8], i: usize) -> u32 {
    u32::from_le_bytes([b[i], b[i + 1], b[i + 2], b[i + 3]])
}

fn u64_at(b: &[u8], i: usize) -> u64 {
    let mut w = [0u8; 8];
    w.copy_from_slice(&b[i..i + 8]);
    u64::from_le_bytes(w)
}

/// A lidar packet of known length, borrowed from the payload.
#[derive(Debug, Clone, Copy)]
pub struct LidarPacket<'a> {
    format: PacketFormat,
    bytes: &'a [u8],
}

impl<'a> LidarPacket<'a> {
    /// View `payload` as a lidar packet of `format`: the length must match, and a
    /// non-legacy packet type must be 1. Nothing else is checked (see [`Self::crc_ok`]).
    pub fn parse(format: &PacketFormat, payload: &'a [u8]) -> Result<LidarPacket<'a>, PacketError> {
        if payload.len() != format.packet_bytes {
            return Err(PacketError::WrongLength {
                expected: format.packet_bytes,
                found: payload.len(),
            });
        }
        let packet = LidarPacket {
            format: *format,
            bytes: payload,
        };
        if let Some(kind) = packet.packet_type() {
            if kind != LIDAR_PACKET_TYPE {
                return Err(PacketError::WrongPacketType { found: kind });
            }
        }
        Ok(packet)
    }

    /// The whole payload.
    pub fn bytes(&self) -> &'a [u8] {
        self.bytes
    }

    fn fusa(&self) -> bool {
        self.format.frame_id_bits() == 32
    }

    fn legacy(&self) -> bool {
        self.format.profile == Profile::Legacy
    }

    /// Packet type; `None` for legacy packets (no header).
    pub fn packet_type(&self) -> Option<u16> {
        if self.legacy() {
            None
        } else if self.fusa() {
            Some(u16::from(self.bytes[0]))
        } else {
            Some(u16_at(self.bytes, 0))
        }
    }

    /// Frame id: the header's (u16, or u32 with the FUSA header), or column 0's for legacy.
    pub fn frame_id(&self) -> u32 {
        if self.legacy() {
            u32::from(u16_at(self.bytes, 10))
        } else if self.fusa() {
            u32_at(self.bytes, 4)
        } else {
            u32::from(u16_at(self.bytes, 2))
        }
    }

    /// Initialization id (u24); `None` for legacy packets.
    pub fn init_id(&self) -> Option<u32> {
        if self.legacy() {
            return None;
        }
        let at = if self.fusa() { 1 } else { 4 };
        let b = self.bytes;
        Some(u32::from_le_bytes([b[at], b[at + 1], b[at + 2], 0]))
    }

    /// Serial number (u40); `None` for legacy packets.
    pub fn serial_number(&self) -> Option<u64> {
        if self.legacy() {
            return None;
        }
        let at = if self.fusa() { 11 } else { 7 };
        let mut w = [0u8; 8];
        w[..5].copy_from_slice(&self.bytes[at..at + 5]);
        Some(u64::from_le_bytes(w))
    }

    /// Alert flags byte (FW 2.5/3.1+); `None` for legacy packets.
    pub fn alert_flags(&self) -> Option<u8> {
        match (self.legacy(), self.fusa()) {
            (true, _) => None,
            (false, true) => Some(self.bytes[8]),
            (false, false) => Some(self.bytes[12]),
        }
    }

    /// Thermal shutdown status (0 normal, 1 imminent); `None` for legacy packets.
    pub fn thermal_shutdown(&self) -> Option<u8> {
        (!self.legacy()).then(|| self.bytes[18] & 0x0F)
    }

    /// Shot limiting status (0 normal, 1 imminent, 2..9 active); `None` for legacy packets.
    pub fn shot_limiting(&self) -> Option<u8> {
        (!self.legacy()).then(|| self.bytes[19] & 0x0F)
    }

    /// CRC-64 stored in the footer, if this format has one.
    pub fn stored_crc(&self) -> Option<u64> {
        self.format
            .has_crc_footer()
            .then(|| u64_at(self.bytes, self.bytes.len() - 8))
    }

    /// Check the CRC-64 footer: `Ok` if it matches (or the format has none).
    pub fn crc_ok(&self) -> Result<(), PacketError> {
        let Some(stored) = self.stored_crc() else {
            return Ok(());
        };
        let computed = crc64_xz(&self.bytes[..self.bytes.len() - 8]);
        if computed == stored {
            Ok(())
        } else {
            Err(PacketError::CrcMismatch { stored, computed })
        }
    }

    /// Columns in this packet.
    pub fn column_count(&self) -> usize {
        self.format.columns_per_packet
    }

    /// Column `index` (`0..column_count()`); `None` beyond.
    pub fn column(&self, index: usize) -> Option<Column<'a>> {
        if index >= self.format.columns_per_packet {
            return None;
        }
        let start = self.format.packet_header_bytes + index * self.format.column_bytes;
        Some(Column {
            format: self.format,
            bytes: &self.bytes[start..start + self.format.column_bytes],
        })
    }
}

/// One column (measurement block) of a lidar packet.
#[derive(Debug, Clone, Copy)]
pub struct Column<'a> {
    format: PacketFormat,
    bytes: &'a [u8],
}

impl<'a> Column<'a> {
    /// Column timestamp, ns (clock per `timestamp_mode`).
    pub fn timestamp_ns(&self) -> u64 {
        u64_at(self.bytes, 0)
    }

    /// Measurement id: the column's index in the frame, `0..columns_per_frame`.
    pub fn measurement_id(&self) -> u16 {
        u16_at(self.bytes, 8)
    }

    /// Column status as ouster-sdk stores it: the u16 header status, or the legacy u32
    /// footer (`0xFFFFFFFF` valid).
    pub fn status(&self) -> u32 {
        if self.format.profile == Profile::Legacy {
            u32_at(self.bytes, self.bytes.len() - 4)
        } else {
            u32::from(u16_at(self.bytes, 10))
        }
    }

    /// Whether the column holds a measurement (status bit 0).
    pub fn is_valid(&self) -> bool {
        self.status() & 1 == 1
    }

    /// Legacy encoder count (0..90111); `None` for other profiles.
    pub fn encoder_count(&self) -> Option<u32> {
        (self.format.profile == Profile::Legacy).then(|| u32_at(self.bytes, 12))
    }

    /// The pixel bytes, `pixels_per_column × pixel_bytes` long.
    pub fn pixel_bytes(&self) -> &'a [u8] {
        let start = self.format.column_header_bytes;
        &self.bytes[start..self.bytes.len() - self.format.column_footer_bytes]
    }

    /// Pixel `row` decoded; `None` beyond the last row.
    pub fn pixel(&self, row: usize) -> Option<Pixel> {
        let size = self.format.profile.pixel_bytes();
        let bytes = self.pixel_bytes().get(row * size..(row + 1) * size)?;
        Some(self.format.profile.decode_pixel(bytes))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn packet_sizes_match_the_spec_table() {
        // spec §2.1 table: 16 / 32 / 64 / 128 channels.
        let table = [
            (Profile::Legacy, [3392, 6464, 12608, 24896]),
            (Profile::Rng19Rfl8Sig16Nir16, [3328, 6400, 12544, 24832]),
            (Profile::Rng19Rfl8Sig16Nir16Dual, [4352, 8448, 16640, 33024]),
            (Profile::Rng15Rfl8Nir8, [1280, 2304, 4352, 8448]),
            (Profile::Rng15Rfl8Nir8Dual, [2304, 4352, 8448, 16640]),
            (Profile::FusaRng15Rfl8Nir8Dual, [2304, 4352, 8448, 16640]),
        ];
        for (profile, sizes) in table {
            for (h, size) in [16, 32, 64, 128].into_iter().zip(sizes) {
                let header = if profile == Profile::FusaRng15Rfl8Nir8Dual {
                    HeaderType::Fusa
                } else {
                    HeaderType::Standard
                };
                assert_eq!(
                    PacketFormat::new(profile, header, h, 16).packet_bytes,
                    size,
                    "{profile} {h}"
                );
            }
        }
    }

    #[test]
    fn pixel_bit_layouts() {
        // RNG19 single: range bits 0-18, flags 19-23, refl byte 4, signal 6-7, nir 8-9.
        let mut b = [0u8; 12];
        b[..4].copy_from_slice(&(0x7_FFFFu32 | (0x15 << 19) | (0xAB << 24)).to_le_bytes());
        b[4] = 200;
        b[6..8].copy_from_slice(&1234u16.to_le_bytes());
        b[8..10].copy_from_slice(&4321u16.to_le_bytes());
        let p = Profile::Rng19Rfl8Sig16Nir16.decode_pixel(&b);
        assert_eq!(
            (p.range_mm, p.flags, p.reflectivity, p.signal, p.near_ir),
            (0x7_FFFF, 0x15, 200, 1234, 4321)
        );
        // Legacy: 20-bit range, flags in the top nibble.
        let p = Profile::Legacy.decode_pixel(&b);
        assert_eq!(
            (p.range_mm, p.flags),
            ((0x7_FFFF | (0x15 << 19)) & 0xF_FFFF, 0xA)
        );
        // Low data rate: 15-bit range × 8, flag bit 15, refl 16-23, nir 24-31 × 16.
        let w: u32 = 1000 | (1 << 15) | (77 << 16) | (9 << 24);
        let p = Profile::Rng15Rfl8Nir8.decode_pixel(&w.to_le_bytes());
        assert_eq!(
            (p.range_mm, p.flags, p.reflectivity, p.near_ir),
            (8000, 1, 77, 144)
        );
        let mut d = [0u8; 8];
        d[..4].copy_from_slice(&w.to_le_bytes());
        d[4..8].copy_from_slice(&(5u32 | (66 << 16) | (200 << 24)).to_le_bytes());
        let p = Profile::FusaRng15Rfl8Nir8Dual.decode_pixel(&d);
        assert_eq!((p.range2_mm, p.reflectivity2, p.flags2), (40, 66, 0));
        // Dual: second word carries range2/flags2/refl2; signal, signal2, nir at 8, 10, 12.
        let mut d = [0u8; 16];
        d[..4].copy_from_slice(&(10u32 | (3 << 19) | (9 << 24)).to_le_bytes());
        d[4..8].copy_from_slice(&(20u32 | (4 << 19) | (8 << 24)).to_le_bytes());
        d[8..10].copy_from_slice(&100u16.to_le_bytes());
        d[10..12].copy_from_slice(&200u16.to_le_bytes());
        d[12..14].copy_from_slice(&300u16.to_le_bytes());
        let p = Profile::Rng19Rfl8Sig16Nir16Dual.decode_pixel(&d);
        assert_eq!(
            (
                p.range_mm,
                p.flags,
                p.reflectivity,
                p.range2_mm,
                p.flags2,
                p.reflectivity2,
                p.signal,
                p.signal2,
                p.near_ir
            ),
            (10, 3, 9, 20, 4, 8, 100, 200, 300)
        );
    }

    #[test]
    fn short_pixel_bytes_read_as_zero_padded() {
        assert_eq!(
            Profile::Rng19Rfl8Sig16Nir16Dual.decode_pixel(&[]),
            Pixel::default()
        );
    }
}
