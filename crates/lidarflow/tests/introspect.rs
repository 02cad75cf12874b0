//! `lidarflow list`, `echo` and `hz` against a running graph: what they print matches
//! the graph's processes, its frames and its rate; a stopped or killed launcher shows.
#![allow(clippy::unwrap_used, clippy::expect_used)]

use std::path::Path;
use std::process::{Child, Command, Output, Stdio};
use std::time::{Duration, Instant};

use crate::common::{graph_file, node_pid, scratch, succeed, wait_for_node, LIDARFLOW};
use serde_json::Value;

/// `lidarflow ARGS` with the test's runtime folder.
fn lidarflow(runtime: &Path, args: &[&str]) -> Output {
    Command::new(LIDARFLOW)
        .env("LIDARFLOW_RUNTIME_DIR", runtime)
        .args(args)
        .output()
        .unwrap()
}

fn stdout(out: &Output) -> String {
    assert!(
        out.status.success(),
        "{}\n{}",
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
    String::from_utf8_lossy(&out.stdout).into_owned()
}

/// `lidarflow list --json`'s entry for graph `name`, once the launcher has written it.
fn listed(runtime: &Path, name: &str) -> Option<Value> {
    let list: Value =
        serde_json::from_str(&stdout(&lidarflow(runtime, &["list", "--json"]))).unwrap();
    list["graphs"]
        .as_array()
        .unwrap()
        .iter()
        .find(|g| g["graph"] == name)
        .cloned()
}

fn start(runtime: &Path, graph: &Path) -> Child {
    Command::new(LIDARFLOW)
        .env("LIDARFLOW_RUNTIME_DIR", runtime)
        .arg("run")
        .arg(graph)
        .args(["--duration", "20", "--quiet"])
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .unwrap()
}

#[test]
fn list_echo_and_hz_describe_a_running_graph() {
    let dir = scratch("introspect");
    let runtime = dir.join("run");
    let (name, graph) = graph_file(
        &dir,
        "introspect",
        "[nodes.src]\nkind = \"synthetic\"\nrate_hz = 20\nrings = 16\ncolumns = 500\n\n\
         [nodes.relay]\nkind = \"passthrough\"\ninput = \"src\"\n",
    );
    let mut launcher = start(&runtime, &graph);
    let src_pid = wait_for_node(&graph, "src");
    let relay_pid = wait_for_node(&graph, "relay");
    let deadline = Instant::now() + Duration::from_secs(10);
    let status = loop {
        if let Some(status) =
            listed(&runtime, &name).filter(|s| s["nodes"][0]["rate_hz"].as_f64() > Some(0.0))
        {
            break status;
        }
        assert!(
            Instant::now() < deadline,
            "the launcher never wrote its status"
        );
        std::thread::sleep(Duration::from_millis(200));
    };
    assert_eq!(status["launcher_pid"], launcher.id());
    assert_eq!(status["launcher_alive"], true);
    assert_eq!(
        Path::new(status["graph_file"].as_str().unwrap()),
        std::fs::canonicalize(&graph).unwrap()
    );
    let nodes = status["nodes"].as_array().unwrap();
    assert_eq!(nodes.len(), 2);
    for (node, pid, kind, input) in [
        (&nodes[0], src_pid, "synthetic", Value::Null),
        (&nodes[1], relay_pid, "passthrough", Value::from("src")),
    ] {
        assert_eq!(node["pid"], pid, "{node}");
        assert_eq!(node["kind"], kind);
        assert_eq!(node["input"], input);
        assert_eq!(node["state"], "running");
        assert_eq!(node["restarts"], 0);
        let topic = format!("lidarflow/{name}/{}/points", node["name"].as_str().unwrap());
        assert_eq!(node["topic"], topic.as_str());
    }
    // The table names the graph, every node and its pid.
    let table = stdout(&lidarflow(&runtime, &["list"]));
    assert!(
        table.contains(&format!("graph {name}  launcher pid {}", launcher.id())),
        "{table}"
    );
    assert!(
        table
            .lines()
            .any(|l| l.contains("relay") && l.contains(&relay_pid.to_string())),
        "{table}"
    );

    // echo, by graph name: consecutive frames of the synthetic sensor's size, young.
    let echoed = stdout(&lidarflow(
        &runtime,
        &["echo", &name, "relay", "--count", "5"],
    ));
    let lines: Vec<&str> = echoed.lines().collect();
    assert_eq!(lines.len(), 5, "{echoed}");
    let field = |line: &str, key: &str| -> f64 {
        let mut words = line.split_whitespace();
        words.find(|w| *w == key).unwrap();
        words.next().unwrap().parse().unwrap()
    };
    // Consecutive, or the gap is the "frames missed" echo reports (a monitor's buffer
    // is small and a loaded machine can deschedule it): every frame is accounted for.
    let missed = |line: &str| -> f64 {
        line.split("  (")
            .nth(1)
            .map_or(0.0, |rest| rest.split(' ').next().unwrap().parse().unwrap())
    };
    let sequences: Vec<f64> = lines.iter().map(|l| field(l, "seq")).collect();
    for (pair, line) in sequences.windows(2).zip(&lines[1..]) {
        assert_eq!(pair[1], pair[0] + 1.0 + missed(line), "{echoed}");
    }
    // The synthetic sensor casts the same room every frame.
    let scanner = lidarflow_sim::Scanner {
        rings: 16,
        columns: 500,
        min_elevation_deg: lidarflow_sim::VLP16_ELEVATION_DEG.0,
        max_elevation_deg: lidarflow_sim::VLP16_ELEVATION_DEG.1,
        period_ns: 50_000_000,
    };
    let mut cast = Vec::new();
    scanner.cast(&lidarflow_sim::Room::default(), &mut cast);
    assert!(!cast.is_empty());
    assert!(
        lines
            .iter()
            .all(|l| field(l, "points") == cast.len() as f64),
        "{} points: {echoed}",
        cast.len()
    );
    assert!(lines.iter().all(|l| field(l, "age") < 1000.0), "{echoed}");
    assert!(lines.iter().all(|l| field(l, "stages") == 2.0), "{echoed}");

    // hz, by graph file: the configured 20 Hz.
    let rates = stdout(&lidarflow(
        &runtime,
        &["hz", graph.to_str().unwrap(), "src", "--duration", "3.5"],
    ));
    let last = rates.lines().last().unwrap();
    let hz = field(last, "rate");
    // 20 Hz; a source on a loaded machine resumes from "now" after a stall rather than
    // bursting, so it can run slower, never faster. Wide enough not to flake, narrow
    // enough to catch a window counted twice (40) or a gap too many (10).
    assert!((15.0..=21.0).contains(&hz), "{rates}");

    // Mistakes get one line and exit 2.
    let wrong = lidarflow(&runtime, &["echo", &name, "nope"]);
    assert_eq!(wrong.status.code(), Some(2));
    assert!(
        String::from_utf8_lossy(&wrong.stderr).contains("has no node `nope` (nodes: src, relay)")
    );
    let unknown = lidarflow(&runtime, &["hz", "no-such-graph", "src"]);
    assert_eq!(unknown.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&unknown.stderr).contains(&format!("running: {name}")));

    // A launcher killed with -9 leaves its status behind: shown as gone.
    let _ = Command::new("kill")
        .args(["-KILL", &launcher.id().to_string()])
        .status();
    launcher.wait().unwrap();
    let gone = listed(&runtime, &name).unwrap();
    assert_eq!(gone["launcher_alive"], false);
    assert!(stdout(&lidarflow(&runtime, &["list"])).contains("launcher gone"));
    // Its children follow it (parent-death signal); the next run replaces the status,
    // and a clean stop removes it.
    let deadline = Instant::now() + Duration::from_secs(5);
    while node_pid(&graph, "src").is_some() || node_pid(&graph, "relay").is_some() {
        assert!(Instant::now() < deadline, "children outlived the launcher");
        std::thread::sleep(Duration::from_millis(50));
    }
    let mut again = start(&runtime, &graph);
    wait_for_node(&graph, "relay");
    let deadline = Instant::now() + Duration::from_secs(10);
    while listed(&runtime, &name).is_none_or(|s| s["launcher_pid"] != again.id()) {
        assert!(
            Instant::now() < deadline,
            "the second launcher never wrote its status"
        );
        std::thread::sleep(Duration::from_millis(200));
    }
    let _ = Command::new("kill")
        .args(["-TERM", &again.id().to_string()])
        .status();
    assert!(again.wait().unwrap().success());
    assert!(listed(&runtime, &name).is_none());
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn logs_filter_by_level_and_come_as_json_on_request() {
    let dir = scratch("logs");
    // A 0.001 ms budget: the relay warns about misses; the run's end is info.
    let (_, graph) = graph_file(
        &dir,
        "logs",
        "[nodes.src]\nkind = \"synthetic\"\nframes = 20\nrate_hz = 20\n\n\
         [nodes.relay]\nkind = \"passthrough\"\ninput = \"src\"\nbudget_ms = 0.001\nwork_ms = 0.1\n",
    );
    let run = |env: &[(&str, &str)]| {
        let out = succeed(
            Command::new(LIDARFLOW)
                .envs(env.iter().copied())
                .arg("run")
                .arg(&graph)
                .arg("--quiet"),
        );
        String::from_utf8_lossy(&out.stderr).into_owned()
    };
    let miss = "[relay] ";
    let text = run(&[]);
    assert!(
        text.lines()
            .any(|l| l.starts_with(miss) && l.contains("over the 0.00 ms budget")),
        "{text}"
    );

    let json = run(&[("LIDARFLOW_LOG_FORMAT", "json")]);
    let events: Vec<Value> = json
        .lines()
        .filter(|l| l.starts_with('{'))
        .map(|l| serde_json::from_str(l).unwrap_or_else(|e| panic!("{e}: {l}")))
        .collect();
    let budget = events
        .iter()
        .find(|e| {
            e["fields"]["message"]
                .as_str()
                .is_some_and(|m| m.starts_with(miss))
        })
        .unwrap_or_else(|| panic!("no budget warning in {json}"));
    assert_eq!(budget["level"], "WARN");
    assert!(budget["timestamp"]
        .as_str()
        .is_some_and(|t| t.starts_with("20")));
    assert!(
        !json.lines().any(|l| l.starts_with(miss)),
        "a text line in JSON mode: {json}"
    );

    let quiet = run(&[("LIDARFLOW_LOG", "error")]);
    assert!(
        !quiet.contains(miss),
        "warnings pass an error filter: {quiet}"
    );
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn the_systemd_unit_uses_only_commands_and_options_that_exist() {
    let unit = std::fs::read_to_string(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../../deploy/lidarflow@.service"
    ))
    .unwrap();
    let mut checked = 0;
    for line in unit.lines().filter(|l| l.starts_with("ExecStart")) {
        let command = line.split_once('=').unwrap().1;
        let mut words = command.split_whitespace();
        assert_eq!(words.next(), Some("/usr/local/bin/lidarflow"), "{line}");
        let sub = words.next().unwrap();
        let help = Command::new(LIDARFLOW)
            .args([sub, "--help"])
            .output()
            .unwrap();
        assert!(
            help.status.success(),
            "`lidarflow {sub}` does not exist: {line}"
        );
        let help = String::from_utf8_lossy(&help.stdout);
        for flag in words.filter(|w| w.starts_with("--")) {
            assert!(
                help.contains(flag),
                "`lidarflow {sub}` has no {flag}: {line}"
            );
        }
        checked += 1;
    }
    assert_eq!(checked, 2, "ExecStartPre (check) and ExecStart (run)");
    for setting in ["RemoveIPC=no", "KillSignal=SIGTERM", "Restart=on-failure"] {
        assert!(unit.lines().any(|l| l == setting), "{setting}");
    }
}
