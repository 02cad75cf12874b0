//! Tests of the simulated Ouster: its metadata and packets go through the real decoder
//! (`lidarflow-ouster`), and the decoded points must land where the simulator's rays hit.

// Tests may panic on the unexpected: the workspace warns on unwrap outside tests only.
#![allow(clippy::unwrap_used)]

use lidarflow_ouster::{
    Decoder, DecoderConfig, FrameInfo, FrameSink, HeaderType, MetadataLayout, Point, PointSink,
    Profile, SensorInfo,
};

use crate::ouster::{
    encoder_rad, OusterConfig, OusterConfigError, OusterSimulator, PacketBufferError,
};
use crate::pose::Pose;
use crate::scene::{Class, Ray, Scene};
use crate::vlp16::{Echo, GroundTruth, RangeNoise};
use crate::{Trajectory, ROAD_HALF_WIDTH_M};

/// Collects decoded frames.
#[derive(Default)]
struct Collect {
    current: Vec<Point>,
    frames: Vec<(FrameInfo, Vec<Point>)>,
}

impl PointSink for Collect {
    fn push(&mut self, point: Point) -> bool {
        self.current.push(point);
        true
    }
}

impl FrameSink for Collect {
    fn finish(&mut self, frame: &FrameInfo) {
        self.frames
            .push((*frame, std::mem::take(&mut self.current)));
    }
}

/// No noise, no dropouts.
fn exact() -> OusterConfig {
    OusterConfig {
        range_noise: RangeNoise::None,
        dropout_probability: 0.0,
        ..OusterConfig::default()
    }
}

fn street(config: OusterConfig) -> OusterSimulator {
    OusterSimulator::new(Scene::street(11), Trajectory::street(), config).unwrap()
}

/// Packets `first..first + count` with their truth.
fn make(sim: &mut OusterSimulator, first: u64, count: u64) -> Vec<(Vec<u8>, Vec<GroundTruth>)> {
    sim.seek(first);
    (0..count)
        .map(|_| {
            let mut p = vec![0u8; sim.packet_bytes()];
            let mut t = vec![GroundTruth::default(); sim.pixels_per_packet()];
            sim.next_packet(&mut p, &mut t).unwrap();
            (p, t)
        })
        .collect()
}

fn decoder(sim: &OusterSimulator) -> Decoder {
    let info = SensorInfo::from_json(&sim.metadata_json()).unwrap();
    Decoder::new(&info, DecoderConfig::default()).unwrap()
}

fn decode(decoder: &mut Decoder, packets: &[(Vec<u8>, Vec<GroundTruth>)]) -> Collect {
    let mut sink = Collect::default();
    for (i, (p, _)) in packets.iter().enumerate() {
        decoder.push_packet(p, i as u64, &mut sink);
    }
    decoder.flush(&mut sink);
    sink
}

fn le16(p: &[u8], at: usize) -> u16 {
    u16::from_le_bytes([p[at], p[at + 1]])
}

fn le64(p: &[u8], at: usize) -> u64 {
    u64::from_le_bytes(p[at..at + 8].try_into().unwrap())
}

/// Column `c`'s byte offset in a packet of `rows` rows (§2.1: 32 + c (12 + 12 H)).
fn column_at(c: usize, rows: usize) -> usize {
    32 + c * (12 + 12 * rows)
}

#[test]
fn the_metadata_parses_with_the_decoder_in_every_mode() {
    let configs = [
        (OusterConfig::default(), 12_544),
        (
            OusterConfig {
                columns_per_frame: 512,
                frames_per_second: 20,
                channels: 32,
                firmware: "v2.3.0".into(),
                ..OusterConfig::default()
            },
            6_400,
        ),
        (
            OusterConfig {
                columns_per_frame: 2048,
                channels: 128,
                firmware: "v3.2.0-rc.1".into(),
                ..OusterConfig::default()
            },
            24_832,
        ),
        (
            OusterConfig {
                frames_per_second: 20,
                channels: 16,
                ..OusterConfig::default()
            },
            3_328,
        ),
    ];
    for (config, packet_bytes) in configs {
        let sim = street(config.clone());
        let info = SensorInfo::from_json(&sim.metadata_json()).unwrap();
        let (w, h) = (config.columns_per_frame, config.channels);
        assert_eq!(info.layout, MetadataLayout::Current);
        assert_eq!(info.prod_line, format!("OS-1-{h}"));
        assert_eq!(info.serial_number, config.serial_number);
        assert_eq!(info.firmware, config.firmware);
        assert_eq!(info.init_id, config.init_id);
        let mode = info.lidar_mode.unwrap();
        assert_eq!((mode.columns, mode.fps), (w, config.frames_per_second));
        assert_eq!(
            (
                info.columns_per_frame,
                info.pixels_per_column,
                info.columns_per_packet
            ),
            (w, h, 16)
        );
        assert_eq!(info.column_window, (0, w - 1));
        assert_eq!(info.profile, Profile::Rng19Rfl8Sig16Nir16);
        assert_eq!(info.header_type, HeaderType::Standard);
        assert_eq!(
            (info.udp_port_lidar, info.udp_port_imu),
            (Some(7502), Some(7503))
        );
        assert_eq!(info.lidar_origin_to_beam_origin_mm, 15.806);
        assert_eq!(info.beam_to_lidar_transform[3], 15.806);
        assert_eq!(info.lidar_to_sensor_transform[11], 36.18);
        assert_eq!(info.lidar_to_sensor_transform[0], -1.0);
        let altitudes: Vec<f64> = sim.beam_altitude_angles_deg().collect();
        let azimuths: Vec<f64> = sim.beam_azimuth_angles_deg().collect();
        assert_eq!(info.beam_altitude_angles_deg, altitudes);
        assert_eq!(info.beam_azimuth_angles_deg, azimuths);
        assert_eq!(
            info.pixel_shift_by_row,
            sim.pixel_shift_by_row().collect::<Vec<_>>()
        );
        // An OS1: +16.6°..-16.6° evenly, top row first; offsets of about ±3.1° and ±1°.
        assert!(
            (altitudes[0] - 16.6).abs() < 1e-9 && (altitudes[h as usize - 1] + 16.6).abs() < 1e-9
        );
        let step = 33.2 / f64::from(h - 1);
        assert!(altitudes
            .windows(2)
            .all(|a| (a[0] - a[1] - step).abs() < 0.002));
        assert!(azimuths.iter().all(|a| (0.5..3.5).contains(&a.abs())));
        // The shift is the offset in columns (positive offset: ahead in the image).
        for (shift, az) in info
            .pixel_shift_by_row
            .iter()
            .zip(&info.beam_azimuth_angles_deg)
        {
            assert_eq!(f64::from(*shift), (az * f64::from(w) / 360.0).round());
        }
        let decoder = Decoder::new(&info, DecoderConfig::default()).unwrap();
        assert_eq!(decoder.packet_format().packet_bytes, packet_bytes);
        assert_eq!(sim.packet_bytes(), packet_bytes);
        let fw3 = !config.firmware.starts_with("v2");
        assert_eq!((decoder.checks_crc(), sim.sends_crc()), (fw3, fw3));
    }
}

#[test]
fn the_decoder_accepts_every_packet_and_finds_every_return() {
    for config in [
        OusterConfig::default(),
        OusterConfig {
            firmware: "v2.5.3".into(),
            dropout_probability: 0.2,
            ..OusterConfig::default()
        },
    ] {
        let mut sim = street(config);
        let per_frame = sim.packets_per_frame() as usize;
        let packets = make(&mut sim, 0, 3 * per_frame as u64);
        let mut decoder = decoder(&sim);
        let sink = decode(&mut decoder, &packets);
        let counters = *decoder.counters();
        assert_eq!(counters.rejected.total(), 0, "{counters:?}");
        assert_eq!(counters.lidar_packets, packets.len() as u64);
        let checked = if sim.sends_crc() {
            packets.len() as u64
        } else {
            0
        };
        assert_eq!(counters.crc_checked, checked);
        assert_eq!(decoder.take_warning(), None);
        assert_eq!(sink.frames.len(), 3);
        for (f, (info, points)) in sink.frames.iter().enumerate() {
            assert!(!info.partial, "{info:?}");
            assert_eq!(info.frame_id, f as u32);
            assert_eq!(info.init_id, sim.config().init_id);
            assert_eq!((info.packets, info.missing_columns), (64, 0));
            let truth = packets[f * per_frame..(f + 1) * per_frame]
                .iter()
                .flat_map(|(_, t)| t.iter());
            let (mut hits, mut silent) = (0usize, 0u32);
            for t in truth {
                match t.echo {
                    Echo::Hit => hits += 1,
                    Echo::Miss | Echo::Dropout => silent += 1,
                }
            }
            assert_eq!(points.len(), hits);
            assert_eq!(info.points, hits);
            assert_eq!(info.zero_range_returns, silent);
            assert!(hits > 30_000, "{hits} of {} pixels returned", 1024 * 64);
            // 1024 columns: time offsets reach (W - 1) column periods.
            let last = points.iter().map(|p| p.time_offset_ns).max().unwrap();
            assert_eq!(u64::from(last), (1023 * 100_000_000u64) / 1024);
        }
    }
}

#[test]
fn the_crc_is_the_spec_crc_and_a_flipped_bit_is_caught() {
    let mut sim = street(OusterConfig::default());
    let packets = make(&mut sim, 0, 70);
    for (p, _) in &packets {
        let stored = le64(p, p.len() - 8);
        assert_eq!(stored, lidarflow_ouster::crc64_xz(&p[..p.len() - 8]));
    }
    let mut broken = packets.clone();
    broken[3].0[1000] ^= 0x10;
    let mut decoder = decoder(&sim);
    decode(&mut decoder, &broken);
    assert_eq!(decoder.counters().rejected.crc_mismatch, 1);
    // FW 2.x has no CRC: the footer is all zeros.
    let mut old = street(OusterConfig {
        firmware: "v2.4.0".into(),
        ..OusterConfig::default()
    });
    let (p, _) = &make(&mut old, 5, 1)[0];
    assert!(p[p.len() - 32..].iter().all(|b| *b == 0));
}

/// Each decoded point of the frames of `packets` with its (packet, column, row) and
/// truth, pairing the returns in packet order.
fn paired<'a>(
    sim: &OusterSimulator,
    first: u64,
    packets: &'a [(Vec<u8>, Vec<GroundTruth>)],
    sink: &'a Collect,
) -> Vec<(u64, usize, usize, GroundTruth, Point, &'a FrameInfo)> {
    let rows = usize::from(sim.config().channels);
    let per_frame = sim.packets_per_frame() as usize;
    let mut out = Vec::new();
    for (f, (info, points)) in sink.frames.iter().enumerate() {
        let mut next = points.iter();
        for (i, (_, truth)) in packets[f * per_frame..(f + 1) * per_frame]
            .iter()
            .enumerate()
        {
            for (k, t) in truth.iter().enumerate() {
                if t.echo == Echo::Hit {
                    let index = first + (f * per_frame + i) as u64;
                    out.push((index, k / rows, k % rows, *t, *next.next().unwrap(), info));
                }
            }
        }
        assert!(next.next().is_none());
    }
    out
}

#[test]
fn decoded_points_are_where_the_rays_hit() {
    let mut sim = street(exact());
    let rows = usize::from(sim.config().channels);
    let packets = make(&mut sim, 0, 128);
    let sink = decode(&mut decoder(&sim), &packets);
    let mut worst = 0.0f64;
    let mut classes = std::collections::HashMap::new();
    for (index, col, row, truth, point, info) in paired(&sim, 0, &packets, &sink) {
        assert_eq!(
            usize::from(point.ring),
            rows - 1 - row,
            "rows run top to bottom"
        );
        let ray = sim.beam_ray(index, col, row).unwrap();
        assert_eq!(
            u64::from(point.time_offset_ns),
            ray.time_ns - info.first_column_ns
        );
        let hit = sim
            .scene()
            .cast(
                ray.origin_m,
                ray.direction,
                ray.time_s,
                sim.config().max_range_m,
            )
            .unwrap();
        assert_eq!((hit.class, hit.object_id), (truth.class, truth.object_id));
        let world = [0, 1, 2].map(|i| ray.origin_m[i] + hit.range_m * ray.direction[i]);
        let expected = sim.pose_at_ns(ray.time_ns).world_to_sensor(world);
        let error = (0..3)
            .map(|i| (f64::from([point.x, point.y, point.z][i]) - expected[i]).powi(2))
            .sum::<f64>()
            .sqrt();
        worst = worst.max(error);
        assert!(
            error < 0.0015,
            "{error} m at packet {index} col {col} row {row}"
        );
        assert_eq!(point.intensity, u16::from(hit.reflectivity));
        *classes.entry(truth.class).or_insert(0usize) += 1;
    }
    assert!(worst > 0.0001, "quantisation shows: {worst}");
    for class in [Class::Road, Class::Building, Class::Car, Class::Sidewalk] {
        assert!(
            classes.get(&class).copied().unwrap_or(0) > 1000,
            "{classes:?}"
        );
    }
}

#[test]
fn road_returns_lie_on_the_road_in_the_world() {
    // Independent of the simulator's rays: the decoder's XYZ, posed at the column time.
    let mut sim = street(exact());
    let packets = make(&mut sim, 640, 128);
    let sink = decode(&mut decoder(&sim), &packets);
    let mut road = 0;
    for (_, _, _, truth, p, info) in paired(&sim, 640, &packets, &sink) {
        if truth.class != Class::Road {
            continue;
        }
        let pose = sim.pose_at_ns(info.first_column_ns + u64::from(p.time_offset_ns));
        let w = pose.sensor_to_world([f64::from(p.x), f64::from(p.y), f64::from(p.z)]);
        assert!(w[1].abs() < ROAD_HALF_WIDTH_M + 0.002);
        let dz = w[2] - sim.scene().ground_height_m(w[0], w[1]);
        assert!(dz.abs() < 0.0015, "{dz} m off the road at {w:?}");
        road += 1;
    }
    assert!(road > 10_000, "{road}");
}

#[test]
fn beams_fan_out_by_altitude_and_look_off_by_their_azimuth() {
    let mut sim = street(exact());
    let w = usize::from(sim.config().columns_per_frame);
    let rows = usize::from(sim.config().channels);
    let altitudes: Vec<f64> = sim.beam_altitude_angles_deg().collect();
    let azimuths: Vec<f64> = sim.beam_azimuth_angles_deg().collect();
    let shifts: Vec<i32> = sim.pixel_shift_by_row().collect();
    let packets = make(&mut sim, 0, 64);
    let sink = decode(&mut decoder(&sim), &packets);
    let mut checked = 0;
    let per_packet = usize::from(sim.config().columns_per_packet);
    let column_deg = 360.0 / w as f64;
    for (index, col, row, _, p, _) in paired(&sim, 0, &packets, &sink) {
        // Relative to the lidar origin, 36.18 mm above the sensor origin.
        let (x, y, z) = (f64::from(p.x), f64::from(p.y), f64::from(p.z) - 0.03618);
        let horizontal = x.hypot(y);
        if horizontal < 5.0 {
            continue; // the 16 mm beam origin offset blurs angles up close
        }
        let elevation = z.atan2(horizontal).to_degrees();
        assert!((elevation - altitudes[rows - 1 - usize::from(p.ring)]).abs() < 0.2);
        let mid = (index as usize % 64) * per_packet + col;
        // The sensor frame is the lidar frame turned half a turn: +180°.
        let wrap = |a: f64| (a + 540.0).rem_euclid(360.0) - 180.0;
        let azimuth = y.atan2(x).to_degrees();
        let encoder = encoder_rad(mid, w).to_degrees() + 180.0;
        assert!(wrap(azimuth - (encoder - azimuths[row])).abs() < 0.2);
        // Destaggered, every row of a column looks the same way (to the rounding).
        let destaggered = (mid as i64 + i64::from(shifts[row])).rem_euclid(w as i64) as usize;
        let image = encoder_rad(destaggered, w).to_degrees() + 180.0;
        assert!(wrap(azimuth - image).abs() < 0.5 * column_deg + 0.2);
        checked += 1;
    }
    assert!(checked > 20_000, "{checked}");
}

#[test]
fn frame_ids_wrap_and_timestamps_advance_by_the_column_period() {
    let mut sim = street(OusterConfig::default());
    let per_frame = sim.packets_per_frame();
    let first = 65_534 * per_frame;
    let packets = make(&mut sim, first, 3 * per_frame);
    let config = sim.config().clone();
    let mut last_ns = None;
    for (i, (p, _)) in packets.iter().enumerate() {
        let index = first + i as u64;
        assert_eq!(le16(p, 0), 1, "packet type");
        let frame_id = u64::from(le16(p, 2));
        assert_eq!(frame_id, (index / per_frame) % 65_536);
        let init = u32::from_le_bytes([p[4], p[5], p[6], 0]);
        let serial = u64::from_le_bytes([p[7], p[8], p[9], p[10], p[11], 0, 0, 0]);
        assert_eq!((init, serial), (config.init_id, config.serial_number));
        let stamp = sim.stamp(index);
        for c in 0..16 {
            let at = column_at(c, 64);
            let ts = le64(p, at);
            assert_eq!(usize::from(le16(p, at + 8)), (i % 64) * 16 + c);
            assert_eq!(le16(p, at + 10), 1, "valid");
            if c == 0 {
                assert_eq!(ts, stamp.first_firing_ns);
            }
            if let Some(prev) = last_ns {
                // 1 s / (1024 × 10) = 97 656.25 ns.
                assert!(matches!(ts - prev, 97_656 | 97_657), "{}", ts - prev);
            }
            last_ns = Some(ts);
        }
        assert_eq!(stamp.capture_ns, sim.stamp(index + 1).first_firing_ns);
    }
    assert_eq!(le16(&packets[2 * per_frame as usize - 1].0, 2), 65_535);
    assert_eq!(le16(&packets[2 * per_frame as usize].0, 2), 0);
    let mut decoder = decoder(&sim);
    let sink = decode(&mut decoder, &packets);
    let ids: Vec<u32> = sink.frames.iter().map(|(f, _)| f.frame_id).collect();
    assert_eq!(ids, [65_534, 65_535, 0]);
    assert!(sink.frames.iter().all(|(f, _)| !f.partial));
    assert_eq!(decoder.counters().late_packets, 0);
    // Other modes: the column period follows W and fps.
    for (columns, fps, period) in [
        (2048, 10, 48_828.125),
        (512, 20, 97_656.25),
        (512, 10, 195_312.5),
    ] {
        let mut sim = street(OusterConfig {
            columns_per_frame: columns,
            frames_per_second: fps,
            ..OusterConfig::default()
        });
        let packets = make(&mut sim, 0, 4);
        let t0 = le64(&packets[0].0, column_at(0, 64));
        let t = le64(&packets[3].0, column_at(15, 64));
        assert_eq!(t - t0, (63.0 * period) as u64);
        assert_eq!(
            sim.packets_per_second(),
            f64::from(columns) * f64::from(fps) / 16.0
        );
    }
}

#[test]
fn the_same_index_gives_the_same_bytes() {
    let mut sim = street(OusterConfig::default());
    let stream = make(&mut sim, 100, 30);
    assert_eq!(make(&mut sim, 100, 30), stream, "seek back");
    let mut other = street(OusterConfig::default());
    let (mut p, mut t) = (vec![0u8; 12_544], vec![GroundTruth::default(); 1024]);
    other.packet(117, &mut p, &mut t).unwrap();
    assert_eq!((p, t), stream[17], "a fresh simulator, one packet alone");
    let mut reseeded = street(OusterConfig {
        seed: 1,
        ..OusterConfig::default()
    });
    let differ = make(&mut reseeded, 100, 30)
        .iter()
        .zip(&stream)
        .filter(|(a, b)| a.0 != b.0)
        .count();
    assert_eq!(differ, 30, "another seed, other noise");
}

#[test]
fn noise_and_dropouts_follow_the_configuration() {
    let sigma_m = 0.02;
    let mut sim = street(OusterConfig {
        range_noise: RangeNoise::Gaussian { sigma_m },
        dropout_probability: 0.1,
        ..OusterConfig::default()
    });
    let packets = make(&mut sim, 0, 64);
    let (mut errors, mut dropped, mut in_range) = (Vec::new(), 0, 0);
    for (i, (p, truth)) in packets.iter().enumerate() {
        for (k, t) in truth.iter().enumerate() {
            let (col, row) = (k / 64, k % 64);
            let at = column_at(col, 64) + 12 + 12 * row;
            let range_mm = u32::from_le_bytes(p[at..at + 4].try_into().unwrap()) & 0x7_FFFF;
            match t.echo {
                Echo::Miss => assert_eq!(range_mm, 0),
                Echo::Dropout => {
                    assert_eq!(range_mm, 0);
                    dropped += 1;
                    in_range += 1;
                }
                Echo::Hit => {
                    in_range += 1;
                    let ray = sim.beam_ray(i as u64, col, row).unwrap();
                    let hit = sim
                        .scene()
                        .cast(ray.origin_m, ray.direction, ray.time_s, 120.0);
                    let exact_mm = hit.unwrap().range_m * 1000.0 + 15.806;
                    errors.push((f64::from(range_mm) - exact_mm) * 1e-3);
                }
            }
        }
    }
    let rate = f64::from(dropped) / f64::from(in_range);
    assert!((rate - 0.1).abs() < 0.01, "{rate}");
    let n = errors.len() as f64;
    let mean = errors.iter().sum::<f64>() / n;
    let std = (errors.iter().map(|e| (e - mean).powi(2)).sum::<f64>() / n).sqrt();
    assert!(mean.abs() < 0.001, "{mean}");
    assert!((std - sigma_m).abs() < 0.05 * sigma_m, "{std}");
    assert!(errors.iter().all(|e| e.abs() <= 4.0 * sigma_m + 0.0006));
}

#[test]
fn reflectivity_signal_and_near_ir_are_plausible() {
    let mut sim = street(exact());
    let packets = make(&mut sim, 0, 320);
    let (mut road, mut sign, mut near, mut far, mut sky) = (vec![], vec![], vec![], vec![], vec![]);
    for (p, truth) in &packets {
        for (k, t) in truth.iter().enumerate() {
            let at = column_at(k / 64, 64) + 12 + 12 * (k % 64);
            let range_m =
                f64::from(u32::from_le_bytes(p[at..at + 4].try_into().unwrap()) & 0x7_FFFF) * 1e-3;
            let (refl, signal, nir) = (p[at + 4], le16(p, at + 6), le16(p, at + 8));
            match (t.echo, t.class) {
                (Echo::Miss, _) => sky.push(nir),
                (_, Class::Road) => {
                    road.push(refl);
                    if range_m < 8.0 {
                        near.push(signal);
                    } else if range_m > 20.0 {
                        far.push(signal);
                    }
                }
                (_, Class::TrafficSign) => sign.push(refl),
                _ => {}
            }
            if t.echo == Echo::Hit {
                assert!(signal >= 1);
            }
        }
    }
    assert!(road.iter().all(|r| *r < 30));
    assert!(
        !sign.is_empty() && sign.iter().all(|r| *r > 150),
        "{}",
        sign.len()
    );
    let min_near = near.iter().min().unwrap();
    let max_far = far.iter().max().unwrap();
    assert!(
        min_near > max_far,
        "signal falls with range: {min_near} vs {max_far}"
    );
    assert!(!sky.is_empty() && sky.iter().all(|n| *n > 1000));
}

#[test]
fn culling_never_changes_what_a_ray_hits() {
    let trajectories = [
        Trajectory::street(),
        Trajectory::Straight {
            start_m: [30.0, -1.75, 1.8],
            yaw_rad: 0.3,
            speed_mps: 30.0,
        },
        Trajectory::Turning {
            pose: Pose {
                position_m: [290.0, 2.0, 4.5],
                yaw_rad: 1.0,
                pitch_rad: 0.1,
                roll_rad: -0.05,
            },
            yaw_rate_rad_s: -2.0,
        },
    ];
    for trajectory in trajectories {
        for (columns, fps) in [(512, 20), (2048, 10)] {
            let config = OusterConfig {
                columns_per_frame: columns,
                frames_per_second: fps,
                ..exact()
            };
            let mut sim = OusterSimulator::new(Scene::street(21), trajectory, config).unwrap();
            let mut compared = 0;
            for index in (0..6000u64).step_by(97) {
                sim.prepare(index);
                for col in 0..16 {
                    for row in 0..64 {
                        let b = sim.beam_ray(index, col, row).unwrap();
                        let ray = Ray::new(b.origin_m, b.direction);
                        let culled =
                            sim.scene()
                                .cast_among(sim.candidates(), &ray, b.time_s, 120.0);
                        let all = sim.scene().cast(b.origin_m, b.direction, b.time_s, 120.0);
                        assert_eq!(culled, all, "{trajectory:?} packet {index} {col} {row}");
                        compared += 1;
                    }
                }
            }
            assert!(compared > 60_000);
        }
    }
}

#[test]
fn configuration_is_validated() {
    let refused = |config: OusterConfig| {
        OusterSimulator::new(Scene::street(1), Trajectory::street(), config).unwrap_err()
    };
    let d = OusterConfig::default;
    for (columns, fps) in [(2048, 20), (1000, 10), (1024, 15), (4096, 5)] {
        let e = refused(OusterConfig {
            columns_per_frame: columns,
            frames_per_second: fps,
            ..d()
        });
        assert_eq!(e, OusterConfigError::LidarMode { columns, fps });
    }
    for channels in [0, 8, 63, 256] {
        assert_eq!(
            refused(OusterConfig { channels, ..d() }),
            OusterConfigError::Channels(channels)
        );
    }
    for columns_per_packet in [0, 24] {
        assert!(matches!(
            refused(OusterConfig {
                columns_per_packet,
                ..d()
            }),
            OusterConfigError::ColumnsPerPacket { .. }
        ));
    }
    assert_eq!(
        refused(OusterConfig {
            columns_per_packet: 64,
            channels: 128,
            ..d()
        }),
        OusterConfigError::PacketTooLarge(32 + 64 * (12 + 128 * 12) + 32)
    );
    for p in [-0.1, 1.5, f64::NAN] {
        assert!(matches!(
            refused(OusterConfig {
                dropout_probability: p,
                ..d()
            }),
            OusterConfigError::DropoutProbability(_)
        ));
    }
    for noise in [
        RangeNoise::Gaussian { sigma_m: -0.01 },
        RangeNoise::Uniform {
            half_width_m: f64::INFINITY,
        },
    ] {
        assert!(matches!(
            refused(OusterConfig {
                range_noise: noise,
                ..d()
            }),
            OusterConfigError::RangeNoise(_)
        ));
    }
    for max_range_m in [0.0, -1.0, 600.0, f64::NAN] {
        assert!(matches!(
            refused(OusterConfig { max_range_m, ..d() }),
            OusterConfigError::MaxRange(_)
        ));
    }
    assert_eq!(
        refused(OusterConfig {
            serial_number: 1 << 40,
            ..d()
        }),
        OusterConfigError::SerialNumber(1 << 40)
    );
    assert_eq!(
        refused(OusterConfig {
            init_id: 1 << 24,
            ..d()
        }),
        OusterConfigError::InitId(1 << 24)
    );
    let e = refused(OusterConfig {
        firmware: "3.0.1\"".into(),
        ..d()
    });
    assert_eq!(e, OusterConfigError::Firmware("3.0.1\"".into()));
    assert!(e.to_string().contains("vMAJOR.MINOR.PATCH"), "{e}");
    // The edges that are allowed.
    for config in [
        OusterConfig {
            columns_per_packet: 1,
            ..d()
        },
        OusterConfig {
            max_range_m: 524.0,
            serial_number: (1 << 40) - 1,
            ..d()
        },
        OusterConfig {
            dropout_probability: 1.0,
            init_id: (1 << 24) - 1,
            ..d()
        },
    ] {
        let sim = OusterSimulator::new(Scene::street(1), Trajectory::street(), config).unwrap();
        SensorInfo::from_json(&sim.metadata_json()).unwrap();
    }
}

#[test]
fn wrong_buffers_are_refused_and_absurd_indices_do_not_panic() {
    let mut sim = street(OusterConfig::default());
    let (mut p, mut t) = (vec![0u8; 12_543], vec![GroundTruth::default(); 1024]);
    assert_eq!(
        sim.next_packet(&mut p, &mut t),
        Err(PacketBufferError::Packet {
            expected: 12_544,
            found: 12_543
        })
    );
    let mut p = vec![0u8; 12_544];
    assert_eq!(
        sim.next_packet(&mut p, &mut t[..1000]),
        Err(PacketBufferError::Truth {
            expected: 1024,
            found: 1000
        })
    );
    assert_eq!(sim.next_index(), 0, "nothing was made");
    assert!(p.iter().all(|b| *b == 0));
    sim.seek(u64::MAX);
    let stamp = sim.next_packet(&mut p, &mut t).unwrap();
    assert_eq!((stamp.index, sim.next_index()), (u64::MAX, u64::MAX));
    assert_eq!(le16(&p, 0), 1);
    assert!(sim.beam_ray(0, 16, 0).is_none() && sim.beam_ray(0, 0, 64).is_none());
}
