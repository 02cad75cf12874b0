//! The mapper as a process: a simulated drive from rest replayed through filter ->
//! mapper, scored with `lidarflow eval-traj` against the simulator's ground truth; the
//! map file, KITTI output, change detection, the pose topic, and localising a second
//! drive in the first drive's map.
#![allow(clippy::unwrap_used, clippy::expect_used)]

use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::{Duration, Instant};

use lidarflow_bus::{open_node, PoseSubscriber};
use lidarflow_cloud::{label, pose_quality};
use lidarflow_files::{pcd, ply};
use lidarflow_register::{traj, Pose};
use serde_json::Value;

const LIDARFLOW: &str = env!("CARGO_BIN_EXE_lidarflow");

fn scratch(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("lidarflow-mtest-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

fn lidarflow(args: &[&str]) -> std::process::Output {
    let out = Command::new(LIDARFLOW).args(args).output().unwrap();
    assert!(
        out.status.success(),
        "lidarflow {args:?}: {}{}",
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
    out
}

fn simulate(dir: &Path, seconds: &str, extra: &[&str]) -> PathBuf {
    let out = dir.join("sim");
    let mut args = vec!["sim", "--seconds", seconds, "--out", out.to_str().unwrap()];
    args.extend_from_slice(extra);
    lidarflow(&args);
    out
}

fn tum(path: &Path) -> Vec<(u64, Pose)> {
    traj::parse_tum(&std::fs::read_to_string(path).unwrap()).unwrap()
}

#[test]
fn a_drive_from_rest_is_mapped_with_little_drift_and_moving_things_are_marked() {
    let dir = scratch("drive");
    let sim = simulate(&dir, "20", &["--from-rest"]);
    let graph = dir.join("graph.toml");
    std::fs::write(
        &graph,
        format!(
            r#"name = "m-drive-{pid}"

[nodes.lidar]
kind = "velodyne"
model = "VLP-16"
source = "pcap://sim/capture.pcap"
speed = "max"

[nodes.filter]
kind = "filter"
input = "lidar"
remove_invalid = true
crop_range_m = [1.0, 100]

[nodes.mapper]
kind = "mapper"
input = "filter"
trajectory = "out/trajectory.tum"
map = "out/map.ply"
dynamic_threshold_m = 0.5

[nodes.kitti]
kind = "mapper"
input = "filter"
metric = "point_to_point"
trajectory = "out/trajectory.txt"
format = "kitti"

[nodes.rec]
kind = "record"
input = "mapper"
dir = "frames"
every = 20
"#,
            pid = std::process::id()
        ),
    )
    .unwrap();
    let report = dir.join("report.json");
    lidarflow(&[
        "run",
        graph.to_str().unwrap(),
        "--quiet",
        "--report",
        report.to_str().unwrap(),
    ]);
    let report: Value = serde_json::from_str(&std::fs::read_to_string(&report).unwrap()).unwrap();
    let frames = report["stages"]
        .as_array()
        .unwrap()
        .iter()
        .find(|s| s["name"] == "mapper")
        .unwrap()["frames_out"]
        .as_u64()
        .unwrap();
    assert!(frames >= 195, "20 s at 10 Hz: {frames} frames");

    // One pose per frame, in the sensor's time.
    let est = tum(&dir.join("out/trajectory.tum"));
    assert_eq!(est.len() as u64, frames);
    assert!(est.windows(2).all(|w| w[1].0 > w[0].0));
    let kitti =
        traj::parse_kitti(&std::fs::read_to_string(dir.join("out/trajectory.txt")).unwrap())
            .unwrap();
    assert_eq!(kitti.len(), est.len());

    // The score, by the shipped tool.
    let truth = sim.join("trajectory.tum");
    let out = lidarflow(&[
        "eval-traj",
        dir.join("out/trajectory.tum").to_str().unwrap(),
        truth.to_str().unwrap(),
        "--json",
    ]);
    let score: Value = serde_json::from_slice(&out.stdout).unwrap();
    let ate = score["ate"]["rmse_m"].as_f64().unwrap();
    let rpe = score["rpe"]["translation_percent"].as_f64().unwrap();
    assert!(score["pairs"].as_u64().unwrap() + 2 >= frames, "{score}");
    assert!(ate < 0.1, "ATE {ate} m");
    assert!(rpe < 1.0, "RPE {rpe} %");
    // The truth really starts at rest: the first second covers under a metre.
    let truth_poses = tum(&truth);
    let t0 = truth_poses[0];
    let after_1s = truth_poses
        .iter()
        .find(|(t, _)| *t >= t0.0 + 1_000_000_000)
        .unwrap();
    let moved = (after_1s.1.translation_m[0] - t0.1.translation_m[0]).abs();
    assert!(moved < 1.0, "moved {moved} m in the first second");

    // The whole-drive map: the street along the ~88 m driven, not just the last 100 m window.
    let map = ply::decode(&std::fs::read(dir.join("out/map.ply")).unwrap()).unwrap();
    assert!(map.len() > 100_000, "{} map points", map.len());
    let (lo, hi) = map.iter().fold((f32::MAX, f32::MIN), |(lo, hi), p| {
        (lo.min(p.x), hi.max(p.x))
    });
    assert!(hi - lo > 150.0, "map spans {lo}..{hi} m along the street");

    // Change detection ran: some points marked dynamic, most not.
    let mut marked = 0;
    let mut total = 0;
    for entry in std::fs::read_dir(dir.join("frames")).unwrap() {
        let cloud = pcd::decode(&std::fs::read(entry.unwrap().path()).unwrap()).unwrap();
        total += cloud.points.len();
        marked += cloud
            .points
            .iter()
            .filter(|p| p.label == label::DYNAMIC)
            .count();
    }
    assert!(total > 100_000, "{total}");
    assert!(
        marked > 0 && (marked as f64) < 0.1 * total as f64,
        "{marked} of {total}"
    );
}

#[test]
fn poses_reach_a_subscriber_outside_the_graph() {
    let dir = scratch("poses");
    let name = format!("m-poses-{}", std::process::id());
    let graph = dir.join("graph.toml");
    std::fs::write(
        &graph,
        format!(
            r#"name = "{name}"

[nodes.lidar]
kind = "velodyne"
model = "VLP-16"
source = "sim://street"
seconds = 3

[nodes.mapper]
kind = "mapper"
input = "lidar"
trajectory = "trajectory.tum"
"#
        ),
    )
    .unwrap();
    let loaded = lidarflow_kinds::load(&graph).unwrap();
    let mapper = loaded.node("mapper").unwrap().id;
    let monitor = open_node(&name, "monitor", false).unwrap();
    let sub = PoseSubscriber::create(&monitor, &lidarflow_node::spec::poses(&loaded, mapper), 64)
        .unwrap();
    let mut run = Command::new(LIDARFLOW)
        .args(["run", graph.to_str().unwrap(), "--quiet"])
        .spawn()
        .unwrap();
    let mut poses = Vec::new();
    let deadline = Instant::now() + Duration::from_secs(30);
    while Instant::now() < deadline {
        sub.wait(Duration::from_millis(100)).unwrap();
        while let Some(rx) = sub.receive().unwrap() {
            assert_eq!(rx.frame.points().len(), 1);
            let pose = rx.frame.points()[0];
            assert_eq!(pose.stamp_ns, rx.frame.header().last_point_ns);
            poses.push(pose);
        }
        if run.try_wait().unwrap().is_some() {
            break;
        }
    }
    let status = run.wait().unwrap();
    assert!(status.success());
    assert!(poses.len() >= 20, "{} poses in 3 s at 10 Hz", poses.len());
    let good = poses
        .iter()
        .filter(|p| p.quality == pose_quality::GOOD)
        .count();
    assert!(good + 2 >= poses.len(), "{good} of {} good", poses.len());
    // The drive goes +x at 5 m/s: about 0.5 m per frame, and the poses say so.
    let first = poses.first().unwrap();
    let last = poses.last().unwrap();
    let dt_s = (last.stamp_ns - first.stamp_ns) as f64 * 1e-9;
    let speed = (last.position_m[0] - first.position_m[0]) / dt_s;
    assert!((speed - 5.0).abs() < 0.25, "{speed} m/s");
    // The same poses went into the trajectory file.
    let file = tum(&dir.join("trajectory.tum"));
    for p in &poses {
        let (_, f) = file.iter().find(|(t, _)| *t == p.stamp_ns).unwrap();
        for i in 0..3 {
            assert!((f.translation_m[i] - p.position_m[i]).abs() < 1e-6);
        }
    }
}

#[test]
fn a_second_drive_is_localised_in_the_first_drives_map() {
    let dir = scratch("localise");
    // Drive 1 maps the street from x = 0; drive 2 starts 40 m further along.
    let first = simulate(&dir.join("a"), "12", &[]);
    let second = simulate(&dir.join("b"), "3", &["--start-x-m", "40"]);
    let graph = |name: &str, pcap: &Path, extra: &str| {
        let path = dir.join(format!("{name}.toml"));
        std::fs::write(
            &path,
            format!(
                r#"name = "m-{name}-{pid}"

[nodes.lidar]
kind = "velodyne"
model = "VLP-16"
source = "pcap://{pcap}"
speed = "max"

[nodes.mapper]
kind = "mapper"
input = "lidar"
trajectory = "{name}.tum"
{extra}
"#,
                pcap = pcap.join("capture.pcap").display(),
                pid = std::process::id()
            ),
        )
        .unwrap();
        path
    };
    let map_graph = graph("map", &first, "map = \"map.pcd\"");
    lidarflow(&["run", map_graph.to_str().unwrap(), "--quiet"]);
    let loc_graph = graph("loc", &second, "initial_map = \"map.pcd\"");
    let out = lidarflow(&["run", loc_graph.to_str().unwrap(), "--quiet"]);
    let log = String::from_utf8_lossy(&out.stderr);
    assert!(log.contains("localised in the initial map"), "{log}");

    // Where drive 2 is in drive 1's map: drive 1's own estimate where it passed the
    // same spot, moved by the true offset between the two sensors there. (Against the
    // truth alone the map's own drift would count: 0.19 m of height at 40 m.)
    let est1 = tum(&dir.join("map.tum"));
    let est2 = tum(&dir.join("loc.tum"));
    let truth1 = tum(&first.join("trajectory.tum"));
    let truth2 = tum(&second.join("trajectory.tum"));
    // The truth at `t` (None past its last packet: a frame ends after its first firing).
    let at = |truth: &[(u64, Pose)], t: u64| {
        traj::associate(&[(t, Pose::IDENTITY)], truth)
            .first()
            .map(|(_, _, g)| *g)
    };
    let est1: Vec<(u64, Pose, Pose)> = est1
        .iter()
        .filter_map(|(t, e)| Some((*t, *e, at(&truth1, *t)?)))
        .collect();
    // 30 frames in 3 s; the first few pass on unposed while two frames must agree on
    // the place in the map (one partial, some with no consensus, then two agreeing).
    assert!(est2.len() >= 20, "{} poses", est2.len());
    let mut compared = 0;
    for (t, pose) in &est2 {
        let Some(world2) = at(&truth2, *t) else {
            continue;
        };
        let (_, e1, world1) = est1
            .iter()
            .min_by(|a, b| {
                let d = |w: &Pose| (w.translation_m[0] - world2.translation_m[0]).abs();
                d(&a.2).total_cmp(&d(&b.2))
            })
            .unwrap();
        compared += 1;
        // The first frames have no (or a still settling) velocity to deskew by: moving
        // at 5 m/s, a scan is smeared over 0.5 m, which biases its pose by up to 0.2 m
        // until the constant-velocity model has caught up (4-5 frames here).
        let tolerance_m = if compared <= 6 { 0.3 } else { 0.05 };
        let expected = e1.compose(&world1.inverse().compose(&world2));
        let d: f64 = (0..3)
            .map(|i| (expected.translation_m[i] - pose.translation_m[i]).powi(2))
            .sum::<f64>()
            .sqrt();
        // The graph's log with it: an identity pose here would be a new map frame
        // (a restart that did not re-localise), which only the log shows.
        assert!(
            d < tolerance_m,
            "pose at {t}: {:?} vs {:?} ({d} m); the graph's log:\n{log}",
            pose.translation_m,
            expected.translation_m
        );
    }
    assert!(compared >= 20, "{compared}");
    // And it is 40 m (plus what it drove before it was localised) down the street from
    // drive 1's map origin, as the truth says.
    let (t2, first2) = est2[0];
    let truth_dx = at(&truth2, t2).unwrap().translation_m[0] - est1[0].2.translation_m[0];
    let x = first2.translation_m[0];
    assert!(
        truth_dx >= 40.0 && (x - truth_dx).abs() < 0.5,
        "{x} vs {truth_dx}"
    );
}
