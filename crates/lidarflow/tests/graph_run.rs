//! Whole graphs as processes: `lidarflow run` on a three-node graph.
//!
//! The tests share /dev/shm and count its files, so they take turns (one lock).
#![allow(clippy::unwrap_used, clippy::expect_used)]

use std::path::{Path, PathBuf};
use std::process::Command;
use std::sync::Mutex;
use std::time::{Duration, Instant};

use lidarflow_bus::{open_node, FrameSubscriber};
use nix::sys::signal::{kill, Signal};
use nix::unistd::Pid;

use crate::common::{
    finish, iceoryx2_files, node_pid, read_report, scratch, stage, start_run, start_run_sigint,
    wait_for_node, LIDARFLOW,
};

static SERIAL: Mutex<()> = Mutex::new(());

/// Source at `rate_hz` -> relay doing `work_ms` against a 1 ms budget -> recorder.
fn three_node_graph(
    dir: &Path,
    name: &str,
    rate_hz: u32,
    frames: Option<u32>,
    work_ms: f64,
) -> PathBuf {
    with_relay_restart(dir, name, rate_hz, frames, work_ms, "always")
}

fn with_relay_restart(
    dir: &Path,
    name: &str,
    rate_hz: u32,
    frames: Option<u32>,
    work_ms: f64,
    restart: &str,
) -> PathBuf {
    let frames = frames.map_or(String::new(), |n| format!("frames = {n}\n"));
    let text = format!(
        r#"name = "{name}"
end_to_end_budget_ms = 50

[nodes.lidar]
kind = "synthetic"
rate_hz = {rate_hz}
rings = 8
columns = 360
{frames}
[nodes.relay]
kind = "passthrough"
input = "lidar"
work_ms = {work_ms}
budget_ms = 1
restart = "{restart}"

[nodes.rec]
kind = "record"
input = "relay"
dir = "frames"
"#
    );
    let path = dir.join("graph.toml");
    std::fs::write(&path, text).unwrap();
    path
}

#[test]
fn a_finite_graph_runs_to_the_end_and_reports_budget_misses() {
    let _turn = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    let dir = scratch("test-finite");
    let name = format!("t-finite-{}", std::process::id());
    let graph = three_node_graph(&dir, &name, 20, Some(30), 3.0);
    let report_path = dir.join("report.json");
    let before = iceoryx2_files(&name);

    // A monitor subscribes to the relay's output as soon as the topic exists.
    let loaded = lidarflow_kinds::load(&graph).unwrap();
    let relay = loaded.node("relay").unwrap().id;
    let monitor = open_node(&name, "monitor", false).unwrap();
    let sub = FrameSubscriber::create(&monitor, &lidarflow_node::spec::points(&loaded, relay), 4)
        .unwrap();

    let run = start_run(&graph, &report_path, &[]);
    let mut seen = Vec::new();
    let deadline = Instant::now() + Duration::from_secs(20);
    while seen.len() < 30 && Instant::now() < deadline {
        sub.wait(Duration::from_millis(100)).unwrap();
        while let Some(rx) = sub.receive().unwrap() {
            let h = *rx.frame.header();
            assert_eq!(rx.dropped, 0, "no frame lost between consecutive frames");
            assert_eq!(h.point_count as usize, rx.frame.points().len());
            assert!(h.point_count > 1000, "a room scan, not an empty frame");
            let stamps = h.stamps();
            assert_eq!(stamps.len(), 2, "source and relay stamped it");
            assert_eq!((stamps[0].node_id, stamps[1].node_id), (0, 1));
            assert!(h.source_complete_ns <= stamps[0].published_ns);
            assert!(stamps[0].published_ns <= stamps[1].received_ns);
            let work = stamps[1].published_ns - stamps[1].received_ns;
            assert!(work >= 3_000_000, "relay spent its 3 ms: {work} ns");
            assert!(h.first_point_ns < h.last_point_ns);
            seen.push(h.sequence);
        }
    }
    assert!(seen.len() >= 20, "monitor saw {} frames", seen.len());
    assert!(
        seen.windows(2).all(|w| w[1] == w[0] + 1),
        "in order: {seen:?}"
    );
    assert_eq!(*seen.last().unwrap(), 29);
    drop(sub);
    drop(monitor);

    let (code, output) = finish(run, Duration::from_secs(20));
    assert_eq!(code, 0, "{output}");
    assert!(output.contains("all sources finished"), "{output}");
    let report = read_report(&report_path);
    for name in ["lidar", "relay", "rec"] {
        assert_eq!(stage(&report, name)["frames_out"], 30, "{name}: {report:#}");
        assert_eq!(stage(&report, name)["dropped"], 0, "{name}");
    }
    let relay = stage(&report, "relay");
    assert_eq!(
        relay["misses"], 30,
        "3 ms of work against a 1 ms budget, every frame"
    );
    assert!(relay["processing"]["p50_ms"].as_f64().unwrap() >= 3.0);
    assert_eq!(stage(&report, "lidar")["misses"], 0, "no budget, no misses");
    assert!(stage(&report, "rec")["end_to_end"]["count"] == 30);
    assert!(
        stage(&report, "lidar")["end_to_end"].is_null(),
        "only leaves report end-to-end"
    );
    assert!(
        output.contains("over the 1.00 ms budget"),
        "misses are logged: {output}"
    );

    let mut files: Vec<_> = std::fs::read_dir(dir.join("frames"))
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .collect();
    files.sort();
    assert_eq!(files.len(), 30);
    let first = std::fs::read(dir.join("frames").join(&files[0])).unwrap();
    let cloud = lidarflow_files::pcd::decode(&first).unwrap();
    assert_eq!(cloud.sequence, Some(0));
    assert!(cloud.points.len() > 1000);
    assert_eq!(
        iceoryx2_files(&name),
        before,
        "no shared memory left behind"
    );
}

#[test]
fn a_killed_node_restarts_and_sigterm_stops_everything_cleanly() {
    let _turn = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    let dir = scratch("test-kill");
    let name = format!("t-kill-{}", std::process::id());
    let graph = three_node_graph(&dir, &name, 20, None, 0.0);
    let report_path = dir.join("report.json");
    let before = iceoryx2_files(&name);
    let run = start_run(&graph, &report_path, &["--duration", "60"]);
    let launcher = Pid::from_raw(run.id() as i32);

    // Wait for the relay, let frames flow, then kill -9 it.
    let victim = wait_for_node(&graph, "relay");
    std::thread::sleep(Duration::from_millis(1500));
    kill(Pid::from_raw(victim), Signal::SIGKILL).unwrap();
    let killed_at = Instant::now();

    // A new relay process appears within a second, and frames flow through it again.
    let restarted = loop {
        if let Some(pid) = node_pid(&graph, "relay").filter(|&p| p != victim) {
            break pid;
        }
        assert!(
            killed_at.elapsed() < Duration::from_secs(2),
            "relay not restarted"
        );
        std::thread::sleep(Duration::from_millis(20));
    };
    let loaded = lidarflow_kinds::load(&graph).unwrap();
    let relay = loaded.node("relay").unwrap().id;
    let monitor = open_node(&name, "monitor", false).unwrap();
    let sub = FrameSubscriber::create(&monitor, &lidarflow_node::spec::points(&loaded, relay), 4)
        .unwrap();
    let mut after_restart = 0;
    while after_restart < 5 && killed_at.elapsed() < Duration::from_secs(5) {
        sub.wait(Duration::from_millis(100)).unwrap();
        while sub.receive().unwrap().is_some() {
            after_restart += 1;
        }
    }
    assert!(
        after_restart >= 5,
        "frames flow through the restarted relay ({restarted})"
    );
    drop(sub);
    drop(monitor);

    // SIGTERM to the launcher: everything stops within 2 s, nothing left in /dev/shm.
    let stop = Instant::now();
    kill(launcher, Signal::SIGTERM).unwrap();
    let (code, output) = finish(run, Duration::from_secs(5));
    let took = stop.elapsed();
    assert_eq!(code, 0, "{output}");
    assert!(took < Duration::from_secs(2), "stopped in {took:?}");
    assert!(output.contains("was killed by signal 9"), "{output}");
    assert!(node_pid(&graph, "relay").is_none() && node_pid(&graph, "lidar").is_none());
    let report = read_report(&report_path);
    assert_eq!(stage(&report, "relay")["restarts"], 1);
    assert_eq!(
        stage(&report, "lidar")["restarts"],
        0,
        "the others never stopped"
    );
    assert_eq!(stage(&report, "rec")["restarts"], 0);
    let produced = stage(&report, "lidar")["frames_out"].as_u64().unwrap();
    let recorded = stage(&report, "rec")["frames_out"].as_u64().unwrap();
    assert!(
        produced >= 30,
        "1.5 s before the kill and frames after it at 20 Hz: {produced}"
    );
    assert!(
        recorded + 25 >= produced,
        "only the gap's frames are missing: {recorded} of {produced}"
    );
    assert_eq!(
        iceoryx2_files(&name),
        before,
        "no shared memory left behind"
    );
}

/// Runs the three-node graph with `prefix` (and `--prefix-nodes only`, if given, and
/// `more` arguments) to its end; returns the report and what the prefix scripts logged.
fn run_prefixed(
    tag: &str,
    script: &str,
    only: Option<&str>,
    more: &[&str],
) -> (serde_json::Value, String) {
    let dir = scratch(tag);
    let name = format!("t-{tag}-{}", std::process::id());
    let graph = three_node_graph(&dir, &name, 50, Some(20), 0.0);
    let log = dir.join("prefix.log");
    let wrapper = dir.join("wrapper.sh");
    std::fs::write(&wrapper, script.replace("LOG", &log.display().to_string())).unwrap();
    let prefix = format!("sh {}", wrapper.display());
    let mut extra = vec!["--prefix", prefix.as_str()];
    if let Some(only) = only {
        extra.extend(["--prefix-nodes", only]);
    }
    extra.extend(more);
    let report_path = dir.join("report.json");
    let (code, output) = finish(
        start_run(&graph, &report_path, &extra),
        Duration::from_secs(30),
    );
    assert_eq!(code, 0, "{output}");
    assert!(output.contains("all sources finished"), "{output}");
    let report = read_report(&report_path);
    for node in ["lidar", "relay", "rec"] {
        assert_eq!(stage(&report, node)["frames_out"], 20, "{node}: {report:#}");
        assert_eq!(stage(&report, node)["restarts"], 0, "{node}: {report:#}");
    }
    (report, std::fs::read_to_string(&log).unwrap_or_default())
}

#[test]
fn nodes_start_under_a_prefix_that_execs_or_forks() {
    let _turn = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    // As qemu-aarch64 or valgrind: the prefix becomes the node (same pid), here only
    // for the relay.
    let exec = "#!/bin/sh\necho \"exec $*\" >> LOG\nexec \"$@\"\n";
    let (_, log) = run_prefixed("prefix-exec", exec, Some("relay"), &[]);
    let lines: Vec<&str> = log.lines().collect();
    assert_eq!(lines.len(), 1, "only the relay starts under it: {log}");
    assert!(
        lines[0].starts_with("exec ")
            && lines[0].contains(" node ")
            && lines[0].ends_with("--name relay"),
        "the prefix's words, then the node's command: {log}"
    );
    // As `perf record` or `strace -f`: the prefix forks and stays the node's parent,
    // which the node accepts (the launcher is alive), for every node.
    let fork = "#!/bin/sh\necho \"fork $*\" >> LOG\n\"$@\"\n";
    let (_, log) = run_prefixed("prefix-fork", fork, None, &[]);
    let mut names: Vec<&str> = log
        .lines()
        .filter_map(|l| l.strip_prefix("fork ")?.rsplit(' ').next())
        .collect();
    names.sort_unstable();
    assert_eq!(names, ["lidar", "rec", "relay"], "{log}");
}

/// The limit in the PM QoS file now, microseconds.
fn cpu_latency_us() -> i32 {
    let bytes = std::fs::read("/dev/cpu_dma_latency").unwrap_or_default();
    i32::from_ne_bytes(
        bytes
            .get(..4)
            .and_then(|b| b.try_into().ok())
            .unwrap_or([0xFF; 4]),
    )
}

#[test]
fn nodes_run_under_the_cpu_latency_limit_the_launcher_holds() {
    let _turn = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    let qos = "/dev/cpu_dma_latency";
    if std::fs::OpenOptions::new().write(true).open(qos).is_err() {
        // Not root, or no such device: the run is refused, saying what it needs.
        let dir = scratch("test-cpu-latency-refused");
        let name = format!("t-cpu-latency-refused-{}", std::process::id());
        let graph = three_node_graph(&dir, &name, 50, Some(5), 0.0);
        let run = start_run(&graph, &dir.join("report.json"), &["--cpu-latency-us", "5"]);
        let (code, output) = finish(run, Duration::from_secs(10));
        assert_eq!(code, 2, "{output}");
        // (Cannot read: no such device, in a container; cannot write: not root.)
        assert!(
            output.contains("--cpu-latency-us") && output.contains("/dev/cpu_dma_latency"),
            "{output}"
        );
        return;
    }
    let before = cpu_latency_us();
    // Below what is held now, so that holding it shows; not a single digit, which
    // would read the same as hex text.
    let us = before.saturating_sub(1).clamp(0, 100);
    // Each node, as it starts, reads the limit the kernel applies.
    let read = "#!/bin/sh\nod -An -td4 /dev/cpu_dma_latency >> LOG\nexec \"$@\"\n";
    let limit = us.to_string();
    let (_, log) = run_prefixed("cpu-latency", read, None, &["--cpu-latency-us", &limit]);
    let seen: Vec<i32> = log
        .split_whitespace()
        .filter_map(|v| v.parse().ok())
        .collect();
    assert_eq!(seen, [us; 3], "{log}");
    assert_eq!(cpu_latency_us(), before, "lifted when the run ended");
}

#[test]
fn a_prefix_naming_no_node_or_no_program_is_refused_readably() {
    let _turn = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    let dir = scratch("test-prefix-bad");
    let name = format!("t-prefix-bad-{}", std::process::id());
    let graph = three_node_graph(&dir, &name, 50, Some(5), 0.0);
    let report_path = dir.join("report.json");
    let run = start_run(
        &graph,
        &report_path,
        &["--prefix", "env", "--prefix-nodes", "relya"],
    );
    let (code, output) = finish(run, Duration::from_secs(10));
    assert_eq!(code, 2, "a configuration error: {output}");
    assert!(
        output.contains("--prefix-nodes: graph")
            && output.contains("has no node `relya`; its nodes are: lidar, relay, rec"),
        "{output}"
    );
    let run = start_run(
        &graph,
        &report_path,
        &[
            "--prefix",
            "no-such-prefix-program",
            "--prefix-nodes",
            "rec",
            "--duration",
            "3",
        ],
    );
    let (code, output) = finish(run, Duration::from_secs(15));
    assert_ne!(code, 0, "{output}");
    assert!(
        output.contains("cannot start node `rec` under --prefix `no-such-prefix-program`"),
        "{output}"
    );
}

#[test]
fn check_refuses_a_bad_graph_with_its_line_and_column() {
    let dir = scratch("test-check");
    let path = dir.join("bad.toml");
    std::fs::write(
        &path,
        "name = \"x\"\n[nodes.a]\nkind = \"synthetic\"\nrate_hx = 10\n",
    )
    .unwrap();
    let out = Command::new(LIDARFLOW)
        .arg("check")
        .arg(&path)
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(2));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("bad.toml:4:1"), "{err}");
    assert!(err.contains("rate_hz"), "suggests the right key: {err}");

    let out = Command::new(LIDARFLOW)
        .arg("check")
        .arg(concat!(
            env!("CARGO_MANIFEST_DIR"),
            "/../../graphs/demo.toml"
        ))
        .output()
        .unwrap();
    assert!(out.status.success());
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(
        text.contains("recorder") && text.contains("60764"),
        "{text}"
    );
}

#[test]
fn the_launcher_cleans_up_after_a_dead_node_it_does_not_restart() {
    let _turn = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    let dir = scratch("test-never");
    let name = format!("t-never-{}", std::process::id());
    let graph = with_relay_restart(&dir, &name, 20, None, 0.0, "never");
    let report_path = dir.join("report.json");
    let before = iceoryx2_files(&name);
    let run = start_run(&graph, &report_path, &["--duration", "3"]);
    let victim = wait_for_node(&graph, "relay");
    std::thread::sleep(Duration::from_millis(500));
    kill(Pid::from_raw(victim), Signal::SIGKILL).unwrap();
    let (code, output) = finish(run, Duration::from_secs(10));
    assert_eq!(code, 1, "a node failed for good: {output}");
    assert!(output.contains("not restarted: relay"), "{output}");
    let report = read_report(&report_path);
    assert_eq!(stage(&report, "relay")["restarts"], 0);
    assert!(
        stage(&report, "lidar")["frames_out"].as_u64().unwrap() >= 40,
        "the source kept going"
    );
    assert_eq!(
        iceoryx2_files(&name),
        before,
        "the dead relay's shared memory is gone too"
    );
}

#[test]
fn children_die_with_a_killed_launcher_and_the_next_run_cleans_up() {
    let _turn = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    let dir = scratch("test-orphans");
    let name = format!("t-orphans-{}", std::process::id());
    let graph = three_node_graph(&dir, &name, 20, None, 0.0);
    let report_path = dir.join("report.json");
    let before = iceoryx2_files(&name);
    let run = start_run(&graph, &report_path, &["--duration", "60"]);
    for node in ["lidar", "relay", "rec"] {
        wait_for_node(&graph, node);
    }
    std::thread::sleep(Duration::from_millis(300));
    kill(Pid::from_raw(run.id() as i32), Signal::SIGKILL).unwrap();
    let _ = finish(run, Duration::from_secs(5));
    let killed = Instant::now();
    while ["lidar", "relay", "rec"]
        .iter()
        .any(|n| node_pid(&graph, n).is_some())
    {
        assert!(
            killed.elapsed() < Duration::from_secs(2),
            "a node outlived its launcher"
        );
        std::thread::sleep(Duration::from_millis(20));
    }

    // The next run of the same graph starts, runs and leaves nothing behind.
    let rerun = three_node_graph(&dir, &name, 20, Some(10), 0.0);
    let (code, output) = finish(
        start_run(&rerun, &report_path, &[]),
        Duration::from_secs(20),
    );
    assert_eq!(code, 0, "{output}");
    assert_eq!(stage(&read_report(&report_path), "rec")["frames_out"], 10);
    assert_eq!(
        iceoryx2_files(&name),
        before,
        "stale resources of the killed run are gone"
    );
}

#[test]
fn a_slow_stage_drops_and_counts_frames_without_slowing_the_source() {
    let _turn = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    let dir = scratch("test-slow");
    let name = format!("t-slow-{}", std::process::id());
    // 40 frames at 40 Hz (25 ms apart) into a relay that needs 60 ms per frame.
    let graph = three_node_graph(&dir, &name, 40, Some(40), 60.0);
    let report_path = dir.join("report.json");
    let (code, output) = finish(
        start_run(&graph, &report_path, &[]),
        Duration::from_secs(30),
    );
    assert_eq!(code, 0, "{output}");
    let report = read_report(&report_path);
    let lidar = stage(&report, "lidar");
    assert_eq!(lidar["frames_out"], 40, "the source published every frame");
    assert!(
        lidar["processing"]["max_ms"].as_f64().unwrap() < 25.0,
        "the source never waited for the slow relay: {lidar:#}"
    );
    let relay = stage(&report, "relay");
    let got = relay["frames_in"].as_u64().unwrap();
    let dropped = relay["dropped"].as_u64().unwrap();
    assert!(got < 40 && dropped > 0, "{relay:#}");
    // Every frame is accounted for: handled, counted as dropped, or never seen
    // because it came before the relay's first frame or after its last.
    assert!(got + dropped <= 40, "{relay:#}");
    assert!(got + dropped >= 30, "{relay:#}");
    assert_eq!(
        stage(&report, "rec")["dropped"],
        0,
        "the recorder keeps up with the relay"
    );
}

/// Regression (lost signals): iceoryx2 0.10 keeps the last signal in one global that
/// its own calls reset, and the launcher discarded the result of a wait that consumed
/// it; about 1 in 20 SIGINTs sent early in a run was lost. Every one must stop it,
/// however early, and leave nothing behind.
#[test]
fn every_early_sigint_stops_the_launcher() {
    let _turn = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    let dir = scratch("test-sigint");
    let name = format!("t-sigint-{}", std::process::id());
    let graph = three_node_graph(&dir, &name, 20, None, 0.0);
    let report_path = dir.join("report.json");
    for round in 0..20u64 {
        let run = start_run(&graph, &report_path, &["--duration", "60"]);
        // 0 to 285 ms in: before, during and after the nodes' start.
        std::thread::sleep(Duration::from_millis(round * 15));
        kill(Pid::from_raw(run.id() as i32), Signal::SIGINT).unwrap();
        // A lost SIGINT runs to `--duration 60`; a stop takes the children's 2 s grace
        // at most, plus the cleanup. 20 s tells the two apart even on a 2-core machine
        // with two more builds running (5 s once did not, at a load average of 8).
        eprintln!("round {round}");
        let (code, output) = finish(run, Duration::from_secs(20));
        assert!(
            code == 0 || code == 130 || code == -1,
            "round {round}: exit {code}: {output}"
        );
        assert_eq!(
            iceoryx2_files(&name),
            Vec::<String>::new(),
            "round {round}: left behind"
        );
    }
}

/// A launcher started with SIGINT ignored (a script's background job) still stops on
/// a SIGINT once it runs: the signal is blocked and read from a descriptor, and the
/// kernel queues a blocked signal whatever its disposition.
#[test]
fn a_launcher_started_with_sigint_ignored_still_stops_on_sigint() {
    let _turn = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    let dir = scratch("test-sigign");
    let name = format!("t-sigign-{}", std::process::id());
    let graph = three_node_graph(&dir, &name, 20, None, 0.0);
    let report_path = dir.join("report.json");
    let run = start_run_sigint(&graph, &report_path, &["--duration", "60"], true);
    wait_for_node(&graph, "rec");
    kill(Pid::from_raw(run.id() as i32), Signal::SIGINT).unwrap();
    let (code, output) = finish(run, Duration::from_secs(20));
    assert!(code == 0 || code == 130, "exit {code}: {output}");
    assert!(output.contains("stopped (signal)"), "{output}");
    assert_eq!(iceoryx2_files(&name), Vec::<String>::new(), "left behind");
}

/// Regression (two graphs with one name): the second launcher was not refused, and
/// both tables showed the first graph's frames. It is refused, naming the first.
#[test]
fn a_second_launcher_of_the_same_graph_name_is_refused() {
    let _turn = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    let dir = scratch("test-twice");
    let name = format!("t-twice-{}", std::process::id());
    let graph = three_node_graph(&dir, &name, 20, None, 0.0);
    let first = start_run(&graph, &dir.join("first.json"), &["--duration", "30"]);
    wait_for_node(&graph, "rec");
    let second = Command::new(LIDARFLOW)
        .args(["run", "--quiet", "--duration", "5"])
        .arg(&graph)
        .output()
        .unwrap();
    let text = String::from_utf8_lossy(&second.stderr);
    assert_eq!(second.status.code(), Some(2), "{text}");
    assert!(
        text.contains(&format!("a graph named `{name}` is already running"))
            && text.contains(&format!("launcher pid {}", first.id())),
        "{text}"
    );
    std::thread::sleep(Duration::from_millis(1500));
    kill(Pid::from_raw(first.id() as i32), Signal::SIGTERM).unwrap();
    let (code, output) = finish(first, Duration::from_secs(5));
    assert_eq!(code, 0, "the first run is unharmed: {output}");
    assert!(stage(&read_report(&dir.join("first.json")), "rec")["frames_out"].as_u64() > Some(0));
}

/// Regression (a bricked graph): a stop during a node's start could leave a service
/// file iceoryx2 had not finished writing (mode 0600), after which every run of that
/// graph got `HangsInCreation` and ran with 0 frames until it was deleted by hand. The
/// next launcher removes its graph's leftovers before any node starts.
#[test]
fn a_half_created_service_file_left_by_a_killed_run_is_removed() {
    use std::os::unix::fs::PermissionsExt;
    let _turn = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    let dir = scratch("test-half");
    let name = format!("t-half-{}", std::process::id());
    let graph = three_node_graph(&dir, &name, 20, None, 0.0);
    let report_path = dir.join("report.json");
    let run = start_run(&graph, &report_path, &["--duration", "30"]);
    wait_for_node(&graph, "rec");
    std::thread::sleep(Duration::from_millis(500));
    let services: Vec<String> = iceoryx2_files(&name)
        .into_iter()
        .filter(|f| f.ends_with(".service"))
        .collect();
    assert!(!services.is_empty(), "the run has service files");
    kill(Pid::from_raw(run.id() as i32), Signal::SIGTERM).unwrap();
    let _ = finish(run, Duration::from_secs(5));
    // What a process killed between iceoryx2's create and its final chmod leaves.
    for service in &services {
        // (A clean stop removed the graph's folder; a killed run's leftovers are there.)
        std::fs::create_dir_all(Path::new(service).parent().unwrap()).unwrap();
        std::fs::write(service, b"half").unwrap();
        std::fs::set_permissions(service, std::fs::Permissions::from_mode(0o600)).unwrap();
    }
    let rerun = three_node_graph(&dir, &name, 20, Some(10), 0.0);
    let (code, output) = finish(
        start_run(&rerun, &report_path, &[]),
        Duration::from_secs(20),
    );
    assert_eq!(code, 0, "{output}");
    assert_eq!(stage(&read_report(&report_path), "rec")["frames_out"], 10);
    assert_eq!(iceoryx2_files(&name), Vec::<String>::new());
}

/// Regression (a shared-memory leak): a node whose topic creation failed half way (a
/// LAS header claiming 2^40 points: `UnableToCreateDataSegment`) left a huge sparse
/// data segment in /dev/shm on every restart, which no later run removed. When a node
/// dies the launcher now removes the graph's data segments that no process maps.
#[test]
fn a_data_segment_no_process_maps_is_removed_when_a_node_dies() {
    let _turn = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    let dir = scratch("test-leak");
    let name = format!("t-leak-{}", std::process::id());
    let graph = three_node_graph(&dir, &name, 20, None, 0.0);
    let report_path = dir.join("report.json");
    let run = start_run(&graph, &report_path, &["--duration", "30"]);
    let victim = wait_for_node(&graph, "relay");
    std::thread::sleep(Duration::from_millis(500));
    // What the failed creation leaves: a sparse 64 GiB file under the graph's prefix.
    let leak = PathBuf::from(format!(
        "/dev/shm/{}0123456789abcdef_42.data",
        lidarflow_bus::Domain::prefix_of(&name)
    ));
    let file = std::fs::File::create(&leak).unwrap();
    file.set_len(64 << 30).unwrap();
    // Left by an earlier restart: a segment just being created is not touched.
    file.set_modified(std::time::SystemTime::now() - Duration::from_secs(10))
        .unwrap();
    drop(file);
    let in_use = iceoryx2_files(&name)
        .into_iter()
        .filter(|f| f.ends_with(".data") && *f != leak.display().to_string())
        .count();
    assert!(in_use >= 2, "the graph's own segments exist");
    kill(Pid::from_raw(victim), Signal::SIGKILL).unwrap();
    let killed = Instant::now();
    while leak.exists() {
        assert!(
            killed.elapsed() < Duration::from_secs(5),
            "the unmapped segment is still there"
        );
        std::thread::sleep(Duration::from_millis(20));
    }
    // The graph's segments in use are untouched: frames flow through the restarted relay.
    std::thread::sleep(Duration::from_millis(1500));
    kill(Pid::from_raw(run.id() as i32), Signal::SIGTERM).unwrap();
    let (code, output) = finish(run, Duration::from_secs(5));
    assert_eq!(code, 0, "{output}");
    assert!(
        output.contains("removed 1 shared-memory segment(s) no process of"),
        "{output}"
    );
    let report = read_report(&report_path);
    assert_eq!(stage(&report, "relay")["restarts"], 1);
    let frames = |node: &str| stage(&report, node)["frames_out"].as_u64().unwrap();
    // The recorder got what the relay sent, but for the frames in flight at the stop.
    assert!(frames("rec") + 3 >= frames("relay"), "{report:#}");
    assert!(
        frames("rec") >= 30,
        "frames flowed before and after the kill: {report:#}"
    );
    assert_eq!(iceoryx2_files(&name), Vec::<String>::new());
}

/// Regression: a node feeding 20 or more consumers passed `check`, then every consumer
/// past iceoryx2's default of 20 nodes per service failed (`ExceedsMaxNumberOfNodes`),
/// and with 19 a monitor (`lidarflow echo`) could not join. The bus now sizes each
/// service's node limit from the graph.
#[test]
fn exceeds_max_number_of_nodes_no_more_24_consumers_and_a_monitor_all_get_every_frame() {
    let _turn = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    let dir = scratch("test-fanout");
    let name = format!("t-fanout-{}", std::process::id());
    let cloud: Vec<lidarflow_cloud::Point> = (0..50)
        .map(|i| lidarflow_cloud::Point::at(i as f32, 1.0, 0.5))
        .collect();
    lidarflow_files::write_file(&dir.join("scan.pcd"), None, &cloud).unwrap();
    const CONSUMERS: usize = 24;
    let mut text = format!(
        "name = \"{name}\"\n[nodes.src]\nkind = \"file\"\npath = \"scan.pcd\"\nspeed = \"max\"\n\
         loop = true\nframes = 20\n"
    );
    for i in 0..CONSUMERS {
        text += &format!("[nodes.c{i}]\nkind = \"passthrough\"\ninput = \"src\"\n");
    }
    let graph = dir.join("graph.toml");
    std::fs::write(&graph, text).unwrap();
    let loaded = lidarflow_kinds::load(&graph).unwrap();
    let src = loaded.node("src").unwrap().id;
    let monitor = open_node(&name, "monitor", false).unwrap();
    let sub =
        FrameSubscriber::create(&monitor, &lidarflow_node::spec::points(&loaded, src), 4).unwrap();

    let report_path = dir.join("report.json");
    let mut run = start_run(&graph, &report_path, &[]);
    // The monitor reads while the graph runs (a 27th process on the topic).
    let mut monitored = 0;
    let deadline = Instant::now() + Duration::from_secs(60);
    while run.try_wait().unwrap().is_none() && Instant::now() < deadline {
        let _ = sub.wait(Duration::from_millis(20));
        while let Ok(Some(_)) = sub.receive() {
            monitored += 1;
        }
    }
    drop(sub);
    drop(monitor);
    let (code, output) = finish(run, Duration::from_secs(10));
    assert_eq!(code, 0, "{output}");
    assert!(!output.contains("ExceedsMaxNumberOfNodes"), "{output}");
    let report = read_report(&report_path);
    for i in 0..CONSUMERS {
        assert_eq!(
            stage(&report, &format!("c{i}"))["frames_out"],
            20,
            "c{i}: {output}"
        );
    }
    assert!(monitored > 0, "the monitor joined and received frames");
}
