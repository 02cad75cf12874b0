//! The `ros2` node against a real peer from PyPI: Python `eclipse-zenoh` subscribes the way
//! an rmw_zenoh node does, `rosbags` decodes each payload as `sensor_msgs/msg/PointCloud2`
//! or `geometry_msgs/msg/PoseStamped` (and computes the types' RIHS01 hashes), zenoh-ext
//! decodes the attachment; everything is compared with what the graph recorded itself
//! (the PCD frames of a `record` node beside the `ros2` node, the mapper's trajectory).
//! A second peer joins after the node sent its sensors' mounts on `/tf_static` and gets
//! them from the transient-local publisher's cache, as rviz2 started later would.
//!
//! The peer runs from the venv `./test.sh` creates (`target/ci-venv`), or `LIDARFLOW_PYTHON`.
#![allow(clippy::unwrap_used, clippy::expect_used)]

use std::collections::HashMap;
use std::path::PathBuf;
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use lidarflow_ros2msg::layout::LIDARFLOW_FIELDS;
use lidarflow_ros2msg::rmw_zenoh::{topic_key_expr, POINT_CLOUD2, POSE_STAMPED, TF_MESSAGE};
use serde_json::Value;

use crate::common::{read_report, scratch, skip_or_fail, stage, test_port, Namespaces, LIDARFLOW};

/// One test at a time: each runs a graph and a Python peer, and the first asserts that
/// no cloud is lost once subscribed, which a second graph's load on a 2-core machine
/// breaks (the publishers drop what a congested link cannot take, as rmw_zenoh's do).
static ONE_AT_A_TIME: std::sync::Mutex<()> = std::sync::Mutex::new(());

fn one_at_a_time() -> std::sync::MutexGuard<'static, ()> {
    ONE_AT_A_TIME.lock().unwrap_or_else(|e| e.into_inner())
}

/// Starts a Python peer (`what`) and waits for its "ready" line; its stdout stays open
/// for what it prints later.
fn spawn_ready(command: &mut Command, what: &str) -> std::process::Child {
    let mut child = command.stdout(Stdio::piped()).spawn().unwrap();
    let mut stdout = std::io::BufReader::new(child.stdout.take().unwrap());
    let mut line = String::new();
    std::io::BufRead::read_line(&mut stdout, &mut line).unwrap();
    assert_eq!(line.trim(), "ready", "the {what} did not start");
    child.stdout = Some(stdout.into_inner());
    child
}

/// The Python with eclipse-zenoh and rosbags, or `None` after saying the test skipped
/// (or failing it, unless skips are allowed).
fn peer_python() -> Option<PathBuf> {
    let python = std::env::var_os("LIDARFLOW_PYTHON").map_or_else(
        || PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../target/ci-venv/bin/python"),
        PathBuf::from,
    );
    let ok = Command::new(&python)
        .args(["-c", "import zenoh, rosbags, numpy, xxhash"])
        .stderr(Stdio::null())
        .status()
        .is_ok_and(|s| s.success());
    if !ok {
        skip_or_fail(
            "no Python with eclipse-zenoh and rosbags (./test.sh creates target/ci-venv; \
             or set LIDARFLOW_PYTHON)",
        );
        return None;
    }
    Some(python)
}

#[test]
fn a_ros2_subscriber_decodes_the_clouds_and_poses_the_graph_recorded() {
    let _one = one_at_a_time();
    let Some(python) = peer_python() else {
        return;
    };
    let dir = scratch("ros2");
    let port = test_port();
    let name = format!("ros2-{}", std::process::id());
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

[nodes.ros]
kind = "ros2"
input = "mapper"
connect = ["tcp/127.0.0.1:{port}"]
frame_id = "velodyne"
# The whole 3 s run: a busy machine must not make one of the two drop what the
# other keeps (they are compared frame by frame).
buffer = 32

[nodes.rec]
kind = "record"
input = "mapper"
dir = "frames"
buffer = 32
"#
        ),
    )
    .unwrap();

    // The subscriber listens; the node connects to it, as a node connects to its router.
    let out = dir.join("peer.json");
    let script = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("tests/ros2_peer.py");
    let mut peer = spawn_ready(
        Command::new(&python)
            .arg(&script)
            .arg(format!("tcp/127.0.0.1:{port}"))
            .arg(&out)
            .arg("60"),
        "peer",
    );

    let report = dir.join("report.json");
    let status = Command::new(LIDARFLOW)
        .args(["run", graph.to_str().unwrap(), "--quiet", "--report"])
        .arg(&report)
        .status()
        .unwrap();
    assert!(status.success());
    let deadline = Instant::now() + Duration::from_secs(60);
    while peer.try_wait().unwrap().is_none() {
        assert!(Instant::now() < deadline, "the peer never finished");
        std::thread::sleep(Duration::from_millis(100));
    }
    let seen: Value = serde_json::from_str(&std::fs::read_to_string(&out).unwrap()).unwrap();

    // The type hashes are the ones ROS 2 (rosbags' RIHS01) computes.
    assert_eq!(seen["hashes"][POINT_CLOUD2.name], POINT_CLOUD2.hash);
    assert_eq!(seen["hashes"][POSE_STAMPED.name], POSE_STAMPED.hash);
    assert_eq!(seen["hashes"][TF_MESSAGE.name], TF_MESSAGE.hash);

    // Every recorded frame, by its first point's time (the cloud's stamp).
    let mut recorded: HashMap<u64, Vec<lidarflow_cloud::Point>> = HashMap::new();
    for entry in std::fs::read_dir(dir.join("frames")).unwrap() {
        let path = entry.unwrap().path();
        let cloud = lidarflow_files::pcd::decode(&std::fs::read(&path).unwrap()).unwrap();
        recorded.insert(cloud.first_point_ns.unwrap(), cloud.points);
    }
    let rep = read_report(&report);
    let frames = stage(&rep, "ros")["frames_out"].as_u64().unwrap() as usize;
    assert_eq!(recorded.len(), frames);

    let clouds = seen["clouds"].as_array().unwrap();
    // The node connects before its first frame, but the subscription reaches it some
    // time later (on a loaded machine, several frames later): only clouds before that
    // may be missing. So what arrived is exactly the recorded frames' tail, in order.
    let mut stamps: Vec<u64> = recorded.keys().copied().collect();
    stamps.sort_unstable();
    let arrived: Vec<u64> = clouds
        .iter()
        .map(|c| c["stamp_ns"].as_u64().unwrap())
        .collect();
    assert!(
        arrived.len() >= frames / 2,
        "{} of {frames} clouds arrived",
        arrived.len()
    );
    assert_eq!(
        arrived,
        stamps[frames - arrived.len()..],
        "once subscribed, the peer got every cloud, in order"
    );
    let key = topic_key_expr(0, "/lidarflow/points", &POINT_CLOUD2);
    let fields: Vec<Value> = LIDARFLOW_FIELDS
        .iter()
        .map(|f| serde_json::json!([f.name, f.offset, f.datatype, 1]))
        .collect();
    let gid = clouds[0]["attachment"]["gid"].clone();
    let mut last_sequence = 0;
    for (i, cloud) in clouds.iter().enumerate() {
        assert_eq!(cloud["key"], key.as_str());
        assert_eq!(cloud["frame_id"], "velodyne");
        assert_eq!(cloud["fields"].as_array().unwrap(), &fields);
        assert_eq!(cloud["point_step"], 28);
        assert_eq!(cloud["height"], 1);
        let attachment = &cloud["attachment"];
        assert_eq!(attachment["gid_len"], 16);
        assert_eq!(attachment["gid"], gid, "one publisher, one GID");
        let sequence = attachment["sequence_number"].as_i64().unwrap();
        assert!(sequence > last_sequence, "sequence numbers increase");
        last_sequence = sequence;
        let stamp = cloud["stamp_ns"].as_u64().unwrap();
        assert!(attachment["source_timestamp_ns"].as_u64().unwrap() > stamp);
        let points = recorded
            .get(&stamp)
            .unwrap_or_else(|| panic!("cloud {i} stamped {stamp} matches no recorded frame"));
        assert_eq!(cloud["width"].as_u64().unwrap() as usize, points.len());
        assert_eq!(
            cloud["row_step"].as_u64().unwrap() as usize,
            28 * points.len()
        );
        // Per-field sums of every cloud (numpy sums in another order: relative 1e-9).
        let sums: [(&str, f64); 8] = [
            ("x", points.iter().map(|p| f64::from(p.x)).sum()),
            ("y", points.iter().map(|p| f64::from(p.y)).sum()),
            ("z", points.iter().map(|p| f64::from(p.z)).sum()),
            (
                "intensity",
                points.iter().map(|p| f64::from(p.intensity)).sum(),
            ),
            (
                "t",
                points.iter().map(|p| f64::from(p.time_offset_ns)).sum(),
            ),
            ("ring", points.iter().map(|p| f64::from(p.ring)).sum()),
            ("cluster", points.iter().map(|p| f64::from(p.cluster)).sum()),
            ("label", points.iter().map(|p| f64::from(p.label)).sum()),
        ];
        for (field, sum) in sums {
            let got = cloud["sums"][field].as_f64().unwrap();
            assert!(
                (got - sum).abs() <= 1e-9 * sum.abs().max(1.0),
                "cloud {i} field {field}: {got} vs {sum}"
            );
        }
        // The first clouds value by value.
        if let Some(values) = cloud["values"].as_object() {
            let column = |name: &str| -> Vec<f64> {
                values[name]
                    .as_array()
                    .unwrap()
                    .iter()
                    .map(|v| v.as_f64().unwrap())
                    .collect()
            };
            let (x, y, z) = (column("x"), column("y"), column("z"));
            let (intensity, t, ring) = (column("intensity"), column("t"), column("ring"));
            let (cluster, label) = (column("cluster"), column("label"));
            for (k, p) in points.iter().enumerate() {
                // The floats as f32 (serde_json's f64 parse may be one f64 ulp off; the
                // f32 each stands for is exact).
                assert_eq!(
                    [x[k] as f32, y[k] as f32, z[k] as f32],
                    [p.x, p.y, p.z],
                    "cloud {i} point {k}"
                );
                assert_eq!(
                    [intensity[k], t[k], ring[k], cluster[k], label[k]],
                    [
                        f64::from(p.intensity),
                        f64::from(p.time_offset_ns),
                        f64::from(p.ring),
                        f64::from(p.cluster),
                        f64::from(p.label)
                    ],
                    "cloud {i} point {k}"
                );
            }
        }
    }
    assert!(
        clouds.iter().filter(|c| c["values"].is_object()).count() >= 3,
        "three clouds compared value by value"
    );

    // Poses: against the mapper's trajectory (TUM: t x y z qx qy qz qw, 9 decimals).
    let trajectory = std::fs::read_to_string(dir.join("trajectory.tum")).unwrap();
    let truth: Vec<Vec<f64>> = trajectory
        .lines()
        .filter(|l| !l.starts_with('#'))
        .map(|l| l.split_whitespace().map(|v| v.parse().unwrap()).collect())
        .collect();
    let poses = seen["poses"].as_array().unwrap();
    assert!(
        poses.len() + 2 >= truth.len() && poses.len() >= 20,
        "{} poses",
        poses.len()
    );
    let pose_key = topic_key_expr(0, "/lidarflow/pose", &POSE_STAMPED);
    for pose in poses {
        assert_eq!(pose["key"], pose_key.as_str());
        assert_eq!(pose["frame_id"], "map");
        let t = pose["stamp_ns"].as_u64().unwrap() as f64 / 1e9;
        let row = truth
            .iter()
            .find(|r| (r[0] - t).abs() < 1e-6)
            .unwrap_or_else(|| panic!("pose at {t} is not in the trajectory"));
        let got: Vec<f64> = pose["position"]
            .as_array()
            .unwrap()
            .iter()
            .chain(pose["orientation"].as_array().unwrap())
            .map(|v| v.as_f64().unwrap())
            .collect();
        for (g, want) in got.iter().zip(&row[1..]) {
            assert!((g - want).abs() < 1e-8, "pose at {t}: {got:?} vs {row:?}");
        }
    }
    // Every pose also went out on /tf as the transform map -> the clouds' frame, the
    // same numbers (rviz2's fixed frame `map` places the clouds by it).
    // (Either subscription may have reached the node a message or two after the other.)
    let tfs = seen["tfs"].as_array().unwrap();
    assert!(
        tfs.len() + 2 >= poses.len() && tfs.len() <= poses.len() + 2,
        "{} transforms, {} poses",
        tfs.len(),
        poses.len()
    );
    let tf_key = topic_key_expr(0, "/tf", &TF_MESSAGE);
    let mut matched = 0;
    for tf in tfs {
        assert_eq!(tf["key"], tf_key.as_str());
        let Some(pose) = poses.iter().find(|p| p["stamp_ns"] == tf["stamp_ns"]) else {
            continue;
        };
        matched += 1;
        assert_eq!(tf["frame_id"], "map");
        assert_eq!(tf["child_frame_id"], "velodyne");
        assert_eq!(tf["translation"], pose["position"]);
        assert_eq!(tf["rotation"], pose["orientation"]);
    }
    assert!(
        matched + 4 >= tfs.len(),
        "{matched} of {} transforms match a pose",
        tfs.len()
    );
    // The last pose moved down the street: the values are real, not zeros.
    let last = poses.last().unwrap()["position"][0].as_f64().unwrap();
    assert!(last > 1.0, "the drive moved {last} m");

    // Discovery: the node's token and its publishers' tokens, as rmw_zenoh writes them.
    let tokens: Vec<&str> = seen["tokens"]
        .as_array()
        .unwrap()
        .iter()
        .map(|t| t.as_str().unwrap())
        .collect();
    let node = tokens
        .iter()
        .find(|t| t.ends_with("/NN/%/%/ros"))
        .unwrap_or_else(|| panic!("no node token in {tokens:?}"));
    let zid = node.split('/').nth(2).unwrap();
    assert_eq!(*node, format!("@ros2_lv/0/{zid}/0/0/NN/%/%/ros"));
    let first_gid = |messages: &[Value]| messages[0]["attachment"]["gid"].clone();
    for (id, topic, ty, depth, gid) in [
        (1, "%lidarflow%points", POINT_CLOUD2, 10, first_gid(clouds)),
        (2, "%lidarflow%pose", POSE_STAMPED, 10, first_gid(poses)),
        (4, "%tf", TF_MESSAGE, 100, Value::Null),
    ] {
        let want = format!(
            "@ros2_lv/0/{zid}/0/{id}/MP/%/%/ros/{topic}/{}/{}/::,{depth}:,:,:,,",
            ty.dds_name, ty.hash
        );
        assert!(tokens.contains(&want.as_str()), "{want} not in {tokens:?}");
        // The messages' GID is rmw_zenoh's for that publisher: XXH3-128 of its token
        // (computed by the peer with the xxhash library), as `ros2 topic info -v` lists.
        if !gid.is_null() {
            assert_eq!(gid, seen["token_gids"][want.as_str()], "{topic}");
        }
    }
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn a_late_ros2_subscriber_gets_the_mounts_from_tf_static() {
    let _one = one_at_a_time();
    let Some(python) = peer_python() else {
        return;
    };
    let dir = scratch("ros2-tf");
    let port = test_port();
    let name = format!("ros2-tf-{}", std::process::id());
    let graph = dir.join("graph.toml");
    // Two mounted sensors merged; the node listens, so the peer can join late.
    std::fs::write(
        &graph,
        format!(
            r#"name = "{name}"

[nodes.roof]
kind = "velodyne"
model = "VLP-16"
source = "sim://street"
seconds = 60
mount = {{ xyz_m = [0.0, 0.0, 1.9], rpy_deg = [0.0, 0.0, 0.0] }}

[nodes.front]
kind = "velodyne"
model = "VLP-16"
source = "sim://street"
seconds = 60
mount = {{ xyz_m = [3.6, -0.2, 0.6], rpy_deg = [1.0, 5.0, -30.0] }}

[nodes.merged]
kind = "merge"
inputs = ["roof", "front"]

[nodes.ros]
kind = "ros2"
input = "merged"
connect = []
listen = ["tcp/127.0.0.1:{port}"]
"#
        ),
    )
    .unwrap();
    let mut run = Command::new(LIDARFLOW)
        .args(["run", graph.to_str().unwrap(), "--quiet"])
        .spawn()
        .unwrap();
    // The node listens once its session is open, and sends its mounts right after:
    // wait for the port, then long enough that the message surely went out before the
    // peer joins.
    let deadline = Instant::now() + Duration::from_secs(30);
    while std::net::TcpStream::connect(("127.0.0.1", port)).is_err() {
        assert!(Instant::now() < deadline, "the ros2 node never listened");
        assert!(run.try_wait().unwrap().is_none(), "the graph ended early");
        std::thread::sleep(Duration::from_millis(100));
    }
    std::thread::sleep(Duration::from_secs(2));
    assert!(run.try_wait().unwrap().is_none(), "the graph ended early");
    let out = dir.join("peer.json");
    let script = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("tests/ros2_tf_peer.py");
    let peer = Command::new(&python)
        .arg(&script)
        .arg(format!("tcp/127.0.0.1:{port}"))
        .arg(&out)
        .arg("10")
        .status()
        .unwrap();
    assert!(peer.success(), "the peer failed");
    // Stopped as a user stops it (Ctrl-C's SIGTERM twin): the nodes end cleanly.
    let pid = nix::unistd::Pid::from_raw(i32::try_from(run.id()).unwrap());
    nix::sys::signal::kill(pid, nix::sys::signal::Signal::SIGTERM).unwrap();
    assert!(
        run.wait().unwrap().success(),
        "the graph did not stop cleanly"
    );
    let seen: Value = serde_json::from_str(&std::fs::read_to_string(&out).unwrap()).unwrap();

    assert_eq!(
        seen["hash"], TF_MESSAGE.hash,
        "rosbags' RIHS01 of TFMessage"
    );
    // Sent once, before the peer existed: only the publisher's cache could hand it over.
    assert_eq!(seen["live"], 0, "a volatile subscriber gets no old message");
    let cached = seen["cached"].as_array().unwrap();
    assert_eq!(cached.len(), 1, "{cached:?}");
    let message = &cached[0];
    assert_eq!(
        message["key"],
        topic_key_expr(0, "/tf_static", &TF_MESSAGE).as_str()
    );
    assert_eq!(message["attachment"]["sequence_number"], 1);
    assert_eq!(message["attachment"]["gid_len"], 16);
    let transforms = message["transforms"].as_array().unwrap();
    assert_eq!(transforms.len(), 2);
    for (sensor, xyz, rpy) in [
        ("roof", [0.0, 0.0, 1.9], [0.0, 0.0, 0.0]),
        ("front", [3.6, -0.2, 0.6], [1.0, 5.0, -30.0]),
    ] {
        let t = transforms
            .iter()
            .find(|t| t["child_frame_id"] == sensor)
            .unwrap_or_else(|| panic!("no transform of {sensor}: {transforms:?}"));
        assert_eq!(t["frame_id"], "base_link");
        assert!(t["stamp_ns"].as_u64().unwrap() > 1_700_000_000_000_000_000);
        let mount = lidarflow_cloud::Mount::from_rpy_deg(rpy, xyz);
        let got = |k: &str| -> Vec<f64> {
            t[k].as_array()
                .unwrap()
                .iter()
                .map(|v| v.as_f64().unwrap())
                .collect()
        };
        for (g, want) in got("translation").iter().zip(xyz) {
            assert!(
                (g - want).abs() < 1e-6,
                "{sensor}: {:?}",
                got("translation")
            );
        }
        for (g, want) in got("rotation").iter().zip(mount.quaternion_xyzw()) {
            assert!((g - want).abs() < 1e-6, "{sensor}: {:?}", got("rotation"));
        }
    }
    // The yaw of -30 degrees, read back from the quaternion tf2 would use.
    let front = transforms
        .iter()
        .find(|t| t["child_frame_id"] == "front")
        .unwrap();
    let q: Vec<f64> = front["rotation"]
        .as_array()
        .unwrap()
        .iter()
        .map(|v| v.as_f64().unwrap())
        .collect();
    let yaw_deg = (2.0 * (q[3] * q[2] + q[0] * q[1]))
        .atan2(1.0 - 2.0 * (q[1] * q[1] + q[2] * q[2]))
        .to_degrees();
    assert!((yaw_deg + 30.0).abs() < 1e-3, "yaw {yaw_deg}");

    // Discovery: the publisher's token says reliable, transient local, depth 1 (tf2's
    // static broadcaster's QoS), as rmw_zenoh writes it.
    let tokens: Vec<&str> = seen["tokens"]
        .as_array()
        .unwrap()
        .iter()
        .map(|t| t.as_str().unwrap())
        .collect();
    let want = format!(
        "/0/3/MP/%/%/ros/%tf_static/{}/{}/:1:,1:,:,:,,",
        TF_MESSAGE.dds_name, TF_MESSAGE.hash
    );
    assert!(
        tokens.iter().any(|t| t.ends_with(&want)),
        "{want} not in {tokens:?}"
    );
    std::fs::remove_dir_all(&dir).unwrap();
}

/// The frames a `record` node wrote into `dir`, by their first point's time.
fn recorded_frames(dir: &std::path::Path) -> HashMap<u64, Vec<lidarflow_cloud::Point>> {
    let mut recorded = HashMap::new();
    for entry in std::fs::read_dir(dir).unwrap() {
        let path = entry.unwrap().path();
        let cloud = lidarflow_files::pcd::decode(&std::fs::read(&path).unwrap()).unwrap();
        recorded.insert(cloud.first_point_ns.unwrap(), cloud.points);
    }
    recorded
}

#[test]
fn each_point_cloud2_layout_decodes_with_the_upstream_drivers_point_types() {
    let _one = one_at_a_time();
    let Some(python) = peer_python() else {
        return;
    };
    layouts_reach(&python, "ros2-layouts");
}

/// The Zenoh that rmw_zenoh's releases ship, both ways: `ros2` nodes' clouds (every
/// layout, Humble's and Kilted's keys) reach its subscriber, its publisher's clouds
/// reach `ros2_in` nodes. rmw_zenoh 0.1.8 (Humble), 0.2.9 (Jazzy) and 0.6.6 (Kilted)
/// ship Zenoh 1.6.2, their latest releases 1.8.0, which PyPI has no wheel of (its
/// source build fetches Zenoh from GitHub): 1.6.2 stands for the releases before it,
/// lidarflow's own 1.10.2 (the other tests' peer) for those after.
#[test]
fn the_zenoh_rmw_zenoh_ships_reads_and_sends_the_clouds() {
    let _one = one_at_a_time();
    let python = std::env::var_os("LIDARFLOW_ZENOH_1_6_PYTHON").map_or_else(
        || PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../target/zenoh-1.6-venv/bin/python"),
        PathBuf::from,
    );
    let version = Command::new(&python)
        .args(["-c", "import importlib.metadata as m, rosbags, numpy, xxhash; print(m.version('eclipse-zenoh'))"])
        .output();
    match version {
        Ok(out) if out.status.success() => {
            assert_eq!(String::from_utf8_lossy(&out.stdout).trim(), "1.6.2");
        }
        _ => {
            skip_or_fail(
                "no Python with eclipse-zenoh 1.6.2 (./test.sh creates target/zenoh-1.6-venv)",
            );
            return;
        }
    }
    layouts_reach(&python, "ros2-zenoh16-out");
    ros2_in_reads(&python, "ros2-zenoh16-in");
}

/// Three `ros2` nodes, one per upstream layout, and `python`'s subscriber decoding them
/// with the upstream point types; every field compared with the recorded frames.
fn layouts_reach(python: &std::path::Path, tag: &str) {
    let dir = scratch(tag);
    let port = test_port();
    let name = format!("{tag}-{}", std::process::id());
    let graph = dir.join("graph.toml");
    let connect = format!("connect = [\"tcp/127.0.0.1:{port}\"]\nbuffer = 32");
    std::fs::write(
        &graph,
        format!(
            r#"name = "{name}"

[nodes.vlp]
kind = "velodyne"
model = "VLP-16"
source = "sim://street"
seconds = 2

[nodes.os]
kind = "ouster"
source = "sim://street"
seconds = 1

[nodes.as_velodyne]
kind = "ros2"
input = "vlp"
topic = "/velodyne_points"
layout = "velodyne"
{connect}

[nodes.as_autoware]
kind = "ros2"
input = "vlp"
topic = "/sensing/lidar/top/pointcloud_raw_ex"
layout = "autoware"
distro = "humble"
{connect}

[nodes.as_ouster]
kind = "ros2"
input = "os"
topic = "/ouster/points"
layout = "ouster"
distro = "kilted"
{connect}

[nodes.rec_vlp]
kind = "record"
input = "vlp"
dir = "vlp"
buffer = 32

[nodes.rec_os]
kind = "record"
input = "os"
dir = "os"
buffer = 32
"#
        ),
    )
    .unwrap();
    let out = dir.join("peer.json");
    let script = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("tests/ros2_peer.py");
    let mut peer = spawn_ready(
        Command::new(python)
            .arg(&script)
            .arg(format!("tcp/127.0.0.1:{port}"))
            .arg(&out)
            .arg("90"),
        "peer",
    );
    let status = Command::new(LIDARFLOW)
        .args(["run", graph.to_str().unwrap(), "--quiet"])
        .status()
        .unwrap();
    assert!(status.success());
    let deadline = Instant::now() + Duration::from_secs(90);
    while peer.try_wait().unwrap().is_none() {
        assert!(Instant::now() < deadline, "the peer never finished");
        std::thread::sleep(Duration::from_millis(100));
    }
    let seen: Value = serde_json::from_str(&std::fs::read_to_string(&out).unwrap()).unwrap();
    let vlp = recorded_frames(&dir.join("vlp"));
    let os = recorded_frames(&dir.join("os"));
    let clouds = seen["clouds"].as_array().unwrap();
    let tokens: Vec<&str> = seen["tokens"]
        .as_array()
        .unwrap()
        .iter()
        .map(|t| t.as_str().unwrap())
        .collect();

    // (topic, upstream layout, distro's hash segment, recorded frames)
    let humble = lidarflow_ros2msg::rmw_zenoh::HUMBLE_TYPE_HASH;
    for (topic, layout, hash, recorded) in [
        ("/velodyne_points", "velodyne", POINT_CLOUD2.hash, &vlp),
        (
            "/sensing/lidar/top/pointcloud_raw_ex",
            "autoware",
            humble,
            &vlp,
        ),
        ("/ouster/points", "ouster", POINT_CLOUD2.hash, &os),
    ] {
        let key = format!(
            "0/{}/{}/{hash}",
            topic.trim_start_matches('/'),
            POINT_CLOUD2.dds_name
        );
        let mine: Vec<&Value> = clouds.iter().filter(|c| c["key"] == key.as_str()).collect();
        assert!(
            mine.len() >= recorded.len() / 2,
            "{topic}: {} clouds of {} frames on {key}",
            mine.len(),
            recorded.len()
        );
        // The publisher's token names the same hash segment (Humble: none).
        let token_tail = format!(
            "/{}/{}/{hash}/::,10:,:,:,,",
            topic.replace('/', "%"),
            POINT_CLOUD2.dds_name
        );
        assert!(
            tokens.iter().any(|t| t.ends_with(&token_tail)),
            "{topic}: no token ending {token_tail} in {tokens:?}"
        );
        let mut compared = 0;
        for cloud in mine {
            assert_eq!(
                cloud["upstream_layout"], layout,
                "{topic}: {:?}",
                cloud["fields"]
            );
            assert_eq!(cloud["height"], 1);
            let stamp = cloud["stamp_ns"].as_u64().unwrap();
            let points = recorded
                .get(&stamp)
                .unwrap_or_else(|| panic!("{topic}: cloud at {stamp} matches no frame"));
            assert_eq!(cloud["width"].as_u64().unwrap() as usize, points.len());
            let distance =
                |p: &lidarflow_cloud::Point| f64::from((p.x * p.x + p.y * p.y + p.z * p.z).sqrt());
            let sum =
                |f: &dyn Fn(&lidarflow_cloud::Point) -> f64| -> f64 { points.iter().map(f).sum() };
            let mut want: Vec<(&str, f64, f64)> = vec![
                ("x", sum(&|p| f64::from(p.x)), 1e-9),
                ("y", sum(&|p| f64::from(p.y)), 1e-9),
                ("z", sum(&|p| f64::from(p.z)), 1e-9),
            ];
            match layout {
                "velodyne" => want.extend([
                    ("intensity", sum(&|p| f64::from(p.intensity)), 1e-9),
                    ("ring", sum(&|p| f64::from(p.ring)), 1e-9),
                    // float32 seconds after the stamp: f32 rounding per point.
                    ("time", sum(&|p| f64::from(p.time_offset_ns) * 1e-9), 1e-6),
                ]),
                "autoware" => want.extend([
                    ("intensity", sum(&|p| f64::from(p.intensity.min(255))), 1e-9),
                    ("return_type", points.len() as f64, 1e-9),
                    ("channel", sum(&|p| f64::from(p.ring)), 1e-9),
                    ("distance", sum(&distance), 1e-6),
                    ("time_stamp", sum(&|p| f64::from(p.time_offset_ns)), 1e-9),
                ]),
                _ => want.extend([
                    ("intensity", sum(&|p| f64::from(p.intensity)), 1e-9),
                    ("reflectivity", sum(&|p| f64::from(p.intensity)), 1e-9),
                    ("t", sum(&|p| f64::from(p.time_offset_ns)), 1e-9),
                    // The simulator is an OS1-64: ouster-ros's row 0 is the top beam.
                    ("ring", sum(&|p| f64::from(63 - p.ring)), 1e-9),
                    ("ambient", 0.0, 0.0),
                    ("range", sum(&|p| (distance(p) * 1000.0).round()), 1e-6),
                ]),
            }
            for (field, expected, relative) in want {
                let got = cloud["sums"][field].as_f64().unwrap();
                assert!(
                    (got - expected).abs() <= relative * expected.abs().max(1.0),
                    "{topic} cloud at {stamp}, {field}: {got} vs {expected}"
                );
            }
            compared += 1;
        }
        assert!(compared >= 3, "{topic}: {compared} clouds compared");
    }
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn a_ros2_in_node_reads_the_drivers_clouds_as_a_python_publisher_sends_them() {
    let _one = one_at_a_time();
    let Some(python) = peer_python() else {
        return;
    };
    ros2_in_reads(&python, "ros2-in");
}

/// Two `ros2_in` nodes and `python`'s publisher of the Velodyne and Ouster drivers'
/// clouds; every recorded point compared with what it sent.
fn ros2_in_reads(python: &std::path::Path, tag: &str) {
    let dir = scratch(tag);
    let port = test_port();
    let name = format!("{tag}-{}", std::process::id());
    let graph = dir.join("graph.toml");
    let connect = format!("connect = [\"tcp/127.0.0.1:{port}\"]");
    std::fs::write(
        &graph,
        format!(
            r#"name = "{name}"

[nodes.velo_in]
kind = "ros2_in"
topic = "/velodyne_points"
{connect}

[nodes.os_in]
kind = "ros2_in"
topic = "/ouster/points"
distro = "humble"
max_points = 4096
{connect}

[nodes.rec_velo]
kind = "record"
input = "velo_in"
dir = "velo"
buffer = 16

[nodes.rec_os]
kind = "record"
input = "os_in"
dir = "os"
buffer = 16
"#
        ),
    )
    .unwrap();
    let out = dir.join("sent.json");
    let script = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("tests/ros2_publisher.py");
    let mut publisher = spawn_ready(
        Command::new(python)
            .arg(&script)
            .arg(format!("tcp/127.0.0.1:{port}"))
            .arg(&out),
        "publisher",
    );
    let report = dir.join("report.json");
    let mut run = Command::new(LIDARFLOW)
        .args(["run", graph.to_str().unwrap(), "--quiet", "--report"])
        .arg(&report)
        .spawn()
        .unwrap();
    assert!(publisher.wait().unwrap().success(), "the publisher failed");
    std::thread::sleep(Duration::from_secs(2));
    let pid = nix::unistd::Pid::from_raw(i32::try_from(run.id()).unwrap());
    nix::sys::signal::kill(pid, nix::sys::signal::Signal::SIGTERM).unwrap();
    assert!(
        run.wait().unwrap().success(),
        "the graph did not stop cleanly"
    );

    let sent: Value = serde_json::from_str(&std::fs::read_to_string(&out).unwrap()).unwrap();
    for (layout, folder) in [("velodyne", "velo"), ("ouster", "os")] {
        let recorded = recorded_frames(&dir.join(folder));
        let clouds = sent[layout].as_array().unwrap();
        assert_eq!(
            recorded.len(),
            clouds.len(),
            "{layout}: every cloud is a frame"
        );
        for cloud in clouds {
            let column = |k: &str| -> Vec<f64> {
                cloud[k]
                    .as_array()
                    .unwrap()
                    .iter()
                    .map(|v| v.as_f64().unwrap())
                    .collect()
            };
            let (x, y, z) = (column("x"), column("y"), column("z"));
            let (intensity, ring) = (column("intensity"), column("ring"));
            let times: Vec<i64> = cloud["time_ns"]
                .as_array()
                .unwrap()
                .iter()
                .map(|v| v.as_i64().unwrap())
                .collect();
            // The frame starts at the earliest point (the Velodyne cloud's stamp is its
            // last point's).
            let earliest = *times.iter().min().unwrap();
            let first_ns = cloud["stamp_ns"]
                .as_u64()
                .unwrap()
                .saturating_add_signed(earliest);
            let points = recorded
                .get(&first_ns)
                .unwrap_or_else(|| panic!("{layout}: no frame starts at {first_ns}"));
            assert_eq!(
                points.len(),
                x.len(),
                "{layout}: the empty pixels skipped, no more"
            );
            for (k, p) in points.iter().enumerate() {
                assert_eq!(
                    [p.x, p.y, p.z],
                    [x[k] as f32, y[k] as f32, z[k] as f32],
                    "{layout} point {k}"
                );
                assert_eq!(f64::from(p.intensity), intensity[k], "{layout} point {k}");
                assert_eq!(f64::from(p.ring), ring[k], "{layout} point {k}");
                assert_eq!(
                    i64::from(p.time_offset_ns),
                    times[k] - earliest,
                    "{layout} point {k}"
                );
            }
        }
    }
    let rep = read_report(&report);
    let velo = stage(&rep, "velo_in");
    assert_eq!(velo["dropped"], 1, "the skipped sequence number: {velo}");
    assert_eq!(
        velo["bad_packets"], 1,
        "the message that is not a cloud: {velo}"
    );
    assert_eq!(stage(&rep, "os_in")["dropped"], 0);
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn a_ros2_node_on_another_computer_reaches_subscribers_through_their_router_as_a_client() {
    let _one = one_at_a_time();
    let Some(python) = peer_python() else {
        return;
    };
    // Two computers: the ROS 2 one (a) and the robot (b).
    let (ros_ip, robot_ip) = ("10.232.0.1", "10.232.0.2");
    let hosts = match Namespaces::create(["ros", "bot"], [ros_ip, robot_ip]) {
        Ok(hosts) => hosts,
        Err(why) => {
            skip_or_fail(&format!(
                "cannot create two network namespaces ({why}; run as root, ./test.sh \
                 installs iproute2's `ip`)"
            ));
            return;
        }
    };
    let dir = scratch("ros2-two-hosts");
    let graph = dir.join("graph.toml");
    let router = format!("tcp/{ros_ip}:7447");
    std::fs::write(
        &graph,
        format!(
            "name = \"ros2-two-hosts-{}\"\n\n[nodes.lidar]\nkind = \"velodyne\"\nmodel = \"VLP-16\"\n\
             source = \"sim://street\"\nseconds = 3\n\n[nodes.ros]\nkind = \"ros2\"\ninput = \"lidar\"\n\
             connect = [\"{router}\"]\n",
            std::process::id()
        ),
    )
    .unwrap();
    // No `mode`: a router on another computer makes the node its client.
    let check = Command::new(LIDARFLOW)
        .arg("check")
        .arg(&graph)
        .output()
        .unwrap();
    let said = String::from_utf8_lossy(&check.stdout);
    assert!(said.contains("mode = client"), "{said}");

    // The ROS 2 computer: rmw_zenohd's router and an rmw_zenoh node's subscriber.
    let out = dir.join("router.json");
    let script = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("tests/ros2_router.py");
    let mut ros = spawn_ready(
        Namespaces::command(&hosts.a, &python)
            .arg(&script)
            .arg("7447")
            .arg(&out)
            .arg("14"),
        "router",
    );
    // The robot computer: the graph.
    let report = dir.join("report.json");
    let status = Namespaces::command(&hosts.b, std::path::Path::new(LIDARFLOW))
        .args(["run", graph.to_str().unwrap(), "--quiet", "--report"])
        .arg(&report)
        .status()
        .unwrap();
    assert!(status.success());
    assert!(ros.wait().unwrap().success(), "the router side failed");
    let seen: Value = serde_json::from_str(&std::fs::read_to_string(&out).unwrap()).unwrap();
    let frames = stage(&read_report(&report), "ros")["frames_out"]
        .as_u64()
        .unwrap();
    let clouds = seen["clouds"].as_u64().unwrap();
    assert!(frames >= 20, "{frames} frames");
    assert!(
        clouds * 2 >= frames && clouds <= frames,
        "{clouds} of {frames} clouds crossed the router"
    );
    let tokens = seen["tokens"].as_array().unwrap();
    assert!(
        tokens.iter().any(|t| t
            .as_str()
            .unwrap()
            .contains("/MP/%/%/ros/%lidarflow%points/")),
        "the publisher's token crossed too: {tokens:?}"
    );
    drop(hosts);
    std::fs::remove_dir_all(&dir).unwrap();
}
