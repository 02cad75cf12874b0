//! Shared helpers: the real captures in `../shared/data/ouster`, and a collecting sink.
#![allow(dead_code, clippy::unwrap_used, clippy::expect_used)]

use std::collections::BTreeMap;
use std::fs::File;
use std::io::BufReader;
use std::path::PathBuf;

use lidarflow_ouster::{Field, FrameFields, FrameInfo, FrameSink, Point, PointSink, SensorInfo};
use lidarflow_pcap::{Filter, Reader};
use md5::{Digest, Md5};

/// The five Ouster captures of `../shared/data/README.md` (file stem).
pub const CAPTURES: [&str; 5] = [
    "os1-32_legacy_fw2.1.1_1024x10",
    "os2-128_single_RNG19_fw2.3.0_1024x10",
    "os0-32_dual_fw2.2.0_1024x10",
    "os0-128_lowdata_RNG15_fw2.3.0_1024x10",
    "os1-128_fusa_lowdata_dual_fw3.1_1024x10",
];

/// `../shared/data/ouster`, or `None` (with a message) when this checkout has no data.
pub fn data_dir() -> Option<PathBuf> {
    let dir = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../../shared/data/ouster");
    if dir.is_dir() {
        Some(dir)
    } else {
        eprintln!(
            "SKIPPED: {} not found (real captures live beside the checkout in CI, see shared/data/README.md)",
            dir.display()
        );
        None
    }
}

/// One UDP datagram of a capture.
#[derive(Clone)]
pub struct Datagram {
    pub dst_port: u16,
    pub timestamp_ns: u64,
    pub payload: Vec<u8>,
}

/// A capture: its metadata text, parsed info and every UDP datagram in file order.
pub struct Capture {
    pub name: &'static str,
    pub metadata: String,
    pub info: SensorInfo,
    pub datagrams: Vec<Datagram>,
}

impl Capture {
    /// Lidar datagrams (port 7502) only.
    pub fn lidar(&self) -> Vec<Datagram> {
        self.datagrams
            .iter()
            .filter(|d| d.dst_port == 7502)
            .cloned()
            .collect()
    }
}

pub fn load(dir: &std::path::Path, name: &'static str) -> Capture {
    let metadata = std::fs::read_to_string(dir.join(format!("{name}.json"))).unwrap();
    let info = SensorInfo::from_json(&metadata).unwrap_or_else(|e| panic!("{name}: {e}"));
    let file = File::open(dir.join(format!("{name}.pcap"))).unwrap();
    let mut reader = Reader::new(BufReader::new(file)).unwrap();
    let mut datagrams = Vec::new();
    while let Some(packet) = reader.next_udp(&Filter::ANY) {
        let packet = packet.unwrap();
        datagrams.push(Datagram {
            dst_port: packet.dst.port(),
            timestamp_ns: packet.timestamp_ns,
            payload: packet.payload.to_vec(),
        });
    }
    Capture {
        name,
        metadata,
        info,
        datagrams,
    }
}

pub fn md5_hex(bytes: &[u8]) -> String {
    format!("{:x}", Md5::digest(bytes))
}

/// ouster-sdk digest names → md5 of our fields (STATUS widened to u64 as the SDK's digest).
pub fn digests(fields: &FrameFields) -> BTreeMap<String, String> {
    let mut out = BTreeMap::new();
    let mut buf = Vec::new();
    for field in Field::ALL {
        buf.clear();
        if fields.write_row_major_le(field, &mut buf) {
            out.insert(field.name().to_string(), md5_hex(&buf));
        }
    }
    let ts: Vec<u8> = fields
        .timestamps_ns()
        .iter()
        .flat_map(|t| t.to_le_bytes())
        .collect();
    out.insert("TIMESTAMP".into(), md5_hex(&ts));
    let mid: Vec<u8> = fields
        .measurement_ids()
        .iter()
        .flat_map(|m| m.to_le_bytes())
        .collect();
    out.insert("MEASUREMENT_ID".into(), md5_hex(&mid));
    let status: Vec<u8> = fields
        .statuses()
        .iter()
        .flat_map(|s| u64::from(*s).to_le_bytes())
        .collect();
    out.insert("STATUS".into(), md5_hex(&status));
    out
}

/// Range and reflectivity images (row-major) and return counts of a frame, for checks.
#[derive(Clone, Default)]
pub struct FrameCopy {
    pub rows: usize,
    pub columns: usize,
    pub range: Vec<u32>,
    pub range2: Vec<u32>,
    pub reflectivity: Vec<u8>,
    pub timestamps: Vec<u64>,
    pub filled: Vec<bool>,
}

/// Collects everything: points per frame, infos, digests, image copies.
#[derive(Default)]
pub struct Collect {
    pub current: Vec<Point>,
    pub frames: Vec<Vec<Point>>,
    pub infos: Vec<FrameInfo>,
    pub digests: Vec<BTreeMap<String, String>>,
    pub copies: Vec<FrameCopy>,
}

impl PointSink for Collect {
    fn push(&mut self, point: Point) -> bool {
        self.current.push(point);
        true
    }
}

impl FrameSink for Collect {
    fn fields(&mut self, fields: &FrameFields, _frame: &FrameInfo) {
        self.digests.push(digests(fields));
        let (h, w) = (fields.height(), fields.width());
        let mut copy = FrameCopy {
            rows: h,
            columns: w,
            ..FrameCopy::default()
        };
        for row in 0..h {
            for col in 0..w {
                copy.range.push(fields.value(Field::Range, row, col));
                copy.range2.push(fields.value(Field::Range2, row, col));
                copy.reflectivity
                    .push(fields.value(Field::Reflectivity, row, col) as u8);
            }
        }
        copy.timestamps = fields.timestamps_ns().to_vec();
        copy.filled = (0..w).map(|c| fields.column_filled(c)).collect();
        self.copies.push(copy);
    }

    fn finish(&mut self, frame: &FrameInfo) {
        self.infos.push(*frame);
        self.frames.push(std::mem::take(&mut self.current));
    }
}

/// Synthetic packets: metadata JSON and packets built from field values.
pub mod synth {
    use lidarflow_ouster::{crc64_xz, PacketFormat, Pixel, Profile, SensorInfo};

    pub const SERIAL: u64 = 992_000_000_777;
    pub const INIT_ID: u32 = 4_242_424;

    /// Current-layout metadata for a sensor of `h` channels in `mode` ("1024x10").
    pub fn metadata(
        profile: Profile,
        h: u16,
        mode: &str,
        window: (u16, u16),
        firmware: &str,
    ) -> String {
        let columns: u16 = mode.split('x').next().unwrap().parse().unwrap();
        let altitudes: Vec<f64> = (0..h)
            .map(|r| 20.0 - 40.0 * f64::from(r) / f64::from(h.max(2) - 1))
            .collect();
        let azimuths: Vec<f64> = (0..h)
            .map(|r| [4.2, 1.4, -1.4, -4.2][usize::from(r % 4)])
            .collect();
        let shifts: Vec<i32> = (0..h)
            .map(|r| [12, 4, -4, -12][usize::from(r % 4)])
            .collect();
        serde_json::json!({
            "sensor_info": {"prod_line": format!("OS-1-{h}-U2"), "prod_sn": SERIAL.to_string(),
                            "build_rev": firmware, "initialization_id": INIT_ID},
            "config_params": {"lidar_mode": mode, "udp_profile_lidar": profile.name(),
                              "udp_port_lidar": 7502, "udp_port_imu": 7503},
            "lidar_data_format": {"columns_per_frame": columns, "columns_per_packet": 16,
                                  "pixels_per_column": h, "pixel_shift_by_row": shifts,
                                  "column_window": [window.0, window.1],
                                  "udp_profile_lidar": profile.name()},
            "beam_intrinsics": {"beam_altitude_angles": altitudes, "beam_azimuth_angles": azimuths,
                                "lidar_origin_to_beam_origin_mm": 15.806,
                                "beam_to_lidar_transform": [1, 0, 0, 15.806, 0, 1, 0, 0, 0, 0, 1, 3.5, 0, 0, 0, 1]},
            "lidar_intrinsics": {"lidar_to_sensor_transform":
                [-0.9986295, -0.0523360, 0, 10.0, 0.0523360, -0.9986295, 0, -5.0, 0, 0, 1, 36.18, 0, 0, 0, 1]}
        })
        .to_string()
    }

    /// A pseudo-random pixel that fits the profile's bit widths (`seed` from row/column).
    pub fn pixel(profile: Profile, seed: u64) -> Pixel {
        let mut x = seed.wrapping_mul(0x9E37_79B9_7F4A_7C15) ^ 0xD1B5_4A32_D192_ED03;
        let mut next = |bits: u32| {
            x ^= x << 13;
            x ^= x >> 7;
            x ^= x << 17;
            (x >> 11) & ((1u64 << bits) - 1)
        };
        let mut p = Pixel::default();
        let zero = next(4) == 0; // some pixels without a return
        match profile {
            Profile::Legacy | Profile::Rng19Rfl8Sig16Nir16 | Profile::Rng19Rfl8Sig16Nir16Dual => {
                let range_bits = if profile == Profile::Legacy { 20 } else { 19 };
                p.range_mm = if zero { 0 } else { next(range_bits) as u32 };
                p.flags = next(if profile == Profile::Legacy { 4 } else { 5 }) as u8;
                p.reflectivity = next(8) as u8;
                p.signal = next(16) as u16;
                p.near_ir = next(16) as u16;
                if profile.is_dual() {
                    p.range2_mm = if next(2) == 0 { 0 } else { next(19) as u32 };
                    p.flags2 = next(5) as u8;
                    p.reflectivity2 = next(8) as u8;
                    p.signal2 = next(16) as u16;
                }
            }
            Profile::Rng15Rfl8Nir8
            | Profile::Rng15Rfl8Nir8Dual
            | Profile::FusaRng15Rfl8Nir8Dual => {
                p.range_mm = if zero { 0 } else { (next(15) as u32) << 3 };
                p.flags = next(1) as u8;
                p.reflectivity = next(8) as u8;
                p.near_ir = (next(8) as u16) << 4;
                if profile.is_dual() {
                    p.range2_mm = if next(2) == 0 {
                        0
                    } else {
                        (next(15) as u32) << 3
                    };
                    p.flags2 = next(1) as u8;
                    p.reflectivity2 = next(8) as u8;
                }
            }
        }
        p
    }

    fn encode_pixel(profile: Profile, p: &Pixel, out: &mut [u8]) {
        let put32 =
            |out: &mut [u8], at: usize, v: u32| out[at..at + 4].copy_from_slice(&v.to_le_bytes());
        let put16 =
            |out: &mut [u8], at: usize, v: u16| out[at..at + 2].copy_from_slice(&v.to_le_bytes());
        match profile {
            Profile::Legacy => {
                put32(out, 0, p.range_mm | (u32::from(p.flags) << 28));
                out[4] = p.reflectivity;
                put16(out, 6, p.signal);
                put16(out, 8, p.near_ir);
            }
            Profile::Rng19Rfl8Sig16Nir16 => {
                put32(out, 0, p.range_mm | (u32::from(p.flags) << 19));
                out[4] = p.reflectivity;
                put16(out, 6, p.signal);
                put16(out, 8, p.near_ir);
            }
            Profile::Rng19Rfl8Sig16Nir16Dual => {
                put32(
                    out,
                    0,
                    p.range_mm | (u32::from(p.flags) << 19) | (u32::from(p.reflectivity) << 24),
                );
                put32(
                    out,
                    4,
                    p.range2_mm | (u32::from(p.flags2) << 19) | (u32::from(p.reflectivity2) << 24),
                );
                put16(out, 8, p.signal);
                put16(out, 10, p.signal2);
                put16(out, 12, p.near_ir);
            }
            Profile::Rng15Rfl8Nir8 => {
                put32(
                    out,
                    0,
                    (p.range_mm >> 3)
                        | (u32::from(p.flags) << 15)
                        | (u32::from(p.reflectivity) << 16)
                        | (u32::from(p.near_ir >> 4) << 24),
                );
            }
            Profile::Rng15Rfl8Nir8Dual | Profile::FusaRng15Rfl8Nir8Dual => {
                put32(
                    out,
                    0,
                    (p.range_mm >> 3)
                        | (u32::from(p.flags) << 15)
                        | (u32::from(p.reflectivity) << 16)
                        | (u32::from(p.near_ir >> 4) << 24),
                );
                put32(
                    out,
                    4,
                    (p.range2_mm >> 3)
                        | (u32::from(p.flags2) << 15)
                        | (u32::from(p.reflectivity2) << 16),
                );
            }
        }
    }

    /// Timestamp of column `col` of frame `frame`, ns.
    pub fn column_ns(info: &SensorInfo, frame: u64, col: usize) -> u64 {
        let period =
            1_000_000_000 / u64::from(info.fps().unwrap_or(10)) / u64::from(info.columns_per_frame);
        1_000_000_000_000 + frame * 100_000_000 + col as u64 * period
    }

    /// Packet `index` of a frame: columns `index·16 ..`, valid where `valid(col)`.
    #[allow(clippy::too_many_arguments)]
    pub fn packet(
        info: &SensorInfo,
        frame_id: u32,
        init_id: u32,
        index: usize,
        frame: u64,
        valid: &dyn Fn(usize) -> bool,
        crc: bool,
    ) -> Vec<u8> {
        let f = PacketFormat::new(
            info.profile,
            info.header_type,
            usize::from(info.pixels_per_column),
            usize::from(info.columns_per_packet),
        );
        let mut out = vec![0u8; f.packet_bytes];
        let legacy = info.profile == Profile::Legacy;
        if !legacy {
            if f.frame_id_bits() == 32 {
                out[0] = 1;
                out[1..4].copy_from_slice(&init_id.to_le_bytes()[..3]);
                out[4..8].copy_from_slice(&frame_id.to_le_bytes());
                out[11..16].copy_from_slice(&SERIAL.to_le_bytes()[..5]);
            } else {
                out[0..2].copy_from_slice(&1u16.to_le_bytes());
                out[2..4].copy_from_slice(&(frame_id as u16).to_le_bytes());
                out[4..7].copy_from_slice(&init_id.to_le_bytes()[..3]);
                out[7..12].copy_from_slice(&SERIAL.to_le_bytes()[..5]);
            }
        }
        let h = usize::from(info.pixels_per_column);
        let w = usize::from(info.columns_per_frame);
        let size = info.profile.pixel_bytes();
        for c in 0..f.columns_per_packet {
            let col = index * f.columns_per_packet + c;
            let start = f.packet_header_bytes + c * f.column_bytes;
            let block = &mut out[start..start + f.column_bytes];
            block[0..8].copy_from_slice(&column_ns(info, frame, col).to_le_bytes());
            block[8..10].copy_from_slice(&(col as u16).to_le_bytes());
            let ok = valid(col);
            if legacy {
                block[10..12].copy_from_slice(&(frame_id as u16).to_le_bytes());
                block[12..16].copy_from_slice(&((col * 90_112 / w) as u32).to_le_bytes());
                let status: u32 = if ok { 0xFFFF_FFFF } else { 0 };
                let n = block.len();
                block[n - 4..].copy_from_slice(&status.to_le_bytes());
            } else {
                block[10..12].copy_from_slice(&u16::from(ok).to_le_bytes());
            }
            if ok {
                for row in 0..h {
                    let p = pixel(
                        info.profile,
                        (frame << 40) ^ ((row as u64) << 20) ^ col as u64,
                    );
                    let at = f.column_header_bytes + row * size;
                    encode_pixel(info.profile, &p, &mut block[at..at + size]);
                }
            }
        }
        if crc {
            let n = out.len();
            let sum = crc64_xz(&out[..n - 8]);
            out[n - 8..].copy_from_slice(&sum.to_le_bytes());
        }
        out
    }

    /// All packets of frame `frame` (id `frame_id`) inside the column window, in order.
    pub fn frame_packets(info: &SensorInfo, frame_id: u32, frame: u64, crc: bool) -> Vec<Vec<u8>> {
        let w = usize::from(info.columns_per_frame);
        let cpp = usize::from(info.columns_per_packet);
        let (a, b) = (
            usize::from(info.column_window.0),
            usize::from(info.column_window.1),
        );
        let in_window = move |c: usize| {
            if a <= b {
                (a..=b).contains(&c)
            } else {
                c >= a || c <= b
            }
        };
        (0..w / cpp)
            .filter(|p| (p * cpp..(p + 1) * cpp).any(in_window))
            .map(|p| packet(info, frame_id, INIT_ID, p, frame, &in_window, crc))
            .collect()
    }
}
