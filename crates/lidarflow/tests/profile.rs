//! `lidarflow profile` as a user runs it: the simulated street through the perception
//! chain as processes, the files it writes, its exit status as a CI gate, `--compare`.
#![allow(clippy::unwrap_used, clippy::expect_used)]

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

use serde_json::Value;

const LIDARFLOW: &str = env!("CARGO_BIN_EXE_lidarflow");

fn scratch(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("lidarflow-prof-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

/// The perception chain on a live-sensor source (profile replaces it), with
/// `ground_budget_ms` on the ground stage.
fn write_graph(dir: &Path, name: &str, ground_budget_ms: f64) -> PathBuf {
    let graph = dir.join("graph.toml");
    std::fs::write(
        &graph,
        format!(
            r#"name = "{name}-{pid}"
end_to_end_budget_ms = 1000

[nodes.lidar]
kind = "velodyne"
model = "VLP-16"
source = "udp://0.0.0.0:2368"
sensor_address = "192.168.1.201"
return_mode = "strongest"

[nodes.filter]
kind = "filter"
input = "lidar"
remove_invalid = true
crop_range_m = [0.5, 60]
budget_ms = 1000

[nodes.ground]
kind = "ground"
input = "filter"
budget_ms = {ground_budget_ms}

[nodes.cluster]
kind = "cluster"
input = "ground"
tolerance_m = 0.4
min_cluster_points = 3
budget_ms = 1000
"#,
            pid = std::process::id()
        ),
    )
    .unwrap();
    graph
}

fn profile(graph: &Path, out: &Path, extra: &[&str]) -> Output {
    let output = Command::new(LIDARFLOW)
        .arg("profile")
        .arg(graph)
        .args([
            "--sim", "street", "--frames", "30", "--speed", "max", "--quiet",
        ])
        .arg("--out")
        .arg(out)
        .args(extra)
        .output()
        .unwrap();
    eprintln!(
        "stdout:\n{}\nstderr:\n{}",
        String::from_utf8_lossy(&output.stdout),
        String::from_utf8_lossy(&output.stderr)
    );
    output
}

fn read_json(path: &Path) -> Value {
    serde_json::from_str(&std::fs::read_to_string(path).unwrap()).unwrap()
}

#[test]
fn profile_writes_the_reports_and_its_exit_status_gates_on_budgets() {
    let dir = scratch("gate");
    let graph = write_graph(&dir, "prof-ok", 1000.0);
    let out = dir.join("ok");
    let run = profile(&graph, &out, &[]);
    assert_eq!(run.status.code(), Some(0), "every budget held");
    let stdout = String::from_utf8_lossy(&run.stdout);
    assert!(stdout.contains("queue99") && stdout.contains("every budget held"));

    let report = read_json(&out.join("report.json"));
    let stages = report["stages"].as_array().unwrap();
    let names: Vec<_> = stages.iter().map(|s| s["name"].as_str().unwrap()).collect();
    assert_eq!(names, ["lidar", "filter", "ground", "cluster"]);
    for s in stages {
        assert_eq!(s["frames_out"], 30, "--frames 30 reaches every stage: {s}");
        assert_eq!(s["processing"]["count"], 30);
        assert!(s["cpu_s"].as_f64().unwrap() > 0.0, "{s}");
        assert!(s["max_rss_mb"].as_f64().unwrap() > 1.0, "{s}");
        assert_eq!(s["blocks"].as_array().unwrap().len(), 10);
        let consumer = s["input"].is_string();
        assert_eq!(
            s["queueing"].is_object(),
            consumer,
            "queueing for consumers only: {s}"
        );
    }
    assert!(report["machine"]["cores"].as_u64().unwrap() >= 1);
    assert!(!report["machine"]["cpu_model"].as_str().unwrap().is_empty());
    let driver = std::fs::read_to_string("/sys/devices/system/cpu/cpuidle/current_driver")
        .unwrap_or_default();
    assert_eq!(report["machine"]["cpuidle_driver"], driver.trim());
    assert!(report["machine"]["cpu_latency_us"].is_null(), "none held");
    assert_eq!(report["machine"]["simd"], lidarflow_cloud::simd::level());
    assert_eq!(report["input"], "sim://street");
    assert_eq!(report["verdict"]["passed"], true);
    assert!(report["real_time_multiple"].as_f64().unwrap() > 0.0);

    // The end-to-end path and its per-frame split: each frame's waits and processing
    // add up to its age at the leaf (the source's own publish is the small rest).
    let path = &report["paths"][0];
    let nodes: Vec<_> = path["nodes"]
        .as_array()
        .unwrap()
        .iter()
        .map(|n| n.as_str().unwrap())
        .collect();
    assert_eq!(nodes, ["lidar", "filter", "ground", "cluster"]);
    assert_eq!(path["end_to_end"]["count"], 30);
    let breakdown = path["breakdown"].as_array().unwrap();
    let labels: Vec<_> = breakdown
        .iter()
        .map(|b| b["label"].as_str().unwrap())
        .collect();
    assert_eq!(&labels[..4], ["mean", "p50", "p90", "p99"]);
    assert_eq!(labels.iter().filter(|l| l.starts_with("worst")).count(), 5);
    for b in breakdown {
        let parts: f64 = b["parts"]
            .as_array()
            .unwrap()
            .iter()
            .map(|p| p["queue_ms"].as_f64().unwrap() + p["processing_ms"].as_f64().unwrap())
            .sum();
        let age = b["age_ms"].as_f64().unwrap();
        assert!(parts <= age + 0.01 && age - parts < 1.0, "{b}");
    }
    let worst = breakdown[4]["age_ms"].as_f64().unwrap();
    assert!((worst - path["end_to_end"]["max_ms"].as_f64().unwrap()).abs() < 0.1);

    // Per-frame records: one row per stage and frame; the HTML is self-contained.
    let csv = std::fs::read_to_string(out.join("frames.csv")).unwrap();
    assert_eq!(csv.lines().count(), 1 + 4 * 30);
    let html = std::fs::read_to_string(out.join("report.html")).unwrap();
    assert!(
        html.matches("<svg").count() > 4 * 2,
        "timeline + histogram per stage, a bar chart per path"
    );
    assert!(html.contains("budget"));
    assert!(!html.contains("<script") && !html.contains("http://") && !html.contains("https://"));
    // The graph as run: the live source replaced by the simulator, paths re-based.
    let ran = std::fs::read_to_string(out.join("graph.toml")).unwrap();
    assert!(
        ran.contains("sim://street") && ran.contains("base_dir") && !ran.contains("sensor_address")
    );

    // A ground budget no frame can hold: exit 1, said per stage; allowed misses: exit 0.
    let tight = write_graph(&dir, "prof-tight", 0.001);
    let missed = profile(&tight, &dir.join("tight"), &[]);
    assert_eq!(missed.status.code(), Some(1));
    let stdout = String::from_utf8_lossy(&missed.stdout);
    assert!(stdout.contains("BUDGET MISSED: ground"), "{stdout}");
    let tight_report = read_json(&dir.join("tight/report.json"));
    assert_eq!(tight_report["verdict"]["passed"], false);
    assert_eq!(tight_report["stages"][2]["misses"], 30);
    let allowed = profile(&tight, &dir.join("allowed"), &["--allow-miss", "100%"]);
    assert_eq!(allowed.status.code(), Some(0));

    // --compare: a report against itself is no change; against one whose ground stage
    // took 50 % longer overall and longer than A's slowest block in every block (a
    // shift no noise explains), "SLOWER" and exit 1.
    let a = out.join("report.json");
    let same = Command::new(LIDARFLOW)
        .args(["profile", "--compare"])
        .arg(&a)
        .arg(&a)
        .output()
        .unwrap();
    assert_eq!(
        same.status.code(),
        Some(0),
        "{}",
        String::from_utf8_lossy(&same.stdout)
    );
    assert!(String::from_utf8_lossy(&same.stdout).contains("no stage got clearly slower"));
    let mut slower = read_json(&a);
    let ground = &mut slower["stages"][2];
    for key in ["p50_ms", "p99_ms"] {
        let v = ground["processing"][key].as_f64().unwrap();
        ground["processing"][key] = Value::from(v * 1.5);
    }
    for key in ["p50_ms", "p99_ms"] {
        let blocks = ground["blocks"].as_array_mut().unwrap();
        let slowest = blocks
            .iter()
            .map(|b| b[key].as_f64().unwrap())
            .fold(0.0, f64::max);
        for (i, block) in blocks.iter_mut().enumerate() {
            block[key] = Value::from(slowest * 1.5 + i as f64 * 0.01);
        }
    }
    // B also held the CPUs awake and ran without SIMD: compare says both.
    slower["machine"]["cpu_latency_us"] = Value::from(0);
    slower["machine"]["simd"] = Value::from("baseline");
    let b = dir.join("slower.json");
    std::fs::write(&b, slower.to_string()).unwrap();
    let cmp = Command::new(LIDARFLOW)
        .args(["profile", "--compare"])
        .arg(&a)
        .arg(&b)
        .output()
        .unwrap();
    let text = String::from_utf8_lossy(&cmp.stdout);
    assert_eq!(cmp.status.code(), Some(1), "{text}");
    assert!(text.contains("SLOWER: ground"), "{text}");
    assert!(
        text.contains("note: A held no CPU wake-up limit, B a 0 us"),
        "{text}"
    );
    let a_simd = lidarflow_cloud::simd::level();
    assert_eq!(
        text.contains(&format!(
            "note: A's hot loops ran with SIMD {a_simd}, B's with baseline"
        )),
        a_simd != "baseline",
        "{text}"
    );
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn profile_refuses_bad_input_with_exit_status_2() {
    let dir = scratch("bad");
    let typo = dir.join("typo.toml");
    std::fs::write(&typo, "name = \"t\"\n[nodes.a]\nkind = \"synthetc\"\n").unwrap();
    let out = Command::new(LIDARFLOW)
        .args(["profile"])
        .arg(&typo)
        .arg("--out")
        .arg(dir.join("o"))
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(2));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("typo.toml:3:"), "{err}");

    let synthetic = dir.join("syn.toml");
    std::fs::write(
        &synthetic,
        "name = \"s\"\n[nodes.a]\nkind = \"synthetic\"\n",
    )
    .unwrap();
    let out = Command::new(LIDARFLOW)
        .args(["profile"])
        .arg(&synthetic)
        .args(["--pcap", "/nonexistent.pcap", "--out"])
        .arg(dir.join("o"))
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&out.stderr)
        .contains("--pcap/--sim feed the graph's sensor source"));

    let missing = Command::new(LIDARFLOW)
        .args([
            "profile",
            "--compare",
            "/nonexistent/a.json",
            "/nonexistent/b.json",
        ])
        .output()
        .unwrap();
    assert_eq!(missing.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&missing.stderr).contains("cannot read /nonexistent/a.json"));
    let _ = std::fs::remove_dir_all(&dir);
}
