//! Registration on genuine decoded VLP-16 frames of the simulator's street, against the
//! simulator's ground truth: known transforms, partial overlap, global registration, the
//! drive itself, degenerate inputs, change detection, and bounded map memory.
#![allow(clippy::unwrap_used)]

mod common;

use lidarflow_cloud::Point;
use lidarflow_register::{
    global_register, mark_dynamic, register_pair, traj, GlobalConfig, Metric, Odometry,
    OdometryConfig, PairConfig, Pose, Quality, VoxelMap, LABEL_DYNAMIC,
};
use lidarflow_sim::Class;

fn moved(points: &[Point], pose: &Pose) -> Vec<Point> {
    points
        .iter()
        .map(|p| {
            let q = pose.transform_point([f64::from(p.x), f64::from(p.y), f64::from(p.z)]);
            Point {
                x: q[0] as f32,
                y: q[1] as f32,
                z: q[2] as f32,
                ..*p
            }
        })
        .collect()
}

/// Translation (m) and rotation (deg) of `a⁻¹ b`.
fn error(a: &Pose, b: &Pose) -> (f64, f64) {
    let e = a.inverse().compose(b);
    (e.translation_norm_m(), e.rotation_angle_rad().to_degrees())
}

/// A deterministic gaussian-ish jitter (sum of uniforms) of standard deviation `sigma`.
fn jitter(points: &[Point], sigma: f32) -> Vec<Point> {
    let mut state = 0x9E37_79B9_7F4A_7C15u64;
    let mut uniform = move || {
        state ^= state << 13;
        state ^= state >> 7;
        state ^= state << 17;
        (state >> 11) as f32 / (1u64 << 53) as f32 - 0.5
    };
    points
        .iter()
        .map(|p| {
            // Four uniforms on [-0.5, 0.5] have variance 1/3.
            let mut n = || (uniform() + uniform() + uniform() + uniform()) * sigma * 3f32.sqrt();
            Point {
                x: p.x + n(),
                y: p.y + n(),
                z: p.z + n(),
                ..*p
            }
        })
        .collect()
}

fn azimuth_deg(p: &Point) -> f32 {
    p.y.atan2(p.x).to_degrees().rem_euclid(360.0)
}

#[test]
fn a_copy_moved_10_degrees_and_1_m_registers_back_within_1_cm_and_0_1_degree() {
    let drive = common::street(0.5);
    let target = &drive.frames[1].points;
    let axis = [0.1f64, -0.05, 1.0];
    let norm = axis.iter().map(|c| c * c).sum::<f64>().sqrt();
    let angle = 10f64.to_radians();
    let motion =
        Pose::from_translation_rotation_vector([0.6, 0.8, 0.0], axis.map(|c| c / norm * angle));
    let source = moved(target, &motion);
    for metric in [Metric::PointToPoint, Metric::PointToPlane] {
        let config = PairConfig {
            metric,
            ..PairConfig::default()
        };
        let r = register_pair(&source, target, &Pose::IDENTITY, &config).unwrap();
        // target_from_source undoes the motion.
        let (t, deg) = error(&motion.inverse(), &r.pose);
        println!("copy {metric:?}: {t:.5} m, {deg:.5} deg, {r:?}");
        assert!(r.quality.is_usable(), "{metric:?}: {r:?}");
        assert!(
            t < 0.01 && deg < 0.1,
            "{metric:?}: {t:.4} m, {deg:.4} deg ({r:?})"
        );
    }
}

#[test]
fn noisy_scans_with_30_percent_overlap_register_within_5_cm() {
    let drive = common::street(0.5);
    let scan = &drive.frames[1].points;
    // The target sees azimuths [0°, 234°), the source [126°, 360°): they share 108°,
    // 30 % of the revolution, and each has its own 2 cm noise.
    let target: Vec<Point> = jitter(
        &scan
            .iter()
            .filter(|p| azimuth_deg(p) < 234.0)
            .copied()
            .collect::<Vec<_>>(),
        0.02,
    );
    let part: Vec<Point> = scan
        .iter()
        .filter(|p| azimuth_deg(p) >= 126.0)
        .copied()
        .collect();
    let motion =
        Pose::from_translation_rotation_vector([0.8, -0.6, 0.05], [0.0, 0.0, 10f64.to_radians()]);
    let source = moved(&jitter(&part, 0.02), &motion);
    // 0.75 m source voxels (the default is 0.5 m) keep the debug-build test short.
    let config = PairConfig {
        voxel_size_m: 0.75,
        ..PairConfig::default()
    };
    let r = register_pair(&source, &target, &Pose::IDENTITY, &config).unwrap();
    let (t, deg) = error(&motion.inverse(), &r.pose);
    println!("partial overlap: {t:.4} m, {deg:.4} deg, {r:?}");
    assert!(r.quality.is_usable(), "{r:?}");
    assert!(t < 0.05 && deg < 0.5, "{t:.4} m, {deg:.4} deg ({r:?})");
}

#[test]
fn global_registration_recovers_a_90_degree_5_m_offset_from_a_scan_to_its_map() {
    let drive = common::street(2.5);
    let k = 12;
    let sensor_from_world = drive.truth(drive.frames[k].end_ns).inverse();
    // The map frame: the scan's own frame turned 90° and moved 5 m.
    let offset =
        Pose::from_translation_rotation_vector([3.0, 4.0, 0.0], [0.0, 0.0, 90f64.to_radians()]);
    let map_from_world = offset.compose(&sensor_from_world);
    let mut map = Vec::new();
    for j in [2, 7, 17, 22] {
        map.extend(moved(&drive.world(j), &map_from_world));
    }
    let scan = drive.deskewed(k);
    // 0.75 m keypoints (the default is 0.5 m) keep the debug-build test short.
    let r = global_register(&scan, &map, &GlobalConfig::for_voxel_size(0.75)).unwrap();
    let (t, deg) = error(&offset, &r.pose);
    println!("global: {t:.4} m, {deg:.4} deg, {r:?}");
    assert!(r.quality.is_usable(), "{r:?}");
    assert!(t < 0.1 && deg < 0.5, "{t:.3} m, {deg:.3} deg ({r:?})");
    // Not the identity's neighbourhood: it really found the offset.
    assert!(r.pose.rotation_angle_rad().to_degrees() > 80.0);
}

/// Runs the odometry over the frames and returns (ATE, RPE over 10 m, verdicts).
fn drive_odometry(
    drive: &common::Drive,
    config: OdometryConfig,
) -> (traj::Ate, traj::Rpe, Vec<Quality>) {
    let mut odometry = Odometry::new(config).unwrap();
    let mut est = Vec::new();
    let mut truth = Vec::new();
    let mut verdicts = Vec::new();
    for f in &drive.frames {
        let r = odometry.register_frame(&f.points, f.start_ns, f.end_ns);
        assert!(r.pose.is_finite());
        est.push((f.end_ns, r.pose));
        truth.push((f.end_ns, drive.truth(f.end_ns)));
        verdicts.push(r.quality);
    }
    (
        traj::ate_rmse(&est, &truth).unwrap(),
        traj::rpe_percent(&est, &truth, 10.0).unwrap(),
        verdicts,
    )
}

#[test]
fn street_drive_follows_the_ground_truth() {
    // 4 s, 20 m: short enough for a debug build. The simulator's drive starts at
    // 5 m/s, so the first two frames are registered without deskew (no velocity yet).
    // Three street layouts (and sensor noise seeds), the same bounds on each.
    for seed in [7u64, 8, 11] {
        let drive = common::street_of(seed, 4.0);
        let (ate, rpe, verdicts) = drive_odometry(&drive, OdometryConfig::default());
        println!("seed {seed}: {ate:?} {rpe:?}");
        assert!(
            verdicts.iter().all(|q| *q == Quality::Good),
            "seed {seed}: {verdicts:?}"
        );
        // Measured: ATE 0.037 / 0.047 / 0.055 m, RPE 0.42 / 0.50 / 0.57 % (the 60 s
        // drive below, seed 7: 0.04 m, 0.14 %).
        assert!(ate.rmse_m < 0.08, "seed {seed}: {ate:?}");
        assert!(rpe.translation_percent < 0.8, "seed {seed}: {rpe:?}");
    }
}

#[test]
#[ignore = "60 s of drive: run in release (cargo test --release -- --ignored), or see bench/register"]
fn long_street_drive_drifts_less_than_kiss_icp_does() {
    let drive = common::street(60.0);
    let (ate, rpe, verdicts) = drive_odometry(&drive, OdometryConfig::default());
    assert!(verdicts.iter().all(|q| q.is_usable()), "{verdicts:?}");
    // kiss-icp 1.3 on the same frames: ATE about 1.2 m, RPE 0.8 % (bench/register).
    assert!(ate.rmse_m < 0.15, "{ate:?}");
    assert!(rpe.translation_percent < 0.3, "{rpe:?}");
}

#[test]
fn point_to_plane_does_not_tilt_on_ring_sampled_ground() {
    // Regression: point-to-point matches the map's ground rings, drawn around earlier
    // sensor positions, and pitches up about 0.08 °/m on this street; the ground truth
    // here is exact (no noise), so any tilt is the method's.
    let config = lidarflow_sim::Vlp16Config {
        seed: 7,
        range_noise: lidarflow_sim::RangeNoise::None,
        dropout_probability: 0.0,
        ..lidarflow_sim::Vlp16Config::default()
    };
    let drive = common::drive(4.0, lidarflow_sim::Trajectory::street(), config);
    let pitch_per_m = |metric| {
        let (_, rpe, _) = drive_odometry(
            &drive,
            OdometryConfig {
                metric,
                ..OdometryConfig::default()
            },
        );
        rpe.rotation_deg_per_m
    };
    let plane = pitch_per_m(Metric::PointToPlane);
    let point = pitch_per_m(Metric::PointToPoint);
    println!("rotation drift: point-to-plane {plane:.4} deg/m, point-to-point {point:.4} deg/m");
    // Measured: 0.020 and 0.091 °/m over these 20 m (the first frames, registered
    // before any velocity is known, weigh heavily on so short a drive).
    assert!(plane < 0.035, "point-to-plane {plane} deg/m");
    assert!(
        point > 2.0 * plane,
        "point-to-point {point} deg/m vs {plane}"
    );
}

#[test]
fn inputs_that_cannot_constrain_a_pose_say_so_and_never_give_nan() {
    let drive = common::street(0.5);
    let frames = &drive.frames;
    let mut odometry = Odometry::new(OdometryConfig::default()).unwrap();
    let f0 = &frames[0];
    assert_eq!(
        odometry
            .register_frame(&f0.points, f0.start_ns, f0.end_ns)
            .quality,
        Quality::Good
    );
    let f1 = &frames[1];
    let good = odometry.register_frame(&f1.points, f1.start_ns, f1.end_ns);
    assert_eq!(good.quality, Quality::Good);

    let mut plane = Vec::new();
    for i in 0..200 {
        for j in 0..200 {
            plane.push(Point::at(
                -50.0 + 0.5 * i as f32,
                -50.0 + 0.5 * j as f32,
                -1.7,
            ));
        }
    }
    let mut nan = f1.points.clone();
    for p in nan.iter_mut().step_by(2) {
        p.x = f32::NAN;
    }
    let few: Vec<Point> = f1.points.iter().step_by(2000).copied().collect();
    let all_equal = vec![Point::at(3.0, 4.0, 0.5); 5000];
    let period = f1.end_ns - f0.end_ns;
    let mut end = f1.end_ns;
    let step = error(
        &f0_pose(
            &drive,
            &mut Odometry::new(OdometryConfig::default()).unwrap(),
        ),
        &good.pose,
    )
    .0;
    for (name, points) in [
        ("empty", Vec::new()),
        ("few", few),
        ("one plane", plane),
        ("all equal", all_equal),
    ] {
        let before = odometry.last_pose();
        end += period;
        let r = odometry.register_frame(&points, end - period + 1, end);
        assert_eq!(r.quality, Quality::NotEnoughStructure, "{name}: {r:?}");
        assert!(
            r.pose.is_finite() && r.rmse_m.is_finite() && r.structure.is_finite(),
            "{name}"
        );
        // The pose is the constant-velocity prediction: one frame's motion on, no jump.
        let moved_m = error(&before, &r.pose).0;
        assert!(
            (moved_m - step).abs() < 0.01,
            "{name}: moved {moved_m} m, a frame is {step} m"
        );
    }
    // Half the points NaN: the other half still registers.
    end += period;
    let r = odometry.register_frame(&nan, end - period + 1, end);
    assert!(r.pose.is_finite(), "{r:?}");

    // The same inputs on a fresh odometry, and to the other registrations.
    let mut fresh = Odometry::new(OdometryConfig::default()).unwrap();
    assert_eq!(
        fresh.register_frame(&[], 0, 1).quality,
        Quality::NotEnoughStructure
    );
    let plane_only = fresh.register_frame(&odometry_plane(), 0, 100_000_000);
    assert_eq!(
        plane_only.quality,
        Quality::NotEnoughStructure,
        "{plane_only:?}"
    );
    assert!(plane_only.pose.is_finite());
    let r = register_pair(&[], &f0.points, &Pose::IDENTITY, &PairConfig::default()).unwrap();
    assert_eq!(r.quality, Quality::NotEnoughStructure);
    let r = register_pair(
        &odometry_plane(),
        &odometry_plane(),
        &Pose::IDENTITY,
        &PairConfig::default(),
    )
    .unwrap();
    assert_eq!(r.quality, Quality::NotEnoughStructure, "{r:?}");
    let r = global_register(&[], &f0.points, &GlobalConfig::default()).unwrap();
    assert_eq!(r.quality, Quality::NotEnoughStructure);
    assert!(r.pose.is_finite());
    let bad = GlobalConfig {
        voxel_size_m: f64::NAN,
        ..GlobalConfig::default()
    };
    assert!(global_register(&f0.points, &f0.points, &bad).is_err());
    let bad = OdometryConfig {
        voxel_size_m: -1.0,
        ..OdometryConfig::default()
    };
    assert!(Odometry::new(bad).is_err());
}

/// The pose the odometry gives the first frame (the identity: it defines the map).
fn f0_pose(drive: &common::Drive, odometry: &mut Odometry) -> Pose {
    let f = &drive.frames[0];
    odometry
        .register_frame(&f.points, f.start_ns, f.end_ns)
        .pose
}

fn odometry_plane() -> Vec<Point> {
    let mut plane = Vec::new();
    for i in 0..150 {
        for j in 0..150 {
            plane.push(Point::at(
                -30.0 + 0.4 * i as f32,
                -30.0 + 0.4 * j as f32,
                -1.7,
            ));
        }
    }
    plane
}

#[test]
fn change_detection_marks_what_the_static_map_lacks() {
    let drive = common::street(2.0);
    let k = 10;
    let is_thing = |c: Class| matches!(c, Class::Car | Class::Pedestrian);
    // The static map: other frames' points without cars and pedestrians.
    let mut map = VoxelMap::new(0.5, 20, 1 << 20).unwrap();
    for j in [0, 4, 8, 12, 16] {
        let world = drive.world(j);
        let keep: Vec<Point> = world
            .iter()
            .zip(&drive.frames[j].truth)
            .filter(|(_, t)| !is_thing(t.class))
            .map(|(p, _)| *p)
            .collect();
        map.insert_points(&keep);
    }
    let mut scan = drive.deskewed(k);
    let pose = drive.truth(drive.frames[k].end_ns);
    let marked = mark_dynamic(&map, &mut scan, &pose, 0.5);
    let truth = &drive.frames[k].truth;
    let near = |p: &Point| p.range_m() < 40.0;
    let things = scan
        .iter()
        .zip(truth)
        .filter(|(p, t)| is_thing(t.class) && near(p))
        .count();
    let things_marked = scan
        .iter()
        .zip(truth)
        .filter(|(p, t)| is_thing(t.class) && near(p) && p.label == LABEL_DYNAMIC)
        .count();
    let static_marked = scan
        .iter()
        .zip(truth)
        .filter(|(p, t)| !is_thing(t.class) && near(p) && p.label == LABEL_DYNAMIC)
        .count();
    let statics = scan
        .iter()
        .zip(truth)
        .filter(|(p, t)| !is_thing(t.class) && near(p))
        .count();
    assert!(things > 100, "{things}");
    assert!(marked >= things_marked + static_marked);
    // Wheels and sills within the threshold of the road stay unmarked.
    assert!(
        things_marked as f64 > 0.8 * things as f64,
        "{things_marked} of {things}"
    );
    // Static surfaces the other frames never saw (occluded, or just come into view).
    assert!(
        (static_marked as f64) < 0.04 * statics as f64,
        "{static_marked} of {statics}"
    );
}

#[test]
fn odometry_marks_dynamic_points_on_the_raw_scan_against_a_static_map() {
    // The same static map as above, in the world frame; the odometry starts in it at the
    // true pose and marks each raw (skewed) scan after deskewing it itself, so a label
    // landing on the wrong point or a smeared comparison shows in the class counts.
    let drive = common::street(2.0);
    let is_thing = |c: Class| matches!(c, Class::Car | Class::Pedestrian);
    let mut static_points = Vec::new();
    for j in [0, 4, 8, 12, 16] {
        let world = drive.world(j);
        static_points.extend(
            world
                .iter()
                .zip(&drive.frames[j].truth)
                .filter(|(_, t)| !is_thing(t.class))
                .map(|(p, _)| *p),
        );
    }
    let config = OdometryConfig::default();
    let mut static_map =
        VoxelMap::new(config.voxel_size_m, config.max_points_per_voxel, 1 << 20).unwrap();
    static_map.insert_points(&static_points);
    let mut odometry = Odometry::new(config).unwrap();
    odometry.start_in_map(&static_points, &drive.truth(drive.frames[0].end_ns));
    let (mut things, mut things_marked, mut statics, mut static_marked) = (0, 0, 0, 0);
    for (k, frame) in drive.frames.iter().enumerate().take(12) {
        let mut scan = frame.points.clone();
        let (r, marked) = odometry.register_frame_marking_dynamic(
            &mut scan,
            frame.start_ns,
            frame.end_ns,
            0.5,
            Some(&static_map),
        );
        assert!(r.quality.is_usable(), "frame {k}: {:?}", r.quality);
        let flagged = scan.iter().filter(|p| p.label == LABEL_DYNAMIC).count();
        assert_eq!(marked, flagged);
        if k < 2 {
            continue; // the velocity (and so the deskew) is known from the third frame
        }
        for (p, t) in scan.iter().zip(&frame.truth) {
            if p.range_m() >= 40.0 || p.range_m() < 1.0 {
                continue;
            }
            let dynamic = p.label == LABEL_DYNAMIC;
            if is_thing(t.class) {
                things += 1;
                things_marked += usize::from(dynamic);
            } else {
                statics += 1;
                static_marked += usize::from(dynamic);
            }
        }
    }
    assert!(things > 1000, "{things}");
    assert!(
        things_marked as f64 > 0.8 * things as f64,
        "{things_marked} of {things}"
    );
    assert!(
        (static_marked as f64) < 0.04 * statics as f64,
        "{static_marked} of {statics}"
    );
}

#[test]
fn map_memory_stays_flat_on_a_looping_replay() {
    // A replay loops back in time: the odometry starts a new map each loop, so the
    // map, its memory and the trajectory repeat instead of growing.
    let drive = common::street(1.5);
    let mut odometry = Odometry::new(OdometryConfig::default()).unwrap();
    let mut per_loop = Vec::new();
    for _ in 0..4 {
        let mut last = Pose::IDENTITY;
        for f in &drive.frames {
            let r = odometry.register_frame(&f.points, f.start_ns, f.end_ns);
            assert_eq!(r.quality, Quality::Good);
            last = r.pose;
        }
        let map = odometry.map();
        per_loop.push((
            map.voxel_count(),
            map.point_count(),
            map.memory_bytes(),
            last,
        ));
    }
    for l in &per_loop[1..] {
        assert_eq!(l.0, per_loop[0].0);
        assert_eq!(l.1, per_loop[0].1);
        assert_eq!(l.2, per_loop[0].2);
        assert!(error(&l.3, &per_loop[0].3).0 < 1e-9);
    }
}

#[test]
#[ignore = "two minutes of drive: run in release (cargo test --release -- --ignored)"]
fn map_memory_stays_flat_on_a_long_drive() {
    // 120 s at 5 m/s: 600 m, two of the street's 300 m layouts; eviction keeps the map
    // to what lies within the maximum range.
    let drive = common::street(120.0);
    let mut odometry = Odometry::new(OdometryConfig::default()).unwrap();
    let mut memory = Vec::new();
    for (k, f) in drive.frames.iter().enumerate() {
        let r = odometry.register_frame(&f.points, f.start_ns, f.end_ns);
        assert!(r.quality.is_usable(), "frame {k}: {r:?}");
        if k % 100 == 99 {
            memory.push((odometry.map().voxel_count(), odometry.map().memory_bytes()));
        }
    }
    // After the first 100 m (200 frames) the map is at its working size.
    let settled = &memory[2..];
    let max_voxels = settled.iter().map(|m| m.0).max().unwrap();
    let min_voxels = settled.iter().map(|m| m.0).min().unwrap();
    assert!(max_voxels < min_voxels * 3 / 2, "{memory:?}");
    assert!(settled.iter().all(|m| m.1 == settled[0].1), "{memory:?}");
}

/// Returns by what they hit (a moving or a parked car, a walking pedestrian, anything
/// else), and how many of each carry [`LABEL_DYNAMIC`].
#[derive(Debug, Default, Clone, Copy)]
struct Motion {
    moving_car: (usize, usize),
    pedestrian: (usize, usize),
    parked_car: (usize, usize),
    other: (usize, usize),
}

impl Motion {
    /// Adds the points of `scan` nearer than `max_range_m`; `truth[i]` is `scan[i]`'s.
    /// Which objects move, the simulator's scene says (every pedestrian walks).
    fn add(
        &mut self,
        drive: &common::Drive,
        scan: &[Point],
        truth: &[lidarflow_sim::GroundTruth],
        max_range_m: f32,
    ) {
        let scene = drive.sim.scene();
        for (p, t) in scan.iter().zip(truth) {
            if p.range_m() >= max_range_m {
                continue;
            }
            let moving = scene
                .object_velocity_mps(t.object_id)
                .is_some_and(|v| v != [0.0; 3]);
            let tally = match (t.class, moving) {
                (Class::Car, true) => &mut self.moving_car,
                (Class::Pedestrian, true) => &mut self.pedestrian,
                (Class::Car, false) => &mut self.parked_car,
                _ => &mut self.other,
            };
            tally.0 += 1;
            tally.1 += usize::from(p.label == LABEL_DYNAMIC);
        }
    }

    /// Of the points labelled dynamic, the fraction on moving things.
    fn precision(&self) -> f64 {
        let on_moving = self.moving_car.1 + self.pedestrian.1;
        on_moving as f64 / (on_moving + self.parked_car.1 + self.other.1) as f64
    }
}

impl std::fmt::Display for Motion {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "moving cars {:.3} of {}, pedestrians {:.3} of {}, parked cars {:.4} of {}, the \
             rest {:.4} of {}; precision {:.3}",
            rate(self.moving_car),
            self.moving_car.0,
            rate(self.pedestrian),
            self.pedestrian.0,
            rate(self.parked_car),
            self.parked_car.0,
            rate(self.other),
            self.other.0,
            self.precision()
        )
    }
}

/// Labelled over all, of one kind of return.
fn rate((all, labelled): (usize, usize)) -> f64 {
    labelled as f64 / all as f64
}

/// Whether `t` is a return from something the scene moves.
fn is_moving(drive: &common::Drive, t: &lidarflow_sim::GroundTruth) -> bool {
    drive
        .sim
        .scene()
        .object_velocity_mps(t.object_id)
        .is_some_and(|v| v != [0.0; 3])
}

#[test]
fn dynamic_labels_land_on_the_moving_cars_and_pedestrians_of_three_streets() {
    // Change detection (`mark_dynamic`, what the mapper runs against an `initial_map`)
    // against a static map of the same stretch of street: the 20 frames around the
    // scored one (not the frame itself), with whatever moves taken out by the truth.
    // Parked cars stay in the map, so marking every car (as a class-based rule would)
    // fails the precision; a label on the wrong point, or a threshold test that does not
    // hold, fails the recall.
    for seed in [7u64, 8, 11] {
        let drive = common::street_of(seed, 6.0);
        let worlds: Vec<Vec<Point>> = (0..drive.frames.len()).map(|j| drive.world(j)).collect();
        let mut m = Motion::default();
        for k in (10..drive.frames.len() - 10).step_by(4) {
            let mut map = VoxelMap::new(0.5, 20, 1 << 20).unwrap();
            for j in (k - 10..=k + 10).filter(|&j| j != k) {
                let keep: Vec<Point> = worlds[j]
                    .iter()
                    .zip(&drive.frames[j].truth)
                    .filter(|(_, t)| !is_moving(&drive, t))
                    .map(|(p, _)| *p)
                    .collect();
                map.insert_points(&keep);
            }
            let mut scan = drive.deskewed(k);
            mark_dynamic(&map, &mut scan, &drive.truth(drive.frames[k].end_ns), 0.5);
            m.add(&drive, &scan, &drive.frames[k].truth, 40.0);
        }
        println!("seed {seed}: labelled dynamic within 40 m: {m}");
        // Measured: precision 0.963-0.969; moving cars 0.930-0.941, pedestrians
        // 0.683-0.882 (feet and legs within 0.5 m of the sidewalk), parked cars < 0.001,
        // the rest 0.0007-0.0009 (surfaces only the scored frame saw).
        assert!(
            m.moving_car.0 > 3000 && m.pedestrian.0 > 200,
            "seed {seed}: {m:?}"
        );
        assert!(
            m.precision() >= 0.9,
            "seed {seed}: precision {:.3}",
            m.precision()
        );
        assert!(rate(m.moving_car) >= 0.85, "seed {seed}: {m:?}");
        assert!(rate(m.pedestrian) >= 0.6, "seed {seed}: {m:?}");
        assert!(rate(m.parked_car) < 0.005, "seed {seed}: {m:?}");
    }
}

#[test]
fn the_mappers_local_map_marks_moving_cars_far_more_than_anything_still() {
    // The mapper without an `initial_map`: each frame against the odometry's local map
    // of the earlier frames, moving things included (graphs/README.md: it "catches cars
    // moving more than the threshold per frame; a slow walker blends into its own
    // past"). Measured on 8 s (frames 3-79) of each street: moving cars 0.249-0.304
    // marked, pedestrians 0.014-0.040, parked cars 0.0013-0.0015, the rest 0.0116-0.0121
    // -- which is still most of what is marked: precision 0.22-0.25. The false labels
    // are road returns (three quarters), then facades and sidewalk, within 20 m and at
    // 30-40 m: a ring's road returns ahead move on 0.5 m a frame at 5 m/s, as far as the
    // 0.5 m threshold, from where the same ring hit the road a frame earlier. So only the
    // contrast is asserted here, not that the labels are mostly on moving things.
    for seed in [7u64, 8, 11] {
        let drive = common::street_of(seed, 8.0);
        let mut odometry = Odometry::new(OdometryConfig::default()).unwrap();
        let mut m = Motion::default();
        for (k, frame) in drive.frames.iter().enumerate() {
            let mut scan = frame.points.clone();
            let (r, marked) = odometry.register_frame_marking_dynamic(
                &mut scan,
                frame.start_ns,
                frame.end_ns,
                0.5,
                None,
            );
            assert!(r.quality.is_usable(), "seed {seed}, frame {k}: {r:?}");
            if k == 0 {
                assert_eq!(marked, 0, "nothing earlier to compare the first frame with");
            }
            if k >= 3 {
                m.add(&drive, &scan, &frame.truth, f32::INFINITY);
            }
        }
        println!("seed {seed}: local map: {m}");
        assert!(m.moving_car.0 > 10_000, "seed {seed}: {m:?}");
        assert!(rate(m.moving_car) >= 0.18, "seed {seed}: {m:?}");
        assert!(rate(m.parked_car) < 0.005, "seed {seed}: {m:?}");
        assert!(rate(m.other) < 0.02, "seed {seed}: {m:?}");
        assert!(
            rate(m.moving_car) > 10.0 * rate(m.other),
            "seed {seed}: {m:?}"
        );
    }
}
