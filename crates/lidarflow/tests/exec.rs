//! `exec` nodes: a program of the user's own (the SDK example `rust-stage`) supervised
//! like a built-in node: a crash restarts it, a hang gets it killed and restarted, the
//! launcher's death takes it along, and a mistyped key stops the graph with exit 2.
//!
//! The tests share the example binary and count iceoryx2 files, so they take turns.
#![allow(clippy::unwrap_used, clippy::expect_used)]

use std::path::{Path, PathBuf};
use std::sync::Mutex;
use std::time::{Duration, Instant};

use lidarflow_bus::{open_node, FrameSubscriber};
use nix::sys::signal::{kill, Signal};
use nix::unistd::Pid;

use crate::common;
use crate::common::{
    finish, iceoryx2_files, read_report, scratch, stage, start_run, wait_for_node,
};

static SERIAL: Mutex<()> = Mutex::new(());

/// The example stage, built beside `lidarflow` by `cargo test --workspace` (or
/// `cargo build --release`).
fn rust_stage() -> PathBuf {
    example("rust-stage")
}

/// Program `name` of the example package (`rust-stage`, `ramp`, `band-check`).
fn example(name: &str) -> PathBuf {
    let path = Path::new(common::LIDARFLOW).with_file_name(name);
    assert!(
        path.exists(),
        "{} is not built: run `cargo build --release -p rust-stage` (the README's test \
         command, `./test.sh`, builds the whole workspace)",
        path.display()
    );
    path
}

/// The height band every test's `band` node keeps, metres.
const BAND_M: (f32, f32) = (-0.5, 0.5);

/// `lidar` (synthetic, 20 Hz) -> `band` (exec: the example) with `band_keys`.
fn write_graph(dir: &Path, name: &str, band_keys: &str) -> PathBuf {
    let text = format!(
        "name = \"{name}\"\n\n[nodes.lidar]\nkind = \"synthetic\"\nrate_hz = 20\nrings = 16\n\
         columns = 360\n\n[nodes.band]\nkind = \"exec\"\ncommand = [\"{}\"]\ninput = \"lidar\"\n\
         publishes = \"points\"\nhang_timeout_ms = 2000\n{band_keys}\n",
        rust_stage().display()
    );
    let path = dir.join("graph.toml");
    std::fs::write(&path, text).unwrap();
    path
}

/// The pid of graph `graph`'s exec node `name`: the process whose environment holds its
/// node spec (its command line is the user's program, not `lidarflow node`).
fn exec_pid(graph: &str, name: &str) -> Option<i32> {
    let needle_graph = format!("\"graph\":\"{graph}\"");
    let needle_node = format!("\"node\":\"{name}\"");
    for entry in std::fs::read_dir("/proc").ok()?.filter_map(|e| e.ok()) {
        let Ok(pid) = entry.file_name().to_string_lossy().parse::<i32>() else {
            continue;
        };
        let Ok(environ) = std::fs::read(entry.path().join("environ")) else {
            continue;
        };
        let Ok(stat) = std::fs::read_to_string(entry.path().join("stat")) else {
            continue;
        };
        if stat.rsplit(") ").next().is_some_and(|s| s.starts_with('Z')) {
            continue; // a zombie not reaped yet
        }
        let is_it = environ.split(|&b| b == 0).any(|var| {
            let var = String::from_utf8_lossy(var);
            var.starts_with(lidarflow_node::SPEC_ENV)
                && var.contains(&needle_graph)
                && var.contains(&needle_node)
        });
        if is_it {
            return Some(pid);
        }
    }
    None
}

fn wait_for_exec(graph: &str, name: &str, other_than: Option<i32>, limit: Duration) -> i32 {
    let start = Instant::now();
    loop {
        if let Some(pid) = exec_pid(graph, name).filter(|p| Some(*p) != other_than) {
            return pid;
        }
        assert!(
            start.elapsed() < limit,
            "exec node `{name}` not (re)started within {limit:?}"
        );
        std::thread::sleep(Duration::from_millis(20));
    }
}

/// A subscriber on `band`'s output.
struct Monitor {
    sub: FrameSubscriber,
    _node: lidarflow_bus::Node,
}

impl Monitor {
    fn new(graph: &Path, name: &str) -> Self {
        let loaded = lidarflow_kinds::load(graph).unwrap();
        let id = loaded.node("band").unwrap().id;
        let node = open_node(name, "monitor-band", false).unwrap();
        let spec = lidarflow_node::spec::points(&loaded, id);
        let sub = FrameSubscriber::create(&node, &spec, 4).unwrap();
        Self { sub, _node: node }
    }

    /// Waits up to `limit` for `n` frames; checks each holds only points in the band.
    fn frames(&mut self, n: usize, limit: Duration) -> usize {
        let start = Instant::now();
        let mut got = 0;
        while got < n && start.elapsed() < limit {
            let _ = self.sub.wait(Duration::from_millis(20));
            while let Ok(Some(received)) = self.sub.receive() {
                let points = received.frame.points();
                assert!(!points.is_empty(), "the band keeps some of the room");
                assert!(
                    points.iter().all(|p| (BAND_M.0..=BAND_M.1).contains(&p.z)),
                    "a point outside the band passed"
                );
                got += 1;
            }
        }
        got
    }
}

#[test]
fn an_exec_stage_filters_and_is_restarted_after_a_crash_and_after_a_hang() {
    let _turn = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    let dir = scratch("exec-faults");
    let name = format!("t-exec-{}", std::process::id());
    let graph = write_graph(
        &dir,
        &name,
        &format!("min_z_m = {}\nmax_z_m = {}", BAND_M.0, BAND_M.1),
    );
    let report_path = dir.join("report.json");
    let before = iceoryx2_files(&name);
    let mut band = Monitor::new(&graph, &name);
    let run = start_run(&graph, &report_path, &["--duration", "60"]);
    let first = wait_for_exec(&name, "band", None, Duration::from_secs(10));
    assert_eq!(band.frames(5, Duration::from_secs(10)), 5, "frames flow");

    // A crash (SIGABRT, as an abort or a failed assertion in C code): restarted, and
    // frames flow again. (Rust handles a SIGSEGV sent by `kill` as a false alarm.)
    kill(Pid::from_raw(first), Signal::SIGABRT).unwrap();
    let second = wait_for_exec(&name, "band", Some(first), Duration::from_secs(5));
    band.frames(100, Duration::from_millis(200)); // what was queued before the crash
                                                  // 40 frames (2 s at 20 Hz): its first stats with finished frames reach the launcher
                                                  // (stats go once a second), so the hang below is judged by `hang_timeout_ms` and
                                                  // not by the 30 s grace before a node's first frame.
    assert_eq!(
        band.frames(40, Duration::from_secs(20)),
        40,
        "after the crash"
    );

    // A hang (SIGSTOP): no stats for hang_timeout_ms, killed and restarted.
    kill(Pid::from_raw(second), Signal::SIGSTOP).unwrap();
    let third = wait_for_exec(&name, "band", Some(second), Duration::from_secs(10));
    assert!(
        !Path::new(&format!("/proc/{second}")).exists(),
        "the hung program was killed and reaped"
    );
    band.frames(100, Duration::from_millis(200));
    assert_eq!(band.frames(5, Duration::from_secs(10)), 5, "after the hang");
    drop(band);

    kill(Pid::from_raw(run.id() as i32), Signal::SIGTERM).unwrap();
    let (code, output) = finish(run, Duration::from_secs(10));
    assert_eq!(code, 0, "{output}");
    assert!(
        output.contains("node `band` was killed by signal 6 (SIGABRT)"),
        "{output}"
    );
    assert!(
        output.contains("node `band` is hung (no stats for "),
        "{output}"
    );
    let report = read_report(&report_path);
    let band = stage(&report, "band");
    assert_eq!(band["kind"], "exec", "{band:#}");
    assert_eq!(band["restarts"], 2, "{band:#}");
    assert_eq!(band["hangs"], 1, "{band:#}");
    assert!(band["frames_out"].as_u64().unwrap() >= 15, "{band:#}");
    // Its latencies come from the SDK's stats like any node's.
    assert!(
        band["processing"]["p50_ms"].as_f64().unwrap() > 0.0,
        "{band:#}"
    );
    assert!(
        exec_pid(&name, "band").is_none(),
        "pid {third} outlived the graph"
    );
    assert_eq!(iceoryx2_files(&name), before, "shared memory left behind");
}

#[test]
fn an_exec_stage_dies_with_a_killed_launcher_and_the_next_run_cleans_up() {
    let _turn = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    let dir = scratch("exec-orphan");
    let name = format!("t-exec-orphan-{}", std::process::id());
    let graph = write_graph(&dir, &name, "min_z_m = -0.5\nmax_z_m = 0.5");
    let report_path = dir.join("report.json");
    let before = iceoryx2_files(&name);
    let run = start_run(&graph, &report_path, &["--duration", "60"]);
    let pid = wait_for_exec(&name, "band", None, Duration::from_secs(10));
    wait_for_node(&graph, "lidar");
    std::thread::sleep(Duration::from_millis(500));
    kill(Pid::from_raw(run.id() as i32), Signal::SIGKILL).unwrap();
    let _ = finish(run, Duration::from_secs(5));
    let killed = Instant::now();
    while Path::new(&format!("/proc/{pid}")).exists() && exec_pid(&name, "band").is_some() {
        assert!(
            killed.elapsed() < Duration::from_secs(3),
            "the exec node outlived its launcher"
        );
        std::thread::sleep(Duration::from_millis(20));
    }
    // The next run starts, runs and leaves nothing of either run behind.
    let (code, output) = finish(
        start_run(&graph, &report_path, &["--duration", "2"]),
        Duration::from_secs(20),
    );
    assert_eq!(code, 0, "{output}");
    assert!(
        stage(&read_report(&report_path), "band")["frames_out"]
            .as_u64()
            .unwrap()
            > 0
    );
    assert_eq!(iceoryx2_files(&name), before, "stale shared memory is gone");
}

#[test]
fn a_mistyped_key_is_reported_by_the_program_with_its_line_and_the_graph_exits_2() {
    let _turn = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    let dir = scratch("exec-typo");
    let name = format!("t-exec-typo-{}", std::process::id());
    // Line 15: `min_zm`; line 16: `max_z_m` of the wrong type.
    let graph = write_graph(&dir, &name, "min_zm = -0.5\nmax_z_m = \"high\"");
    let text = std::fs::read_to_string(&graph).unwrap();
    assert_eq!(text.lines().nth(14), Some("min_zm = -0.5"), "{text}");
    let report_path = dir.join("report.json");
    let started = Instant::now();
    let (code, output) = finish(
        start_run(&graph, &report_path, &["--duration", "60"]),
        Duration::from_secs(20),
    );
    assert_eq!(code, 2, "{output}");
    let file = std::fs::canonicalize(&graph).unwrap();
    let file = file.display();
    assert!(
        output.contains(&format!(
            "{file}:15:1: unknown key `min_zm` in node `band`; did you mean `min_z_m`?"
        )),
        "{output}"
    );
    assert!(
        output.contains(&format!(
            "{file}:16:11: `max_z_m` in node `band` must be a number, found the string \"high\""
        )),
        "{output}"
    );
    assert!(
        output.contains("node `band` refused its configuration"),
        "{output}"
    );
    assert!(
        !output.contains("crash-looping"),
        "not restarted over and over: {output}"
    );
    assert!(
        started.elapsed() < Duration::from_secs(10),
        "stopped at once"
    );

    // A value the stage itself refuses (its `ConfigError`) stops the graph the same way.
    let graph = write_graph(&dir, &name, "min_z_m = 1\nmax_z_m = 0");
    let (code, output) = finish(
        start_run(&graph, &report_path, &["--duration", "60"]),
        Duration::from_secs(20),
    );
    assert_eq!(code, 2, "{output}");
    assert!(
        output.contains("node `band`: `min_z_m` (1) must be below `max_z_m` (0)"),
        "{output}"
    );

    // `profile` stops and exits 2 the same way, saying why.
    let profiled = std::process::Command::new(common::LIDARFLOW)
        .arg("profile")
        .arg(&graph)
        .args(["--duration", "60", "--quiet", "--out"])
        .arg(dir.join("profile"))
        .output()
        .unwrap();
    let text = format!(
        "{}{}",
        String::from_utf8_lossy(&profiled.stdout),
        String::from_utf8_lossy(&profiled.stderr)
    );
    assert_eq!(profiled.status.code(), Some(2), "{text}");
    assert!(text.contains("a node refused its configuration"), "{text}");
}

#[test]
fn check_refuses_an_exec_node_whose_program_is_missing() {
    let dir = scratch("exec-missing");
    let path = dir.join("graph.toml");
    std::fs::write(
        &path,
        "name = \"t-exec-missing\"\n\n[nodes.lidar]\nkind = \"synthetic\"\n\n\
         [nodes.band]\nkind = \"exec\"\ncommand = [\"./not-built/stage\"]\ninput = \"lidar\"\n",
    )
    .unwrap();
    let out = std::process::Command::new(common::LIDARFLOW)
        .arg("check")
        .arg(&path)
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(2));
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(
        stderr.contains(":8:11: the program of `command` in node `band`, `")
            && stderr.contains("not-built/stage`, does not exist"),
        "{stderr}"
    );
}

#[test]
fn a_source_a_transform_and_a_sink_of_ones_own_make_a_graph() {
    let _turn = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    let dir = scratch("exec-chain");
    let name = format!("t-exec-chain-{}", std::process::id());
    let summary = dir.join("summary.txt");
    let text = format!(
        "name = \"{name}\"\n\n\
         [nodes.ramp]\nkind = \"exec\"\ncommand = [\"{}\"]\npublishes = \"points\"\n\
         max_points = 1000\npoints = 600\nrate_hz = 20\n\n\
         [nodes.band]\nkind = \"exec\"\ncommand = [\"{}\"]\ninput = \"ramp\"\n\
         publishes = \"points\"\nmin_z_m = -1.0\nmax_z_m = 1.5\n\n\
         [nodes.check]\nkind = \"exec\"\ncommand = [\"{}\"]\ninput = \"band\"\n\
         min_z_m = -1.0\nmax_z_m = 1.5\nsummary = \"{}\"\n",
        example("ramp").display(),
        rust_stage().display(),
        example("band-check").display(),
        summary.display()
    );
    let graph = dir.join("graph.toml");
    std::fs::write(&graph, text).unwrap();
    let before = iceoryx2_files(&name);
    let report_path = dir.join("report.json");
    let (code, output) = finish(
        start_run(&graph, &report_path, &["--duration", "4"]),
        Duration::from_secs(30),
    );
    assert_eq!(code, 0, "{output}");
    let report = read_report(&report_path);
    let (ramp, band, check) = (
        stage(&report, "ramp"),
        stage(&report, "band"),
        stage(&report, "check"),
    );
    let sent = ramp["frames_out"].as_u64().unwrap();
    assert!(sent >= 40, "a 20 Hz source for 4 s: {ramp:#}");
    assert!(band["frames_out"].as_u64().unwrap() + 5 >= sent, "{band:#}");
    assert_eq!(
        check["errors"], 0,
        "no point outside the band reached the sink: {check:#}"
    );
    // The sink's own count, written by `Sink::finish` at the stop: every frame it got,
    // the points of the ramp's column (-3 m + i x 1 cm) within -1.0..=1.5 m, none outside.
    let kept = (0..600)
        .filter(|&i| (-1.0..=1.5).contains(&(-3.0 + i as f32 * (6.0 / 600.0))))
        .count() as u64;
    assert_eq!(kept, 251);
    let summary = std::fs::read_to_string(&summary).unwrap();
    let fields: Vec<u64> = summary
        .split_whitespace()
        .filter_map(|w| w.parse().ok())
        .collect();
    let [frames, points, outside] = fields[..] else {
        panic!("{summary}");
    };
    assert_eq!(frames, check["frames_in"].as_u64().unwrap(), "{summary}");
    assert!(frames + 5 >= sent, "{summary} of {sent}");
    assert_eq!(points, frames * kept, "{summary}");
    assert_eq!(outside, 0, "{summary}");
    assert_eq!(iceoryx2_files(&name), before, "shared memory left behind");
}
