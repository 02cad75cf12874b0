//! The velodyne node kind end to end: simulated capture -> udp / pcap / sim sources ->
//! recorder, compared with `lidarflow export` of the same packets.
#![allow(clippy::unwrap_used, clippy::expect_used)]

use crate::common;

use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::sync::Mutex;
use std::time::{Duration, Instant};

use crate::common::{lidarflow, wait_for_udp_port};
use serde_json::Value;

static SERIAL: Mutex<()> = Mutex::new(());

const LIDARFLOW: &str = env!("CARGO_BIN_EXE_lidarflow");

fn scratch(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("lidarflow-vtest-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

/// A 3-second simulated street drive, written once per test.
fn simulated_capture(dir: &Path) -> PathBuf {
    let out = dir.join("sim");
    lidarflow(&[
        "sim",
        "--scene",
        "street",
        "--seconds",
        "3",
        "--out",
        out.to_str().unwrap(),
    ]);
    out.join("capture.pcap")
}

/// Frames (sequence, points) that `lidarflow export` finds in a capture.
fn exported_frames(capture: &Path, dir: &Path) -> Vec<(u64, usize)> {
    let out = dir.join("export");
    lidarflow(&[
        "export",
        capture.to_str().unwrap(),
        "--model",
        "VLP-16",
        "--out",
        out.to_str().unwrap(),
    ]);
    pcd_frames(&out)
}

/// (sequence, points) of every PCD file in a folder, by sequence.
fn pcd_frames(dir: &Path) -> Vec<(u64, usize)> {
    let mut frames: Vec<(u64, usize)> = std::fs::read_dir(dir)
        .unwrap()
        .map(|e| {
            let bytes = std::fs::read(e.unwrap().path()).unwrap();
            let cloud = lidarflow_files::pcd::decode(&bytes).unwrap();
            (cloud.sequence.unwrap(), cloud.points.len())
        })
        .collect();
    frames.sort();
    frames
}

fn graph(dir: &Path, name: &str, source_lines: &str) -> PathBuf {
    let text = format!(
        r#"name = "{name}"

[nodes.lidar]
kind = "velodyne"
model = "VLP-16"
{source_lines}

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

fn report(path: &Path) -> Value {
    serde_json::from_str(&std::fs::read_to_string(path).unwrap()).unwrap()
}

fn stage<'a>(report: &'a Value, name: &str) -> &'a Value {
    report["stages"]
        .as_array()
        .unwrap()
        .iter()
        .find(|s| s["name"] == name)
        .unwrap()
}

#[test]
fn a_pcap_replay_at_max_speed_delivers_every_frame_and_exits_by_itself() {
    let _turn = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    let dir = scratch("pcap");
    let capture = simulated_capture(&dir);
    let expected = exported_frames(&capture, &dir);
    assert!(
        expected.len() >= 29,
        "3 s at 10 Hz: {} frames",
        expected.len()
    );
    let name = format!("v-pcap-{}", std::process::id());
    let graph = graph(
        &dir,
        &name,
        &format!("source = \"pcap://{}\"\nspeed = \"max\"", capture.display()),
    );
    let report_path = dir.join("report.json");
    let out = lidarflow(&[
        "run",
        graph.to_str().unwrap(),
        "--quiet",
        "--report",
        report_path.to_str().unwrap(),
    ]);
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(text.contains("all sources finished"), "{text}");
    // Every frame, partial last one included, passed the recorder: same points as export.
    assert_eq!(pcd_frames(&dir.join("frames")), expected);
    let report = report(&report_path);
    assert_eq!(stage(&report, "rec")["dropped"], 0);
    assert_eq!(stage(&report, "lidar")["bad_packets"], 0);
}

#[test]
fn the_live_udp_path_receives_every_frame_of_a_replay() {
    let _turn = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    let dir = scratch("udp");
    let capture = simulated_capture(&dir);
    let expected = exported_frames(&capture, &dir);
    let port = common::test_port();
    let name = format!("v-udp-{}", std::process::id());
    let graph = graph(
        &dir,
        &name,
        &format!("source = \"udp://127.0.0.1:{port}\"\nsensor_address = \"127.0.0.1\""),
    );
    let report_path = dir.join("report.json");
    let mut run = Command::new(LIDARFLOW)
        .args([
            "run",
            graph.to_str().unwrap(),
            "--quiet",
            "--duration",
            "30",
        ])
        .args(["--report", report_path.to_str().unwrap()])
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    wait_for_udp_port(port);
    lidarflow(&[
        "replay",
        capture.to_str().unwrap(),
        "--to",
        &format!("udp://127.0.0.1:{port}"),
        "--port",
        "2368",
    ]);
    // Wait for the recorder to write the frames the replay made, then stop the graph.
    let deadline = Instant::now() + Duration::from_secs(10);
    let want = expected.len() - 1;
    while pcd_count(&dir.join("frames")) < want && Instant::now() < deadline {
        std::thread::sleep(Duration::from_millis(100));
    }
    nix::sys::signal::kill(
        nix::unistd::Pid::from_raw(run.id() as i32),
        nix::sys::signal::Signal::SIGTERM,
    )
    .unwrap();
    let status = run.wait().unwrap();
    assert!(status.success());
    // A live stream never ends, so the last (partial) frame is never closed: every
    // other frame arrives with exactly the points export decodes from the file.
    assert_eq!(pcd_frames(&dir.join("frames")), expected[..want].to_vec());
    let report = report(&report_path);
    assert_eq!(stage(&report, "lidar")["lost_packets"], 0, "{report:#}");
    assert_eq!(stage(&report, "rec")["dropped"], 0);
}

fn pcd_count(dir: &Path) -> usize {
    std::fs::read_dir(dir).map_or(0, |d| d.count())
}

#[test]
fn the_sim_source_feeds_the_real_decoder() {
    let _turn = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    let dir = scratch("simsrc");
    let name = format!("v-sim-{}", std::process::id());
    let graph = graph(
        &dir,
        &name,
        "source = \"sim://street\"\nspeed = \"max\"\nseconds = 2",
    );
    let report_path = dir.join("report.json");
    lidarflow(&[
        "run",
        graph.to_str().unwrap(),
        "--quiet",
        "--report",
        report_path.to_str().unwrap(),
    ]);
    let frames = pcd_frames(&dir.join("frames"));
    assert!(
        (20..=21).contains(&frames.len()),
        "2 s at 10 Hz: {}",
        frames.len()
    );
    // A street scan of a VLP-16: most of its 28 800 firings return.
    for (_, points) in &frames[..frames.len() - 1] {
        assert!(*points > 20_000 && *points <= 28_900, "{points}");
    }
}

#[test]
fn check_explains_a_bad_source() {
    let dir = scratch("badsrc");
    let path = dir.join("bad.toml");
    std::fs::write(
        &path,
        "name = \"x\"\n[nodes.l]\nkind = \"velodyne\"\nmodel = \"VLP-61\"\nsource = \"udpp://0.0.0.0:2368\"\nloop = true\n",
    )
    .unwrap();
    let out = Command::new(LIDARFLOW)
        .arg("check")
        .arg(&path)
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(2));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("bad.toml:4:9") && err.contains("VLP-16"),
        "{err}"
    );
    assert!(
        err.contains("bad.toml:5:10") && err.contains("udp"),
        "{err}"
    );
}

/// Runs `graph` for a moment (sending `datagrams` from 127.0.0.1 to `port` once it
/// listens), stops it, and returns its stderr and report.
fn run_udp_briefly(dir: &Path, graph: &Path, port: u16, datagrams: usize) -> (String, Value) {
    let report_path = dir.join("report.json");
    let run = Command::new(LIDARFLOW)
        .args(["run", graph.to_str().unwrap(), "--duration", "30"])
        .args(["--report", report_path.to_str().unwrap()])
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    wait_for_udp_port(port);
    let sender = std::net::UdpSocket::bind("127.0.0.1:0").unwrap();
    for _ in 0..datagrams {
        sender.send_to(&[0u8; 1206], ("127.0.0.1", port)).unwrap();
    }
    std::thread::sleep(Duration::from_millis(500));
    nix::sys::signal::kill(
        nix::unistd::Pid::from_raw(run.id() as i32),
        nix::sys::signal::Signal::SIGTERM,
    )
    .unwrap();
    let out = run.wait_with_output().unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    (
        String::from_utf8_lossy(&out.stderr).into_owned(),
        report(&report_path),
    )
}

#[test]
fn a_udp_source_without_sensor_address_warns_once_at_start() {
    let _turn = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    let dir = scratch("anysender");
    let port = common::test_port();
    let name = format!("v-any-{}", std::process::id());
    let graph = graph(&dir, &name, &format!("source = \"udp://127.0.0.1:{port}\""));
    let (stderr, _) = run_udp_briefly(&dir, &graph, port, 0);
    let warning = format!(
        "[lidar] no sensor_address set: accepting packets from any sender on 127.0.0.1:{port}; \
         set sensor_address = \"192.168.1.201\" to drop others"
    );
    assert_eq!(stderr.matches(&warning).count(), 1, "{stderr}");
}

#[test]
fn a_udp_source_with_sensor_address_drops_and_counts_other_senders() {
    let _turn = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    let dir = scratch("foreign");
    let port = common::test_port();
    let name = format!("v-foreign-{}", std::process::id());
    // 192.0.2.1 (TEST-NET-1) is never 127.0.0.1, where the datagrams come from.
    let graph = graph(
        &dir,
        &name,
        &format!("source = \"udp://127.0.0.1:{port}\"\nsensor_address = \"192.0.2.1\""),
    );
    let (stderr, report) = run_udp_briefly(&dir, &graph, port, 5);
    assert!(!stderr.contains("no sensor_address set"), "{stderr}");
    assert_eq!(stage(&report, "lidar")["bad_packets"], 5, "{report:#}");
    assert_eq!(pcd_count(&dir.join("frames")), 0);
}
