//! The real captures in `../shared/data/ouster`: field digests equal ouster-sdk's, first
//! packets match ouster-sdk's parser fixtures, XYZ follows the spec formula, IMU packets
//! are counted.
#![allow(clippy::unwrap_used, clippy::expect_used)]

mod common;

use common::{data_dir, load, Collect, CAPTURES};
use lidarflow_ouster::{
    Decoder, DecoderConfig, FrameEnd, HeaderType, ImuPacket, LidarPacket, PacketFormat, Profile,
};

/// Decode every datagram of a capture, flushing at the end.
fn decode(capture: &common::Capture) -> (Decoder, Collect) {
    let mut decoder = Decoder::new(&capture.info, DecoderConfig::default()).unwrap();
    let mut sink = Collect::default();
    for d in &capture.datagrams {
        decoder.push_packet(&d.payload, d.timestamp_ns, &mut sink);
    }
    decoder.flush(&mut sink);
    (decoder, sink)
}

#[test]
fn field_digests_equal_ouster_sdk() {
    let Some(dir) = data_dir() else { return };
    let mut checked = 0;
    for name in CAPTURES {
        let digest_path = dir.join(format!("{name}_digest.json"));
        let Ok(text) = std::fs::read_to_string(&digest_path) else {
            assert!(name.contains("fusa"), "{name} should have a digest");
            continue;
        };
        let digest: serde_json::Value = serde_json::from_str(&text).unwrap();
        let scans = digest["scans"].as_array().unwrap();
        let capture = load(&dir, name);
        let (decoder, sink) = decode(&capture);
        assert_eq!(sink.infos.len(), scans.len(), "{name}: frames");
        for (i, scan) in scans.iter().enumerate() {
            let ours = &sink.digests[i];
            let info = &sink.infos[i];
            for (key, expected) in scan.as_object().unwrap() {
                let expected = expected.as_str().unwrap();
                match key.as_str() {
                    "FRAME_ID" => {
                        assert_eq!(info.frame_id.to_string(), expected, "{name} frame {i}")
                    }
                    // The legacy encoder count is not kept in the frame image.
                    "ENCODER_COUNT" => {}
                    _ => {
                        let got = ours
                            .get(key)
                            .unwrap_or_else(|| panic!("{name}: we have no {key}"));
                        assert_eq!(got, expected, "{name} frame {i}: {key}");
                        checked += 1;
                    }
                }
            }
            // Every field we decode for this profile was in the digest, so none went unchecked.
            for key in ours.keys() {
                if key != "FLAGS" && key != "FLAGS2" {
                    assert!(scan.get(key).is_some(), "{name}: digest lacks {key}");
                }
            }
            assert!(!info.partial, "{name}: a whole frame");
            assert_eq!(info.end, FrameEnd::Complete);
            assert_eq!(info.missing_packets, 0);
            assert_eq!(info.packets, 64);
        }
        let c = decoder.counters();
        assert_eq!(c.rejected.total(), 0, "{name}: {c:?}");
        assert_eq!(c.lidar_packets, 64, "{name}");
        println!(
            "{name}: {} digests equal ouster-sdk's",
            scans[0].as_object().unwrap().len() - 2
        );
    }
    // legacy and single: 4 pixel + 3 column fields; dual: 7 + 3; low data rate: 3 + 3.
    assert_eq!(
        checked,
        7 + 7 + 10 + 6,
        "fields checked over the four digested captures"
    );
}

#[test]
fn first_packets_match_ouster_sdk_parser_fixtures() {
    let Some(dir) = data_dir() else { return };
    // spec §3.1 item 5 (ouster-sdk tests/parsing_benchmark_test.cpp) and the digests.
    let fixtures: [(&str, u32, Option<u32>, Option<u64>); 5] = [
        ("os1-32_legacy_fw2.1.1_1024x10", 638, None, None),
        (
            "os2-128_single_RNG19_fw2.3.0_1024x10",
            1259,
            Some(5_431_293),
            Some(992_210_000_957),
        ),
        (
            "os0-32_dual_fw2.2.0_1024x10",
            1453,
            Some(9_599_938),
            Some(992_137_000_142),
        ),
        (
            "os0-128_lowdata_RNG15_fw2.3.0_1024x10",
            1491,
            Some(5_431_292),
            Some(122_150_000_150),
        ),
        (
            "os1-128_fusa_lowdata_dual_fw3.1_1024x10",
            229,
            Some(390_076),
            Some(122_246_000_293),
        ),
    ];
    for (name, frame_id, init_id, serial) in fixtures {
        let capture = load(&dir, name);
        let info = &capture.info;
        let format = PacketFormat::new(
            info.profile,
            info.header_type,
            usize::from(info.pixels_per_column),
            usize::from(info.columns_per_packet),
        );
        let first = &capture.lidar()[0];
        let packet = LidarPacket::parse(&format, &first.payload).unwrap();
        assert_eq!(packet.frame_id(), frame_id, "{name}");
        assert_eq!(packet.init_id(), init_id, "{name}");
        assert_eq!(packet.serial_number(), serial, "{name}");
        if let Some(serial) = serial {
            assert_eq!(info.serial_number, serial, "{name}: metadata serial");
        }
        assert_eq!(
            packet.packet_type(),
            info.profile.ne(&Profile::Legacy).then_some(1)
        );
        // None of these firmwares fills the CRC footer: FW 2.x, and FUSA has none.
        let decoder = Decoder::new(info, DecoderConfig::default()).unwrap();
        assert!(!decoder.checks_crc(), "{name}");
    }
}

#[test]
fn fusa_capture_is_one_partial_frame() {
    let Some(dir) = data_dir() else { return };
    let capture = load(&dir, "os1-128_fusa_lowdata_dual_fw3.1_1024x10");
    assert_eq!(capture.info.header_type, HeaderType::Fusa);
    assert_eq!(capture.info.profile, Profile::FusaRng15Rfl8Nir8Dual);
    let (decoder, sink) = decode(&capture);
    assert_eq!(sink.infos.len(), 1);
    let info = sink.infos[0];
    assert_eq!((info.frame_id, info.init_id), (229, 390_076));
    assert_eq!(
        (info.packets, info.expected_packets, info.missing_packets),
        (8, 64, 56)
    );
    assert_eq!(info.missing_columns, 1024 - 8 * 16);
    assert!(info.partial);
    assert_eq!(info.end, FrameEnd::EndOfInput);
    let points = &sink.frames[0];
    assert!(points.iter().any(|p| p.return_index == 1), "second returns");
    let copy = &sink.copies[0];
    let returns = copy
        .range
        .iter()
        .chain(&copy.range2)
        .filter(|&&r| r != 0)
        .count();
    assert_eq!(points.len(), returns);
    assert_eq!(decoder.counters().imu_packets, 2);
}

/// Spec §2.7 written out in f64 straight from the metadata (independent of the LUT).
fn reference_xyz(
    info: &lidarflow_ouster::SensorInfo,
    row: usize,
    col: usize,
    range_mm: f64,
) -> [f64; 3] {
    use std::f64::consts::PI;
    let w = f64::from(info.columns_per_frame);
    let theta_enc = 2.0 * PI * (1.0 - col as f64 / w);
    let theta_az = -2.0 * PI * info.beam_azimuth_angles_deg[row] / 360.0;
    let phi = 2.0 * PI * info.beam_altitude_angles_deg[row] / 360.0;
    let n = info.beam_to_lidar_transform[3];
    let nz = info.beam_to_lidar_transform[11];
    let n_dist = if nz == 0.0 { n } else { n.hypot(nz) };
    let l = [
        (range_mm - n_dist) * (theta_enc + theta_az).cos() * phi.cos() + n * theta_enc.cos(),
        (range_mm - n_dist) * (theta_enc + theta_az).sin() * phi.cos() + n * theta_enc.sin(),
        (range_mm - n_dist) * phi.sin() + nz,
    ];
    let t = &info.lidar_to_sensor_transform;
    let mut s = [0.0; 3];
    for (i, out) in s.iter_mut().enumerate() {
        *out = 0.001 * (t[4 * i] * l[0] + t[4 * i + 1] * l[1] + t[4 * i + 2] * l[2] + t[4 * i + 3]);
    }
    s
}

#[test]
fn points_follow_the_spec_xyz_formula_and_mapping() {
    let Some(dir) = data_dir() else { return };
    for name in CAPTURES {
        let capture = load(&dir, name);
        let info = &capture.info;
        let (_, sink) = decode(&capture);
        let h = usize::from(info.pixels_per_column);
        for (frame, copy) in sink.frames.iter().zip(&sink.copies) {
            let first_ts = (0..copy.columns)
                .filter(|&c| copy.filled[c])
                .map(|c| copy.timestamps[c])
                .min()
                .unwrap();
            let mut points = frame.iter();
            let mut worst = 0.0f64;
            for col in 0..copy.columns {
                for row in 0..h {
                    for (ret, image) in [(0u8, &copy.range), (1, &copy.range2)] {
                        let r = image[row * copy.columns + col];
                        if r == 0 {
                            continue;
                        }
                        let p = points.next().expect("a point per non-zero return");
                        let want = reference_xyz(info, row, col, f64::from(r));
                        for (got, want) in [p.x, p.y, p.z].iter().zip(want) {
                            worst = worst.max((f64::from(*got) - want).abs());
                        }
                        assert_eq!(p.ring as usize, h - 1 - row);
                        assert_eq!(p.return_index, ret);
                        assert_eq!(u64::from(p.time_offset_ns), copy.timestamps[col] - first_ts);
                        if ret == 0 {
                            assert_eq!(
                                p.intensity,
                                u16::from(copy.reflectivity[row * copy.columns + col])
                            );
                        }
                        assert_eq!((p.cluster, p.label), (0, 0));
                    }
                }
            }
            assert!(points.next().is_none(), "{name}: no extra points");
            assert!(worst < 1e-4, "{name}: worst XYZ deviation {worst} m");
            println!(
                "{name}: {} points, worst deviation from the f64 formula {worst:.2e} m",
                frame.len()
            );
        }
    }
}

#[test]
fn imu_packets_are_counted_and_parse() {
    let Some(dir) = data_dir() else { return };
    let capture = load(&dir, "os2-128_single_RNG19_fw2.3.0_1024x10");
    let (decoder, _) = decode(&capture);
    assert_eq!(decoder.counters().imu_packets, 10);
    for d in capture.datagrams.iter().filter(|d| d.dst_port == 7503) {
        let imu = ImuPacket::parse(&d.payload).unwrap();
        let g = imu.accel_g.iter().map(|a| a * a).sum::<f32>().sqrt();
        assert!(
            (0.8..1.2).contains(&g),
            "a resting sensor measures 1 g, got {g}"
        );
        assert!(imu.gyro_deg_per_s.iter().all(|w| w.abs() < 10.0));
    }
}
