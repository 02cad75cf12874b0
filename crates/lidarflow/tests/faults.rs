//! Faults under `lidarflow run`: a hung stage (SIGSTOP), a stage that crashes on start,
//! `kill -9` of each stage in turn, and the recorder's whole-file writes.
//!
//! The tests share /dev/shm and count its files, so they take turns (one lock).
#![allow(clippy::unwrap_used, clippy::expect_used)]

use std::io::{BufRead, BufReader};
use std::path::{Path, PathBuf};
use std::process::Child;
use std::sync::{mpsc, Mutex};
use std::time::{Duration, Instant};

use lidarflow_bus::{open_node, FrameSubscriber};
use nix::sys::signal::{kill, Signal};
use nix::unistd::Pid;
use serde_json::Value;

use crate::common;
use crate::common::{iceoryx2_files, node_pid, read_report, scratch, stage, wait_for_node};

static SERIAL: Mutex<()> = Mutex::new(());

/// The synthetic source's rate in every test, Hz.
const RATE_HZ: u64 = 20;

/// Writes `graph.toml` in `dir`: a 20 Hz synthetic source `lidar`, then `nodes`.
fn write_graph(dir: &Path, name: &str, nodes: &str) -> PathBuf {
    let text = format!(
        "name = \"{name}\"\n\n[nodes.lidar]\nkind = \"synthetic\"\nrate_hz = {RATE_HZ}\n\
         rings = 8\ncolumns = 360\n\n{nodes}"
    );
    let path = dir.join("graph.toml");
    std::fs::write(&path, text).unwrap();
    path
}

/// Fails if graph `name` has iceoryx2 files that it did not have before the test (its
/// files are its own: the check is exact, whatever else runs on the machine).
fn assert_no_new_files(name: &str, before: &[String]) {
    let left: Vec<_> = iceoryx2_files(name)
        .into_iter()
        .filter(|f| !before.contains(f))
        .collect();
    assert!(left.is_empty(), "shared memory left behind: {left:?}");
}

/// A running `lidarflow run`, its stderr lines timestamped as they arrive.
struct Run {
    child: Child,
    lines: mpsc::Receiver<(Instant, String)>,
    seen: Vec<(Instant, String)>,
}

impl Run {
    fn start(graph: &Path, report: &Path, extra: &[&str]) -> Self {
        let mut child = common::start_run(graph, report, extra);
        let stderr = child.stderr.take().unwrap();
        let (send, lines) = mpsc::channel();
        std::thread::Builder::new()
            .name("stderr-reader".into())
            .spawn(move || {
                for line in BufReader::new(stderr).lines().map_while(Result::ok) {
                    if send.send((Instant::now(), line)).is_err() {
                        break;
                    }
                }
            })
            .unwrap();
        Self {
            child,
            lines,
            seen: Vec::new(),
        }
    }

    /// Every stderr line so far.
    fn lines(&mut self) -> &[(Instant, String)] {
        while let Ok(line) = self.lines.try_recv() {
            self.seen.push(line);
        }
        &self.seen
    }

    /// SIGTERM (unless it is ending by itself), then waits; the exit code and stderr.
    fn finish(mut self, terminate: bool, limit: Duration) -> (i32, String) {
        if terminate {
            kill(Pid::from_raw(self.child.id() as i32), Signal::SIGTERM).unwrap();
        }
        let start = Instant::now();
        let status = loop {
            if let Some(status) = self.child.try_wait().unwrap() {
                break status;
            }
            if start.elapsed() > limit {
                let _ = self.child.kill();
                panic!("lidarflow run did not finish within {limit:?}");
            }
            std::thread::sleep(Duration::from_millis(20));
        };
        // The reader ends at EOF, once the launcher (and its children) closed stderr.
        let until = Instant::now() + Duration::from_secs(2);
        while Instant::now() < until {
            match self.lines.recv_timeout(Duration::from_millis(100)) {
                Ok(line) => self.seen.push(line),
                Err(mpsc::RecvTimeoutError::Disconnected) => break,
                Err(mpsc::RecvTimeoutError::Timeout) => {}
            }
        }
        let text: Vec<_> = self.seen.iter().map(|(_, l)| l.as_str()).collect();
        (status.code().unwrap_or(-1), text.join("\n"))
    }
}

fn count(report: &Value, name: &str, field: &str) -> u64 {
    stage(report, name)[field]
        .as_u64()
        .unwrap_or_else(|| panic!("{name}.{field} in {report:#}"))
}

/// A subscriber on node `name`'s output, for watching frames flow.
struct Monitor {
    sub: FrameSubscriber,
    _node: lidarflow_bus::Node,
}

impl Monitor {
    fn new(graph: &Path, graph_name: &str, name: &str) -> Self {
        let loaded = lidarflow_kinds::load(graph).unwrap();
        let id = loaded.node(name).unwrap().id;
        let node = open_node(graph_name, &format!("monitor-{name}"), false).unwrap();
        let sub =
            FrameSubscriber::create(&node, &lidarflow_node::spec::points(&loaded, id), 4).unwrap();
        Self { sub, _node: node }
    }

    /// Frames that arrived within `wait`.
    fn take(&mut self, wait: Duration) -> u64 {
        let _ = self.sub.wait(wait);
        let mut frames = 0;
        while let Ok(Some(_)) = self.sub.receive() {
            frames += 1;
        }
        frames
    }

    /// Waits up to `limit` for a frame; how long it took.
    fn first_frame(&mut self, since: Instant, limit: Duration) -> Option<Duration> {
        while since.elapsed() < limit {
            if self.take(Duration::from_millis(10)) > 0 {
                return Some(since.elapsed());
            }
        }
        None
    }
}

/// Checks that every `.pcd` file in `dir` is whole (its `POINTS` records are all there,
/// and nothing follows them) and that no temporary file remains; returns the count.
fn check_recorded_files(dir: &Path) -> usize {
    let mut pcd = 0;
    for entry in std::fs::read_dir(dir).unwrap() {
        let name = entry.unwrap().file_name().to_string_lossy().into_owned();
        assert!(
            !name.ends_with(".tmp") && !name.starts_with('.'),
            "a temporary file remains: {name}"
        );
        assert!(name.ends_with(".pcd"), "unexpected file {name}");
        let bytes = std::fs::read(dir.join(&name)).unwrap();
        let marker = b"DATA binary\n";
        let data_at = bytes
            .windows(marker.len())
            .position(|w| w == marker)
            .unwrap_or_else(|| panic!("{name}: no DATA line"))
            + marker.len();
        let header = std::str::from_utf8(&bytes[..data_at]).unwrap();
        let field = |key: &str| -> Vec<usize> {
            let line = header
                .lines()
                .find(|l| l.starts_with(key))
                .unwrap_or_else(|| panic!("{name}: no {key}"));
            line.split_whitespace()
                .skip(1)
                .map(|v| v.parse().unwrap())
                .collect()
        };
        let record: usize = field("SIZE ")
            .iter()
            .zip(field("COUNT "))
            .map(|(s, c)| s * c)
            .sum();
        let points = field("POINTS ")[0];
        assert!(points > 1000, "{name}: a scan, not an empty frame");
        assert_eq!(
            bytes.len() - data_at,
            points * record,
            "{name}: POINTS {points} x {record} bytes"
        );
        let cloud = lidarflow_files::pcd::decode(&bytes).unwrap();
        assert_eq!(cloud.points.len(), points);
        pcd += 1;
    }
    pcd
}

#[test]
fn a_stopped_stage_is_detected_as_hung_killed_and_restarted() {
    let _turn = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    let dir = scratch("faults-hang");
    let name = format!("t-hang-{}", std::process::id());
    let timeout = Duration::from_millis(2000);
    let graph = write_graph(
        &dir,
        &name,
        &format!(
            "[nodes.relay]\nkind = \"passthrough\"\ninput = \"lidar\"\nhang_timeout_ms = {}\n\n\
             [nodes.rec]\nkind = \"record\"\ninput = \"relay\"\ndir = \"frames\"\n\n\
             [nodes.side]\nkind = \"record\"\ninput = \"lidar\"\ndir = \"side\"\n",
            timeout.as_millis()
        ),
    );
    let report_path = dir.join("report.json");
    let before = iceoryx2_files(&name);
    let mut relayed = Monitor::new(&graph, &name, "relay");
    let mut run = Run::start(&graph, &report_path, &["--duration", "60"]);

    let victim = wait_for_node(&graph, "relay");
    let rec = wait_for_node(&graph, "rec");
    assert!(
        relayed
            .first_frame(Instant::now(), Duration::from_secs(5))
            .is_some(),
        "frames flow before the stop"
    );
    std::thread::sleep(Duration::from_millis(1200));
    // `side` records the source's frames beside the relay: it must not notice.
    let side_files = || std::fs::read_dir(dir.join("side")).map_or(0, |d| d.count());
    let side_before = side_files();
    kill(Pid::from_raw(victim), Signal::SIGSTOP).unwrap();
    let stopped = Instant::now();
    relayed.take(Duration::from_millis(100)); // frames in flight at the stop

    // The launcher sees the silence, kills the relay and starts a new one.
    let mut relayed_at = Vec::new();
    let restarted_after = loop {
        if relayed.take(Duration::from_millis(20)) > 0 {
            relayed_at.push(Instant::now());
        }
        if node_pid(&graph, "relay").is_some_and(|p| p != victim) {
            break stopped.elapsed();
        }
        assert!(
            stopped.elapsed() < timeout + Duration::from_millis(1500),
            "relay not restarted within the timeout + 1.5 s"
        );
    };
    let detected_at = run
        .lines()
        .iter()
        .find(|(_, l)| l.contains("node `relay` is hung"))
        .map(|(at, _)| *at)
        .expect("the hang is reported");
    let detected_after = detected_at.duration_since(stopped);
    eprintln!(
        "hang: detected {:.0} ms after SIGSTOP, new process {:.0} ms after",
        detected_after.as_secs_f64() * 1e3,
        restarted_after.as_secs_f64() * 1e3
    );
    // Its last stats came at most one interval (1 s) before the stop.
    assert!(
        detected_after + Duration::from_millis(1100) >= timeout,
        "not before the timeout: {detected_after:?}"
    );
    assert!(
        relayed_at.iter().all(|&at| at > detected_at),
        "the stopped relay published nothing until its replacement started"
    );
    let during = side_files() - side_before;
    let expected = restarted_after.as_secs_f64() * RATE_HZ as f64;
    assert!(
        during as f64 >= expected * 0.6,
        "the source and its other consumer kept going while the relay hung: {during} of \
         ~{expected:.0}"
    );
    assert!(
        !Path::new(&format!("/proc/{victim}")).exists(),
        "the hung process was killed and reaped"
    );

    // Frames flow through the new relay; the recorder never stopped.
    let flowing = Instant::now();
    let mut after = 0;
    while after < 5 && flowing.elapsed() < Duration::from_secs(3) {
        after += relayed.take(Duration::from_millis(50));
    }
    assert!(after >= 5, "frames flow through the restarted relay");
    assert_eq!(
        node_pid(&graph, "rec"),
        Some(rec),
        "the recorder never stopped"
    );
    drop(relayed);

    let (code, output) = run.finish(true, Duration::from_secs(5));
    assert_eq!(code, 0, "{output}");
    let hung = output
        .lines()
        .find(|l| l.starts_with("lidarflow: node `relay` is hung (no stats for "))
        .unwrap_or_else(|| panic!("{output}"));
    assert!(hung.ends_with(" s); killing and restarting it"), "{hung}");
    assert!(
        output.contains("node `relay` was killed by signal 9 (SIGKILL) (it hung)"),
        "{output}"
    );
    let report = read_report(&report_path);
    assert_eq!(count(&report, "relay", "hangs"), 1, "{report:#}");
    assert_eq!(count(&report, "relay", "restarts"), 1);
    for other in ["lidar", "rec", "side"] {
        assert_eq!(count(&report, other, "hangs"), 0, "{other}");
        assert_eq!(count(&report, other, "restarts"), 0, "{other}");
    }
    assert!(count(&report, "rec", "frames_out") >= 20);
    assert_no_new_files(&name, &before);
}

#[test]
fn a_stage_that_fails_at_start_backs_off_and_the_rest_keep_running() {
    let _turn = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    let dir = scratch("faults-crashloop");
    let name = format!("t-crashloop-{}", std::process::id());
    // `blocker` is a file, so the recorder cannot create its folder and exits 1.
    std::fs::write(dir.join("blocker"), "not a folder").unwrap();
    let graph = write_graph(
        &dir,
        &name,
        "[nodes.relay]\nkind = \"passthrough\"\ninput = \"lidar\"\n\n\
         [nodes.bad]\nkind = \"record\"\ninput = \"lidar\"\ndir = \"blocker/frames\"\n",
    );
    let report_path = dir.join("report.json");
    let run = Run::start(&graph, &report_path, &["--duration", "3.5"]);
    let (code, output) = run_and_keep_lines(run, Duration::from_secs(10));
    let (code, output, lines) = (code, output.0, output.1);
    // It stayed up to the end, and then said the recorder's frames were lost.
    assert_eq!(code, 1, "{output}");
    assert!(
        output.contains("node `bad` was crash-looping when the graph stopped"),
        "{output}"
    );

    // Exits come ever further apart: 100 ms, 200 ms, 400 ms ... after the previous.
    let exits: Vec<Instant> = lines
        .iter()
        .filter(|(_, l)| l.contains("node `bad` exited with status"))
        .map(|(at, _)| *at)
        .collect();
    let report = read_report(&report_path);
    let restarts = count(&report, "bad", "restarts");
    assert!(
        (4..=5).contains(&restarts),
        "0.1 + 0.2 + 0.4 + 0.8 + 1.6 s of backoff fit 5 restarts in 3.5 s: {restarts}\n{output}"
    );
    assert!(exits.len() as u64 >= restarts, "{output}");
    let gaps: Vec<f64> = exits
        .windows(2)
        .map(|w| w[1].duration_since(w[0]).as_secs_f64())
        .collect();
    eprintln!("crash loop: exits {:?} s apart", gaps);
    // The times are when this test's reader thread got each line, so a late read of one
    // line shortens the next gap: 50 ms of slack for a loaded machine (a launcher with no
    // backoff would still fail from the second gap on).
    for (n, gap) in gaps.iter().enumerate() {
        let backoff = 0.1 * f64::from(1u32 << n);
        assert!(
            *gap >= backoff - 0.05 && *gap < backoff + 0.5,
            "exit {} came {gap:.3} s after the previous; backoff {backoff} s\n{output}",
            n + 2
        );
    }
    // Reported as crash-looping from the third quick exit on, with the doubling delay.
    let mut looping = Vec::new();
    for (_, line) in &lines {
        let Some(rest) = line.strip_prefix("lidarflow: node `bad` is crash-looping (") else {
            continue;
        };
        let exits: u32 = rest.split(' ').next().unwrap().parse().unwrap();
        let delay = rest.rsplit("next start in ").next().unwrap();
        assert_eq!(
            delay,
            format!("{:.1} s", 0.1 * f64::from(1u32 << (exits - 1))),
            "{line}"
        );
        looping.push(exits);
    }
    assert_eq!(looping.first(), Some(&3), "{output}");
    assert!(looping.windows(2).all(|w| w[1] == w[0] + 1), "{looping:?}");
    assert!(
        !output.contains("is hung"),
        "a crash is not a hang: {output}"
    );

    // The source waited for its consumers, at most 1 s, then started without `bad`.
    assert!(
        output.contains("[lidar] starting with 1 of its 2 consumer(s) connected after"),
        "{output}"
    );
    // The rest kept running.
    for other in ["lidar", "relay"] {
        assert_eq!(count(&report, other, "restarts"), 0, "{other}");
    }
    assert!(
        count(&report, "relay", "frames_out") >= 40,
        "the relay kept going: {report:#}"
    );
}

/// Regression (a source stuck when its only consumer cannot start): the source's
/// start-up warning asked iceoryx2 for a zero-timeout wait, which its socket takes as
/// "block forever", so the source sent nothing, was killed as hung after 30 s, and the
/// run exited 0 with everything lost. Now the source starts after its 1 s wait and
/// the run exits 1, naming the recorder that lost the frames.
#[test]
fn a_source_whose_only_consumer_cannot_start_still_runs_and_the_run_fails() {
    let _turn = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    let dir = scratch("faults-lone");
    let name = format!("t-lone-{}", std::process::id());
    std::fs::write(dir.join("blocker"), "not a folder").unwrap();
    let graph = write_graph(
        &dir,
        &name,
        "[nodes.bad]\nkind = \"record\"\ninput = \"lidar\"\ndir = \"blocker/frames\"\n",
    );
    let report_path = dir.join("report.json");
    let started = Instant::now();
    let run = Run::start(&graph, &report_path, &["--duration", "4"]);
    let (code, (output, lines)) = run_and_keep_lines(run, Duration::from_secs(15));
    assert_eq!(code, 1, "{output}");
    assert!(
        output.contains("node `bad` was crash-looping when the graph stopped"),
        "{output}"
    );
    let warned = lines
        .iter()
        .find(|(_, l)| l.contains("[lidar] starting with 0 of its 1 consumer(s) connected"))
        .map(|(at, _)| at.duration_since(started));
    assert!(
        warned.is_some_and(|w| w < Duration::from_secs(3)),
        "the source said it starts without its consumer, after its 1 s wait: {warned:?}\n{output}"
    );
    let report = read_report(&report_path);
    assert!(
        count(&report, "lidar", "frames_out") >= 20,
        "the source ran (20 Hz from ~1 s to 4 s): {report:#}"
    );
    assert_eq!(count(&report, "lidar", "hangs"), 0, "{report:#}");
}

/// Waits for a run that ends by itself; its exit code, stderr text and timed lines.
fn run_and_keep_lines(run: Run, limit: Duration) -> (i32, (String, Vec<(Instant, String)>)) {
    let mut run = run;
    let start = Instant::now();
    while run.child.try_wait().unwrap().is_none() {
        assert!(start.elapsed() < limit, "lidarflow run did not finish");
        run.lines();
        std::thread::sleep(Duration::from_millis(10));
    }
    run.lines();
    let lines = run.seen.clone();
    let (code, text) = run.finish(false, Duration::from_secs(2));
    (code, (text, lines))
}

/// Rounds of "kill -9 each stage in turn": 1 in CI; the long version is
/// `LIDARFLOW_FAULT_ROUNDS=30 cargo test --release -p lidarflow --test e2e faults::each_killed`
/// (a round takes 11 s, so each stage has run the 10 s that make it healthy again and
/// restarts without backoff).
fn fault_rounds() -> u64 {
    std::env::var("LIDARFLOW_FAULT_ROUNDS").map_or(1, |s| s.parse().expect("a count"))
}

/// Time between rounds of kills: a restarted stage must run 10 s to count as healthy.
const ROUND: Duration = Duration::from_secs(11);

#[test]
fn each_killed_stage_restarts_and_only_the_gap_is_lost() {
    let _turn = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    let rounds = fault_rounds();
    let dir = scratch("faults-kill-each");
    let name = format!("t-kill-each-{}", std::process::id());
    let graph = write_graph(
        &dir,
        &name,
        "[nodes.f1]\nkind = \"passthrough\"\ninput = \"lidar\"\n\n\
         [nodes.f2]\nkind = \"passthrough\"\ninput = \"f1\"\n\n\
         [nodes.rec]\nkind = \"record\"\ninput = \"f2\"\ndir = \"frames\"\n",
    );
    let frames_dir = dir.join("frames");
    let report_path = dir.join("report.json");
    let before = iceoryx2_files(&name);
    let mut monitors = [
        Monitor::new(&graph, &name, "f1"),
        Monitor::new(&graph, &name, "f2"),
    ];
    let duration_s = (60 + rounds * ROUND.as_secs()).to_string();
    let run = Run::start(&graph, &report_path, &["--duration", &duration_s]);
    for node in ["lidar", "f1", "f2", "rec"] {
        wait_for_node(&graph, node);
    }
    std::thread::sleep(Duration::from_millis(1000));

    let files = |dir: &Path| std::fs::read_dir(dir).map_or(0, |d| d.count());
    let mut gaps = Vec::new();
    let kills = (0..rounds).flat_map(|round| {
        ["f1", "f2", "rec"]
            .into_iter()
            .enumerate()
            .map(move |(i, victim)| (round, i, victim))
    });
    let mut round_start = (0, Instant::now());
    for (round, i, victim_name) in kills {
        if round != round_start.0 {
            std::thread::sleep(ROUND.saturating_sub(round_start.1.elapsed()));
            round_start = (round, Instant::now());
        }
        let victim = node_pid(&graph, victim_name).unwrap();
        for m in &mut monitors {
            m.take(Duration::ZERO);
        }
        let recorded = files(&frames_dir);
        kill(Pid::from_raw(victim), Signal::SIGKILL).unwrap();
        let killed = Instant::now();
        // Frames flow again within 1 s: out of the restarted stage (or into its files).
        let flowing = if let Some(m) = monitors.get_mut(i) {
            m.take(Duration::from_millis(30)); // in flight at the kill
            m.first_frame(killed, Duration::from_secs(1))
        } else {
            let mut seen = None;
            while killed.elapsed() < Duration::from_secs(1) {
                if files(&frames_dir) > recorded + 1 {
                    seen = Some(killed.elapsed());
                    break;
                }
                std::thread::sleep(Duration::from_millis(5));
            }
            seen
        };
        let gap =
            flowing.unwrap_or_else(|| panic!("nothing from {victim_name} 1 s after the kill"));
        assert!(node_pid(&graph, victim_name).is_some_and(|p| p != victim));
        eprintln!(
            "round {round}: kill -9 {victim_name}: frames again {:.0} ms later",
            gap.as_secs_f64() * 1e3
        );
        gaps.push(gap);
        std::thread::sleep(Duration::from_millis(700));
    }
    drop(monitors);

    let (code, output) = run.finish(true, Duration::from_secs(5));
    assert_eq!(code, 0, "{output}");
    assert!(
        !output.contains("is hung"),
        "a restart is not a hang: {output}"
    );
    let report = read_report(&report_path);
    for (node, restarts) in [
        ("lidar", 0),
        ("f1", rounds),
        ("f2", rounds),
        ("rec", rounds),
    ] {
        assert_eq!(count(&report, node, "restarts"), restarts, "{node}");
        // `dropped` counts frames a live producer published that a live consumer's
        // buffer lost (gaps in the producer's output index); a restarted producer
        // counts from 0 again, so frames lost with a dead stage are not "dropped".
        assert_eq!(count(&report, node, "dropped"), 0, "{node}: {report:#}");
    }
    // The leaf finished one file per frame. Its report count misses at most the one
    // stats interval (1 s) each killed recorder had not sent yet.
    let produced = count(&report, "lidar", "frames_out");
    let reported = count(&report, "rec", "frames_out");
    let finished = check_recorded_files(&frames_dir) as u64;
    assert!(
        finished >= reported && finished <= reported + rounds * (RATE_HZ + 1),
        "{finished} files, {reported} reported"
    );
    // The file names carry the source's sequence numbers. Between the first and the
    // last frame recorded, frames are missing in exactly one run per kill (those
    // published while that stage was down: at most gap x rate, plus one in its buffer
    // and one in hand), and nowhere else. The rest of `produced - finished` came
    // before the consumers first connected or after SIGTERM reached every node.
    let mut sequences: Vec<u64> = std::fs::read_dir(&frames_dir)
        .unwrap()
        .map(|e| {
            let name = e.unwrap().file_name().to_string_lossy().into_owned();
            name["frame_".len()..]
                .split('_')
                .next()
                .unwrap()
                .parse()
                .unwrap()
        })
        .collect();
    sequences.sort_unstable();
    let runs: Vec<u64> = sequences
        .windows(2)
        .map(|w| w[1] - w[0] - 1)
        .filter(|&missing| missing > 0)
        .collect();
    let (first, last) = (sequences[0], *sequences.last().unwrap());
    eprintln!(
        "kill each: {produced} produced, {finished} recorded; missing runs {runs:?}, \
         {first} before the first, {} after the last",
        produced - 1 - last
    );
    assert_eq!(
        runs.len() as u64,
        3 * rounds,
        "one run of lost frames per kill: {runs:?}"
    );
    let worst = gaps.iter().max().unwrap();
    eprintln!(
        "{} kills: frames again after at most {:.0} ms",
        gaps.len(),
        worst.as_secs_f64() * 1e3
    );
    for (missing, gap) in runs.iter().zip(&gaps) {
        let most = gap.as_secs_f64() * RATE_HZ as f64 + 2.0;
        assert!(*missing as f64 <= most, "{missing} lost in a {gap:?} gap");
    }
    assert_eq!(
        produced - finished,
        first + runs.iter().sum::<u64>() + (produced - 1 - last),
        "every frame not recorded is accounted for"
    );
    assert_no_new_files(&name, &before);
}

#[test]
fn the_recorder_leaves_only_whole_files_after_a_normal_run() {
    let _turn = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    let dir = scratch("faults-record");
    let name = format!("t-record-{}", std::process::id());
    let graph = write_graph(
        &dir,
        &name,
        "frames = 15\n\n[nodes.rec]\nkind = \"record\"\ninput = \"lidar\"\ndir = \"frames\"\n",
    );
    // A half-written frame of an earlier, killed recorder is removed at start.
    std::fs::create_dir_all(dir.join("frames")).unwrap();
    std::fs::write(
        dir.join("frames/.frame_00000099_1.pcd.tmp"),
        "VERSION 0.7\n",
    )
    .unwrap();
    let report_path = dir.join("report.json");
    let run = Run::start(&graph, &report_path, &[]);
    let (code, (output, _)) = run_and_keep_lines(run, Duration::from_secs(20));
    assert_eq!(code, 0, "{output}");
    assert_eq!(count(&read_report(&report_path), "rec", "frames_out"), 15);
    assert_eq!(check_recorded_files(&dir.join("frames")), 15);
}
