//! Both methods on edge cases, synthetic terrain and the simulated street.
#![allow(clippy::unwrap_used, clippy::expect_used)]

mod common;

use common::{jitter, street_frames_of, surface, wall_y};
use lidarflow_cloud::{label, Point};
use lidarflow_segment::{
    segment, validate, GroundModel, Method, PatchStatus, RansacParams, SegmentError, Workspace,
    ZoneParams,
};
use lidarflow_sim::Class;

const H: f32 = 1.73;

fn ransac() -> Method {
    Method::Ransac(RansacParams::default())
}

fn zones() -> Method {
    Method::Zones(ZoneParams::default())
}

fn run(method: &Method, input: &[Point]) -> (Vec<Point>, GroundModel) {
    let mut out = vec![Point::default(); input.len()];
    let model = segment(method, input, &mut out, &mut Workspace::new()).unwrap();
    (out, model)
}

fn ground_fraction(out: &[Point], range: std::ops::Range<usize>) -> f64 {
    let n = range.len();
    out[range]
        .iter()
        .filter(|p| p.label == label::GROUND)
        .count() as f64
        / n as f64
}

/// The normal angle between a model plane and a unit normal, degrees.
fn angle_deg(plane: [f32; 4], normal: [f32; 3]) -> f32 {
    let dot = plane[0] * normal[0] + plane[1] * normal[1] + plane[2] * normal[2];
    dot.abs().min(1.0).acos().to_degrees()
}

#[test]
fn empty_input_is_no_ground_for_both() {
    for method in [ransac(), zones()] {
        let (out, model) = run(&method, &[]);
        assert!(out.is_empty());
        assert_eq!(model, GroundModel::NONE);
        assert!(!model.has_plane());
    }
}

#[test]
fn one_point_and_all_equal_points_are_not_ground() {
    for method in [ransac(), zones()] {
        let (out, model) = run(&method, &[Point::at(5.0, 0.0, -H)]);
        assert_eq!(out[0].label, label::NOT_GROUND);
        assert_eq!(model.patches, 0);
        let same = vec![Point::at(5.0, 1.0, -H); 500];
        let (out, model) = run(&method, &same);
        assert!(
            out.iter().all(|p| p.label == label::NOT_GROUND),
            "{method:?}"
        );
        assert_eq!(model, GroundModel::NONE, "{method:?}");
    }
}

#[test]
fn collinear_points_give_ransac_no_plane() {
    let line: Vec<Point> = (0..300)
        .map(|i| Point::at(3.0 + i as f32 * 0.1, 0.5, -H))
        .collect();
    let (out, model) = run(&ransac(), &line);
    assert!(out.iter().all(|p| p.label == label::NOT_GROUND));
    assert!(!model.has_plane());
    // The zones never fail on it either (one scan line on level ground is ground).
    let (out, _) = run(&zones(), &line);
    assert!(out.iter().all(|p| p.label != label::UNLABELLED));
}

#[test]
fn a_vertical_wall_alone_is_not_ground() {
    let wall = wall_y(6.0, (-15.0, 15.0), (-H, 4.0), 0.1);
    for method in [ransac(), zones()] {
        let (out, model) = run(&method, &wall);
        let ground = out.iter().filter(|p| p.label == label::GROUND).count();
        // The zones may keep the wall's very foot (< 2 %): its lowest row is level.
        assert!(
            ground * 50 <= wall.len(),
            "{method:?}: {ground} of {} wall points ground",
            wall.len()
        );
        if let Method::Ransac(_) = method {
            assert_eq!(ground, 0);
            assert!(!model.has_plane());
        }
    }
    // Without the tilt limit RANSAC takes the wall, as Open3D would.
    let any = Method::Ransac(RansacParams {
        max_tilt_deg: 90.0,
        ..RansacParams::default()
    });
    let (out, model) = run(&any, &wall);
    assert!(out.iter().all(|p| p.label == label::GROUND));
    assert!(angle_deg(model.plane, [0.0, 1.0, 0.0]) < 0.1);
}

#[test]
fn nan_and_infinite_points_are_unlabelled_and_change_nothing_else() {
    let mut floor = surface((-20.0, 20.0), (-20.0, 20.0), 0.4, |_, _| -H);
    jitter(&mut floor, 0.01);
    for method in [ransac(), zones()] {
        let (clean, clean_model) = run(&method, &floor);
        let mut dirty = floor.clone();
        let bad = [
            Point::at(f32::NAN, 1.0, -H),
            Point::at(1.0, f32::INFINITY, -H),
            Point::at(3.0, 3.0, f32::NAN),
            Point::at(f32::NEG_INFINITY, f32::NAN, f32::NAN),
        ];
        dirty.extend_from_slice(&bad);
        let (out, model) = run(&method, &dirty);
        assert!(out[floor.len()..]
            .iter()
            .all(|p| p.label == label::UNLABELLED));
        assert_eq!(model.unlabelled_points, bad.len());
        assert_eq!(&out[..floor.len()], &clean[..], "{method:?}");
        assert_eq!(model.ground_points, clean_model.ground_points);
        assert!(model.plane.iter().all(|c| c.is_finite()));
    }
    let all_nan = vec![Point::at(f32::NAN, f32::NAN, f32::NAN); 100];
    for method in [ransac(), zones()] {
        let (out, model) = run(&method, &all_nan);
        assert!(out.iter().all(|p| p.label == label::UNLABELLED));
        assert_eq!(model.unlabelled_points, 100);
    }
}

#[test]
fn output_keeps_every_other_field_and_the_order() {
    let mut floor = surface((3.0, 30.0), (-10.0, 10.0), 0.5, |_, _| -H);
    for (i, p) in floor.iter_mut().enumerate() {
        p.intensity = i as u16;
        p.ring = (i % 16) as u8;
        p.time_offset_ns = i as u32 * 7;
        p.cluster = 9;
        p.label = 77;
    }
    for method in [ransac(), zones()] {
        let mut out = vec![Point::default(); floor.len() + 5];
        segment(&method, &floor, &mut out, &mut Workspace::new()).unwrap();
        for (o, p) in out.iter().zip(&floor) {
            assert_eq!(
                Point {
                    label: o.label,
                    ..*p
                },
                *o
            );
            assert!(o.label == label::GROUND || o.label == label::NOT_GROUND);
        }
        assert_eq!(
            out[floor.len()],
            Point::default(),
            "writes only input.len() points"
        );
    }
}

#[test]
fn bad_parameters_and_short_output_are_refused() {
    let bad = [
        Method::Ransac(RansacParams {
            distance_m: 0.0,
            ..RansacParams::default()
        }),
        Method::Ransac(RansacParams {
            distance_m: f32::NAN,
            ..RansacParams::default()
        }),
        Method::Ransac(RansacParams {
            iterations: 0,
            ..RansacParams::default()
        }),
        Method::Ransac(RansacParams {
            confidence: 1.5,
            ..RansacParams::default()
        }),
        Method::Ransac(RansacParams {
            max_tilt_deg: 91.0,
            ..RansacParams::default()
        }),
        Method::Zones(ZoneParams {
            sensor_height_m: -1.0,
            ..ZoneParams::default()
        }),
        Method::Zones(ZoneParams {
            max_range_m: 2.0,
            ..ZoneParams::default()
        }),
        Method::Zones(ZoneParams {
            rings_per_zone: [2, 0, 4, 4],
            ..ZoneParams::default()
        }),
        Method::Zones(ZoneParams {
            sectors_per_zone: [16, 32, 0, 32],
            ..ZoneParams::default()
        }),
        Method::Zones(ZoneParams {
            min_uprightness: 1.2,
            ..ZoneParams::default()
        }),
        Method::Zones(ZoneParams {
            max_flatness: [0.1, f32::NAN, 0.1, 0.1],
            ..ZoneParams::default()
        }),
        Method::Zones(ZoneParams {
            max_step_m: -0.1,
            ..ZoneParams::default()
        }),
    ];
    let floor = surface((3.0, 10.0), (-3.0, 3.0), 0.5, |_, _| -H);
    let mut out = vec![Point::default(); floor.len()];
    for method in &bad {
        assert!(
            matches!(validate(method), Err(SegmentError::Parameter { .. })),
            "{method:?}"
        );
        assert!(segment(method, &floor, &mut out, &mut Workspace::new()).is_err());
    }
    assert_eq!(validate(&ransac()), Ok(()));
    assert_eq!(validate(&zones()), Ok(()));
    let mut short = vec![Point::default(); 3];
    assert_eq!(
        segment(&zones(), &floor, &mut short, &mut Workspace::new()),
        Err(SegmentError::OutputTooShort {
            needed: floor.len(),
            capacity: 3
        })
    );
}

#[test]
fn ransac_is_deterministic_from_its_seed() {
    let mut cloud = surface((-20.0, 20.0), (-20.0, 20.0), 0.5, |x, y| {
        -H + 0.05 * x - 0.02 * y
    });
    jitter(&mut cloud, 0.03);
    cloud.extend(wall_y(8.0, (-20.0, 20.0), (-H, 2.0), 0.3));
    let seeded = |seed| {
        Method::Ransac(RansacParams {
            seed,
            confidence: 1.0,
            iterations: 50,
            ..RansacParams::default()
        })
    };
    let (a, ma) = run(&seeded(3), &cloud);
    let (b, mb) = run(&seeded(3), &cloud);
    assert_eq!(a, b);
    assert_eq!(ma, mb);
    // Another seed samples differently but finds the same plane.
    let (_, mc) = run(&seeded(4), &cloud);
    let n = [-0.05f32, 0.02, 1.0];
    let len = (n[0] * n[0] + n[1] * n[1] + n[2] * n[2]).sqrt();
    let n = n.map(|c| c / len);
    assert!(angle_deg(ma.plane, n) < 0.5, "{:?}", ma.plane);
    assert!(angle_deg(mc.plane, n) < 0.5, "{:?}", mc.plane);
}

#[test]
fn ransac_finds_a_clear_plane_and_orients_it_up() {
    // 60 % plane tilted 8° (as a pitched sensor sees level ground), 40 % clutter.
    let (s, c) = 8f32.to_radians().sin_cos();
    let mut cloud = surface((-20.0, 20.0), (-20.0, 20.0), 0.3, |x, _| -H - x * s / c);
    jitter(&mut cloud, 0.02);
    let ground = cloud.len();
    for i in 0..(ground * 2 / 3) {
        let h = (i as u64 + 7).wrapping_mul(0x9E37_79B9_7F4A_7C15);
        let (x, y) = (
            ((h >> 8) % 4000) as f32 / 100.0 - 20.0,
            ((h >> 24) % 4000) as f32 / 100.0 - 20.0,
        );
        let z = -H - x * s / c + 0.4 + ((h >> 40) % 300) as f32 / 100.0;
        cloud.push(Point::at(x, y, z));
    }
    let (out, model) = run(&ransac(), &cloud);
    assert!(
        angle_deg(model.plane, [s, 0.0, c]) < 0.2,
        "{:?}",
        model.plane
    );
    assert!(model.plane[2] > 0.0, "normal up");
    assert!(
        (model.plane[3] - H * c).abs() < 0.02,
        "offset {:?}",
        model.plane
    );
    assert!(ground_fraction(&out, 0..ground) > 0.99);
    assert!(ground_fraction(&out, ground..cloud.len()) < 0.01);
}

#[test]
fn zones_follow_a_ramp_ahead_and_a_pitched_sensor() {
    // Level road, then a 12 % ramp from x = 10 m; a box on the ramp.
    let ramp = |x: f32, _y: f32| if x < 10.0 { -H } else { -H + 0.12 * (x - 10.0) };
    let mut cloud = surface((-40.0, 45.0), (-12.0, 12.0), 0.3, ramp);
    jitter(&mut cloud, 0.02);
    let ground = cloud.len();
    let box_at = |x0: f32| {
        let mut b = Vec::new();
        for i in 0..12 {
            for k in 1..15 {
                let x = x0 + i as f32 * 0.1;
                b.push(Point::at(x, 2.0, ramp(x, 2.0) + k as f32 * 0.1));
            }
        }
        b
    };
    cloud.extend(box_at(25.0));
    let (out, model) = run(&zones(), &cloud);
    let ramp_points: Vec<usize> = (0..ground).filter(|&i| cloud[i].x > 12.0).collect();
    let on_ramp = ramp_points
        .iter()
        .filter(|&&i| out[i].label == label::GROUND)
        .count();
    assert!(
        on_ramp as f64 > 0.95 * ramp_points.len() as f64,
        "{on_ramp} of {} ramp points ground",
        ramp_points.len()
    );
    assert!(ground_fraction(&out, 0..ground) > 0.95);
    let box_ground = out[ground..]
        .iter()
        .filter(|p| p.label == label::GROUND)
        .count();
    assert!(box_ground <= 12, "{box_ground} box points ground");
    // The nearest plane is the level road.
    assert!(
        angle_deg(model.plane, [0.0, 0.0, 1.0]) < 1.0,
        "{:?}",
        model.plane
    );
    // RANSAC takes one plane and loses most of the ramp or the road.
    let (out, _) = run(&ransac(), &cloud);
    assert!(ground_fraction(&out, 0..ground) < 0.9);

    // A sensor pitched 5° nose down sees the level ground tilted.
    let (s, c) = 5f32.to_radians().sin_cos();
    let mut tilted = surface((-40.0, 40.0), (-40.0, 40.0), 0.4, |x, _| (-H - x * s) / c);
    jitter(&mut tilted, 0.02);
    let (out, model) = run(&zones(), &tilted);
    assert!(ground_fraction(&out, 0..tilted.len()) > 0.97);
    assert!(
        angle_deg(model.plane, [s, 0.0, c]) < 1.0,
        "{:?}",
        model.plane
    );
}

#[test]
fn zones_keep_a_curb_and_raised_sidewalk_and_drop_the_facade() {
    // Road at -H for y > -4; a 0.15 m curb face at y = -4; a sidewalk rising 2 % to
    // a facade at y = -7.
    let mut road = surface((-30.0, 30.0), (-3.95, 10.0), 0.2, |_, _| -H);
    jitter(&mut road, 0.01);
    let mut sidewalk = surface((-30.0, 30.0), (-7.0, -4.0), 0.2, |_, y| {
        -H + 0.15 + 0.02 * (-4.0 - y)
    });
    jitter(&mut sidewalk, 0.01);
    let curb = wall_y(-4.0, (-30.0, 30.0), (-H, -H + 0.15), 0.05);
    let facade = wall_y(-7.05, (-30.0, 30.0), (-H + 0.3, 6.0), 0.2);
    let mut cloud = road.clone();
    let r = 0..cloud.len();
    cloud.extend_from_slice(&sidewalk);
    let s = r.end..cloud.len();
    cloud.extend_from_slice(&curb);
    let c = s.end..cloud.len();
    cloud.extend_from_slice(&facade);
    let f = c.end..cloud.len();
    let (out, _) = run(&zones(), &cloud);
    assert!(
        ground_fraction(&out, r.clone()) > 0.97,
        "road {}",
        ground_fraction(&out, r.clone())
    );
    assert!(
        ground_fraction(&out, s.clone()) > 0.95,
        "sidewalk {}",
        ground_fraction(&out, s.clone())
    );
    assert!(
        ground_fraction(&out, c.clone()) > 0.8,
        "curb {}",
        ground_fraction(&out, c.clone())
    );
    assert!(
        ground_fraction(&out, f.clone()) < 0.02,
        "facade {}",
        ground_fraction(&out, f.clone())
    );
    // Without the step test, Patchwork++'s plane per patch cuts sidewalk at the curb.
    let no_step = Method::Zones(ZoneParams {
        max_step_m: 0.0,
        ..ZoneParams::default()
    });
    let (plain, _) = run(&no_step, &cloud);
    assert!(ground_fraction(&plain, s.clone()) < ground_fraction(&out, s.clone()));
    // A 0.1 m RANSAC takes the road and, tilting its one plane by half a degree, about
    // half of the sidewalk.
    let (flat, _) = run(&ransac(), &cloud);
    assert!(ground_fraction(&flat, r) > 0.97);
    assert!(ground_fraction(&flat, s.clone()) < ground_fraction(&out, s) - 0.3);
}

#[test]
fn patches_report_their_planes_and_decisions() {
    let mut floor = surface((-30.0, 30.0), (-30.0, 30.0), 0.4, |_, _| -H);
    jitter(&mut floor, 0.01);
    let mut out = vec![Point::default(); floor.len()];
    let mut ws = Workspace::new();
    let model = segment(&zones(), &floor, &mut out, &mut ws).unwrap();
    let patches = ws.patches();
    assert!(!patches.is_empty());
    let ground: Vec<_> = patches.iter().filter(|p| p.status.is_ground()).collect();
    assert_eq!(ground.len(), model.patches);
    assert_eq!(
        ground
            .iter()
            .map(|p| p.ground_points as usize)
            .sum::<usize>(),
        model.ground_points
    );
    for p in &ground {
        assert!(angle_deg(p.plane, [0.0, 0.0, 1.0]) < 1.0, "{p:?}");
        assert!((p.mean_m[2] + H).abs() < 0.05, "{p:?}");
        assert_eq!(p.status, PatchStatus::Ground);
    }
    segment(&ransac(), &floor, &mut out, &mut ws).unwrap();
    assert!(ws.patches().is_empty(), "RANSAC has no patches");
}

/// Ground precision, recall, F1 and sidewalk recall of `method` on `frames`.
fn street_scores(method: &Method, frames: &[common::Frame]) -> (f64, f64, f64, f64) {
    let mut ws = Workspace::new();
    let mut out = Vec::new();
    let (mut tp, mut fp, mut fn_, mut side, mut side_hit) = (0u64, 0u64, 0u64, 0u64, 0u64);
    for frame in frames {
        out.resize(frame.points.len(), Point::default());
        segment(method, &frame.points, &mut out, &mut ws).unwrap();
        for (p, &class) in out.iter().zip(&frame.classes) {
            let said = p.label == label::GROUND;
            match (class.is_ground(), said) {
                (true, true) => tp += 1,
                (false, true) => fp += 1,
                (true, false) => fn_ += 1,
                _ => {}
            }
            if class == Class::Sidewalk {
                side += 1;
                side_hit += u64::from(said);
            }
        }
    }
    let precision = tp as f64 / (tp + fp) as f64;
    let recall = tp as f64 / (tp + fn_) as f64;
    let f1 = 2.0 * tp as f64 / (2 * tp + fp + fn_) as f64;
    (precision, recall, f1, side_hit as f64 / side as f64)
}

#[test]
fn zones_beat_ransac_on_the_simulated_street() {
    // 3 s of the drive on each of three street layouts: 29 revolutions, ~800 k points
    // with per-point truth, each.
    for seed in [7u64, 8, 11] {
        let frames = street_frames_of(seed, 3.0);
        assert!(frames.len() >= 25, "seed {seed}: {} frames", frames.len());
        // The pairing of points and truth: road returns lie on the road plane.
        let road_z: Vec<f32> = frames[0]
            .points
            .iter()
            .zip(&frames[0].classes)
            .filter(|(p, c)| **c == Class::Road && p.x.hypot(p.y) < 20.0)
            .map(|(p, _)| p.z)
            .collect();
        assert!(road_z.len() > 1000, "seed {seed}");
        assert!(
            road_z.iter().all(|z| (z + H).abs() < 0.1),
            "seed {seed}: road points off the road plane"
        );

        let (zp, zr, zf1, zside) = street_scores(&zones(), &frames);
        let (rp, rr, rf1, rside) = street_scores(&ransac(), &frames);
        println!(
            "seed {seed}: zones:  precision {zp:.4} recall {zr:.4} F1 {zf1:.4} sidewalk \
             recall {zside:.4}"
        );
        println!(
            "seed {seed}: ransac: precision {rp:.4} recall {rr:.4} F1 {rf1:.4} sidewalk \
             recall {rside:.4}"
        );
        // Measured (seeds 7 / 8 / 11): zones F1 0.963 / 0.959 / 0.963 (precision
        // 0.972 / 0.965 / 0.970, recall 0.954 / 0.953 / 0.955), sidewalk recall 0.934 /
        // 0.920 / 0.941; RANSAC F1 0.838 / 0.873 / 0.860, sidewalk recall 0.754 / 0.098 /
        // 0.639. The bounds are seed 7's minus a margin; the other streets hold them.
        assert!(zf1 >= 0.95, "seed {seed}: zones F1 {zf1}");
        assert!(
            zp >= 0.95 && zr >= 0.93,
            "seed {seed}: zones precision {zp} recall {zr}"
        );
        assert!(zside >= 0.9, "seed {seed}: zones sidewalk recall {zside}");
        assert!(
            zside > rside + 0.1,
            "seed {seed}: zones {zside} vs RANSAC {rside} on sidewalks"
        );
        assert!(zf1 > rf1 + 0.05, "seed {seed}: zones {zf1} vs RANSAC {rf1}");
    }
}

#[test]
fn obstacle_feet_demote_the_ground_under_a_wall_and_clearance_zero_turns_it_off() {
    // Flat ground, and a wall standing on it from 5 cm above it.
    let mut input = surface((-20.0, 20.0), (-20.0, 20.0), 0.2, |_, _| -H);
    let plane = input.len();
    input.extend(wall_y(6.0, (-3.0, 3.0), (-H + 0.05, 1.0), 0.1));
    // Ground points called not ground, at the wall's foot and in all.
    let at_foot = |p: &Point| (p.y - 6.0).abs() < 0.3 && p.x.abs() < 2.9;
    let not_ground = |clearance: f32| {
        let method = Method::Zones(ZoneParams {
            obstacle_clearance_m: clearance,
            ..ZoneParams::default()
        });
        let (out, _) = run(&method, &input);
        let off: Vec<&Point> = out[..plane]
            .iter()
            .filter(|p| p.label != label::GROUND)
            .collect();
        (off.iter().filter(|p| at_foot(p)).count(), off.len())
    };
    let (foot_on, all_on) = not_ground(ZoneParams::default().obstacle_clearance_m);
    let (foot_off, all_off) = not_ground(0.0);
    // (The columns are polar cells: the wall's hold part of the band.)
    assert!(foot_on >= 20, "{foot_on} at the foot");
    assert_eq!(foot_off, 0);
    assert!(all_on >= all_off + foot_on, "{all_on} {all_off} {foot_on}");
}
