//! The `two-lidars` rig's geometry: each sensor's packets, decoded by the real decoders
//! with the rig's mount (as a graph node with that `mount` does), land in the robot
//! frame; posed by the base trajectory they must lie on the scene surfaces they hit,
//! and the road both sensors see must be one surface, the plane z = 0.01 x + 0.02 y.

// Tests may panic on the unexpected: the workspace warns on unwrap outside tests only.
#![allow(clippy::unwrap_used)]

use lidarflow_cloud::{Point, PointSink};
use lidarflow_sim::{
    rig_scene_and_base_trajectory, rig_simulator, Class, Echo, GroundTruth, OusterConfig,
    OusterSimulator, PacketSimulator, RangeNoise, Rig, RigSensor, RigSimulator, Scene, SimScene,
    StreetStart, Trajectory, Vlp16Config, DATA_PACKET_BYTES, RETURNS_PER_PACKET, ROAD_HALF_WIDTH_M,
    STREET_ROAD,
};

const SEED: u64 = 3;
const START_NS: u64 = 1_700_000_000_000_000_000;

/// Decoded points in firing order, with the time of each frame's first point.
#[derive(Default)]
struct Collect {
    current: Vec<Point>,
    /// (first point or column time ns, the frame's points).
    frames: Vec<(u64, Vec<Point>)>,
}

impl PointSink for Collect {
    fn push(&mut self, point: Point) -> bool {
        self.current.push(point);
        true
    }
}

impl lidarflow_velodyne::FrameSink for Collect {
    fn finish(&mut self, frame: &lidarflow_velodyne::FrameInfo) {
        let points = std::mem::take(&mut self.current);
        self.frames.push((frame.first_point_ns, points));
    }
}

impl lidarflow_ouster::FrameSink for Collect {
    fn finish(&mut self, frame: &lidarflow_ouster::FrameInfo) {
        let points = std::mem::take(&mut self.current);
        self.frames.push((frame.first_column_ns, points));
    }
}

impl Collect {
    /// Every point with its time, ns since the epoch, in firing order.
    fn timed(&self) -> Vec<(u64, Point)> {
        self.frames
            .iter()
            .flat_map(|(t0, points)| {
                points
                    .iter()
                    .map(move |p| (t0 + u64::from(p.time_offset_ns), *p))
            })
            .collect()
    }
}

/// A decoded robot-frame point, in the world by the base pose at its time, with the
/// truth of its firing.
struct Placed {
    world_m: [f64; 3],
    /// The sensor's origin in the world at that time, by the base pose and the mount.
    sensor_origin_m: [f64; 3],
    truth: GroundTruth,
    time_s: f64,
}

fn sensor<'a>(rig: &'a Rig, name: &str) -> &'a RigSensor {
    rig.sensor(name).unwrap()
}

fn base() -> (Scene, Trajectory) {
    rig_scene_and_base_trajectory(SimScene::Street, SEED, StreetStart::default())
}

fn place(
    base: &Trajectory,
    sensor: &RigSensor,
    points: &[(u64, Point)],
    truth: &[GroundTruth],
) -> Vec<Placed> {
    let hits: Vec<GroundTruth> = truth
        .iter()
        .copied()
        .filter(|t| t.echo == Echo::Hit)
        .collect();
    assert_eq!(
        hits.len(),
        points.len(),
        "{}: one point per return",
        sensor.name
    );
    let origin_in_robot = sensor.mount().translation_m.map(f64::from);
    points
        .iter()
        .zip(hits)
        .map(|((time_ns, p), truth)| {
            let time_s = (time_ns - START_NS) as f64 * 1e-9;
            let world_from_base = base.pose_at(time_s);
            Placed {
                world_m: world_from_base.sensor_to_world([p.x, p.y, p.z].map(f64::from)),
                sensor_origin_m: world_from_base.sensor_to_world(origin_in_robot),
                truth,
                time_s,
            }
        })
        .collect()
}

/// The roof VLP-16, noise off: `packets` packets decoded with its mount.
fn roof_points(rig: &Rig, packets: usize) -> (Trajectory, Scene, Vec<Placed>) {
    let roof = sensor(rig, "roof");
    let (scene, base) = base();
    let config = Vlp16Config {
        seed: SEED,
        start_epoch_ns: START_NS,
        range_noise: RangeNoise::None,
        dropout_probability: 0.0,
        base_from_sensor: Some(roof.base_from_sensor()),
        ..Vlp16Config::default()
    };
    let mut sim = PacketSimulator::new(scene.clone(), base, config).unwrap();
    let mut decoder = lidarflow_velodyne::Decoder::new(lidarflow_velodyne::DecoderConfig {
        min_range_m: 0.0,
        max_range_m: 500.0,
        mount: Some(roof.mount()),
        ..lidarflow_velodyne::DecoderConfig::new(lidarflow_velodyne::Model::Vlp16)
    })
    .unwrap();
    let mut sink = Collect::default();
    let mut truth_all = Vec::new();
    let mut packet = [0u8; DATA_PACKET_BYTES];
    let mut truth = [GroundTruth::default(); RETURNS_PER_PACKET];
    for _ in 0..packets {
        let stamp = sim.next_packet(&mut packet, &mut truth);
        decoder.push_packet(&packet, stamp.capture_ns, &mut sink);
        truth_all.extend_from_slice(&truth);
    }
    decoder.flush(&mut sink);
    let placed = place(&base, roof, &sink.timed(), &truth_all);
    (base, scene, placed)
}

/// The front OS1-64, noise off: `packets` packets decoded with its mount.
fn front_points(rig: &Rig, packets: u64) -> (Trajectory, Scene, Vec<Placed>) {
    let front = sensor(rig, "front");
    let (scene, base) = base();
    let config = OusterConfig {
        seed: SEED,
        start_epoch_ns: START_NS,
        range_noise: RangeNoise::None,
        dropout_probability: 0.0,
        base_from_sensor: Some(front.base_from_sensor()),
        ..OusterConfig::default()
    };
    let mut sim = OusterSimulator::new(scene.clone(), base, config).unwrap();
    let info = lidarflow_ouster::SensorInfo::from_json(&sim.metadata_json()).unwrap();
    let mut decoder = lidarflow_ouster::Decoder::new(
        &info,
        lidarflow_ouster::DecoderConfig {
            mount: Some(front.mount()),
            ..lidarflow_ouster::DecoderConfig::default()
        },
    )
    .unwrap();
    let mut sink = Collect::default();
    let mut truth_all = Vec::new();
    let mut packet = vec![0u8; sim.packet_bytes()];
    let mut truth = vec![GroundTruth::default(); sim.pixels_per_packet()];
    for _ in 0..packets {
        let stamp = sim.next_packet(&mut packet, &mut truth).unwrap();
        decoder.push_packet(&packet, stamp.capture_ns, &mut sink);
        truth_all.extend_from_slice(&truth);
    }
    decoder.flush(&mut sink);
    let placed = place(&base, front, &sink.timed(), &truth_all);
    (base, scene, placed)
}

/// Road returns: on the road plane within 1 cm. Returns them.
fn on_the_road<'a>(name: &str, placed: &'a [Placed]) -> Vec<&'a Placed> {
    let road: Vec<&Placed> = placed
        .iter()
        .filter(|p| p.truth.class == Class::Road)
        .collect();
    for p in &road {
        let [x, y, z] = p.world_m;
        let dz = z - STREET_ROAD.height_m(x, y);
        assert!(
            dz.abs() < 0.01,
            "{name}: {dz} m off the road at {:?}",
            p.world_m
        );
        assert!(y.abs() < ROAD_HALF_WIDTH_M + 0.01, "{name}: {y}");
    }
    road
}

/// Every return lies where a ray cast from the sensor's world origin towards it meets
/// the scene (within 2 cm, allowing the beam origins' offsets from the sensor origin on
/// edges); checks every `step`-th return.
fn on_the_scene(name: &str, scene: &Scene, placed: &[Placed], step: usize) {
    let mut worst = 0.0f64;
    let mut checked = 0;
    for p in placed.iter().step_by(step) {
        let d: [f64; 3] = std::array::from_fn(|i| p.world_m[i] - p.sensor_origin_m[i]);
        let range = (d[0] * d[0] + d[1] * d[1] + d[2] * d[2]).sqrt();
        let dir = d.map(|v| v / range);
        let hit = scene.cast(p.sensor_origin_m, dir, p.time_s, range + 1.0);
        let error = hit.map_or(f64::INFINITY, |h| (h.range_m - range).abs());
        // Grazing rays past an edge may meet the surface behind it: rare, and never on
        // the road.
        if p.truth.class == Class::Road {
            assert!(error < 0.02, "{name}: {error} m at {:?}", p.world_m);
        }
        worst = worst.max(if error < 0.02 { error } else { 0.0 });
        checked += usize::from(error < 0.02);
    }
    let total = placed.len().div_ceil(step);
    assert!(
        checked * 100 >= total * 98,
        "{name}: {checked} of {total} returns on the scene (worst {worst} m)"
    );
}

#[test]
fn the_roof_vlp16_sees_the_road_where_it_is_in_the_robot_frame() {
    let rig = Rig::two_lidars();
    // 0.2 s: two revolutions.
    let (_, scene, placed) = roof_points(&rig, 151);
    let road = on_the_road("roof", &placed);
    assert!(road.len() > 5_000, "{} road returns", road.len());
    on_the_scene("roof", &scene, &placed, 7);
}

#[test]
fn the_front_os1_sees_the_road_where_it_is_in_the_robot_frame() {
    let rig = Rig::two_lidars();
    // Two frames of 64 packets.
    let (_, scene, placed) = front_points(&rig, 128);
    let road = on_the_road("front", &placed);
    assert!(road.len() > 20_000, "{} road returns", road.len());
    on_the_scene("front", &scene, &placed, 29);
}

#[test]
fn both_sensors_see_one_road_near_the_car() {
    let rig = Rig::two_lidars();
    let (base, _, roof) = roof_points(&rig, 76);
    let (_, _, front) = front_points(&rig, 64);
    let road_roof = on_the_road("roof", &roof);
    let road_front = on_the_road("front", &front);
    // Both see the road 8-15 m ahead of the base: the same stretch of one plane, so the
    // two sensors' road heights there agree to within the 1 cm each is of the plane.
    let ahead = |p: &&&Placed| {
        let base_pose = base.pose_at(p.time_s);
        let d = [0, 1].map(|i| p.world_m[i] - base_pose.position_m[i]);
        (8.0..15.0).contains(&d[0]) && d[1].abs() < 3.0
    };
    let mean_offset = |road: &[&Placed]| {
        let near: Vec<f64> = road
            .iter()
            .filter(ahead)
            .map(|p| p.world_m[2] - STREET_ROAD.height_m(p.world_m[0], p.world_m[1]))
            .collect();
        assert!(near.len() > 50, "{} road returns ahead", near.len());
        near.iter().sum::<f64>() / near.len() as f64
    };
    let (roof_dz, front_dz) = (mean_offset(&road_roof), mean_offset(&road_front));
    assert!(
        (roof_dz - front_dz).abs() < 0.005,
        "roof {roof_dz} m, front {front_dz} m"
    );
    // The front sensor sees the road right ahead of the bumper, which the roof cannot.
    let nearest_front = road_front
        .iter()
        .map(|p| {
            let b = base.pose_at(p.time_s).position_m;
            (p.world_m[0] - b[0]).hypot(p.world_m[1] - b[1])
        })
        .fold(f64::INFINITY, f64::min);
    assert!(
        nearest_front < 6.0,
        "front's nearest road at {nearest_front} m"
    );
}

#[test]
fn rig_simulators_share_the_drive_and_the_clock_and_ride_their_mounts() {
    let rig = Rig::two_lidars();
    let (_, base) = base();
    let mut starts = Vec::new();
    for s in &rig.sensors {
        let sim = rig_simulator(
            s,
            SimScene::Street,
            SEED,
            600,
            START_NS,
            StreetStart::default(),
        )
        .unwrap();
        let (trajectory, mount, first_ns) = match &sim {
            RigSimulator::Vlp16(sim) => (
                *sim.trajectory(),
                sim.config().base_from_sensor,
                sim.stamp(0).first_firing_ns,
            ),
            RigSimulator::Ouster(sim) => (
                *sim.trajectory(),
                sim.config().base_from_sensor,
                sim.stamp(0).first_firing_ns,
            ),
        };
        assert_eq!(trajectory, base, "{}", s.name);
        assert_eq!(mount, Some(s.base_from_sensor()), "{}", s.name);
        starts.push(first_ns);
        // The sensor's own trajectory is the base's composed with the mount.
        let sensor_pose = match &sim {
            RigSimulator::Vlp16(sim) => sim.pose_at_ns(START_NS + 500_000_000),
            RigSimulator::Ouster(sim) => sim.pose_at_ns(START_NS + 500_000_000),
        };
        let expected = base.pose_at(0.5).compose(&s.base_from_sensor());
        assert_eq!(sensor_pose, expected);
    }
    assert_eq!(starts, [START_NS, START_NS]);
    // The base rides on the road; the roof sensor 1.9 m above it.
    let at = base.pose_at(1.0).position_m;
    assert!((at[2] - STREET_ROAD.height_m(at[0], at[1])).abs() < 1e-9);
}

#[test]
fn a_mount_that_is_not_finite_is_refused() {
    let (scene, base) = base();
    let bad = Some(lidarflow_sim::Pose {
        position_m: [0.0, f64::NAN, 1.0],
        ..lidarflow_sim::Pose::default()
    });
    let vlp16 = Vlp16Config {
        base_from_sensor: bad,
        ..Vlp16Config::default()
    };
    assert_eq!(
        PacketSimulator::new(scene.clone(), base, vlp16).err(),
        Some(lidarflow_sim::ConfigError::BaseFromSensor)
    );
    let ouster = OusterConfig {
        base_from_sensor: bad,
        ..OusterConfig::default()
    };
    assert_eq!(
        OusterSimulator::new(scene, base, ouster).err(),
        Some(lidarflow_sim::OusterConfigError::BaseFromSensor)
    );
}
