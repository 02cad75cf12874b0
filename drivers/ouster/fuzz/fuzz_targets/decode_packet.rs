//! Any bytes through the decoder (every profile, 16/32/64/128 channels, STANDARD and FUSA
//! headers, CRC on and off, reorder window on and off) and through the metadata parser:
//! must never panic, and points must be finite.
#![no_main]

use std::sync::OnceLock;

use libfuzzer_sys::fuzz_target;
use lidarflow_ouster::{
    CrcCheck, Decoder, DecoderConfig, FrameInfo, FrameSink, ImuPacket, LidarPacket, PacketFormat,
    Point, PointSink, Profile, SensorInfo,
};

struct CountSink(usize);

impl PointSink for CountSink {
    fn push(&mut self, point: Point) -> bool {
        assert!(point.x.is_finite() && point.y.is_finite() && point.z.is_finite());
        self.0 += 1;
        self.0 < 1_000_000
    }
}

impl FrameSink for CountSink {
    fn finish(&mut self, _frame: &FrameInfo) {
        self.0 = 0;
    }
}

/// Metadata for every profile × channel count, 512x20, firmware 3.0 (CRC checked).
fn infos() -> &'static Vec<SensorInfo> {
    static INFOS: OnceLock<Vec<SensorInfo>> = OnceLock::new();
    INFOS.get_or_init(|| {
        let mut out = Vec::new();
        for profile in Profile::ALL {
            for h in [16usize, 32, 64, 128] {
                let angles: Vec<String> = (0..h).map(|r| format!("{}", 20.0 - r as f64 * 0.3)).collect();
                let json = format!(
                    r#"{{"sensor_info": {{"prod_line": "OS-1-{h}", "prod_sn": "0", "build_rev": "v3.0.0"}},
                        "config_params": {{"lidar_mode": "512x20"}},
                        "lidar_data_format": {{"columns_per_frame": 512, "pixels_per_column": {h},
                                               "column_window": [500, 100],
                                               "udp_profile_lidar": "{}"}},
                        "beam_intrinsics": {{"beam_altitude_angles": [{a}], "beam_azimuth_angles": [{a}]}}}}"#,
                    profile.name(),
                    a = angles.join(",")
                );
                if let Ok(info) = SensorInfo::from_json(&json) {
                    out.push(info);
                }
            }
        }
        out
    })
}

/// One decoder per metadata × {CRC auto, never} × {reorder window 4, 0}.
fn decoders() -> &'static Vec<Option<Decoder>> {
    static DECODERS: OnceLock<Vec<Option<Decoder>>> = OnceLock::new();
    DECODERS.get_or_init(|| {
        let mut out = Vec::new();
        for info in infos() {
            for crc in [CrcCheck::Auto, CrcCheck::Never] {
                for window in [4, 0] {
                    let config = DecoderConfig {
                        crc,
                        check_serial: false,
                        reorder_window_packets: window,
                        mount: None,
                    };
                    out.push(Decoder::new(info, config).ok());
                }
            }
        }
        out
    })
}

fuzz_target!(|data: &[u8]| {
    let Some((&selector, rest)) = data.split_first() else {
        return;
    };
    if selector == 0xFF {
        if let Ok(text) = std::str::from_utf8(rest) {
            if let Ok(info) = SensorInfo::from_json(text) {
                let _ = Decoder::new(&info, DecoderConfig::default());
            }
        }
        return;
    }
    // Decoders are built once per (metadata, configuration) and cloned: a fresh state
    // every run, without rebuilding the XYZ table.
    let decoders = decoders();
    let Some(Some(template)) = decoders.get(usize::from(selector) % decoders.len()) else {
        return;
    };
    let mut decoder = template.clone();
    let size = decoder.packet_format().packet_bytes;
    let format: PacketFormat = *decoder.packet_format();
    let mut sink = CountSink(0);
    let _ = ImuPacket::parse(rest);
    let _ = lidarflow_ouster::decode_imu(rest);
    // As given (usually a wrong length), then cut into whole packets (with the CRC
    // check off, or the footer patched to match), so the frame assembler sees sequences.
    decoder.push_packet(rest, 0, &mut sink);
    let mut packet = vec![0u8; size];
    for (i, chunk) in rest.chunks(size.max(1)).enumerate() {
        packet.fill(0);
        packet[..chunk.len()].copy_from_slice(chunk);
        if format.has_crc_footer() {
            let n = packet.len();
            let crc = lidarflow_ouster::crc64_xz(&packet[..n - 8]);
            packet[n - 8..].copy_from_slice(&crc.to_le_bytes());
        }
        if let Ok(p) = LidarPacket::parse(&format, &packet) {
            let _ = (p.frame_id(), p.init_id(), p.serial_number(), p.crc_ok());
            for c in 0..p.column_count() {
                if let Some(col) = p.column(c) {
                    let _ = (col.pixel(0), col.status(), col.encoder_count());
                }
            }
        }
        decoder.push_packet(&packet, i as u64, &mut sink);
        // Mostly-valid packets: mask measurement ids into range and set the lidar type.
        let cols = format.columns_per_packet;
        for c in 0..cols {
            let at = format.packet_header_bytes + c * format.column_bytes + 8;
            let mid = u16::from_le_bytes([packet[at], packet[at + 1]]) % 512;
            packet[at..at + 2].copy_from_slice(&mid.to_le_bytes());
        }
        if format.profile != Profile::Legacy {
            packet[0] = 1;
            if format.frame_id_bits() == 16 {
                packet[1] = 0;
            }
        }
        if format.has_crc_footer() {
            let n = packet.len();
            let crc = lidarflow_ouster::crc64_xz(&packet[..n - 8]);
            packet[n - 8..].copy_from_slice(&crc.to_le_bytes());
        }
        decoder.push_packet(&packet, i as u64, &mut sink);
    }
    decoder.flush(&mut sink);
    while decoder.take_warning().is_some() {}
});
