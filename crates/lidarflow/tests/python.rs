//! Python stages (`python/`, the `lidarflow` package) in a graph: the Python example
//! keeps exactly the points the Rust example keeps on the same frames; a frame's points
//! and the output are numpy views of shared memory, not copies; a stage that raises is
//! restarted, one that blocks is declared hung and restarted, both counted; frames a
//! slow Python stage cannot take are dropped and counted, the source never slowed.
//!
//! The Python is the venv `./test.sh` creates (`target/ci-venv`, with `pip install
//! ./python`), or `LIDARFLOW_PYTHON`. The tests take turns (they count processes).
#![allow(clippy::unwrap_used, clippy::expect_used)]

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::sync::Mutex;
use std::time::{Duration, Instant};

use lidarflow_bus::{open_node, FrameSubscriber};
use lidarflow_cloud::Point;
use nix::sys::signal::{kill, Signal};
use nix::unistd::Pid;

use crate::common;
use crate::common::{finish, read_report, scratch, skip_or_fail, stage, start_run};

static SERIAL: Mutex<()> = Mutex::new(());

/// The Python with the `lidarflow` package, or `None` (the test then fails, or says it
/// skipped with `LIDARFLOW_ALLOW_SKIP=1`).
fn python() -> Option<PathBuf> {
    let python = std::env::var_os("LIDARFLOW_PYTHON").map_or_else(
        || PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../target/ci-venv/bin/python"),
        PathBuf::from,
    );
    let ok = Command::new(&python)
        .args(["-c", "import lidarflow, numpy"])
        .stderr(Stdio::null())
        .status()
        .is_ok_and(|s| s.success());
    ok.then_some(python)
}

fn python_or_skip() -> Option<PathBuf> {
    let python = python();
    if python.is_none() {
        skip_or_fail(
            "no Python with the lidarflow package (./test.sh creates target/ci-venv and \
             runs `pip install ./python` there; or set LIDARFLOW_PYTHON)",
        );
    }
    python
}

fn repo(path: &str) -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("../..")
        .join(path)
}

/// A synthetic `lidar` at `rate_hz` and the `extra` nodes after it.
fn write_graph(dir: &Path, name: &str, rate_hz: u32, extra: &str) -> PathBuf {
    let text = format!(
        "name = \"{name}\"\n\n[nodes.lidar]\nkind = \"synthetic\"\nrate_hz = {rate_hz}\n\
         rings = 16\ncolumns = 720\n\n{extra}"
    );
    let path = dir.join("graph.toml");
    std::fs::write(&path, text).unwrap();
    path
}

/// An exec node running `command` on `lidar`, with `keys`.
fn exec_node(name: &str, command: &[&Path], keys: &str) -> String {
    let words: Vec<String> = command
        .iter()
        .map(|p| format!("\"{}\"", p.display()))
        .collect();
    format!(
        "[nodes.{name}]\nkind = \"exec\"\ncommand = [{}]\ninput = \"lidar\"\n\
         publishes = \"points\"\nhang_timeout_ms = 2000\n{keys}\n\n",
        words.join(", ")
    )
}

/// Runs `graph` until `done` says so (it is called in a loop and may read monitors) or
/// `limit` passes, then stops it with SIGTERM: its exit status and output.
fn run_until(
    graph: &Path,
    report: &Path,
    limit: Duration,
    mut done: impl FnMut() -> bool,
) -> (i32, String) {
    let run = start_run(graph, report, &["--duration", "60"]);
    let start = Instant::now();
    while !done() && start.elapsed() < limit {
        std::thread::sleep(Duration::from_millis(20));
    }
    kill(Pid::from_raw(run.id() as i32), Signal::SIGTERM).unwrap();
    finish(run, Duration::from_secs(10))
}

/// Lines a stage's log holds so far (0 before it exists).
fn lines(path: &Path) -> usize {
    std::fs::read_to_string(path)
        .map(|t| t.lines().count())
        .unwrap_or(0)
}

/// `lidar` (20 Hz) -> `probe`, the [`PROBE`] stage with `keys`, in scratch folder `tag`:
/// (folder, graph, the probe's log).
fn probe_graph(python: &Path, tag: &str, keys: &str) -> (PathBuf, PathBuf, PathBuf) {
    let dir = scratch(tag);
    let name = format!("t-{tag}-{}", std::process::id());
    let probe = dir.join("probe.py");
    std::fs::write(&probe, PROBE).unwrap();
    let log = dir.join("probe.log");
    let keys = format!("log = \"{}\"\n{keys}", log.display());
    let graph = write_graph(
        &dir,
        &name,
        20,
        &exec_node("probe", &[python, &probe], &keys),
    );
    (dir, graph, log)
}

/// A subscriber (in a monitor place) on node `node`'s output.
struct Monitor {
    sub: FrameSubscriber,
    _node: lidarflow_bus::Node,
}

impl Monitor {
    fn new(graph: &Path, name: &str, node: &str) -> Self {
        let loaded = lidarflow_kinds::load(graph).unwrap();
        let id = loaded.node(node).unwrap().id;
        let bus = open_node(name, &format!("monitor-{node}"), false).unwrap();
        let spec = lidarflow_node::spec::points(&loaded, id);
        let sub = FrameSubscriber::create(&bus, &spec, 4).unwrap();
        Self { sub, _node: bus }
    }

    /// Takes what has arrived into `frames`, by sequence.
    fn take(&mut self, frames: &mut BTreeMap<u64, Vec<Point>>) {
        let _ = self.sub.wait(Duration::from_millis(5));
        while let Ok(Some(received)) = self.sub.receive() {
            let frame = &received.frame;
            frames.insert(frame.header().sequence, frame.points().to_vec());
        }
    }
}

#[test]
fn the_python_example_keeps_exactly_the_points_the_rust_example_keeps() {
    let _turn = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    let Some(python) = python_or_skip() else {
        return;
    };
    let rust_stage = Path::new(common::LIDARFLOW).with_file_name("rust-stage");
    assert!(
        rust_stage.exists(),
        "build it: cargo build --release -p rust-stage"
    );
    let dir = scratch("python-same");
    let name = format!("t-py-same-{}", std::process::id());
    let band = "min_z_m = -0.4\nmax_z_m = 0.9";
    let stage_py = repo("examples/python-stage/stage.py");
    let graph = write_graph(
        &dir,
        &name,
        10,
        &format!(
            "{}{}",
            exec_node("rust_band", &[&rust_stage], band),
            exec_node("py_band", &[&python, &stage_py], band)
        ),
    );
    let report_path = dir.join("report.json");
    let mut rust = Monitor::new(&graph, &name, "rust_band");
    let mut py = Monitor::new(&graph, &name, "py_band");
    let (mut from_rust, mut from_py) = (BTreeMap::new(), BTreeMap::new());
    let (code, output) = run_until(&graph, &report_path, Duration::from_secs(40), || {
        rust.take(&mut from_rust);
        py.take(&mut from_py);
        from_rust.keys().filter(|k| from_py.contains_key(k)).count() >= 15
    });
    drop((rust, py));
    assert_eq!(code, 0, "{output}");
    let mut compared = 0;
    for (sequence, points) in &from_rust {
        let Some(theirs) = from_py.get(sequence) else {
            continue;
        };
        assert!(!points.is_empty(), "the band keeps some of the room");
        assert!(
            points.len() < 16 * 720,
            "the band drops some of the room (frame {sequence})"
        );
        assert_eq!(points, theirs, "frame {sequence}: Python and Rust differ");
        compared += 1;
    }
    assert!(
        compared >= 15,
        "only {compared} frames seen from both\n{output}"
    );
    let report = read_report(&report_path);
    let py_band = stage(&report, "py_band");
    assert_eq!(py_band["kind"], "exec", "{py_band:#}");
    assert_eq!(py_band["errors"], 0, "{py_band:#}");
    assert!(
        py_band["processing"]["p50_ms"].as_f64().unwrap() > 0.0,
        "its latency comes from the SDK's stats: {py_band:#}"
    );
}

/// A Python stage that copies its input into the output and writes, per frame, whether
/// the input array and the output view lie in a `/dev/shm` mapping; it raises on its
/// `fail_at`-th frame and blocks on its `hang_at`-th, once each (marker files).
const PROBE: &str = r#"
import os, sys, time
import numpy as np
import lidarflow as lf

def in_shm(address):
    for line in open("/proc/self/maps"):
        fields = line.split()
        low, high = (int(x, 16) for x in fields[0].split("-"))
        if low <= address < high:
            return len(fields) > 5 and fields[5].startswith("/dev/shm/")
    return False

class Probe(lf.Transform):
    keys = ("log", "fail_at", "hang_at", "sleep_s")

    def __init__(self, params):
        self.log = params["log"]
        self.fail_at = params.get("fail_at", -1)
        self.hang_at = params.get("hang_at", -1)
        self.sleep_s = params.get("sleep_s", 0.0)
        self.n = 0

    def once(self, what):
        marker = f"{self.log}.{what}"
        if os.path.exists(marker):
            return False
        open(marker, "w").close()
        return True

    def process(self, frame, out):
        self.n += 1
        if self.n == self.fail_at and self.once("failed"):
            raise RuntimeError("probe: failing on purpose")
        if self.n == self.hang_at and self.once("hung"):
            time.sleep(3600)
        time.sleep(self.sleep_s)
        view = out.view(len(frame.points))
        view[...] = frame.points
        with open(self.log, "a") as f:
            f.write(f"{in_shm(frame.points.ctypes.data)} {in_shm(view.ctypes.data)} "
                    f"{frame.points.flags.writeable} {len(frame.points)}\n")

lf.run(Probe)
"#;

#[test]
fn python_frames_are_shared_memory_views_and_a_raise_or_a_hang_restarts_the_stage() {
    let _turn = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    let Some(python) = python_or_skip() else {
        return;
    };
    let (dir, graph, log) = probe_graph(&python, "python-faults", "fail_at = 10\nhang_at = 30");
    let report_path = dir.join("report.json");
    // 10 frames, the raise, a restart, 30 more (its first stats reach the launcher, so
    // the hang is judged by hang_timeout_ms), the hang, a kill and a restart, 5 more.
    let (code, output) = run_until(&graph, &report_path, Duration::from_secs(45), || {
        lines(&log) >= 9 + 29 + 5 && dir.join("probe.log.hung").exists()
    });
    assert_eq!(code, 0, "{output}");
    let text = std::fs::read_to_string(&log).unwrap();
    assert!(text.lines().count() >= 9 + 29 + 5, "{text}\n{output}");
    for line in text.lines() {
        let words: Vec<&str> = line.split(' ').collect();
        assert_eq!(
            words[..3],
            ["True", "True", "False"],
            "input and output in /dev/shm, the input read-only: {line}"
        );
        let points: usize = words[3].parse().unwrap();
        assert!(
            points > 1000,
            "the room's points were copied through: {line}"
        );
    }
    assert!(output.contains("probe: failing on purpose"), "{output}");
    // The exception's traceback held the stage's views: they are let go before the
    // call's buffers are closed, so no kept view is reported.
    assert!(!output.contains("kept a view"), "{output}");
    assert!(
        output.contains("node `probe` is hung (no stats for "),
        "{output}"
    );
    let report = read_report(&report_path);
    let probe = stage(&report, "probe");
    assert_eq!(probe["restarts"], 2, "{probe:#}");
    assert_eq!(probe["hangs"], 1, "{probe:#}");
}

#[test]
fn frames_a_slow_python_stage_cannot_take_are_dropped_and_counted_and_the_source_keeps_its_pace() {
    let _turn = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    let Some(python) = python_or_skip() else {
        return;
    };
    let (dir, graph, _log) = probe_graph(&python, "python-slow", "sleep_s = 0.2");
    let report_path = dir.join("report.json");
    let run = start_run(&graph, &report_path, &["--duration", "8"]);
    let (code, output) = finish(run, Duration::from_secs(30));
    assert_eq!(code, 0, "{output}");
    let report = read_report(&report_path);
    let lidar = stage(&report, "lidar");
    let probe = stage(&report, "probe");
    let sent = lidar["frames_out"].as_u64().unwrap();
    let (taken, dropped) = (
        probe["frames_in"].as_u64().unwrap(),
        probe["dropped"].as_u64().unwrap(),
    );
    // 8 s at 20 Hz, less the start: the source kept its pace though the stage takes
    // 5 frames a second.
    assert!(sent >= 120, "the source was slowed: {lidar:#}");
    assert!(taken <= sent / 2, "{probe:#}");
    assert!(
        dropped >= sent / 3,
        "the frames it could not take are counted: {probe:#}"
    );
    assert!(
        taken + dropped + 8 >= sent,
        "every frame is taken, dropped or still queued: {lidar:#} {probe:#}"
    );
}

#[test]
fn the_python_point_dtype_is_the_wire_contracts_point_layout() {
    let Some(python) = python_or_skip() else {
        return;
    };
    let out = Command::new(&python)
        .args([
            "-c",
            "import lidarflow as lf\n\
             d = lf.POINT_DTYPE\n\
             print(d.itemsize)\n\
             for n in d.names: print(n, d.fields[n][1], d.fields[n][0].itemsize, d.fields[n][0].str)",
        ])
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let text = String::from_utf8(out.stdout).unwrap();
    let mut lines = text.lines();
    assert_eq!(lines.next(), Some("24"));
    let theirs: Vec<(String, usize, usize)> = lines
        .map(|l| {
            let w: Vec<&str> = l.split(' ').collect();
            // Little-endian or byte-sized: the wire is little-endian.
            assert!(w[3].starts_with('<') || w[3].starts_with('|'), "{l}");
            (
                w[0].to_string(),
                w[1].parse().unwrap(),
                w[2].parse().unwrap(),
            )
        })
        .collect();
    let ours: Vec<(String, usize, usize)> = lidarflow_node::contract::POINT_LAYOUT
        .iter()
        .map(|(n, o, s)| (n.to_string(), *o, *s))
        .collect();
    assert_eq!(theirs, ours);
}

/// A loaned output sample holds an earlier frame's points (the loan does not clear it:
/// `crates/bus/src/loan.rs`): `out.view(n)` zeroes exactly its `n` places, so a stage
/// that sets some fields only sends zeros in the others; `out.write` copies whole
/// records and returns them to change in place.
#[test]
fn an_output_view_is_zeroed_and_write_returns_the_places_it_wrote() {
    let Some(python) = python_or_skip() else {
        return;
    };
    let script = "import numpy as np, lidarflow as lf\n\
         raw = bytearray(b'\\xab' * 24 * 8)\n\
         out = lf.Output(raw, 8)\n\
         v = out.view(3)\n\
         assert bytes(raw[:72]) == bytes(72), 'view zeroes its n places'\n\
         assert bytes(raw[72:]) == b'\\xab' * (24 * 5), 'and only those'\n\
         v['x'] = 4.0\n\
         got = np.frombuffer(bytes(raw), lf.POINT_DTYPE, count=3)\n\
         assert list(got['x']) == [4.0] * 3 and not got['intensity'].any() and not got['cluster'].any()\n\
         pts = np.zeros(2, lf.POINT_DTYPE); pts['x'] = [1.5, 2.5]; pts['intensity'] = 7\n\
         w = out.write(pts)\n\
         w['ring'] = 5\n\
         got = np.frombuffer(bytes(raw), lf.POINT_DTYPE, count=3)\n\
         assert list(got['x']) == [1.5, 2.5, 4.0], got\n\
         assert list(got['ring']) == [5, 5, 0] and list(got['intensity']) == [7, 7, 0], got\n\
         assert out.count == 2\n\
         print('ok')";
    let out = Command::new(&python).args(["-c", script]).output().unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert_eq!(String::from_utf8_lossy(&out.stdout).trim(), "ok");
}

/// A Python source: `frames` ramps of `points` points at 20 Hz, then the end; ramp
/// `fail_at` is refused with `lf.FrameFailed` (counted, the source goes on).
const RAMP: &str = r#"
import time
import lidarflow as lf
import numpy as np

class Ramp(lf.Source):
    keys = ("points", "frames", "fail_at")

    def __init__(self, params):
        self.points, self.frames, self.sent = params["points"], params["frames"], 0
        self.fail_at = params.get("fail_at", -1)
        self.next = time.monotonic() + 0.05

    def produce(self, out):
        if self.sent == self.frames:
            return False
        now = time.monotonic()
        if now < self.next:
            lf.nap(min(self.next - now, 0.1))
            return None
        self.next += 0.05
        if self.sent == self.fail_at:
            self.sent += 1
            raise lf.FrameFailed(f"ramp {self.fail_at} refused on purpose")
        view = out.view(self.points)
        view[...] = 0
        view["z"] = np.arange(self.points, dtype=np.float32) + self.sent
        self.sent += 1
        return True

lf.run(Ramp)
"#;

/// A Python sink: one line per frame (sequence, points, sum of z), a marker at finish.
const TALLY: &str = r#"
import lidarflow as lf

class Tally(lf.Sink):
    keys = ("log",)

    def consume(self, frame):
        with open(self.params["log"], "a") as f:
            f.write(f"{frame.header.sequence} {len(frame.points)} {float(frame.points['z'].sum())}\n")

    def finish(self):
        open(self.params["log"] + ".finished", "w").close()

lf.run(Tally)
"#;

#[test]
fn a_python_source_feeds_a_python_sink_every_frame_in_order_and_a_refused_frame_is_counted() {
    let _turn = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    let Some(python) = python_or_skip() else {
        return;
    };
    let dir = scratch("python-source-sink");
    let name = format!("t-py-ss-{}", std::process::id());
    let (ramp, tally, log) = (
        dir.join("ramp.py"),
        dir.join("tally.py"),
        dir.join("tally.log"),
    );
    std::fs::write(&ramp, RAMP).unwrap();
    std::fs::write(&tally, TALLY).unwrap();
    let graph = dir.join("graph.toml");
    std::fs::write(
        &graph,
        format!(
            "name = \"{name}\"\n\n[nodes.ramp]\nkind = \"exec\"\ncommand = [\"{py}\", \"{}\"]\n\
             publishes = \"points\"\nmax_points = 1000\npoints = 100\nframes = 30\nfail_at = 5\n\n\
             [nodes.tally]\nkind = \"exec\"\ncommand = [\"{py}\", \"{}\"]\ninput = \"ramp\"\n\
             log = \"{}\"\n",
            ramp.display(),
            tally.display(),
            log.display(),
            py = python.display()
        ),
    )
    .unwrap();
    let report_path = dir.join("report.json");
    let (code, output) = run_until(&graph, &report_path, Duration::from_secs(20), || {
        lines(&log) >= 29
    });
    assert_eq!(code, 0, "{output}");
    let text = std::fs::read_to_string(&log).unwrap();
    let got: Vec<(u64, usize, f64)> = text
        .lines()
        .map(|l| {
            let w: Vec<&str> = l.split(' ').collect();
            (
                w[0].parse().unwrap(),
                w[1].parse().unwrap(),
                w[2].parse().unwrap(),
            )
        })
        .collect();
    // Ramp 5 was refused: the next ramp takes its number, so the sequence has no gap.
    let expected: Vec<(u64, usize, f64)> = (0..30u64)
        .filter(|&k| k != 5)
        .enumerate()
        .map(|(seq, k)| (seq as u64, 100, (0..100).map(|i| (i + k) as f64).sum()))
        .collect();
    assert_eq!(got, expected, "{output}");
    assert!(
        dir.join("tally.log.finished").exists(),
        "the sink's finish() ran at the stop"
    );
    let report = read_report(&report_path);
    let ramp = stage(&report, "ramp");
    assert_eq!(ramp["frames_out"], 29, "{ramp:#}");
    assert_eq!(ramp["errors"], 1, "the refused ramp is counted: {ramp:#}");
    assert_eq!(
        ramp["restarts"], 0,
        "FrameFailed does not end the node: {ramp:#}"
    );
    assert!(output.contains("ramp 5 refused on purpose"), "{output}");
}

#[test]
fn the_scikit_learn_example_clusters_the_street_s_obstacles() {
    let _turn = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    let Some(python) = python_or_skip() else {
        return;
    };
    let has_sklearn = Command::new(&python)
        .args(["-c", "import sklearn"])
        .stderr(Stdio::null())
        .status()
        .is_ok_and(|s| s.success());
    if !has_sklearn && skip_or_fail("no scikit-learn in the test venv (./test.sh installs it)") {
        return;
    }
    let dir = scratch("python-dbscan");
    let name = format!("t-py-dbscan-{}", std::process::id());
    let text = std::fs::read_to_string(repo("graphs/python-dbscan.toml"))
        .unwrap()
        .replace("name = \"python-dbscan\"", &format!("name = \"{name}\""))
        .replace(
            "command = [\"../examples/python-stage/dbscan.py\"]",
            &format!(
                "command = [\"{}\", \"{}\"]",
                python.display(),
                repo("examples/python-stage/dbscan.py").display()
            ),
        )
        .replace(
            "dir = \"../target/python-dbscan\"",
            &format!("dir = \"{}\"", dir.join("rec").display()),
        );
    let graph = dir.join("graph.toml");
    std::fs::write(&graph, text).unwrap();
    let report_path = dir.join("report.json");
    let mut dbscan = Monitor::new(&graph, &name, "dbscan");
    let mut frames = BTreeMap::new();
    let (code, output) = run_until(&graph, &report_path, Duration::from_secs(40), || {
        dbscan.take(&mut frames);
        frames.len() >= 5
    });
    drop(dbscan);
    assert_eq!(code, 0, "{output}");
    assert!(frames.len() >= 5, "{output}");
    for (sequence, points) in &frames {
        let ground = lidarflow_cloud::label::GROUND;
        assert!(
            points
                .iter()
                .filter(|p| p.label == ground)
                .all(|p| p.cluster == 0),
            "frame {sequence}: a ground point in a cluster"
        );
        let clusters: std::collections::BTreeSet<u16> = points
            .iter()
            .map(|p| p.cluster)
            .filter(|&c| c > 0)
            .collect();
        assert!(
            clusters.len() >= 5,
            "frame {sequence}: only {} clusters on the street",
            clusters.len()
        );
    }
}

#[test]
fn a_python_stage_s_mistyped_or_missing_key_stops_the_graph_with_its_message() {
    let _turn = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    let Some(python) = python_or_skip() else {
        return;
    };
    let stage_py = repo("examples/python-stage/stage.py");
    for (tag, keys, expected) in [
        (
            "typo",
            "min_zm = -0.4\nmax_z_m = 0.9",
            "graph.toml:15:1: unknown key `min_zm` in node `band`; did you mean `min_z_m`?",
        ),
        ("missing", "max_z_m = 0.9", "missing key(s) ['min_z_m']"),
        (
            "range",
            "min_z_m = 2.0\nmax_z_m = 0.9",
            "`min_z_m` (2.0) must be below `max_z_m` (0.9)",
        ),
    ] {
        let dir = scratch(&format!("python-config-{tag}"));
        let name = format!("t-py-config-{tag}-{}", std::process::id());
        let graph = write_graph(
            &dir,
            &name,
            10,
            &exec_node("band", &[&python, &stage_py], keys),
        );
        let report_path = dir.join("report.json");
        let run = start_run(&graph, &report_path, &["--duration", "30"]);
        let (code, output) = finish(run, Duration::from_secs(20));
        assert_eq!(code, 2, "{tag}: {output}");
        assert!(
            output.contains(expected),
            "{tag}: expected {expected:?} in\n{output}"
        );
        assert!(
            output.contains("node `band` refused its configuration"),
            "{tag}: {output}"
        );
    }
}
