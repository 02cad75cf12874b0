//! The ouster node kind end to end: simulator / simulated capture / real captures ->
//! recorder, compared with decoding the same packets in-process with lidarflow-ouster.
#![allow(clippy::unwrap_used, clippy::expect_used)]

use std::io::Read;
use std::path::{Path, PathBuf};
use std::process::{Command, Output, Stdio};
use std::sync::Mutex;
use std::time::{Duration, Instant};

use lidarflow_cloud::Point;
use lidarflow_ouster::{Decoder, DecoderConfig, FrameInfo, FrameSink, PointSink, SensorInfo};

use crate::common;

static SERIAL: Mutex<()> = Mutex::new(());

const LIDARFLOW: &str = env!("CARGO_BIN_EXE_lidarflow");

/// Most a whole graph run may take here before the test calls it hung.
const RUN_LIMIT: Duration = Duration::from_secs(120);

fn scratch(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("lidarflow-otest-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

/// Runs lidarflow with `args`, killing it after [`RUN_LIMIT`].
fn lidarflow_raw(args: &[&str]) -> Output {
    let mut child = Command::new(LIDARFLOW)
        .args(args)
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let started = Instant::now();
    loop {
        if child.try_wait().unwrap().is_some() {
            break;
        }
        if started.elapsed() > RUN_LIMIT {
            let _ = child.kill();
            let _ = child.wait();
            panic!("lidarflow {args:?} did not finish within {RUN_LIMIT:?}");
        }
        std::thread::sleep(Duration::from_millis(50));
    }
    let status = child.wait().unwrap();
    let (mut stdout, mut stderr) = (Vec::new(), Vec::new());
    child
        .stdout
        .take()
        .unwrap()
        .read_to_end(&mut stdout)
        .unwrap();
    child
        .stderr
        .take()
        .unwrap()
        .read_to_end(&mut stderr)
        .unwrap();
    Output {
        status,
        stdout,
        stderr,
    }
}

fn lidarflow(args: &[&str]) -> Output {
    let out = lidarflow_raw(args);
    assert!(
        out.status.success(),
        "lidarflow {args:?} failed:\n{}{}",
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
    out
}

/// Every frame's points, by frame, as the decoder emits them.
#[derive(Default)]
struct Collect {
    frames: Vec<Vec<Point>>,
    current: Vec<Point>,
}

impl PointSink for Collect {
    fn push(&mut self, point: Point) -> bool {
        self.current.push(point);
        true
    }
}

impl FrameSink for Collect {
    fn finish(&mut self, _frame: &FrameInfo) {
        self.frames.push(std::mem::take(&mut self.current));
    }
}

/// Every recorded PCD in `dir`, by sequence: (sequence, points).
fn recorded(dir: &Path) -> Vec<(u64, Vec<Point>)> {
    let mut frames: Vec<(u64, Vec<Point>)> = std::fs::read_dir(dir)
        .unwrap()
        .map(|e| {
            let bytes = std::fs::read(e.unwrap().path()).unwrap();
            let cloud = lidarflow_files::pcd::decode(&bytes).unwrap();
            (cloud.sequence.unwrap(), cloud.points)
        })
        .collect();
    frames.sort_by_key(|f| f.0);
    frames
}

/// A graph of one ouster node and a recorder writing into `frames/`.
fn graph(dir: &Path, name: &str, node_lines: &str) -> PathBuf {
    let text = format!(
        r#"name = "{name}"

[nodes.lidar]
kind = "ouster"
restart = "never"
{node_lines}

[nodes.rec]
kind = "record"
input = "lidar"
dir = "frames"
"#
    );
    let path = dir.join("graph.toml");
    std::fs::write(&path, text).unwrap();
    path
}

/// Decodes a capture's lidar-port packets in-process.
fn decode_capture(capture: &Path, metadata: &Path) -> Vec<Vec<Point>> {
    let info = SensorInfo::from_json(&std::fs::read_to_string(metadata).unwrap()).unwrap();
    let mut decoder = Decoder::new(&info, DecoderConfig::default()).unwrap();
    let file = std::fs::File::open(capture).unwrap();
    let mut reader = lidarflow_pcap::Reader::new(std::io::BufReader::new(file)).unwrap();
    let filter = lidarflow_pcap::Filter {
        dst_port: Some(info.udp_port_lidar.unwrap_or(7502)),
        src_addr: None,
    };
    let mut sink = Collect::default();
    while let Some(packet) = reader.next_udp(&filter) {
        let packet = packet.unwrap();
        decoder.push_packet(packet.payload, packet.timestamp_ns, &mut sink);
    }
    decoder.flush(&mut sink);
    sink.frames
}

fn run_graph(graph: &Path) -> Output {
    lidarflow(&["run", graph.to_str().unwrap(), "--quiet"])
}

#[test]
fn the_sim_source_publishes_exactly_what_the_decoder_makes_of_the_simulator() {
    let _turn = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    let dir = scratch("sim");
    let name = format!("o-sim-{}", std::process::id());
    let graph = graph(
        &dir,
        &name,
        "source = \"sim://street\"\nspeed = \"max\"\nseconds = 1",
    );
    run_graph(&graph);
    let got = recorded(&dir.join("frames"));

    // The same simulator in-process (its points do not depend on its start time).
    let mut simulator = lidarflow_sim::OusterSimulator::new(
        lidarflow_sim::Scene::street(0),
        lidarflow_sim::Trajectory::Street(lidarflow_sim::StreetDrive::default()),
        lidarflow_sim::OusterConfig::default(),
    )
    .unwrap();
    let info = SensorInfo::from_json(&simulator.metadata_json()).unwrap();
    let mut decoder = Decoder::new(&info, DecoderConfig::default()).unwrap();
    let mut packet = vec![0u8; simulator.packet_bytes()];
    let mut truth = vec![lidarflow_sim::GroundTruth::default(); simulator.pixels_per_packet()];
    let end_ns = simulator.config().start_epoch_ns + 1_000_000_000;
    let mut sink = Collect::default();
    loop {
        let stamp = simulator.next_packet(&mut packet, &mut truth).unwrap();
        if stamp.capture_ns > end_ns {
            break;
        }
        decoder.push_packet(&packet, stamp.capture_ns, &mut sink);
    }
    decoder.flush(&mut sink);
    let expected = sink.frames;

    assert!(
        expected.len() >= 10,
        "1 s at 10 Hz: {} frames",
        expected.len()
    );
    assert_eq!(got.len(), expected.len(), "frames recorded");
    for (i, ((sequence, points), want)) in got.iter().zip(&expected).enumerate() {
        assert_eq!(*sequence, i as u64);
        // An OS1-64 frame has 65536 pixels; a street returns most of them.
        assert!(want.len() > 30_000, "frame {i}: {} points", want.len());
        assert_eq!(points.len(), want.len(), "frame {i} point count");
        assert!(points == want, "frame {i}: points differ");
    }
}

#[test]
fn the_imu_side_topic_carries_the_simulated_imu_in_the_robot_frame() {
    let _turn = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    let dir = scratch("imu");
    let name = format!("o-imu-{}", std::process::id());
    // The simulated sensor stands level on the road; its node says it is mounted upside
    // down (a half turn about x), so its samples, like its points, are turned by that
    // mount: the specific force of +1 g along the sensor's z comes out along the robot's
    // -z (it would be +z if the mount were not applied).
    let graph = graph(
        &dir,
        &name,
        "source = \"sim://street\"\nseconds = 3\n\
         mount = { xyz_m = [0.0, 0.0, 1.0], rpy_deg = [180.0, 0.0, 0.0] }",
    );
    let loaded = lidarflow_kinds::load(&graph).unwrap();
    let lidar = loaded.node("lidar").unwrap().id;
    let spec = lidarflow_node::spec::imu(&lidarflow_node::spec::points(&loaded, lidar));
    let monitor = lidarflow_bus::open_node(&name, "monitor", false).unwrap();
    let imu = lidarflow_bus::ImuSubscriber::create(&monitor, &spec, 64).unwrap();
    let run = Command::new(env!("CARGO_BIN_EXE_lidarflow"))
        .args(["run", graph.to_str().unwrap(), "--quiet"])
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    let mut samples = Vec::new();
    let deadline = Instant::now() + Duration::from_secs(20);
    while samples.len() < 150 && Instant::now() < deadline {
        let _ = imu.wait(Duration::from_millis(100));
        while let Some(received) = imu.receive().unwrap() {
            let header = *received.frame.header();
            assert!(
                header.in_robot_frame(),
                "a mounted sensor's IMU is in the robot frame"
            );
            samples.push((header.sequence, received.frame.points()[0]));
        }
    }
    let mut run = run;
    let _ = run.kill();
    let _ = run.wait();
    assert!(
        samples.len() >= 150,
        "{} IMU samples in 20 s",
        samples.len()
    );
    // 100 Hz on the sensor's clock, numbered one by one.
    let dt: Vec<u64> = samples
        .windows(2)
        .map(|w| w[1].1.stamp_ns - w[0].1.stamp_ns)
        .collect();
    assert!(dt.iter().all(|&d| d == 10_000_000), "{dt:?}");
    assert!(samples.windows(2).all(|w| w[1].0 == w[0].0 + 1));
    // The street drive at 5 m/s: 1 g (the road tilts it by its 1 % slope and 2 %
    // crossfall: 0.2 m/s² sideways at most), a small yaw rate.
    for (_, s) in &samples {
        let [ax, ay, az] = s.accel_mps2;
        assert!((az + 9.80665).abs() < 0.05, "{s:?}");
        assert!(ax.abs() < 0.35 && ay.abs() < 0.35, "{s:?}");
        assert!(s.gyro_radps.iter().all(|w| w.abs() < 0.1), "{s:?}");
    }
}

#[test]
fn a_mapper_with_imu_predicts_from_the_ouster_gyro_and_refuses_a_velodyne() {
    let _turn = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    let dir = scratch("mapper-imu");
    let name = format!("o-mimu-{}", std::process::id());
    let text = format!(
        "name = \"{name}\"\n\
         [nodes.lidar]\nkind = \"ouster\"\nsource = \"sim://street\"\nspeed = \"max\"\nseconds = 2\n\
         [nodes.mapper]\nkind = \"mapper\"\ninput = \"lidar\"\nimu = true\n\
         trajectory = \"trajectory.tum\"\n"
    );
    let graph = dir.join("graph.toml");
    std::fs::write(&graph, text).unwrap();
    let out = lidarflow_raw(&["run", graph.to_str().unwrap(), "--quiet"]);
    let log = String::from_utf8_lossy(&out.stderr).into_owned();
    assert!(out.status.success(), "{log}");
    // 2 s at 10 Hz: every frame but the first (no interval before it) from the gyro.
    let predicted: u64 = log
        .lines()
        .find(|l| l.contains("frames predicted with the IMU's gyro"))
        .and_then(|l| l.split_whitespace().nth(1))
        .and_then(|n| n.parse().ok())
        .unwrap_or_else(|| panic!("no IMU line in {log}"));
    assert!(predicted >= 15, "{predicted} frames from the gyro\n{log}");
    let poses = std::fs::read_to_string(dir.join("trajectory.tum")).unwrap();
    assert!(
        poses.lines().filter(|l| !l.starts_with('#')).count() >= 18,
        "{poses}"
    );

    // A Velodyne has no IMU: the key is refused at start, as a configuration to fix.
    let text = format!(
        "name = \"{name}-v\"\n\
         [nodes.lidar]\nkind = \"velodyne\"\nmodel = \"VLP-16\"\nsource = \"sim://street\"\nseconds = 1\n\
         [nodes.mapper]\nkind = \"mapper\"\ninput = \"lidar\"\nimu = true\n"
    );
    std::fs::write(&graph, text).unwrap();
    let out = lidarflow_raw(&["run", graph.to_str().unwrap(), "--quiet"]);
    let log = String::from_utf8_lossy(&out.stderr).into_owned();
    assert_eq!(out.status.code(), Some(2), "{log}");
    assert!(
        log.contains("sets `imu = true`, but no ouster node upstream publishes an IMU"),
        "{log}"
    );
}

#[test]
fn a_simulated_capture_replays_like_export() {
    let _turn = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    let dir = scratch("pcap");
    let sim = dir.join("sim");
    lidarflow(&[
        "sim",
        "--model",
        "OS1-64",
        "--seconds",
        "1",
        "--out",
        sim.to_str().unwrap(),
    ]);
    let (capture, metadata) = (sim.join("capture.pcap"), sim.join("metadata.json"));
    assert!(sim.join("trajectory.tum").is_file());
    let export = dir.join("export");
    lidarflow(&[
        "export",
        capture.to_str().unwrap(),
        "--model",
        "OS1-64",
        "--metadata",
        metadata.to_str().unwrap(),
        "--out",
        export.to_str().unwrap(),
    ]);
    let exported = recorded(&export);
    assert!(exported.len() >= 10, "{} frames exported", exported.len());
    assert_eq!(
        exported.iter().map(|f| f.1.clone()).collect::<Vec<_>>(),
        decode_capture(&capture, &metadata),
        "export = in-process decode"
    );

    let name = format!("o-pcap-{}", std::process::id());
    let graph = graph(
        &dir,
        &name,
        &format!(
            "source = \"pcap://{}\"\nmetadata = \"{}\"\nspeed = \"max\"",
            capture.display(),
            metadata.display()
        ),
    );
    run_graph(&graph);
    let got = recorded(&dir.join("frames"));
    assert_eq!(got.len(), exported.len(), "frames");
    for (g, e) in got.iter().zip(&exported) {
        assert_eq!(g.0, e.0, "sequence");
        assert!(g.1 == e.1, "frame {}: points differ from export", g.0);
    }
}

/// The real captures with their metadata: (pcap, json) pairs.
fn real_captures() -> Option<Vec<(PathBuf, PathBuf)>> {
    let dir = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../../shared/data/ouster");
    let Ok(entries) = std::fs::read_dir(&dir) else {
        eprintln!(
            "SKIPPED: {} is absent (the real Ouster captures live beside the checkout in CI)",
            dir.display()
        );
        return None;
    };
    let mut pairs: Vec<(PathBuf, PathBuf)> = entries
        .map(|e| e.unwrap().path())
        .filter(|p| p.extension().is_some_and(|e| e == "pcap"))
        .map(|p| (p.clone(), p.with_extension("json")))
        .filter(|(_, json)| json.is_file())
        .collect();
    pairs.sort();
    Some(pairs)
}

#[test]
fn real_captures_replay_into_the_frames_the_decoder_makes_of_them() {
    let _turn = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    let Some(pairs) = real_captures() else {
        return;
    };
    assert!(pairs.len() >= 4, "{pairs:?}");
    for (n, (capture, metadata)) in pairs.iter().enumerate() {
        let dir = scratch(&format!("real{n}"));
        let expected = decode_capture(capture, metadata);
        assert!(!expected.is_empty(), "{}", capture.display());
        let name = format!("o-real{n}-{}", std::process::id());
        let graph = graph(
            &dir,
            &name,
            &format!(
                "source = \"pcap://{}\"\nmetadata = \"{}\"\nspeed = \"max\"",
                capture.display(),
                metadata.display()
            ),
        );
        let out = run_graph(&graph);
        let got = recorded(&dir.join("frames"));
        assert_eq!(
            got.len(),
            expected.len(),
            "{}: frames\n{}{}",
            capture.display(),
            String::from_utf8_lossy(&out.stdout),
            String::from_utf8_lossy(&out.stderr)
        );
        let total = |frames: &mut dyn Iterator<Item = usize>| frames.sum::<usize>();
        assert_eq!(
            total(&mut got.iter().map(|f| f.1.len())),
            total(&mut expected.iter().map(Vec::len)),
            "{}: points",
            capture.display()
        );
        assert!(
            got.iter().map(|f| &f.1).eq(expected.iter()),
            "{}: points differ",
            capture.display()
        );
    }
}

#[test]
fn another_sensors_metadata_is_reported_not_decoded() {
    let _turn = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    let Some(pairs) = real_captures() else {
        return;
    };
    let find = |needle: &str| {
        pairs
            .iter()
            .find(|(p, _)| p.to_string_lossy().contains(needle))
    };
    let (Some((capture, _)), Some((_, wrong))) = (find("os2-128_single"), find("os0-32_dual"))
    else {
        // The data folder is there, so its captures must be: a partial copy is a failure,
        // not a skip.
        panic!("the os2-128 / os0-32 captures are not in {pairs:?}");
    };
    let dir = scratch("wrong");
    let name = format!("o-wrong-{}", std::process::id());
    let graph = graph(
        &dir,
        &name,
        &format!(
            "source = \"pcap://{}\"\nmetadata = \"{}\"\nspeed = \"max\"",
            capture.display(),
            wrong.display()
        ),
    );
    let out = lidarflow_raw(&["run", graph.to_str().unwrap(), "--quiet"]);
    let stderr = String::from_utf8_lossy(&out.stderr);
    // Nothing decodes, and the node says why instead of publishing nothing silently.
    assert!(
        !out.status.success(),
        "a source that decoded nothing must not succeed:\n{stderr}"
    );
    assert!(stderr.contains("64 refused (64 wrong length"), "{stderr}");
    assert!(
        stderr.contains("the metadata does not match this sensor's packets"),
        "{stderr}"
    );
    assert!(
        stderr.contains("none of the 64 packets fit the metadata"),
        "{stderr}"
    );
    assert!(!stderr.contains("panicked"), "{stderr}");
}

/// Regression: `export` of a Velodyne capture with Ouster metadata (and of an Ouster
/// capture with `--model VLP-16`) exited 0 with 0 frames; it now fails and says what
/// the packets look like.
#[test]
fn messages_export_with_the_wrong_decoder_fails_saying_what_the_packets_are() {
    let data = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../../shared/data");
    let velodyne = data.join("velodyne/vlp16_1200rpm_50frames.pcap");
    let ouster = data.join("ouster/os1-32_legacy_fw2.1.1_1024x10.pcap");
    if !data.is_dir() {
        eprintln!(
            "SKIPPED: {} is absent (the real captures live beside the checkout in CI)",
            data.display()
        );
        return;
    }
    // The folder is there: a capture missing from it fails rather than skips.
    for capture in [&velodyne, &ouster] {
        assert!(capture.is_file(), "{} is missing", capture.display());
    }
    let export = |args: &[&str]| {
        let out = Command::new(LIDARFLOW)
            .arg("export")
            .args(args)
            .args(["--format", "none"])
            .output()
            .unwrap();
        (
            out.status.success(),
            String::from_utf8_lossy(&out.stderr).into_owned(),
        )
    };
    let metadata = ouster.with_extension("json");
    let (ok, stderr) = export(&[
        velodyne.to_str().unwrap(),
        "--metadata",
        metadata.to_str().unwrap(),
    ]);
    assert!(!ok, "{stderr}");
    assert!(
        stderr.contains("0 of 2269 packets are Ouster lidar packets for this metadata")
            && stderr.contains("expected 6464-byte packets on port 7502")
            && stderr.contains("1206-byte packets on port 2368 (1902)")
            && stderr.contains("a Velodyne capture?"),
        "{stderr}"
    );
    let (ok, stderr) = export(&[ouster.to_str().unwrap(), "--model", "VLP-16"]);
    assert!(!ok, "{stderr}");
    assert!(
        stderr.contains("0 of 64 packets are VLP-16 data packets")
            && stderr.contains("6464-byte packets on port 7502 (64)")
            && stderr.contains("an Ouster capture?"),
        "{stderr}"
    );
    // The right decoder still exits 0.
    let (ok, stderr) = export(&[
        ouster.to_str().unwrap(),
        "--metadata",
        metadata.to_str().unwrap(),
    ]);
    assert!(ok, "{stderr}");
}

#[test]
fn a_live_sensors_imu_port_reaches_the_imu_topic() {
    let _turn = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    let dir = scratch("udp-imu");
    let name = format!("o-uimu-{}", std::process::id());
    let out = lidarflow(&[
        "sim",
        "--model",
        "OS1-64",
        "--seconds",
        "2",
        "--out",
        dir.join("cap").to_str().unwrap(),
    ]);
    assert!(out.status.success());
    // The sensor's ports, as its metadata says: one test port each.
    let lidar_port = common::test_port();
    let imu_port = common::test_port();
    let mut metadata: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("cap/metadata.json")).unwrap())
            .unwrap();
    metadata["config_params"]["udp_port_lidar"] = lidar_port.into();
    metadata["config_params"]["udp_port_imu"] = imu_port.into();
    std::fs::write(dir.join("live.json"), metadata.to_string()).unwrap();
    let graph = graph(
        &dir,
        &name,
        &format!(
            "source = \"udp://127.0.0.1:{lidar_port}\"\nsensor_address = \"127.0.0.1\"\n\
             metadata = \"live.json\""
        ),
    );
    let loaded = lidarflow_kinds::load(&graph).unwrap();
    let lidar = loaded.node("lidar").unwrap().id;
    let spec = lidarflow_node::spec::imu(&lidarflow_node::spec::points(&loaded, lidar));
    let monitor = lidarflow_bus::open_node(&name, "monitor", false).unwrap();
    let imu = lidarflow_bus::ImuSubscriber::create(&monitor, &spec, 256).unwrap();
    let mut run = Command::new(LIDARFLOW)
        .args(["run", graph.to_str().unwrap(), "--quiet"])
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    // Both ports bound.
    let bound = |port: u16| common::udp_receive_queue(port).is_some();
    let deadline = Instant::now() + Duration::from_secs(20);
    while !(bound(lidar_port) && bound(imu_port)) {
        assert!(Instant::now() < deadline, "the node never bound both ports");
        std::thread::sleep(Duration::from_millis(50));
    }

    // The capture's packets at their pace, each to its own port (as a sensor sends),
    // while the samples are read.
    let capture = dir.join("cap/capture.pcap");
    let sender = std::thread::spawn(move || {
        let socket = std::net::UdpSocket::bind("127.0.0.1:0").unwrap();
        let file = std::fs::File::open(capture).unwrap();
        let mut reader = lidarflow_pcap::Reader::new(std::io::BufReader::new(file)).unwrap();
        let (mut imu_sent, mut lidar_sent, mut first_ns) = (0usize, 0usize, None);
        let started = Instant::now();
        while let Some(packet) = reader.next_udp(&lidarflow_pcap::Filter::ANY) {
            let packet = packet.unwrap();
            let t0 = *first_ns.get_or_insert(packet.timestamp_ns);
            let due = Duration::from_nanos(packet.timestamp_ns - t0);
            if let Some(wait) = due.checked_sub(started.elapsed()) {
                std::thread::sleep(wait);
            }
            let port = if packet.dst.port() == 7503 {
                imu_sent += 1;
                imu_port
            } else {
                lidar_sent += 1;
                lidar_port
            };
            socket.send_to(packet.payload, ("127.0.0.1", port)).unwrap();
        }
        (imu_sent, lidar_sent)
    });
    let mut samples = Vec::new();
    let deadline = Instant::now() + Duration::from_secs(20);
    let mut sent_at = None;
    while Instant::now() < deadline {
        let _ = imu.wait(Duration::from_millis(100));
        while let Some(received) = imu.receive().unwrap() {
            samples.push((received.frame.header().sequence, received.frame.points()[0]));
        }
        // A second after the last packet went out, everything that came is in.
        if sender.is_finished() && sent_at.get_or_insert_with(Instant::now).elapsed().as_secs() >= 1
        {
            break;
        }
    }
    let (imu_sent, lidar_sent) = sender.join().unwrap();
    assert!(
        imu_sent >= 150 && lidar_sent > 1000,
        "{imu_sent} {lidar_sent}"
    );
    let _ = run.kill();
    let _ = run.wait();
    // Every IMU packet, in order, 100 Hz on the sensor's clock, 1 g on a level road.
    assert_eq!(samples.len(), imu_sent, "IMU samples of {imu_sent} sent");
    assert!(samples.windows(2).all(|w| w[1].0 == w[0].0 + 1));
    assert!(samples
        .windows(2)
        .all(|w| i128::from(w[1].1.stamp_ns) - i128::from(w[0].1.stamp_ns) == 10_000_000));
    for (_, s) in &samples {
        assert!((s.accel_mps2[2] - 9.80665).abs() < 0.05, "{s:?}");
    }
    std::fs::remove_dir_all(&dir).unwrap();
}
