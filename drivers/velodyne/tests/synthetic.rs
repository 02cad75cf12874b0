//! Packets synthesised per the spec's formulas (§1.1–1.6): dual return, VLP-32C, the
//! field-of-view jump, frame cutting, time handling and every rejection path.

mod common;

use common::{angle_diff_deg, azimuth_deg, CollectSink, PacketBuilder};
use lidarflow_velodyne::{
    Calibration, ConfigError, Decoder, DecoderConfig, FrameEnd, Model, PacketError, PacketOutcome,
    Point, ReturnMode, Warning, RETURN_INDEX_LAST, RETURN_INDEX_STRONGEST,
};

const STRONGEST: u8 = 0x37;
const LAST: u8 = 0x38;
const DUAL: u8 = 0x39;
const VLP16_ID: u8 = 0x22;
const VLP32C_ID: u8 = 0x28;
const HOUR_NS: u64 = 3_600_000_000_000;
/// Some hour boundary (2023-11-14 22:00 UTC), ns since the epoch.
const HOUR0_NS: u64 = 1_700_000_000_000_000_000 - 1_700_000_000_000_000_000 % HOUR_NS;

fn decoder(config: DecoderConfig) -> Decoder {
    Decoder::new(config).unwrap_or_else(|e| panic!("{e}"))
}

/// Expected point in the sensor frame (x forward, y left, z up) for distance `d_m`,
/// elevation ω, point azimuth α' (clockwise from forward) and vertical offset (spec §1.6).
fn expected_xyz(
    d_m: f64,
    elevation_deg: f64,
    azimuth_deg: f64,
    vertical_offset_m: f64,
) -> [f64; 3] {
    let (sa, ca) = azimuth_deg.to_radians().sin_cos();
    let (se, ce) = elevation_deg.to_radians().sin_cos();
    [d_m * ce * ca, -d_m * ce * sa, d_m * se + vertical_offset_m]
}

fn assert_point(p: &Point, expected: [f64; 3], tolerance_m: f64, what: &str) {
    let got = [f64::from(p.x), f64::from(p.y), f64::from(p.z)];
    for axis in 0..3 {
        assert!(
            (got[axis] - expected[axis]).abs() < tolerance_m,
            "{what}: got {got:?}, expected {expected:?}"
        );
    }
}

fn all_points(sink: &CollectSink) -> Vec<Point> {
    sink.frames
        .iter()
        .flat_map(|(_, p)| p.iter().copied())
        .chain(sink.current.iter().copied())
        .collect()
}

#[test]
fn dual_return_emits_both_returns_once_each_with_their_type() {
    // Six block pairs sharing their azimuth, 40 counts apart (spec §1.5: pairs share one
    // azimuth; interpolate to the next pair).
    let mut b = PacketBuilder::new(DUAL, VLP16_ID).toh_us(1_000_000);
    for pair in 0..6 {
        let az = 10_000 + 40 * pair as u16;
        b = b.azimuth(2 * pair, az).azimuth(2 * pair + 1, az);
        let (last, strongest) = (2 * pair, 2 * pair + 1);
        b = b
            // ch 0: both returns equal (2 m) -> one point.
            .channel(last, 0, 1_000, 50)
            .channel(strongest, 0, 1_000, 50)
            // ch 1: last 10 m weak, strongest 5 m bright -> two points.
            .channel(last, 1, 5_000, 10)
            .channel(strongest, 1, 2_500, 80)
            // ch 2: no return at all.
            // ch 3: only a last return.
            .channel(last, 3, 3_000, 7)
            // ch 16 (second sequence): equal returns, 4 m.
            .channel(last, 16, 2_000, 30)
            .channel(strongest, 16, 2_000, 30);
    }
    let mut d = decoder(DecoderConfig::new(Model::Vlp16));
    let mut sink = CollectSink::default();
    let outcome = d.push_packet(&b.build(), HOUR0_NS + 1_000_000_000, &mut sink);
    assert_eq!(
        outcome,
        PacketOutcome::Points {
            points: 30,
            frames_finished: 0
        }
    );
    let c = *d.counters();
    assert_eq!(c.dual_duplicates, 12, "ch 0 and ch 16 of six pairs");
    // Per pair: 28 channels without any return (ch 2 and the 27 unset) count once each,
    // ch 3's missing strongest return once.
    assert_eq!(c.zero_range_points, 6 * 29);
    let points = all_points(&sink);
    assert_eq!(points.len(), 30);

    let spec = Model::Vlp16.spec();
    let rate_cdeg_per_us = 40.0 / 110.592;
    for pair in 0..6usize {
        let p = &points[5 * pair..5 * pair + 5];
        let az = 100.0 + 0.4 * pair as f64;
        // Dual timing: pair k fires at 110.592·k µs (spec §1.3), channel c at +2.304·(c%16).
        let t0 = (110_592 * pair) as u32;
        let az_ch = |c: usize| {
            az + rate_cdeg_per_us * (2.304 * (c % 16) as f64 + 55.296 * (c / 16) as f64) / 100.0
        };
        let xyz = |d: f64, laser: usize, c: usize| {
            expected_xyz(
                d,
                spec.elevation_deg[laser],
                az_ch(c),
                spec.vertical_offset_mm[laser] / 1000.0,
            )
        };
        assert_eq!(
            (p[0].return_index, p[0].intensity, p[0].time_offset_ns),
            (RETURN_INDEX_STRONGEST, 50, t0)
        );
        assert_point(&p[0], xyz(2.0, 0, 0), 1e-5, "ch 0 merged");
        assert_eq!((p[1].return_index, p[1].intensity), (RETURN_INDEX_LAST, 10));
        assert_point(&p[1], xyz(10.0, 1, 1), 1e-5, "ch 1 last");
        assert_eq!(
            (p[2].return_index, p[2].intensity),
            (RETURN_INDEX_STRONGEST, 80)
        );
        assert_point(&p[2], xyz(5.0, 1, 1), 1e-5, "ch 1 strongest");
        assert_eq!(p[1].time_offset_ns, t0 + 2_304);
        assert_eq!(
            p[2].time_offset_ns,
            t0 + 2_304,
            "both returns of a firing share its time"
        );
        assert_eq!(
            (p[3].return_index, p[3].intensity, p[3].time_offset_ns),
            (RETURN_INDEX_LAST, 7, t0 + 3 * 2_304)
        );
        assert_point(&p[3], xyz(6.0, 3, 3), 1e-5, "ch 3 last only");
        assert_eq!(
            (p[4].return_index, p[4].time_offset_ns),
            (RETURN_INDEX_STRONGEST, t0 + 55_296)
        );
        assert_point(&p[4], xyz(4.0, 0, 16), 1e-5, "ch 16 second sequence");
        assert_eq!(p[4].ring, 0);
    }
}

#[test]
fn single_return_modes_tag_their_returns() {
    for (byte, index) in [
        (STRONGEST, RETURN_INDEX_STRONGEST),
        (LAST, RETURN_INDEX_LAST),
    ] {
        let packet = PacketBuilder::new(byte, VLP16_ID)
            .azimuths(0, 40)
            .all_channels(1_000, 5)
            .build();
        let mut d = decoder(DecoderConfig::new(Model::Vlp16));
        let mut sink = CollectSink::default();
        d.push_packet(&packet, HOUR0_NS, &mut sink);
        let points = all_points(&sink);
        assert_eq!(points.len(), 384);
        assert!(points.iter().all(|p| p.return_index == index));
    }
}

#[test]
fn vlp32c_uses_4mm_units_azimuth_offsets_and_pair_timing() {
    // 600 rpm: 20 counts per 55.296 µs block.
    let packet = PacketBuilder::new(STRONGEST, VLP32C_ID)
        .azimuths(9_000, 20)
        .all_channels(2_500, 9)
        .toh_us(5_000_000)
        .build();
    let mut d = decoder(DecoderConfig::new(Model::Vlp32c));
    let mut sink = CollectSink::default();
    d.push_packet(&packet, HOUR0_NS + 5_000_000_000, &mut sink);
    assert_eq!(d.take_warning(), None);
    let points = all_points(&sink);
    assert_eq!(points.len(), 12 * 32);
    let spec = Model::Vlp32c.spec();
    let rings = spec.rings();
    for (i, p) in points.iter().enumerate() {
        let (block, laser) = (i / 32, i % 32);
        // 2500 counts × 4 mm = 10 m; no vertical offsets on the VLP-32C.
        assert!((f64::from(p.range_m()) - 10.0).abs() < 1e-5, "{p:?}");
        // Lasers fire in pairs: 55.296·b + 2.304·(c/2) µs (spec §1.3).
        assert_eq!(
            p.time_offset_ns,
            (55_296 * block + 2_304 * (laser / 2)) as u32
        );
        // Azimuth = block azimuth + rotation since the block + δ (manual §9.5).
        let firing = 90.0 + 0.2 * block as f64 + 0.2 * (2.304 * (laser / 2) as f64) / 55.296;
        let expected = firing + spec.azimuth_offset_deg[laser];
        assert!(
            angle_diff_deg(azimuth_deg(p), expected).abs() < 1e-4,
            "laser {laser}: {} vs {expected}",
            azimuth_deg(p)
        );
        let elevation = (f64::from(p.z) / 10.0).asin().to_degrees();
        assert!((elevation - spec.elevation_deg[laser]).abs() < 1e-4);
        assert_eq!(p.ring, rings[laser]);
    }
    // Laser 0 (−25°, δ +1.4°) is the lowest ring, laser 29 (+15°) the highest.
    assert_eq!((points[0].ring, points[29].ring), (0, 31));
    assert!(angle_diff_deg(azimuth_deg(&points[0]), 91.4).abs() < 1e-4);
    assert!(angle_diff_deg(azimuth_deg(&points[1]), 90.0 - 4.2).abs() < 1e-4);
}

#[test]
fn beam_origins_follow_velodynes_tables() {
    // Laser 0 (block 0, channel 0: fired at the block azimuth 0°) of each model, 10 m away,
    // decoded with the built-in tables. z = d·sin ω + the manual's vertical offset, which
    // Velodyne gives for the VLP-16 (11.2 mm) and Puck Hi-Res (7.4 mm) and not for the
    // VLP-32C or HDL-32E (zero there; velodyne-decoder 3.1 adds 42.4 mm · tan 25° =
    // 19.8 mm on the VLP-32C and 17.17 mm on the HDL-32E: see the `model` module docs).
    // Literal angles and offsets, so a change to a built-in table fails here.
    let cases = [
        // (model, product id, raw counts for 10 m, ω, δ, vertical offset m)
        (Model::Vlp32c, VLP32C_ID, 2_500u16, -25.0f64, 1.4f64, 0.0f64),
        (Model::Hdl32e, 0x21, 5_000, -30.67, 0.0, 0.0),
        (Model::Vlp16, VLP16_ID, 5_000, -15.0, 0.0, 0.0112),
        (Model::PuckHiRes, 0x24, 5_000, -10.0, 0.0, 0.0074),
    ];
    for (model, product_id, raw, elevation_deg, azimuth_deg, vertical_m) in cases {
        let packet = PacketBuilder::new(STRONGEST, product_id)
            .azimuths(0, 20)
            .channel(0, 0, raw, 77)
            .build();
        let mut d = decoder(DecoderConfig::new(model));
        let mut sink = CollectSink::default();
        d.push_packet(&packet, HOUR0_NS, &mut sink);
        d.flush(&mut sink);
        assert_eq!(d.take_warning(), None, "{model}");
        let points = all_points(&sink);
        assert_eq!(points.len(), 1, "{model}");
        let p = points[0];
        assert_eq!(
            (p.intensity, p.ring, p.time_offset_ns),
            (77, 0, 0),
            "{model}"
        );
        let d_m = f64::from(raw) * model.spec().distance_unit_m;
        assert_eq!(d_m, 10.0, "{model}");
        // The decoder's own arithmetic, in f64, rounded once to f32: exact.
        let z = (d_m * elevation_deg.to_radians().sin() + vertical_m) as f32;
        assert_eq!(p.z, z, "{model}: z");
        // No horizontal offset either: the point lies on the beam through the origin.
        assert_point(
            &p,
            expected_xyz(d_m, elevation_deg, azimuth_deg, vertical_m),
            2e-6,
            &model.to_string(),
        );
    }
}

#[test]
fn vlp32c_dual_timing() {
    let mut b = PacketBuilder::new(DUAL, VLP32C_ID);
    for pair in 0..6 {
        let az = 20_000 + 20 * pair as u16;
        b = b
            .azimuth(2 * pair, az)
            .azimuth(2 * pair + 1, az)
            .channel(2 * pair, 31, 1_000, 1)
            .channel(2 * pair + 1, 31, 900, 2);
    }
    let mut d = decoder(DecoderConfig::new(Model::Vlp32c));
    let mut sink = CollectSink::default();
    d.push_packet(&b.build(), HOUR0_NS, &mut sink);
    let points = all_points(&sink);
    assert_eq!(points.len(), 12);
    for (i, p) in points.iter().enumerate() {
        // dual: 55.296·(b/2) + 2.304·(c/2) µs, relative to the first point (pair 0, ch 31).
        assert_eq!(p.time_offset_ns, (55_296 * (i / 2)) as u32, "{i}");
        let expected_m = if i % 2 == 0 { 4.0 } else { 3.6 };
        assert!((f64::from(p.range_m()) - expected_m).abs() < 1e-5);
    }
}

/// The nebula VLP-32C capture's restricted field of view (270°→90°) puts a jump from
/// ≈90.95° to ≈270.17° inside a packet (spec §1.4).
fn fov_jump_packet(toh_us: u32) -> Vec<u8> {
    let mut b = PacketBuilder::new(STRONGEST, VLP32C_ID)
        .all_channels(2_500, 1)
        .toh_us(toh_us);
    for block in 0..12u16 {
        let az = if block < 8 {
            8_956 + 20 * block
        } else {
            27_017 + 20 * (block - 8)
        };
        b = b.azimuth(usize::from(block), az);
    }
    b.build()
}

#[test]
fn field_of_view_jump_inside_a_packet_keeps_the_nominal_rate() {
    let mut d = decoder(DecoderConfig::new(Model::Vlp32c));
    let mut sink = CollectSink::default();
    d.push_packet(&fov_jump_packet(0), HOUR0_NS, &mut sink);
    assert_eq!(d.counters().azimuth_jumps, 1);
    let points = all_points(&sink);
    let spec = Model::Vlp32c.spec();
    // Block 0, laser 31 fires 15 × 2.304 µs after the block: 20 counts per 55.296 µs.
    let firing = 89.56 + 0.2 * 15.0 * 2.304 / 55.296;
    let expected = firing + spec.azimuth_offset_deg[31];
    assert!(
        angle_diff_deg(azimuth_deg(&points[31]), expected).abs() < 1e-3,
        "{} vs {expected}",
        azimuth_deg(&points[31])
    );
    // The naive packet average, (270.77° − 89.56°) / 11 blocks, would put it ~10° off.
    let naive = 89.56 + (181.21 / 11.0) * 15.0 * 2.304 / 55.296 + spec.azimuth_offset_deg[31];
    assert!(angle_diff_deg(naive, expected).abs() > 9.0);
    // After the jump the block azimuths are used as sent: block 8 laser 0 at 270.17° + 1.4°.
    assert!(angle_diff_deg(azimuth_deg(&points[8 * 32]), 270.17 + 1.4).abs() < 1e-3);
}

#[test]
fn field_of_view_sensor_with_the_cut_in_the_blind_sector() {
    // A 270°→90° sensor sends 180° of azimuth per revolution; cutting at 180° (inside the
    // blind sector) makes one frame per sweep, closed where the jump crosses 180°.
    let mut config = DecoderConfig::new(Model::Vlp32c);
    config.cut_azimuth_deg = 180.0;
    let mut d = decoder(config);
    let mut sink = CollectSink::default();
    let mut toh_us = 0u32;
    for _sweep in 0..3 {
        let mut az = 27_000u32;
        // 180° at 20 counts per block: 900 blocks = 75 packets.
        for _ in 0..75 {
            let packet = PacketBuilder::new(STRONGEST, VLP32C_ID)
                .azimuths(az, 20)
                .all_channels(2_500, 1)
                .toh_us(toh_us)
                .build();
            d.push_packet(&packet, HOUR0_NS + u64::from(toh_us) * 1_000, &mut sink);
            az = (az + 240) % 36_000;
            toh_us += 664;
        }
    }
    d.flush(&mut sink);
    let frames: Vec<_> = sink.frames.iter().map(|(f, _)| *f).collect();
    assert_eq!(frames.len(), 3, "{frames:?}");
    assert!(
        frames[0].started_mid_revolution && frames[0].end == FrameEnd::Cut && frames[0].partial
    );
    assert!(!frames[1].partial && frames[1].end == FrameEnd::Cut);
    assert_eq!(frames[1].points, 900 * 32);
    assert_eq!(frames[1].packets, 75);
    assert!(frames[2].partial && frames[2].end == FrameEnd::EndOfInput);
    assert_eq!(
        d.counters().azimuth_jumps,
        0,
        "the jump falls between packets here"
    );
}

/// `revolutions` turns of a VLP-16 at 600 rpm (40 counts per block, 480 per packet),
/// starting at azimuth `start_cdeg`, every channel returning `raw` counts.
fn spin_vlp16(
    d: &mut Decoder,
    sink: &mut CollectSink,
    start_cdeg: u32,
    packets: usize,
    toh_start_us: u32,
    host_ns: u64,
) {
    let mut az = start_cdeg;
    let mut toh_us = toh_start_us;
    for i in 0..packets {
        let packet = PacketBuilder::new(STRONGEST, VLP16_ID)
            .azimuths(az, 40)
            .all_channels(1_500, 1)
            .toh_us(toh_us)
            .build();
        d.push_packet(&packet, host_ns + i as u64 * 1_327_104, sink);
        az = (az + 480) % 36_000;
        toh_us = (toh_us + 1_327) % 3_600_000_000;
    }
}

#[test]
fn frames_cut_at_a_non_zero_angle() {
    let mut config = DecoderConfig::new(Model::Vlp16);
    config.cut_azimuth_deg = 90.0;
    let mut d = decoder(config);
    let mut sink = CollectSink::default();
    // Start at 0°, 2.5 turns: 75 packets per turn.
    spin_vlp16(&mut d, &mut sink, 0, 187, 0, HOUR0_NS);
    d.flush(&mut sink);
    let frames = &sink.frames;
    assert_eq!(frames.len(), 4, "0→90 partial, two full turns, the rest");
    assert!(
        frames[0].0.partial
            && frames[0].0.started_mid_revolution
            && frames[0].0.end == FrameEnd::Cut
    );
    assert_eq!(frames[0].0.points, 225 * 32, "blocks 0°..89.6°");
    for (info, points) in &frames[1..3] {
        assert!(!info.partial && info.end == FrameEnd::Cut, "{info:?}");
        assert_eq!(info.points, 900 * 32, "one revolution of blocks");
        // Starts at the cut: the first point is the firing at exactly 90°.
        assert!(angle_diff_deg(azimuth_deg(&points[0]), 90.0).abs() < 1e-4);
        // Ends just before it (the last firing of the block at 89.6°).
        let last = azimuth_deg(points.last().unwrap_or_else(|| panic!("empty")));
        assert!(
            angle_diff_deg(last, 90.0) < 0.0 && angle_diff_deg(last, 90.0) > -0.4,
            "{last}"
        );
        assert_eq!(
            info.last_point_ns - info.first_point_ns,
            u64::from(points[points.len() - 1].time_offset_ns)
        );
    }
    assert!(frames[3].0.partial && frames[3].0.end == FrameEnd::EndOfInput);
    // Consecutive frames follow each other: the gap is one firing-to-firing step.
    let gap = frames[2].0.first_point_ns - frames[1].0.last_point_ns;
    assert_eq!(gap, 55_296 - 15 * 2_304, "recharge between sequences");
    assert_eq!(d.counters().partial_frames, 2);
}

#[test]
fn time_runs_on_across_the_top_of_the_hour() {
    // The sensor's µs-past-the-hour wraps mid-capture; the host clock is 0.3 s behind.
    let mut d = decoder(DecoderConfig::new(Model::Vlp16));
    let mut sink = CollectSink::default();
    let start_us = 3_600_000_000 - 50 * 1_327;
    spin_vlp16(
        &mut d,
        &mut sink,
        0,
        160,
        start_us,
        HOUR0_NS + HOUR_NS - 50 * 1_327_104 - 300_000_000,
    );
    d.flush(&mut sink);
    let frames: Vec<_> = sink.frames.iter().map(|(f, _)| *f).collect();
    assert_eq!(frames.len(), 3);
    assert!(
        frames.iter().all(|f| f.end != FrameEnd::TimeGap),
        "{frames:?}"
    );
    // Frame 0 starts 50 packets before the hour.
    assert_eq!(
        frames[0].first_point_ns,
        HOUR0_NS + HOUR_NS - 50 * 1_327_000
    );
    assert!(frames[1].first_point_ns > frames[0].last_point_ns);
    assert!(frames[1].first_point_ns - frames[0].last_point_ns < 1_000_000);
    assert!(frames[2].first_point_ns > HOUR0_NS + HOUR_NS);
}

#[test]
fn a_gap_in_time_closes_the_frame_as_partial() {
    let mut d = decoder(DecoderConfig::new(Model::Vlp16));
    let mut sink = CollectSink::default();
    spin_vlp16(&mut d, &mut sink, 10_000, 10, 0, HOUR0_NS);
    // One second later, same azimuth region: a stall, not a new revolution.
    spin_vlp16(
        &mut d,
        &mut sink,
        15_000,
        10,
        1_000_000,
        HOUR0_NS + 1_000_000_000,
    );
    d.flush(&mut sink);
    let frames: Vec<_> = sink.frames.iter().map(|(f, _)| *f).collect();
    assert_eq!(frames.len(), 2);
    assert_eq!(
        (frames[0].end, frames[0].partial, frames[0].packets),
        (FrameEnd::TimeGap, true, 10)
    );
    assert!(frames[1].started_mid_revolution);
    assert_eq!(
        frames[1].first_point_ns - frames[0].first_point_ns,
        1_000_000_000
    );
}

#[test]
fn full_sink_overflow_is_counted() {
    let mut d = decoder(DecoderConfig::new(Model::Vlp16));
    let mut sink = CollectSink {
        capacity: Some(100),
        ..CollectSink::default()
    };
    spin_vlp16(&mut d, &mut sink, 0, 2, 0, HOUR0_NS);
    let info = d.flush(&mut sink).unwrap_or_else(|| panic!("no frame"));
    assert_eq!((info.points, info.overflow_points), (100, 2 * 384 - 100));
    assert_eq!(d.counters().overflow_points, 2 * 384 - 100);
    assert_eq!(d.counters().points, 100);
}

#[test]
fn range_limits_and_field_of_view_window_drop_and_count() {
    let mut config = DecoderConfig::new(Model::Vlp16);
    config.min_range_m = 3.5;
    config.max_range_m = 50.0;
    config.fov_deg = Some((350.0, 3.0));
    let mut d = decoder(config);
    let mut sink = CollectSink::default();
    // Blocks from 355° in 1° steps wrap past 0° and leave the window after 3°.
    let mut b = PacketBuilder::new(STRONGEST, VLP16_ID);
    for block in 0..12 {
        b = b.azimuth(block, ((35_500 + 100 * block) % 36_000) as u16);
        for c in 0..32 {
            let raw = if c == 5 { 1_000 } else { 2_000 }; // ch 5: 2 m, too close
            b = b.channel(block, c, raw, 1);
        }
    }
    d.push_packet(&b.build(), HOUR0_NS, &mut sink);
    let c = *d.counters();
    assert_eq!(c.out_of_range_points, 12);
    let inside = all_points(&sink);
    assert!(inside.iter().all(|p| {
        let a = azimuth_deg(p);
        !(3.0..350.0).contains(&a)
    }));
    assert_eq!(
        c.out_of_fov_points + inside.len() as u64 + c.out_of_range_points,
        12 * 32
    );
    assert!(c.out_of_fov_points > 0 && !inside.is_empty());
}

#[test]
fn configured_return_mode_overrides_the_byte_and_warns_once() {
    let dual_packet = PacketBuilder::new(DUAL, VLP16_ID)
        .azimuths(0, 40)
        .all_channels(1_000, 1)
        .build();
    let mut config = DecoderConfig::new(Model::Vlp16);
    config.return_mode = Some(ReturnMode::Strongest);
    let mut d = decoder(config);
    let mut sink = CollectSink::default();
    for _ in 0..3 {
        d.push_packet(&dual_packet, HOUR0_NS, &mut sink);
    }
    assert_eq!(d.counters().return_mode_mismatches, 3);
    assert_eq!(
        d.take_warning(),
        Some(Warning::ReturnModeMismatch {
            configured: ReturnMode::Strongest,
            packet: ReturnMode::Dual
        })
    );
    assert_eq!(d.take_warning(), None);
    // Decoded as single return: all 384 slots of each packet.
    assert_eq!(d.counters().points, 3 * 384);

    // A packet without factory bytes: rejected unless a mode is configured.
    let no_bytes = PacketBuilder::new(0, 0)
        .azimuths(0, 40)
        .all_channels(1_000, 1)
        .build();
    let mut d = decoder(DecoderConfig::new(Model::Vlp16));
    assert_eq!(
        d.push_packet(&no_bytes, HOUR0_NS, &mut sink),
        PacketOutcome::Rejected(PacketError::UnknownReturnMode { byte: 0 })
    );
    assert_eq!(d.counters().rejected.unknown_return_mode, 1);
    let mut config = DecoderConfig::new(Model::Vlp16);
    config.return_mode = Some(ReturnMode::Last);
    let mut d = decoder(config);
    assert!(matches!(
        d.push_packet(&no_bytes, HOUR0_NS, &mut sink),
        PacketOutcome::Points { points: 384, .. }
    ));
    let warning = d
        .take_warning()
        .unwrap_or_else(|| panic!("product 0x00 is not the VLP-16's"));
    assert!(warning.to_string().contains("0x00"), "{warning}");
}

#[test]
fn every_rejection_reason_is_counted() {
    let good = PacketBuilder::new(STRONGEST, VLP16_ID)
        .azimuths(0, 40)
        .build();
    let mut bad_flag = good.clone();
    bad_flag[701] = 0xDD; // block 7 flag FF DD
    let mut bad_azimuth = good.clone();
    bad_azimuth[302..304].copy_from_slice(&40_000u16.to_le_bytes());
    let mut bad_time = good.clone();
    bad_time[1200..1204].copy_from_slice(&u32::MAX.to_le_bytes());
    let mut d = decoder(DecoderConfig::new(Model::Vlp16));
    let mut sink = CollectSink::default();
    let cases: [(&[u8], PacketError); 5] = [
        (&good[..1205], PacketError::WrongLength { len: 1205 }),
        (&[0u8; 1212], PacketError::WrongLength { len: 1212 }),
        (
            &bad_flag,
            PacketError::BadBlockFlag {
                block: 7,
                flag: 0xDDFF,
            },
        ),
        (
            &bad_azimuth,
            PacketError::AzimuthOutOfRange {
                block: 3,
                azimuth_cdeg: 40_000,
            },
        ),
        (
            &bad_time,
            PacketError::TimestampOutOfRange { toh_us: u32::MAX },
        ),
    ];
    for (payload, error) in cases {
        assert_eq!(
            d.push_packet(payload, HOUR0_NS, &mut sink),
            PacketOutcome::Rejected(error)
        );
    }
    let r = d.counters().rejected;
    assert_eq!(
        (
            r.wrong_length,
            r.bad_block_flag,
            r.azimuth_out_of_range,
            r.timestamp_out_of_range,
            r.total()
        ),
        (2, 1, 1, 1, 5)
    );
    assert_eq!(d.counters().data_packets, 0);
    assert_eq!(d.flush(&mut sink), None);
}

#[test]
fn calibration_overrides_the_built_in_tables() {
    // Laser 0 moved to 0° elevation and +2° azimuth offset; 16 entries needed.
    let mut yaml = String::from("lasers:\n");
    for id in 0..16 {
        let (rot, vert) = if id == 0 {
            (-2f64.to_radians(), 0.0)
        } else {
            (0.0, 0.1)
        };
        yaml.push_str(&format!("- {{laser_id: {id}, rot_correction: {rot}, vert_correction: {vert}, vert_offset_correction: 0.0}}\n"));
    }
    yaml.push_str("distance_resolution: 0.004\n");
    let calibration = Calibration::from_ros_yaml(&yaml).unwrap_or_else(|e| panic!("{e}"));
    let mut config = DecoderConfig::new(Model::Vlp16);
    config.calibration = Some(calibration.clone());
    let mut d = decoder(config);
    let mut sink = CollectSink::default();
    let packet = PacketBuilder::new(STRONGEST, VLP16_ID)
        .azimuths(0, 40)
        .channel(0, 0, 1_000, 3)
        .build();
    d.push_packet(&packet, HOUR0_NS, &mut sink);
    let p = all_points(&sink)[0];
    assert_point(
        &p,
        expected_xyz(4.0, 0.0, 2.0, 0.0),
        1e-5,
        "calibrated laser 0",
    );

    let short = Calibration {
        lasers: calibration.lasers[..8].to_vec(),
        ..calibration
    };
    let mut config = DecoderConfig::new(Model::Vlp16);
    config.calibration = Some(short);
    assert_eq!(
        Decoder::new(config).err(),
        Some(ConfigError::CalibrationLaserCount {
            model: Model::Vlp16,
            needed: 16,
            found: 8
        })
    );
}

#[test]
fn invalid_configurations_are_refused() {
    let base = DecoderConfig::new(Model::Hdl32e);
    let cases = [
        (
            DecoderConfig {
                cut_azimuth_deg: f32::NAN,
                ..base.clone()
            },
            "cut",
        ),
        (
            DecoderConfig {
                fov_deg: Some((10.0, 10.0)),
                ..base.clone()
            },
            "fov",
        ),
        (
            DecoderConfig {
                min_range_m: 5.0,
                max_range_m: 1.0,
                ..base.clone()
            },
            "range",
        ),
        (
            DecoderConfig {
                min_range_m: f32::NAN,
                ..base.clone()
            },
            "range",
        ),
        (
            DecoderConfig {
                max_frame_span_ns: 0,
                ..base.clone()
            },
            "span",
        ),
        (
            DecoderConfig {
                max_frame_span_ns: u64::from(u32::MAX) + 1,
                ..base.clone()
            },
            "span",
        ),
    ];
    for (config, what) in cases {
        let err = Decoder::new(config).err();
        let ok = match what {
            "cut" => matches!(err, Some(ConfigError::CutAzimuth { .. })),
            "fov" => matches!(err, Some(ConfigError::FieldOfView { .. })),
            "range" => matches!(err, Some(ConfigError::RangeLimits { .. })),
            _ => matches!(err, Some(ConfigError::MaxFrameSpan { .. })),
        };
        assert!(ok, "{what}: {err:?}");
    }
}

#[test]
fn lost_packets_are_counted_from_timestamp_gaps() {
    let mut d = decoder(DecoderConfig::new(Model::Vlp16));
    let mut sink = CollectSink::default();
    let packet = |toh_us: u32| {
        PacketBuilder::new(STRONGEST, VLP16_ID)
            .azimuths(0, 40)
            .toh_us(toh_us)
            .build()
    };
    // 1327.104 µs apart, truncated to µs as the sensor does.
    let stamp = |i: u64| (i * 1_327_104 / 1_000) as u32;
    for i in [0, 1, 2, 6, 7] {
        d.push_packet(&packet(stamp(i)), HOUR0_NS, &mut sink);
    }
    assert_eq!(d.counters().lost_packets, 3, "packets 3, 4 and 5 missing");
    // Out of order by one packet: nothing lost, nothing double counted after it.
    d.push_packet(&packet(stamp(9)), HOUR0_NS, &mut sink);
    d.push_packet(&packet(stamp(8)), HOUR0_NS, &mut sink);
    d.push_packet(&packet(stamp(10)), HOUR0_NS, &mut sink);
    assert_eq!(
        d.counters().lost_packets,
        4,
        "packet 8 counted lost when 9 came first, and not again"
    );
    // A long silence is an interruption, not loss.
    d.push_packet(&packet(stamp(10) + 5_000_000), HOUR0_NS, &mut sink);
    assert_eq!(d.counters().lost_packets, 4);
    // Across the hour wrap.
    d.push_packet(&packet(3_599_999_000), HOUR0_NS, &mut sink);
    d.push_packet(
        &packet(3_599_999_000 + 2 * 1_327 - 3_600_000_000),
        HOUR0_NS,
        &mut sink,
    );
    assert_eq!(d.counters().lost_packets, 5);
    // Dual return halves the period.
    let mut d = decoder(DecoderConfig::new(Model::Vlp16));
    let dual = |toh_us: u32| PacketBuilder::new(DUAL, VLP16_ID).toh_us(toh_us).build();
    for toh in [0, 664, 1_327, 1_991] {
        d.push_packet(&dual(toh), HOUR0_NS, &mut sink);
    }
    assert_eq!(d.counters().lost_packets, 0);
}

/// A mount (robot <- sensor) moves every decoded point exactly as `Mount::apply` would.
#[test]
fn a_mount_puts_every_point_in_the_robot_frame() {
    let packet = PacketBuilder::new(STRONGEST, VLP16_ID)
        .toh_us(1_000_000)
        .azimuths(1_000, 40)
        .all_channels(2_500, 40)
        .build();
    let decode = |config: DecoderConfig| {
        let mut d = decoder(config);
        let mut sink = CollectSink::default();
        d.push_packet(&packet, HOUR0_NS + 1_000_000_000, &mut sink);
        all_points(&sink)
    };
    let plain = decode(DecoderConfig::new(Model::Vlp16));
    let mount = lidarflow_velodyne::Mount::from_rpy_deg([0.0, 5.0, 180.0], [0.8, 0.0, 1.9]);
    let mut config = DecoderConfig::new(Model::Vlp16);
    config.mount = Some(mount);
    let mounted = decode(config);
    assert_eq!(plain.len(), 384, "12 blocks x 32 firings");
    assert_eq!(plain.len(), mounted.len());
    for (p, m) in plain.iter().zip(&mounted) {
        let mut expected = *p;
        mount.apply(&mut expected);
        assert_eq!(*m, expected);
    }
    // Facing backwards: the points 5 m ahead of the sensor are behind the robot.
    assert!(plain.iter().all(|p| p.x > 3.0));
    assert!(mounted.iter().all(|p| p.x < 0.8 - 3.0));
}
