//! ROS 2 bags against a real writer from PyPI: `rosbags` (pure Python, its own rosbag2
//! sqlite3 and MCAP writers) records the packets of a simulated VLP-16 and OS1-64 capture
//! as a ROS 2 recording of their drivers holds them (`velodyne_msgs/msg/VelodyneScan`,
//! `ouster_sensor_msgs/msg/PacketMsg`), in both storages; `lidarflow-rosbag` and
//! `lidarflow-ros2msg` must read back every packet, byte for byte, with its time, and
//! say clearly what is wrong with a bag without the topic, a truncated one, a foreign file.
//!
//! The writer runs from the venv `./test.sh` creates (`target/ci-venv`), or `LIDARFLOW_PYTHON`.
#![allow(clippy::unwrap_used, clippy::expect_used)]

use std::io::Write;
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};

use lidarflow_rosbag::{BagError, TopicReader};

use crate::common::{scratch, skip_or_fail, LIDARFLOW};

/// The Python with rosbags, or `None` after saying the test skipped (or failing it).
fn writer_python() -> Option<PathBuf> {
    let python = std::env::var_os("LIDARFLOW_PYTHON").map_or_else(
        || PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../target/ci-venv/bin/python"),
        PathBuf::from,
    );
    let ok = Command::new(&python)
        .args(["-c", "import rosbags, numpy"])
        .stderr(Stdio::null())
        .status()
        .is_ok_and(|s| s.success());
    if !ok {
        skip_or_fail(
            "no Python with rosbags (./test.sh creates target/ci-venv; or set LIDARFLOW_PYTHON)",
        );
        return None;
    }
    Some(python)
}

/// The UDP payloads of a capture sent to `port`, with their capture times.
fn pcap_packets(path: &Path, port: u16) -> Vec<(u64, Vec<u8>)> {
    let file = std::io::BufReader::new(std::fs::File::open(path).unwrap());
    let mut reader = lidarflow_pcap::Reader::new(file).unwrap();
    let filter = lidarflow_pcap::Filter {
        dst_port: Some(port),
        ..lidarflow_pcap::Filter::ANY
    };
    let mut out = Vec::new();
    while let Some(packet) = reader.next_udp(&filter) {
        let packet = packet.unwrap();
        out.push((packet.timestamp_ns, packet.payload.to_vec()));
    }
    out
}

/// Simulates `args` and has rosbags write the packets sent to `port` as `kind` bags in
/// `dir` (`db3/`, `mcap/`): returns the packets.
fn bags_of(python: &Path, dir: &Path, args: &[&str], port: u16, kind: &str) -> Vec<(u64, Vec<u8>)> {
    let sim = dir.join("sim");
    let status = Command::new(LIDARFLOW)
        .args(["sim", "--seconds", "0.5", "--out", sim.to_str().unwrap()])
        .args(args)
        .stdout(Stdio::null())
        .status()
        .unwrap();
    assert!(status.success());
    let packets = pcap_packets(&sim.join("capture.pcap"), port);
    assert!(packets.len() > 100, "{} packets", packets.len());
    let records = dir.join("packets.bin");
    let mut out = std::io::BufWriter::new(std::fs::File::create(&records).unwrap());
    for (time_ns, payload) in &packets {
        out.write_all(&time_ns.to_le_bytes()).unwrap();
        out.write_all(&(payload.len() as u32).to_le_bytes())
            .unwrap();
        out.write_all(payload).unwrap();
    }
    out.flush().unwrap();
    let script = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("tests/rosbag_writer.py");
    let status = Command::new(python)
        .arg(&script)
        .arg(&records)
        .arg(dir)
        .arg(kind)
        .status()
        .unwrap();
    assert!(status.success(), "rosbags failed");
    packets
}

/// The files in `dir` by name, with their bytes.
fn files_in(dir: &Path) -> Vec<(String, Vec<u8>)> {
    let mut files: Vec<(String, Vec<u8>)> = std::fs::read_dir(dir)
        .unwrap()
        .map(|e| {
            let path = e.unwrap().path();
            let name = path.file_name().unwrap().to_string_lossy().into_owned();
            (name, std::fs::read(&path).unwrap())
        })
        .collect();
    files.sort();
    files
}

/// Every message of `topic` in the bag at `path`, and its type.
fn read_all(path: &Path, topic: &str) -> (Vec<lidarflow_rosbag::BagMessage>, String) {
    let mut reader = TopicReader::open(path, topic).unwrap();
    let mut messages = Vec::new();
    while let Some(message) = reader.next_message().unwrap() {
        messages.push(message);
    }
    (messages, reader.type_name().unwrap().to_string())
}

#[test]
fn velodyne_and_ouster_bags_give_back_every_packet_of_their_capture() {
    let Some(python) = writer_python() else {
        return;
    };
    for (kind, args, port, topic) in [
        ("velodyne", vec![], 2368, "/velodyne_packets"),
        (
            "ouster",
            vec!["--model", "OS1-64"],
            7502,
            "/ouster/lidar_packets",
        ),
    ] {
        let dir = scratch(&format!("rosbag-{kind}"));
        let packets = bags_of(&python, &dir, &args, port, kind);
        for storage in ["db3", "mcap"] {
            // The bag folder, as `ros2 bag record` leaves it.
            let (messages, type_name) = read_all(&dir.join(storage), topic);
            let mut got: Vec<(u64, Vec<u8>)> = Vec::new();
            if kind == "velodyne" {
                assert_eq!(type_name, lidarflow_ros2msg::packets::VELODYNE_SCAN);
                assert_eq!(messages.len(), packets.len().div_ceil(76), "{storage}");
                for message in &messages {
                    let scan = lidarflow_ros2msg::decode_velodyne_scan(&message.data).unwrap();
                    assert_eq!(scan.header.frame_id, "velodyne");
                    // The scan is stamped with its last packet, as the driver does by default.
                    assert_eq!(scan.header.stamp.to_ns(), message.time_ns);
                    assert_eq!(scan.packets.last().unwrap().stamp_ns, message.time_ns);
                    got.extend(scan.packets.iter().map(|p| (p.stamp_ns, p.data.to_vec())));
                }
            } else {
                assert_eq!(type_name, lidarflow_ros2msg::packets::OUSTER_PACKET[0]);
                for message in &messages {
                    let buf = lidarflow_ros2msg::decode_ouster_packet(&message.data).unwrap();
                    got.push((message.time_ns, buf.to_vec()));
                }
            }
            assert_eq!(got.len(), packets.len(), "{kind} {storage}");
            assert!(
                got == packets,
                "{kind} {storage}: the packets differ from the capture's"
            );
        }

        // Replayed by a graph and exported, each bag gives the pcap's frames exactly.
        let sensor = if kind == "velodyne" {
            "kind = \"velodyne\"\nmodel = \"VLP-16\"".to_string()
        } else {
            format!(
                "kind = \"ouster\"\nmetadata = \"{}\"",
                dir.join("sim/metadata.json").display()
            )
        };
        let export_model: Vec<String> = if kind == "velodyne" {
            vec!["--model".into(), "VLP-16".into()]
        } else {
            vec![
                "--metadata".into(),
                dir.join("sim/metadata.json").display().to_string(),
            ]
        };
        let pcap = dir.join("sim/capture.pcap");
        let mut replays = Vec::new();
        let mut exports = Vec::new();
        for (name, source) in [
            ("pcap", format!("pcap://{}", pcap.display())),
            ("db3", format!("bag://{}", dir.join("db3").display())),
            ("mcap", format!("bag://{}", dir.join("mcap").display())),
        ] {
            let graph = dir.join(format!("{name}.toml"));
            std::fs::write(
                &graph,
                format!(
                    "name = \"rosbag-{kind}-{name}-{}\"\n\n[nodes.lidar]\n{sensor}\n\
                     source = \"{source}\"\nspeed = \"max\"\n\n\
                     [nodes.rec]\nkind = \"record\"\ninput = \"lidar\"\ndir = \"{name}-frames\"\n",
                    std::process::id()
                ),
            )
            .unwrap();
            let run = Command::new(LIDARFLOW)
                .args(["run", graph.to_str().unwrap(), "--quiet"])
                .output()
                .unwrap();
            assert!(
                run.status.success(),
                "{name}: {}",
                String::from_utf8_lossy(&run.stderr)
            );
            replays.push(files_in(&dir.join(format!("{name}-frames"))));
            let out = dir.join(format!("{name}-export"));
            let capture = if name == "pcap" {
                pcap.clone()
            } else {
                dir.join(name)
            };
            let export = Command::new(LIDARFLOW)
                .arg("export")
                .arg(&capture)
                .args(&export_model)
                .arg("--out")
                .arg(&out)
                .output()
                .unwrap();
            assert!(
                export.status.success(),
                "{name}: {}",
                String::from_utf8_lossy(&export.stderr)
            );
            exports.push(files_in(&out));
        }
        assert!(replays[0].len() >= 3, "{kind}: {} frames", replays[0].len());
        assert!(
            exports[0].len() >= 3,
            "{kind}: {} exported frames",
            exports[0].len()
        );
        for (i, storage) in ["db3", "mcap"].iter().enumerate() {
            assert!(
                replays[i + 1] == replays[0],
                "{kind}: the {storage} replay's frames differ"
            );
            assert!(
                exports[i + 1] == exports[0],
                "{kind}: the {storage} export's frames differ"
            );
        }

        // A topic the bag does not have: the error lists the ones it has.
        for storage in ["db3", "mcap"] {
            let e = match TopicReader::open(&dir.join(storage), "/points") {
                Ok(mut reader) => reader.next_message().unwrap_err(),
                Err(e) => e,
            };
            assert!(matches!(e, BagError::NoTopic { .. }), "{e}");
            let said = e.to_string();
            assert!(said.contains("no topic `/points`"), "{said}");
            assert!(said.contains("/status (std_msgs/msg/String)"), "{said}");
        }

        // A truncated MCAP: an error after the messages before the cut, never a panic.
        let mcap = lidarflow_rosbag::storage_file(&dir.join("mcap")).unwrap();
        let bytes = std::fs::read(&mcap).unwrap();
        let cut = dir.join("cut.mcap");
        std::fs::write(&cut, &bytes[..bytes.len() / 2]).unwrap();
        let mut reader = TopicReader::open(&cut, topic).unwrap();
        let mut read = 0;
        let e = loop {
            match reader.next_message() {
                Ok(Some(_)) => read += 1,
                Ok(None) => panic!("a truncated bag read to its end"),
                Err(e) => break e,
            }
        };
        assert!(read > 0, "the messages before the cut are read");
        assert!(matches!(e, BagError::Mcap(..)), "{e}");
        std::fs::remove_dir_all(&dir).unwrap();
    }

    // Not a bag: a pcap named .db3, and a folder without storage files.
    let dir = scratch("rosbag-foreign");
    let fake = dir.join("drive.db3");
    std::fs::write(&fake, b"\xd4\xc3\xb2\xa1 not sqlite at all").unwrap();
    let e = TopicReader::open(&fake, "/velodyne_packets").err().unwrap();
    assert!(e.to_string().contains("not a readable rosbag2 .db3"), "{e}");
    let e = TopicReader::open(&dir.join("missing"), "/x").err().unwrap();
    assert!(e.to_string().contains("cannot open"), "{e}");
    let empty = dir.join("empty");
    std::fs::create_dir_all(&empty).unwrap();
    let e = TopicReader::open(&empty, "/x").err().unwrap();
    assert!(e.to_string().contains("no .db3 or .mcap"), "{e}");
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn a_bag_node_plays_a_bags_pointcloud2_topic_point_for_point() {
    let Some(python) = writer_python() else {
        return;
    };
    let dir = scratch("rosbag-clouds");
    let script = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("tests/rosbag_writer.py");
    let status = Command::new(&python)
        .arg(&script)
        .arg("--clouds")
        .arg(&dir)
        .status()
        .unwrap();
    assert!(status.success(), "rosbags failed");
    let sent: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("clouds.json")).unwrap()).unwrap();
    let sent = sent.as_array().unwrap();
    for storage in ["db3", "mcap"] {
        let graph = dir.join(format!("{storage}.toml"));
        std::fs::write(
            &graph,
            format!(
                "name = \"rosbag-clouds-{storage}-{}\"\n\n[nodes.bag]\nkind = \"bag\"\n\
                 path = \"{storage}\"\ntopic = \"/ouster/points\"\nspeed = \"max\"\n\n\
                 [nodes.rec]\nkind = \"record\"\ninput = \"bag\"\ndir = \"{storage}-frames\"\n",
                std::process::id()
            ),
        )
        .unwrap();
        let run = Command::new(LIDARFLOW)
            .args(["run", graph.to_str().unwrap(), "--quiet"])
            .output()
            .unwrap();
        assert!(
            run.status.success(),
            "{storage}: {}",
            String::from_utf8_lossy(&run.stderr)
        );
        let mut frames: Vec<lidarflow_files::pcd::PcdCloud> =
            std::fs::read_dir(dir.join(format!("{storage}-frames")))
                .unwrap()
                .map(|e| {
                    lidarflow_files::pcd::decode(&std::fs::read(e.unwrap().path()).unwrap())
                        .unwrap()
                })
                .collect();
        frames.sort_by_key(|f| f.first_point_ns);
        assert_eq!(frames.len(), sent.len(), "{storage}: one frame per cloud");
        for (frame, cloud) in frames.iter().zip(sent) {
            assert_eq!(
                frame.first_point_ns,
                cloud["stamp_ns"].as_u64(),
                "{storage}"
            );
            let col = |k: &str| -> Vec<f64> {
                cloud[k]
                    .as_array()
                    .unwrap()
                    .iter()
                    .map(|v| v.as_f64().unwrap())
                    .collect()
            };
            let (x, y, z, intensity, ring, t) = (
                col("x"),
                col("y"),
                col("z"),
                col("intensity"),
                col("ring"),
                col("t"),
            );
            assert_eq!(
                frame.points.len(),
                x.len(),
                "{storage}: the NaN pixels skipped"
            );
            for (k, p) in frame.points.iter().enumerate() {
                assert_eq!([p.x, p.y, p.z], [x[k] as f32, y[k] as f32, z[k] as f32]);
                assert_eq!(
                    [
                        f64::from(p.intensity),
                        f64::from(p.ring),
                        f64::from(p.time_offset_ns)
                    ],
                    [intensity[k], ring[k], t[k]],
                    "{storage} point {k}"
                );
            }
        }
    }
    // `loop = true`: the clouds again and again, until stopped.
    let graph = dir.join("loop.toml");
    std::fs::write(
        &graph,
        format!(
            "name = \"rosbag-clouds-loop-{}\"\n\n[nodes.bag]\nkind = \"bag\"\npath = \"mcap\"\n\
             topic = \"/ouster/points\"\nspeed = 4\nloop = true\n\n\
             [nodes.rec]\nkind = \"record\"\ninput = \"bag\"\ndir = \"loop-frames\"\n",
            std::process::id()
        ),
    )
    .unwrap();
    let mut run = Command::new(LIDARFLOW)
        .args(["run", graph.to_str().unwrap(), "--quiet"])
        .spawn()
        .unwrap();
    std::thread::sleep(std::time::Duration::from_secs(3));
    let pid = nix::unistd::Pid::from_raw(i32::try_from(run.id()).unwrap());
    nix::sys::signal::kill(pid, nix::sys::signal::Signal::SIGTERM).unwrap();
    assert!(
        run.wait().unwrap().success(),
        "the looping graph did not stop cleanly"
    );
    let looped = std::fs::read_dir(dir.join("loop-frames")).unwrap().count();
    assert!(
        looped >= 2 * sent.len(),
        "{looped} frames: the bag did not loop"
    );
    a_topic_of_another_type_stops_the_graph_with_status_2(&dir);
    std::fs::remove_dir_all(&dir).unwrap();
}

/// A node pointed at a topic of another type (a `bag` node at a String topic, a
/// `velodyne` one at clouds) stops the graph with status 2 and says what the topic
/// holds, at once, not restarted again and again: the graph file is what is wrong. The
/// type is known when a `.db3` opens, with the first message of an `.mcap`.
fn a_topic_of_another_type_stops_the_graph_with_status_2(dir: &Path) {
    let cases = [
        (
            "kind = \"bag\"\ntopic = \"/status\"\npath",
            "topic /status holds std_msgs/msg/String, not sensor_msgs/msg/PointCloud2",
        ),
        (
            "kind = \"velodyne\"\nmodel = \"VLP-16\"\ntopic = \"/ouster/points\"\nsource",
            "holds sensor_msgs/msg/PointCloud2, not velodyne_msgs/msg/VelodyneScan (clouds, \
             not packets: a `bag` node plays a PointCloud2 topic)",
        ),
    ];
    for (i, (node, said)) in cases.iter().enumerate() {
        for storage in ["db3", "mcap"] {
            let place = if node.ends_with("path") {
                format!("\"{storage}\"")
            } else {
                format!("\"bag://{storage}\"")
            };
            let graph = dir.join(format!("wrong-{i}-{storage}.toml"));
            std::fs::write(
                &graph,
                format!(
                    "name = \"rosbag-wrong-{i}-{storage}-{}\"\n\n[nodes.src]\n{node} = {place}\n\
                     speed = \"max\"\n\n[nodes.rec]\nkind = \"record\"\ninput = \"src\"\n\
                     dir = \"wrong-frames\"\n",
                    std::process::id()
                ),
            )
            .unwrap();
            // `--duration`: a node restarted again and again would keep the graph up.
            let started = std::time::Instant::now();
            let run = Command::new(LIDARFLOW)
                .args([
                    "run",
                    graph.to_str().unwrap(),
                    "--quiet",
                    "--duration",
                    "15",
                ])
                .output()
                .unwrap();
            let stderr = String::from_utf8_lossy(&run.stderr);
            assert_eq!(run.status.code(), Some(2), "{i} {storage}: {stderr}");
            assert_eq!(
                stderr.matches(said).count(),
                1,
                "{i} {storage}: said once, the node not restarted: {stderr}"
            );
            assert!(
                started.elapsed() < std::time::Duration::from_secs(10),
                "{i} {storage}: took {:?}",
                started.elapsed()
            );
        }
    }
}
