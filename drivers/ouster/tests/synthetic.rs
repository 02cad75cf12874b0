//! Packets the tests build themselves: every profile, channel count and lidar mode; the
//! column window; CRC-64; the FUSA 32-bit frame id; XYZ against the spec formula.
#![allow(clippy::unwrap_used, clippy::expect_used)]

mod common;

use common::synth::{self, column_ns, frame_packets, pixel};
use common::Collect;
use lidarflow_ouster::{
    ConfigError, CrcCheck, Decoder, DecoderConfig, Field, FrameEnd, HeaderType, PacketError,
    PacketOutcome, Profile, SensorInfo, Warning,
};

fn info(profile: Profile, h: u16, mode: &str, window: (u16, u16), firmware: &str) -> SensorInfo {
    SensorInfo::from_json(&synth::metadata(profile, h, mode, window, firmware)).unwrap()
}

fn decode(info: &SensorInfo, config: DecoderConfig, packets: &[Vec<u8>]) -> (Decoder, Collect) {
    let mut decoder = Decoder::new(info, config).unwrap();
    let mut sink = Collect::default();
    for (i, p) in packets.iter().enumerate() {
        let outcome = decoder.push_packet(p, i as u64 * 1_000, &mut sink);
        assert!(
            matches!(outcome, PacketOutcome::Points { .. }),
            "{outcome:?}"
        );
    }
    decoder.flush(&mut sink);
    (decoder, sink)
}

/// Every field of every pixel round-trips, and points match the non-zero returns.
fn check_round_trip(info: &SensorInfo) {
    let packets = frame_packets(info, 100, 0, false);
    let mut decoder = Decoder::new(info, DecoderConfig::default()).unwrap();
    struct Check<'a> {
        info: &'a SensorInfo,
        points: usize,
        frames: usize,
        expected_points: usize,
    }
    impl lidarflow_ouster::PointSink for Check<'_> {
        fn push(&mut self, p: lidarflow_ouster::Point) -> bool {
            assert!(p.x.is_finite() && p.y.is_finite() && p.z.is_finite());
            self.points += 1;
            true
        }
    }

    impl lidarflow_ouster::FrameSink for Check<'_> {
        fn fields(
            &mut self,
            fields: &lidarflow_ouster::FrameFields,
            frame: &lidarflow_ouster::FrameInfo,
        ) {
            let profile = self.info.profile;
            assert_eq!(frame.end, FrameEnd::Complete);
            assert!(!frame.partial);
            for col in 0..fields.width() {
                assert_eq!(fields.timestamps_ns()[col], column_ns(self.info, 0, col));
                assert_eq!(usize::from(fields.measurement_ids()[col]), col);
                for row in 0..fields.height() {
                    let p = pixel(profile, ((row as u64) << 20) ^ col as u64);
                    let want = [
                        (Field::Range, p.range_mm),
                        (Field::Reflectivity, u32::from(p.reflectivity)),
                        (Field::Signal, u32::from(p.signal)),
                        (Field::NearIr, u32::from(p.near_ir)),
                        (Field::Flags, u32::from(p.flags)),
                        (Field::Range2, p.range2_mm),
                        (Field::Reflectivity2, u32::from(p.reflectivity2)),
                        (Field::Signal2, u32::from(p.signal2)),
                        (Field::Flags2, u32::from(p.flags2)),
                    ];
                    for (field, value) in want {
                        let got = fields.value(field, row, col);
                        let value = if fields.has(field) { value } else { 0 };
                        assert_eq!(got, value, "{profile} {field:?} ({row}, {col})");
                    }
                    self.expected_points += usize::from(p.range_mm != 0)
                        + usize::from(profile.is_dual() && p.range2_mm != 0);
                }
            }
        }
        fn finish(&mut self, _frame: &lidarflow_ouster::FrameInfo) {
            self.frames += 1;
        }
    }
    let mut sink = Check {
        info,
        points: 0,
        frames: 0,
        expected_points: 0,
    };
    for p in &packets {
        decoder.push_packet(p, 0, &mut sink);
    }
    assert_eq!(
        sink.frames, 1,
        "{} {}",
        info.profile, info.pixels_per_column
    );
    assert_eq!(sink.points, sink.expected_points);
    assert_eq!(
        decoder.counters().zero_range_returns as usize + sink.points,
        info.pixels_per_column as usize
            * info.columns_per_frame as usize
            * if info.profile.is_dual() { 2 } else { 1 }
    );
}

#[test]
fn every_profile_and_channel_count_round_trips() {
    for profile in Profile::ALL {
        for h in [16, 32, 64, 128] {
            check_round_trip(&info(profile, h, "512x20", (0, 511), "v2.3.0"));
        }
    }
}

#[test]
fn every_lidar_mode_round_trips() {
    for profile in Profile::ALL {
        for mode in [
            "512x10", "512x20", "1024x10", "1024x20", "2048x10", "4096x5",
        ] {
            let columns: u16 = mode.split('x').next().unwrap().parse().unwrap();
            check_round_trip(&info(profile, 16, mode, (0, columns - 1), "v2.3.0"));
        }
    }
    check_round_trip(&info(
        Profile::Rng19Rfl8Sig16Nir16,
        128,
        "2048x10",
        (0, 2047),
        "v2.3.0",
    ));
}

#[test]
fn fusa_profile_implies_the_fusa_header() {
    let i = info(
        Profile::FusaRng15Rfl8Nir8Dual,
        32,
        "1024x10",
        (0, 1023),
        "v3.1.0",
    );
    assert_eq!(i.header_type, HeaderType::Fusa);
    let i = info(
        Profile::Rng15Rfl8Nir8Dual,
        32,
        "1024x10",
        (0, 1023),
        "v3.1.0",
    );
    assert_eq!(i.header_type, HeaderType::Standard);
}

#[test]
fn column_window_sets_the_expected_packets() {
    // Wrapping window [1000, 23]: packets 62, 63, 0, 1 (ouster-sdk lidar_packets_per_frame = 4).
    let i = info(
        Profile::Rng19Rfl8Sig16Nir16,
        32,
        "1024x10",
        (1000, 23),
        "v2.3.0",
    );
    let packets = frame_packets(&i, 7, 0, false);
    assert_eq!(packets.len(), 4);
    let (decoder, sink) = decode(&i, DecoderConfig::default(), &packets);
    assert_eq!(decoder.expected_packets_per_frame(), 4);
    let f = sink.infos[0];
    assert_eq!(
        (f.end, f.partial, f.missing_columns, f.invalid_columns),
        (FrameEnd::Complete, false, 0, 0)
    );
    // Columns outside the window (but inside its packets) are invalid: empty, not missing.
    let copy = &sink.copies[0];
    assert!(!copy.filled[999] && copy.filled[1000] && copy.filled[23] && !copy.filled[24]);
    // Time offsets start at the earliest valid column (column 0 of this frame).
    let first = column_ns(&i, 0, 0);
    assert!(sink.frames[0]
        .iter()
        .all(|p| u64::from(p.time_offset_ns) <= column_ns(&i, 0, 1023) - first));

    // One packet of the window lost: partial, 16 columns of the window missing.
    let (decoder, sink) = decode(&i, DecoderConfig::default(), &packets[1..]);
    let f = sink.infos[0];
    assert!(f.partial);
    assert_eq!(
        (f.missing_packets, f.missing_columns, f.end),
        (1, 16, FrameEnd::EndOfInput)
    );
    assert_eq!(decoder.counters().missing_columns, 16);
}

#[test]
fn crc_is_checked_on_fw3_and_failures_dropped() {
    let i = info(
        Profile::Rng19Rfl8Sig16Nir16Dual,
        16,
        "1024x10",
        (0, 1023),
        "v3.0.1",
    );
    let mut packets = frame_packets(&i, 9, 0, true);
    let (decoder, sink) = decode(&i, DecoderConfig::default(), &packets);
    assert!(decoder.checks_crc());
    assert_eq!(
        (
            decoder.counters().crc_checked,
            decoder.counters().rejected.crc_mismatch
        ),
        (64, 0)
    );
    assert!(!sink.infos[0].partial);

    packets[5][100] ^= 0x40;
    let mut decoder = Decoder::new(&i, DecoderConfig::default()).unwrap();
    let mut sink = Collect::default();
    let outcomes: Vec<_> = packets
        .iter()
        .map(|p| decoder.push_packet(p, 0, &mut sink))
        .collect();
    assert!(matches!(
        outcomes[5],
        PacketOutcome::Rejected(PacketError::CrcMismatch { .. })
    ));
    assert!(matches!(
        decoder.take_warning(),
        Some(Warning::CrcMismatch { .. })
    ));
    decoder.flush(&mut sink);
    assert_eq!(decoder.counters().rejected.crc_mismatch, 1);
    assert_eq!(sink.infos[0].missing_packets, 1);

    // Not checked when asked not to, nor on FW 2.x (whose footer is no CRC).
    let config = DecoderConfig {
        crc: CrcCheck::Never,
        ..DecoderConfig::default()
    };
    let (decoder, _) = decode(&i, config, &packets);
    assert_eq!(decoder.counters().crc_checked, 0);
    let fw2 = info(
        Profile::Rng19Rfl8Sig16Nir16Dual,
        16,
        "1024x10",
        (0, 1023),
        "v2.5.0",
    );
    let (decoder, sink) = decode(
        &fw2,
        DecoderConfig::default(),
        &frame_packets(&fw2, 9, 0, false),
    );
    assert!(!decoder.checks_crc() && !sink.infos[0].partial);
    // Forced on a format without a CRC footer: refused.
    let legacy = info(Profile::Legacy, 16, "1024x10", (0, 1023), "v3.0.1");
    let config = DecoderConfig {
        crc: CrcCheck::Always,
        ..DecoderConfig::default()
    };
    assert!(matches!(
        Decoder::new(&legacy, config),
        Err(ConfigError::NoCrcInFormat { .. })
    ));
}

#[test]
fn fusa_frame_ids_are_32_bit() {
    let i = info(
        Profile::FusaRng15Rfl8Nir8Dual,
        16,
        "512x20",
        (0, 511),
        "v3.1.0",
    );
    let mut packets = Vec::new();
    for (k, id) in [0xFFFF_FFFEu32, 0xFFFF_FFFF, 0, 65_535, 65_536]
        .into_iter()
        .enumerate()
    {
        packets.extend(frame_packets(&i, id, k as u64, false));
    }
    let (decoder, sink) = decode(&i, DecoderConfig::default(), &packets);
    let ids: Vec<u32> = sink.infos.iter().map(|f| f.frame_id).collect();
    // 0 follows 0xFFFFFFFF; 65 535 → 65 536 is an ordinary step, not a 16-bit wrap.
    assert_eq!(ids, vec![0xFFFF_FFFE, 0xFFFF_FFFF, 0, 65_535, 65_536]);
    assert!(sink.infos.iter().all(|f| !f.partial));
    assert_eq!(decoder.counters().late_packets, 0);
}

#[test]
fn xyz_follows_the_spec_formula_with_a_vertical_beam_offset() {
    use std::f64::consts::PI;
    let i = info(
        Profile::Rng19Rfl8Sig16Nir16,
        64,
        "1024x10",
        (0, 1023),
        "v2.3.0",
    );
    let (_, sink) = decode(
        &i,
        DecoderConfig::default(),
        &frame_packets(&i, 1, 0, false),
    );
    let copy = &sink.copies[0];
    let (n, nz) = (i.beam_to_lidar_transform[3], i.beam_to_lidar_transform[11]);
    assert!(nz != 0.0);
    let t = &i.lidar_to_sensor_transform;
    let mut points = sink.frames[0].iter();
    let mut worst = 0.0f64;
    for col in 0..1024 {
        for row in 0..64 {
            let r = f64::from(copy.range[row * 1024 + col]);
            if r == 0.0 {
                continue;
            }
            let enc = 2.0 * PI * (1.0 - col as f64 / 1024.0);
            let az = -i.beam_azimuth_angles_deg[row].to_radians();
            let phi = i.beam_altitude_angles_deg[row].to_radians();
            let nd = n.hypot(nz);
            let l = [
                (r - nd) * (enc + az).cos() * phi.cos() + n * enc.cos(),
                (r - nd) * (enc + az).sin() * phi.cos() + n * enc.sin(),
                (r - nd) * phi.sin() + nz,
            ];
            let p = points.next().unwrap();
            for (k, got) in [p.x, p.y, p.z].into_iter().enumerate() {
                let want = 0.001
                    * (t[4 * k] * l[0] + t[4 * k + 1] * l[1] + t[4 * k + 2] * l[2] + t[4 * k + 3]);
                worst = worst.max((f64::from(got) - want).abs());
            }
        }
    }
    assert!(points.next().is_none());
    assert!(worst < 1e-4, "worst {worst} m");
}

#[test]
fn destaggering_rolls_each_row_by_its_shift() {
    let i = info(Profile::Rng15Rfl8Nir8, 16, "512x20", (0, 511), "v2.3.0");
    struct Grab(Vec<u8>, Vec<u8>);
    impl lidarflow_ouster::PointSink for Grab {
        fn push(&mut self, _p: lidarflow_ouster::Point) -> bool {
            true
        }
    }

    impl lidarflow_ouster::FrameSink for Grab {
        fn fields(&mut self, f: &lidarflow_ouster::FrameFields, _i: &lidarflow_ouster::FrameInfo) {
            f.write_row_major_le(Field::Reflectivity, &mut self.0);
            f.write_destaggered_row_major_le(Field::Reflectivity, &mut self.1);
        }
        fn finish(&mut self, _i: &lidarflow_ouster::FrameInfo) {}
    }
    let mut decoder = Decoder::new(&i, DecoderConfig::default()).unwrap();
    let mut sink = Grab(Vec::new(), Vec::new());
    for p in frame_packets(&i, 1, 0, false) {
        decoder.push_packet(&p, 0, &mut sink);
    }
    for row in 0..16 {
        let shift = i.pixel_shift_by_row[row];
        for col in 0..512usize {
            // np.roll(staggered_row, shift)[col] == staggered_row[(col - shift) mod W]
            let src = (col as i64 - i64::from(shift)).rem_euclid(512) as usize;
            assert_eq!(sink.1[row * 512 + col], sink.0[row * 512 + src]);
        }
    }
}

#[test]
fn config_errors() {
    let i = info(
        Profile::Rng19Rfl8Sig16Nir16,
        16,
        "512x20",
        (0, 511),
        "v2.3.0",
    );
    let config = DecoderConfig {
        reorder_window_packets: 32,
        ..DecoderConfig::default()
    };
    assert!(matches!(
        Decoder::new(&i, config),
        Err(ConfigError::ReorderWindow {
            packets_per_frame: 32,
            ..
        })
    ));
    let mut bad = i.clone();
    bad.beam_altitude_angles_deg.pop();
    let err = Decoder::new(&bad, DecoderConfig::default()).unwrap_err();
    assert!(err.to_string().contains("beam_altitude_angles"), "{err}");
    let mut bad = i.clone();
    bad.columns_per_frame = 500;
    bad.lidar_mode = None;
    assert!(Decoder::new(&bad, DecoderConfig::default()).is_err());
    let mut bad = i;
    bad.lidar_to_sensor_transform[5] = f64::NAN;
    assert!(Decoder::new(&bad, DecoderConfig::default()).is_err());
}

/// Writes in place through `spare`/`commit` into fixed storage, as a loaned sample.
struct SpareSink {
    storage: Vec<lidarflow_ouster::Point>,
    len: usize,
    frames: Vec<(usize, usize)>,
    kept: Vec<lidarflow_ouster::Point>,
}

impl lidarflow_ouster::PointSink for SpareSink {
    fn push(&mut self, p: lidarflow_ouster::Point) -> bool {
        match self.storage.get_mut(self.len) {
            Some(slot) => {
                *slot = p;
                self.len += 1;
                true
            }
            None => false,
        }
    }
    fn spare(&mut self) -> &mut [lidarflow_ouster::Point] {
        &mut self.storage[self.len..]
    }
    fn commit(&mut self, n: usize) {
        self.len += n;
    }
}

impl lidarflow_ouster::FrameSink for SpareSink {
    fn finish(&mut self, frame: &lidarflow_ouster::FrameInfo) {
        self.frames.push((frame.points, frame.overflow_points));
        self.kept = self.storage[..self.len].to_vec();
        self.len = 0;
    }
}

#[test]
fn in_place_and_copying_sinks_give_the_same_points() {
    let i = info(
        Profile::Rng19Rfl8Sig16Nir16Dual,
        32,
        "512x20",
        (0, 511),
        "v2.3.0",
    );
    let packets = frame_packets(&i, 3, 0, false);
    let (_, reference) = decode(&i, DecoderConfig::default(), &packets);
    let all = &reference.frames[0];
    for room in [all.len() + 64, all.len(), all.len() - 10, 5] {
        let mut sink = SpareSink {
            storage: vec![lidarflow_ouster::Point::default(); room],
            len: 0,
            frames: Vec::new(),
            kept: Vec::new(),
        };
        let mut decoder = Decoder::new(&i, DecoderConfig::default()).unwrap();
        for p in &packets {
            decoder.push_packet(p, 0, &mut sink);
        }
        let kept = room.min(all.len());
        assert_eq!(sink.frames, vec![(kept, all.len() - kept)], "room {room}");
        assert_eq!(&sink.kept[..], &all[..kept], "room {room}");
        assert_eq!(
            decoder.counters().overflow_points as usize,
            all.len() - kept
        );
    }
}

/// A mount (robot <- sensor) moves every decoded point exactly as `Mount::apply` would:
/// it is folded into the XYZ table, after the metadata's `lidar_to_sensor_transform`.
#[test]
fn a_mount_puts_every_point_in_the_robot_frame() {
    let i = info(
        Profile::Rng19Rfl8Sig16Nir16,
        64,
        "1024x10",
        (0, 1023),
        "v2.5.0",
    );
    let packets = frame_packets(&i, 100, 0, false);
    let (_, plain) = decode(&i, DecoderConfig::default(), &packets);
    let mount = lidarflow_cloud::Mount::from_rpy_deg([3.0, -12.0, 150.0], [1.2, -0.4, 1.8]);
    let config = DecoderConfig {
        mount: Some(mount),
        ..DecoderConfig::default()
    };
    let (_, mounted) = decode(&i, config, &packets);
    let points = |c: &Collect| -> Vec<_> {
        c.frames
            .iter()
            .flatten()
            .chain(&c.current)
            .copied()
            .collect()
    };
    let (plain, mounted) = (points(&plain), points(&mounted));
    assert!(plain.len() > 1000);
    assert_eq!(plain.len(), mounted.len());
    for (p, m) in plain.iter().zip(&mounted) {
        let mut expected = *p;
        mount.apply(&mut expected);
        for (got, want) in [(m.x, expected.x), (m.y, expected.y), (m.z, expected.z)] {
            assert!((got - want).abs() < 1e-3, "{m:?} vs {expected:?}");
        }
        assert_eq!(
            (m.intensity, m.ring, m.time_offset_ns),
            (p.intensity, p.ring, p.time_offset_ns)
        );
    }
}
