//! `lidarflow sim --rig two-lidars`: the files it writes, the graph `rig.toml` is, and
//! the captures decoded with rig.toml's mounts and posed by the base's trajectory.tum
//! putting both sensors' road on the one road plane.

// Tests may panic on the unexpected: the workspace warns on unwrap outside tests only.
#![allow(clippy::unwrap_used)]

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

use lidarflow_cloud::{Mount, Point, PointSink};
use lidarflow_sim::STREET_ROAD;

const LIDARFLOW: &str = env!("CARGO_BIN_EXE_lidarflow");

fn scratch(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("lidarflow-rigtest-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

fn lidarflow(args: &[&str]) -> Output {
    Command::new(LIDARFLOW).args(args).output().unwrap()
}

fn ok(args: &[&str]) -> String {
    let out = lidarflow(args);
    assert!(
        out.status.success(),
        "lidarflow {args:?} failed:\n{}{}",
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
    String::from_utf8_lossy(&out.stdout).into_owned()
}

/// Decoded points, each with its time (ns since the epoch).
#[derive(Default)]
struct Collect {
    current: Vec<Point>,
    timed: Vec<(u64, Point)>,
}

impl PointSink for Collect {
    fn push(&mut self, point: Point) -> bool {
        self.current.push(point);
        true
    }
}

impl Collect {
    fn close(&mut self, first_ns: u64) {
        let points = std::mem::take(&mut self.current);
        self.timed.extend(
            points
                .into_iter()
                .map(|p| (first_ns + u64::from(p.time_offset_ns), p)),
        );
    }
}

impl lidarflow_velodyne::FrameSink for Collect {
    fn finish(&mut self, frame: &lidarflow_velodyne::FrameInfo) {
        self.close(frame.first_point_ns);
    }
}

impl lidarflow_ouster::FrameSink for Collect {
    fn finish(&mut self, frame: &lidarflow_ouster::FrameInfo) {
        self.close(frame.first_column_ns);
    }
}

/// The `mount` of node `name` in rig.toml, as the graph reads it.
fn mount_of(rig: &toml::Table, name: &str) -> Mount {
    let mount = rig["nodes"][name]["mount"].as_table().unwrap();
    let list = |key: &str| -> [f64; 3] {
        let v: Vec<f64> = mount[key]
            .as_array()
            .unwrap()
            .iter()
            .map(|x| x.as_float().unwrap())
            .collect();
        v.try_into().unwrap()
    };
    Mount::from_rpy_deg(list("rpy_deg"), list("xyz_m"))
}

/// Every UDP payload of `capture` to `port`, with its capture time.
fn packets(capture: &Path, port: u16) -> Vec<(u64, Vec<u8>)> {
    let file = std::fs::File::open(capture).unwrap();
    let mut reader = lidarflow_pcap::Reader::new(std::io::BufReader::new(file)).unwrap();
    let filter = lidarflow_pcap::Filter {
        dst_port: Some(port),
        src_addr: None,
    };
    let mut out = Vec::new();
    while let Some(packet) = reader.next_udp(&filter) {
        let packet = packet.unwrap();
        out.push((packet.timestamp_ns, packet.payload.to_vec()));
    }
    out
}

/// The base trajectory (TUM): (time s, position m, quaternion xyzw) per line.
fn base_trajectory(path: &Path) -> Vec<(f64, [f64; 3], [f64; 4])> {
    std::fs::read_to_string(path)
        .unwrap()
        .lines()
        .filter_map(|l| lidarflow_sim::parse_tum_line(l).unwrap())
        .map(|p| (p.time_s, p.position_m, p.quaternion_xyzw))
        .collect()
}

/// The first pose's time in a TUM file, exact: `seconds.nanoseconds` read as integers.
fn first_stamp_ns(path: &Path) -> u64 {
    let text = std::fs::read_to_string(path).unwrap();
    let line = text
        .lines()
        .find(|l| !l.trim().is_empty() && !l.starts_with('#'))
        .unwrap();
    let (s, ns) = line
        .split_whitespace()
        .next()
        .unwrap()
        .split_once('.')
        .unwrap();
    s.parse::<u64>().unwrap() * 1_000_000_000 + ns.parse::<u64>().unwrap()
}

/// world_from_base at `time_s`, interpolated between the 100 Hz samples.
fn base_at(trajectory: &[(f64, [f64; 3], [f64; 4])], time_s: f64) -> Mount {
    let i = trajectory
        .partition_point(|s| s.0 <= time_s)
        .clamp(1, trajectory.len() - 1);
    let (a, b) = (trajectory[i - 1], trajectory[i]);
    let w = ((time_s - a.0) / (b.0 - a.0)).clamp(0.0, 1.0);
    let lerp = |x: f64, y: f64| x + w * (y - x);
    let position = std::array::from_fn(|k| lerp(a.1[k], b.1[k]));
    let q = std::array::from_fn(|k| lerp(a.2[k], b.2[k]));
    Mount::from_quaternion_xyzw(q, position).unwrap()
}

/// Of the returns on the ego lane 3-20 m ahead of the base (no car drives there), the
/// share within 2 cm of the road plane, and how many there were.
fn road_share(trajectory: &[(f64, [f64; 3], [f64; 4])], points: &[(u64, Point)]) -> (f64, usize) {
    let (mut near, mut on_road) = (0usize, 0usize);
    for (time_ns, p) in points {
        let time_s = *time_ns as f64 * 1e-9;
        // Ahead and to the side in the base frame; world by the base pose.
        let (ahead, left) = (f64::from(p.x), f64::from(p.y));
        if !(3.0..20.0).contains(&ahead) || left.abs() > 1.2 {
            continue;
        }
        let world = base_at(trajectory, time_s).apply_xyz([p.x, p.y, p.z]);
        let [x, y, z] = world.map(f64::from);
        if (z - STREET_ROAD.height_m(x, y)).abs() > 0.5 {
            continue; // Above the road: not a road return.
        }
        near += 1;
        on_road += usize::from((z - STREET_ROAD.height_m(x, y)).abs() < 0.02);
    }
    (on_road as f64 / near.max(1) as f64, near)
}

#[test]
fn a_two_lidar_rig_decodes_into_one_robot_frame() {
    let dir = scratch("two");
    let out = dir.join("sim");
    let said = ok(&[
        "sim",
        "--rig",
        "two-lidars",
        "--seconds",
        "0.5",
        "--seed",
        "2",
        "--out",
        out.to_str().unwrap(),
    ]);
    assert!(said.contains("rig two-lidars"), "{said}");
    for file in [
        "roof/capture.pcap",
        "roof/labels.lfgt",
        "roof/trajectory.tum",
        "front/capture.pcap",
        "front/metadata.json",
        "front/trajectory.tum",
        "trajectory.tum",
        "rig.toml",
    ] {
        assert!(out.join(file).is_file(), "{file} missing");
    }
    // rig.toml is a graph: its nodes, mounts included, are what a graph file takes.
    let rig_toml = out.join("rig.toml");
    ok(&["check", rig_toml.to_str().unwrap()]);
    let rig: toml::Table = std::fs::read_to_string(&rig_toml).unwrap().parse().unwrap();
    let trajectory = base_trajectory(&out.join("trajectory.tum"));

    let mut roof = lidarflow_velodyne::Decoder::new(lidarflow_velodyne::DecoderConfig {
        mount: Some(mount_of(&rig, "roof")),
        ..lidarflow_velodyne::DecoderConfig::new(lidarflow_velodyne::Model::Vlp16)
    })
    .unwrap();
    let mut roof_points = Collect::default();
    let roof_packets = packets(&out.join("roof/capture.pcap"), 2368);
    for (time_ns, payload) in &roof_packets {
        roof.push_packet(payload, *time_ns, &mut roof_points);
    }
    roof.flush(&mut roof_points);

    let metadata = std::fs::read_to_string(out.join("front/metadata.json")).unwrap();
    let info = lidarflow_ouster::SensorInfo::from_json(&metadata).unwrap();
    let mut front = lidarflow_ouster::Decoder::new(
        &info,
        lidarflow_ouster::DecoderConfig {
            mount: Some(mount_of(&rig, "front")),
            ..lidarflow_ouster::DecoderConfig::default()
        },
    )
    .unwrap();
    let mut front_points = Collect::default();
    let front_packets = packets(&out.join("front/capture.pcap"), 7502);
    for (time_ns, payload) in &front_packets {
        front.push_packet(payload, *time_ns, &mut front_points);
    }
    front.flush(&mut front_points);

    // Same start: both captures' first packets begin at the base trajectory's first pose.
    // Read as integer nanoseconds: an f64 of epoch seconds is only good to ~0.24 µs, and
    // the VLP-16's microsecond clock already takes up to 1 µs of the tolerance.
    let t0_ns = first_stamp_ns(&out.join("trajectory.tum"));
    let roof_t0_ns = roof_points.timed[0].0;
    assert!(
        roof_t0_ns <= t0_ns && t0_ns - roof_t0_ns < 1_000,
        "roof {roof_t0_ns} vs {t0_ns}"
    );
    assert_eq!(front_points.timed[0].0, t0_ns, "front's first point");

    for (name, points) in [("roof", &roof_points), ("front", &front_points)] {
        let (share, near) = road_share(&trajectory, &points.timed);
        assert!(near > 500, "{name}: {near} returns on the lane ahead");
        assert!(share > 0.97, "{name}: {share} of {near} on the road");
    }
}

#[test]
fn a_rig_refuses_a_model_a_mode_an_unknown_name_and_the_room() {
    let dir = scratch("refuse");
    let out = dir.to_str().unwrap();
    for (args, says) in [
        (vec!["--model", "OS1-64"], "cannot be used with '--model"),
        (vec!["--mode", "512x10"], "cannot be used with '--mode"),
        (vec!["--scene", "room"], "street only"),
    ] {
        let mut all = vec!["sim", "--rig", "two-lidars", "--out", out];
        all.extend(args);
        let result = lidarflow(&all);
        let stderr = String::from_utf8_lossy(&result.stderr);
        assert!(!result.status.success(), "{all:?}");
        assert!(stderr.contains(says), "{all:?}: {stderr}");
    }
    let result = lidarflow(&["sim", "--rig", "three-lidars", "--out", out]);
    let stderr = String::from_utf8_lossy(&result.stderr);
    assert!(stderr.contains("expected one of two-lidars"), "{stderr}");
}
