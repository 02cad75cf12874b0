//! Soak: a simulated drive replayed in a loop at recorded pace through the full graph
//! (decoder -> filter -> ground -> cluster, filter -> mapper), one process per node,
//! with every process's memory and file descriptors and the graph's shared memory
//! sampled into the report: they stay flat, and frames keep flowing.
//!
//! CI runs 60 s sampled every second; the long version is an hour at the default 5 s:
//! `LIDARFLOW_SOAK_SECONDS=3600 cargo test --release -p lidarflow --test e2e soak:: -- --nocapture`.
#![allow(clippy::unwrap_used, clippy::expect_used)]

use std::process::Command;

use crate::common::{graph_file, read_report, scratch, stage, succeed, LIDARFLOW};

const NODES: [&str; 5] = ["lidar", "filter", "ground", "cluster", "mapper"];

#[test]
fn a_looping_replay_through_the_full_graph_keeps_memory_descriptors_and_shm_flat() {
    let seconds: f64 = std::env::var("LIDARFLOW_SOAK_SECONDS").map_or(60.0, |s| {
        s.parse().expect("LIDARFLOW_SOAK_SECONDS: seconds")
    });
    let sample_every_s = if seconds > 600.0 { 5.0 } else { 1.0 };
    let dir = scratch("soak");
    // 12 s of street: the replay loops five times a minute.
    succeed(
        Command::new(LIDARFLOW)
            .args(["sim", "--seconds", "12", "--out"])
            .arg(dir.join("sim")),
    );
    let (_, graph) = graph_file(
        &dir,
        "soak",
        r#"[nodes.lidar]
kind = "velodyne"
model = "VLP-16"
source = "pcap://sim/capture.pcap"
loop = true

[nodes.filter]
kind = "filter"
input = "lidar"
crop_range_m = [0.5, 60]
voxel_m = 0.1

[nodes.ground]
kind = "ground"
input = "filter"

[nodes.cluster]
kind = "cluster"
input = "ground"

[nodes.mapper]
kind = "mapper"
input = "filter"
"#,
    );
    let report_path = dir.join("report.json");
    let out = Command::new(LIDARFLOW)
        .arg("run")
        .arg(&graph)
        .args(["--duration", &seconds.to_string()])
        .args(["--sample-every", &sample_every_s.to_string()])
        .arg("--report")
        .arg(&report_path)
        .arg("--quiet")
        .output()
        .unwrap();
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success(),
        "{stdout}\n{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let report = read_report(&report_path);
    let resources = &report["resources"];
    let verdict = resources["verdict"].as_str().unwrap();
    eprintln!("{stdout}");
    for p in resources["processes"].as_array().unwrap() {
        eprintln!(
            "{:8} rss kB first {} early {} late {} max {}; fds {} -> {}",
            p["name"].as_str().unwrap(),
            p["rss_kb"]["first"],
            p["rss_kb"]["early"],
            p["rss_kb"]["late"],
            p["rss_kb"]["max"],
            p["fds"]["first"],
            p["fds"]["last"]
        );
    }
    eprintln!("shm bytes {}", resources["shm_bytes"]);
    assert!(
        stdout.contains(&format!("resources: {verdict}")),
        "{stdout}"
    );
    assert_eq!(resources["flat"], true, "{verdict}: {resources:#}");

    let samples = resources["samples"].as_array().unwrap();
    let expected = (seconds / sample_every_s) as usize;
    assert!(samples.len() + 2 >= expected, "{} samples", samples.len());
    // Every node and the launcher ran through every sample (nothing died and restarted).
    for s in samples {
        let processes = s["processes"].as_array().unwrap();
        assert_eq!(processes.len(), NODES.len() + 1);
        assert!(
            processes.iter().all(|p| p["rss_kb"].as_u64().unwrap() > 0),
            "{s}"
        );
    }
    // The topics' shared memory is mapped from the first sample on and never changes.
    let shm = &resources["shm_bytes"];
    assert!(shm["first"].as_u64().unwrap() > 1 << 20, "{shm}");
    assert_eq!(shm["first"], shm["max"], "{shm}");
    assert_eq!(shm["first"], shm["last"], "{shm}");

    // Frames flowed the whole time at the sensor's 10 Hz, through every stage.
    let produced = stage(&report, "lidar")["frames_out"].as_u64().unwrap();
    assert!(
        produced as f64 >= seconds * 10.0 * 0.9,
        "{produced} frames in {seconds} s"
    );
    // Every frame a stage's input sent reached it or was counted as dropped there (a
    // busy machine may make a stage drop; it may not make a frame vanish), up to the
    // few still queued when the graph stopped.
    for name in NODES {
        let s = stage(&report, name);
        assert_eq!(s["restarts"], 0, "{name}: {s}");
        assert_eq!(s["errors"], 0, "{name}: {s}");
        let input = match name {
            "lidar" => continue,
            "filter" => "lidar",
            "ground" | "mapper" => "filter",
            _ => "ground",
        };
        let sent = stage(&report, input)["frames_out"].as_u64().unwrap();
        let seen = s["frames_in"].as_u64().unwrap() + s["dropped"].as_u64().unwrap();
        assert!(
            seen + 5 >= sent && seen <= sent,
            "{name}: {seen} of the {sent} frames {input} sent"
        );
    }
    let _ = std::fs::remove_dir_all(&dir);
}
