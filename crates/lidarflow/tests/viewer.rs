//! The viewer sinks, through whole graphs on the simulated VLP-16: the `mcap` recording
//! read back with the `mcap` crate and decoded with the Foxglove SDK's message types,
//! the `foxglove` server driven by Foxglove's own protocol client (npm
//! `@foxglove/ws-protocol`, installed by `./test.sh`), and a client that stops reading.
//! Every check compares against the PCD files and box lines a `record` node beside the
//! viewer sink wrote from the same frames.
#![allow(clippy::unwrap_used, clippy::expect_used)]

use std::collections::{BTreeMap, HashMap};
use std::net::TcpStream;
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use crate::common::{read_report, scratch, skip_or_fail, stage, succeed, test_port, LIDARFLOW};
use foxglove::messages::{FrameTransform, PointCloud, PosesInFrame, SceneUpdate};
use foxglove::Decode;
use lidarflow_cloud::Point;
use serde_json::Value;

/// The record node's frames, sorted by sequence, and its box lines by sequence.
fn recorded(dir: &Path) -> (Vec<lidarflow_files::pcd::PcdCloud>, HashMap<u64, Value>) {
    let mut pcds: Vec<PathBuf> = std::fs::read_dir(dir)
        .unwrap()
        .map(|e| e.unwrap().path())
        .filter(|p| p.extension().is_some_and(|x| x == "pcd"))
        .collect();
    pcds.sort();
    let clouds = pcds
        .iter()
        .map(|p| lidarflow_files::pcd::decode(&std::fs::read(p).unwrap()).unwrap())
        .collect();
    let boxes = std::fs::read_to_string(dir.join("boxes.jsonl"))
        .unwrap()
        .lines()
        .map(|l| serde_json::from_str::<Value>(l).unwrap())
        .map(|v| (v["sequence"].as_u64().unwrap(), v))
        .collect();
    (clouds, boxes)
}

/// The points of an encoded `foxglove.PointCloud`, read through its field table.
fn cloud_points(cloud: &PointCloud) -> Vec<Point> {
    let offset = |name: &str| {
        cloud
            .fields
            .iter()
            .find(|f| f.name == name)
            .unwrap_or_else(|| panic!("no field {name}"))
            .offset as usize
    };
    let (x, y, z, cluster, label) = (
        offset("x"),
        offset("y"),
        offset("z"),
        offset("cluster"),
        offset("label"),
    );
    let f32_at = |b: &[u8], o: usize| f32::from_le_bytes(b[o..o + 4].try_into().unwrap());
    cloud
        .data
        .chunks_exact(cloud.point_stride as usize)
        .map(|b| Point {
            cluster: u16::from_le_bytes(b[cluster..cluster + 2].try_into().unwrap()),
            label: b[label],
            ..Point::at(f32_at(b, x), f32_at(b, y), f32_at(b, z))
        })
        .collect()
}

fn run(graph: &Path, extra: &[&str]) -> Value {
    let report = graph.with_file_name("report.json");
    succeed(
        Command::new(LIDARFLOW)
            .args(["run", graph.to_str().unwrap(), "--quiet", "--report"])
            .arg(&report)
            .args(extra),
    );
    read_report(&report)
}

#[test]
fn an_mcap_recording_holds_every_frame_box_and_pose_the_graph_published() {
    let dir = scratch("viewer-mcap");
    let graph = dir.join("graph.toml");
    std::fs::write(
        &graph,
        format!(
            r#"name = "v-mcap-{pid}"

[nodes.lidar]
kind = "velodyne"
model = "VLP-16"
source = "sim://street"
speed = "max"
seconds = 2

[nodes.mapper]
kind = "mapper"
input = "lidar"
trajectory = "trajectory.tum"

[nodes.ground]
kind = "ground"
input = "mapper"

[nodes.cluster]
kind = "cluster"
input = "ground"

[nodes.rec]
kind = "mcap"
input = "cluster"
path = "out/drive.mcap"
chunk_size_bytes = 1048576

[nodes.frames]
kind = "record"
input = "cluster"
dir = "frames"
"#,
            pid = std::process::id()
        ),
    )
    .unwrap();
    let report = run(&graph, &[]);
    let rec = stage(&report, "rec");
    assert_eq!(rec["errors"], 0, "{rec}");
    let frames = rec["frames_in"].as_u64().unwrap();
    assert!(frames >= 19, "2 s at 10 Hz: {frames}");

    let path = dir.join("out/drive.mcap");
    assert!(
        !dir.join("out/.drive.mcap.tmp").exists(),
        "renamed when complete"
    );
    let bytes = std::fs::read(&path).unwrap();
    let summary = mcap::Summary::read(&bytes).unwrap().expect("a summary");
    let mut topics: BTreeMap<String, (String, String)> = BTreeMap::new();
    for channel in summary.channels.values() {
        let schema = channel.schema.as_ref().expect("every channel has a schema");
        assert_eq!(channel.message_encoding, "protobuf");
        assert_eq!(schema.encoding, "protobuf");
        assert!(schema.data.len() > 100, "a FileDescriptorSet");
        topics.insert(
            channel.topic.clone(),
            (schema.name.clone(), channel.message_encoding.clone()),
        );
    }
    let names: Vec<(&str, &str)> = topics
        .iter()
        .map(|(t, (s, _))| (t.as_str(), s.as_str()))
        .collect();
    assert_eq!(
        names,
        [
            ("/cluster/boxes", "foxglove.SceneUpdate"),
            ("/cluster/points", "foxglove.PointCloud"),
            ("/mapper/trajectory", "foxglove.PosesInFrame"),
            ("/tf", "foxglove.FrameTransform"),
        ]
    );
    assert!(
        summary.chunk_indexes.len() > 1,
        "1 MiB chunks: {}",
        summary.chunk_indexes.len()
    );

    let mut by_topic: BTreeMap<String, Vec<(u64, Vec<u8>)>> = BTreeMap::new();
    for message in mcap::MessageStream::new(&bytes).unwrap() {
        let message = message.unwrap();
        by_topic
            .entry(message.channel.topic.clone())
            .or_default()
            .push((message.log_time, message.data.into_owned()));
    }
    let (clouds, box_lines) = recorded(&dir.join("frames"));
    assert_eq!(clouds.len() as u64, frames);
    let points = &by_topic["/cluster/points"];
    assert_eq!(points.len() as u64, frames, "one PointCloud per frame");
    assert_eq!(by_topic["/cluster/boxes"].len() as u64, frames);
    let mut total = 0;
    for ((log_ns, data), pcd) in points.iter().zip(&clouds) {
        let cloud = PointCloud::decode(data.as_slice()).unwrap();
        assert_eq!(cloud.frame_id, "sensor");
        assert_eq!(cloud.timestamp.unwrap().total_nanos(), *log_ns);
        let got = cloud_points(&cloud);
        assert_eq!(got.len(), pcd.points.len(), "frame {:?}", pcd.sequence);
        for (a, b) in got.iter().zip(&pcd.points) {
            assert_eq!(
                (a.x, a.y, a.z, a.cluster, a.label),
                (b.x, b.y, b.z, b.cluster, b.label)
            );
        }
        total += got.len();
    }
    assert!(total > 10_000 * clouds.len(), "{total} points");
    for ((_, data), pcd) in by_topic["/cluster/boxes"].iter().zip(&clouds) {
        let update = SceneUpdate::decode(data.as_slice()).unwrap();
        let line = &box_lines[&pcd.sequence.unwrap()];
        let boxes = line["boxes"].as_array().unwrap();
        let cubes = &update.entities[0].cubes;
        assert_eq!(cubes.len(), boxes.len());
        assert!(!cubes.is_empty(), "a street has obstacles");
        for (cube, b) in cubes.iter().zip(boxes) {
            let position = cube.pose.unwrap().position.unwrap();
            let center: Vec<f64> = b["center"]
                .as_array()
                .unwrap()
                .iter()
                .map(|v| v.as_f64().unwrap())
                .collect();
            let close = |a: f64, b: f64| (a - b).abs() < 1e-5;
            assert!(
                close(position.x, center[0]) && close(position.y, center[1]),
                "{position:?} {center:?}"
            );
        }
    }

    // Poses: one transform per line of the mapper's own trajectory file, same positions.
    let tum: Vec<Vec<f64>> = std::fs::read_to_string(dir.join("trajectory.tum"))
        .unwrap()
        .lines()
        .filter(|l| !l.starts_with('#'))
        .map(|l| l.split_whitespace().map(|v| v.parse().unwrap()).collect())
        .collect();
    let transforms = &by_topic["/tf"];
    assert_eq!(transforms.len(), tum.len());
    assert!(tum.len() as u64 >= frames - 1, "{} poses", tum.len());
    for ((log_ns, data), line) in transforms.iter().zip(&tum) {
        let tf = FrameTransform::decode(data.as_slice()).unwrap();
        assert_eq!(
            (tf.parent_frame_id.as_str(), tf.child_frame_id.as_str()),
            ("map", "sensor")
        );
        assert!(((*log_ns as f64) * 1e-9 - line[0]).abs() < 1e-6);
        let t = tf.translation.unwrap();
        for (got, want) in [t.x, t.y, t.z].iter().zip(&line[1..4]) {
            assert!((got - want).abs() < 1e-5, "{t:?} vs {line:?}");
        }
    }
    let last =
        PosesInFrame::decode(by_topic["/mapper/trajectory"].last().unwrap().1.as_slice()).unwrap();
    assert_eq!(last.poses.len(), tum.len(), "the whole (short) drive");
    let end = last.poses.last().unwrap().position.unwrap();
    assert!((end.x - tum.last().unwrap()[1]).abs() < 1e-5);
    assert!(end.x > 5.0, "the sensor drove down the street: {end:?}");
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn an_mcap_recording_of_mounted_sensors_names_the_robot_frame_and_holds_the_mounts() {
    let dir = scratch("viewer-mounts");
    let graph = dir.join("graph.toml");
    std::fs::write(
        &graph,
        format!(
            r#"name = "v-mounts-{pid}"

[nodes.roof]
kind = "velodyne"
model = "VLP-16"
source = "sim://street"
speed = "max"
seconds = 1
mount = {{ xyz_m = [0.5, -0.25, 1.9], rpy_deg = [0.0, 0.0, 90.0] }}

[nodes.rec]
kind = "mcap"
input = "roof"
path = "drive.mcap"
robot_frame_id = "chassis"
"#,
            pid = std::process::id()
        ),
    )
    .unwrap();
    let report = run(&graph, &[]);
    assert_eq!(stage(&report, "rec")["errors"], 0, "{report}");
    let bytes = std::fs::read(dir.join("drive.mcap")).unwrap();
    let mut by_topic: BTreeMap<String, Vec<Vec<u8>>> = BTreeMap::new();
    for message in mcap::MessageStream::new(&bytes).unwrap() {
        let message = message.unwrap();
        by_topic
            .entry(message.channel.topic.clone())
            .or_default()
            .push(message.data.into_owned());
    }
    let clouds = &by_topic["/roof/points"];
    assert!(clouds.len() >= 9, "{} clouds", clouds.len());
    for data in clouds {
        // The mount put the points in the robot frame, and the header says so.
        assert_eq!(
            PointCloud::decode(data.as_slice()).unwrap().frame_id,
            "chassis"
        );
    }
    let mounts = &by_topic["/tf_static"];
    assert_eq!(mounts.len(), 1, "written once");
    let tfs = foxglove::messages::FrameTransforms::decode(mounts[0].as_slice())
        .unwrap()
        .transforms;
    assert_eq!(tfs.len(), 1);
    let tf = &tfs[0];
    assert_eq!(
        (tf.parent_frame_id.as_str(), tf.child_frame_id.as_str()),
        ("chassis", "roof")
    );
    let t = tf.translation.unwrap();
    assert_eq!([t.x, t.y, t.z], [0.5, -0.25, 1.9f32 as f64]);
    // Yaw 90 degrees: (0, 0, sin 45°, cos 45°).
    let q = tf.rotation.unwrap();
    let half = std::f64::consts::FRAC_PI_4;
    assert!(
        (q.z - half.sin()).abs() < 1e-6 && (q.w - half.cos()).abs() < 1e-6,
        "{q:?}"
    );
    assert!(q.x.abs() < 1e-6 && q.y.abs() < 1e-6, "{q:?}");
    let _ = std::fs::remove_dir_all(&dir);
}

/// Writes a real-pace graph: `seconds` of simulated street -> ground -> cluster -> foxglove on
/// `port`, and a recorder of every frame beside it.
fn live_graph(dir: &Path, tag: &str, port: u16, seconds: u32) -> PathBuf {
    let graph = dir.join("graph.toml");
    std::fs::write(
        &graph,
        format!(
            r#"name = "v-{tag}-{pid}"

[nodes.lidar]
kind = "velodyne"
model = "VLP-16"
source = "sim://street"
seconds = {seconds}

[nodes.ground]
kind = "ground"
input = "lidar"

[nodes.cluster]
kind = "cluster"
input = "ground"

[nodes.viewer]
kind = "foxglove"
input = "cluster"
listen = "127.0.0.1:{port}"

[nodes.frames]
kind = "record"
input = "cluster"
dir = "frames"
"#,
            pid = std::process::id()
        ),
    )
    .unwrap();
    graph
}

/// Waits until something listens on `port`.
fn wait_for_port(port: u16) {
    let deadline = Instant::now() + Duration::from_secs(15);
    while TcpStream::connect(("127.0.0.1", port)).is_err() {
        assert!(Instant::now() < deadline, "nothing listens on {port}");
        std::thread::sleep(Duration::from_millis(50));
    }
}

/// Where `./test.sh` installs the npm client: `target/foxglove-client/node_modules`.
fn client_modules() -> PathBuf {
    std::env::var_os("LIDARFLOW_FOXGLOVE_CLIENT").map_or_else(
        || Path::new(env!("CARGO_MANIFEST_DIR")).join("../../target/foxglove-client/node_modules"),
        PathBuf::from,
    )
}

#[test]
fn the_foxglove_server_speaks_the_protocol_to_foxgloves_own_client() {
    let modules = client_modules();
    if !modules.join("@foxglove/ws-protocol").is_dir() {
        skip_or_fail(&format!(
            "no {}/@foxglove/ws-protocol (./test.sh installs it: npm install --prefix \
             target/foxglove-client @foxglove/ws-protocol@0.8.0 protobufjs@7 ws@8)",
            modules.display()
        ));
        return;
    }
    let dir = scratch("viewer-ws");
    let port = test_port();
    let graph = live_graph(&dir, "ws", port, 8);
    let report = graph.with_file_name("report.json");
    let graph_run = Command::new(LIDARFLOW)
        .args([
            "run",
            graph.to_str().unwrap(),
            "--quiet",
            "--duration",
            "40",
            "--report",
        ])
        .arg(&report)
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    wait_for_port(port);
    let script = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/foxglove_client.cjs");
    let client = Command::new("node")
        .arg(&script)
        .arg(format!("ws://127.0.0.1:{port}"))
        .args(["/cluster/points", "/cluster/boxes"])
        .env("NODE_PATH", &modules)
        .output()
        .expect("node runs (./test.sh installs node and npm)");
    let out = graph_run.wait_with_output().unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{stderr}");
    let text = String::from_utf8_lossy(&client.stdout);
    assert!(
        client.status.success(),
        "client: {text} {}\ngraph: {stderr}",
        String::from_utf8_lossy(&client.stderr)
    );
    let result: Value = serde_json::from_str(text.trim()).unwrap();
    assert_eq!(result["subprotocol"], "foxglove.websocket.v1");
    assert_eq!(
        result["serverInfo"],
        format!("lidarflow v-ws-{} / viewer", std::process::id())
    );
    let channels: Vec<(&str, &str, &str)> = result["channels"]
        .as_array()
        .unwrap()
        .iter()
        .map(|c| {
            assert_eq!(c["schemaEncoding"], "protobuf");
            (
                c["topic"].as_str().unwrap(),
                c["schemaName"].as_str().unwrap(),
                c["encoding"].as_str().unwrap(),
            )
        })
        .collect();
    assert_eq!(
        channels,
        [
            ("/cluster/points", "foxglove.PointCloud", "protobuf"),
            ("/cluster/boxes", "foxglove.SceneUpdate", "protobuf"),
        ]
    );

    // The cloud the client decoded is one of the frames the recorder wrote.
    let cloud = &result["messages"]["/cluster/points"];
    assert_eq!(cloud["frameId"], "sensor");
    assert_eq!(cloud["stride"], 24);
    let count = cloud["count"].as_u64().unwrap() as usize;
    assert!(count > 10_000, "{cloud}");
    let first: Vec<(f32, f32, f32, u16)> = cloud["points"]
        .as_array()
        .unwrap()
        .iter()
        .map(|p| {
            let f = |k: &str| p[k].as_f64().unwrap() as f32;
            (
                f("x"),
                f("y"),
                f("z"),
                p["cluster"].as_u64().unwrap() as u16,
            )
        })
        .collect();
    assert_eq!(first.len(), 10);
    let (clouds, box_lines) = recorded(&dir.join("frames"));
    let matching = clouds.iter().find(|c| {
        c.points.len() == count
            && c.points
                .iter()
                .zip(&first)
                .all(|(p, q)| (p.x, p.y, p.z, p.cluster) == *q)
    });
    let pcd = matching.unwrap_or_else(|| {
        panic!(
            "no recorded frame of {count} points starts with {first:?} ({} frames)",
            clouds.len()
        )
    });
    let sum_x: f64 = pcd.points.iter().map(|p| f64::from(p.x)).sum();
    assert!(
        (sum_x - cloud["sumX"].as_f64().unwrap()).abs() < 1e-3 * sum_x.abs().max(1.0),
        "every point's x, summed: {sum_x} vs {}",
        cloud["sumX"]
    );
    // Boxes: the client's first box message is a frame's whole box list.
    let scene = &result["messages"]["/cluster/boxes"];
    assert_eq!(scene["frameId"], "sensor");
    let cubes = scene["cubes"].as_array().unwrap();
    assert!(!cubes.is_empty());
    let first_cube = (
        cubes[0]["x"].as_f64().unwrap(),
        cubes[0]["y"].as_f64().unwrap(),
    );
    let line = box_lines.values().find(|l| {
        let boxes = l["boxes"].as_array().unwrap();
        boxes.len() == cubes.len()
            && (boxes[0]["center"][0].as_f64().unwrap() - first_cube.0).abs() < 1e-5
            && (boxes[0]["center"][1].as_f64().unwrap() - first_cube.1).abs() < 1e-5
    });
    assert!(line.is_some(), "no recorded box list like {scene}");
    let report = read_report(&report);
    assert_eq!(stage(&report, "viewer")["errors"], 0);
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn a_client_that_stops_reading_loses_frames_at_the_server_not_the_graph() {
    let dir = scratch("viewer-slow");
    let port = test_port();
    let graph = live_graph(&dir, "slow", port, 7);
    let report = graph.with_file_name("report.json");
    let graph_run = Command::new(LIDARFLOW)
        .args([
            "run",
            graph.to_str().unwrap(),
            "--quiet",
            "--duration",
            "40",
            "--report",
        ])
        .arg(&report)
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    wait_for_port(port);
    let mut request = tungstenite::client::IntoClientRequest::into_client_request(format!(
        "ws://127.0.0.1:{port}"
    ))
    .unwrap();
    // As the current Foxglove app offers (its SDK's names): the server speaks v1, not v1.1.
    request.headers_mut().insert(
        "Sec-WebSocket-Protocol",
        "foxglove.sdk.v1.1, foxglove.sdk.v1".parse().unwrap(),
    );
    let stream = TcpStream::connect(("127.0.0.1", port)).unwrap();
    let (mut socket, response) = tungstenite::client(request, stream).unwrap();
    assert_eq!(
        response.headers()["Sec-WebSocket-Protocol"],
        "foxglove.sdk.v1",
        "the SDK's name for the v1 messages"
    );
    let mut advertised = None;
    while advertised.is_none() {
        if let tungstenite::Message::Text(text) = socket.read().unwrap() {
            let v: Value = serde_json::from_str(text.as_str()).unwrap();
            if v["op"] == "advertise" {
                advertised = Some(v);
            }
        }
    }
    let points = advertised.unwrap()["channels"][0]["id"].as_u64().unwrap();
    socket
        .send(tungstenite::Message::text(format!(
            r#"{{"op":"subscribe","subscriptions":[{{"id":7,"channelId":{points}}}]}}"#
        )))
        .unwrap();
    // Read one frame to see the subscription work, then stop reading.
    loop {
        if let tungstenite::Message::Binary(data) = socket.read().unwrap() {
            assert_eq!(data[0], 1, "messageData");
            assert_eq!(u32::from_le_bytes(data[1..5].try_into().unwrap()), 7);
            break;
        }
    }
    let out = graph_run.wait_with_output().unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    drop(socket);
    let report = read_report(&report);
    let viewer = stage(&report, "viewer");
    let recorder = stage(&report, "frames");
    // The viewer node itself kept up with every frame and counted what the client missed.
    assert_eq!(viewer["frames_in"], recorder["frames_in"], "{viewer}");
    assert!(
        viewer["dropped"].as_u64().unwrap() > 10,
        "a client that reads nothing for ~6 s misses most of its ~60 frames: {viewer}"
    );
    assert_eq!(recorder["dropped"], 0, "the graph lost nothing: {recorder}");
    assert_eq!(stage(&report, "cluster")["dropped"], 0);
    let _ = std::fs::remove_dir_all(&dir);
}
