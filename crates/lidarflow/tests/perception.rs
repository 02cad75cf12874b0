//! The perception chain as processes: simulated street -> filter -> ground -> cluster
//! -> record, checking what each stage wrote into the frames and the box log.
#![allow(clippy::unwrap_used, clippy::expect_used)]

use std::path::PathBuf;
use std::process::Command;

use lidarflow_cloud::label;
use serde_json::Value;

const LIDARFLOW: &str = env!("CARGO_BIN_EXE_lidarflow");

fn scratch(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("lidarflow-ptest-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

#[test]
fn the_chain_labels_ground_clusters_obstacles_and_logs_their_boxes() {
    let dir = scratch("chain");
    let graph = dir.join("graph.toml");
    std::fs::write(
        &graph,
        format!(
            r#"name = "p-chain-{pid}"

[nodes.lidar]
kind = "velodyne"
model = "VLP-16"
source = "sim://street"
speed = "max"
seconds = 1

[nodes.filter]
kind = "filter"
input = "lidar"
remove_invalid = true
crop_range_m = [1.0, 40]
voxel_m = 0.1

[nodes.ground]
kind = "ground"
input = "filter"
sensor_height_m = 1.73

[nodes.cluster]
kind = "cluster"
input = "ground"
tolerance_m = 0.5

[nodes.rec]
kind = "record"
input = "cluster"
dir = "frames"
"#,
            pid = std::process::id()
        ),
    )
    .unwrap();
    let report = dir.join("report.json");
    let out = Command::new(LIDARFLOW)
        .args([
            "run",
            graph.to_str().unwrap(),
            "--quiet",
            "--report",
            report.to_str().unwrap(),
        ])
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let report: Value = serde_json::from_str(&std::fs::read_to_string(&report).unwrap()).unwrap();
    for stage in report["stages"].as_array().unwrap() {
        assert_eq!(stage["dropped"], 0, "batch mode drops nothing: {stage}");
        assert_eq!(stage["errors"], 0, "{stage}");
    }

    let frames_dir = dir.join("frames");
    let mut pcds: Vec<_> = std::fs::read_dir(&frames_dir)
        .unwrap()
        .map(|e| e.unwrap().path())
        .filter(|p| p.extension().is_some_and(|x| x == "pcd"))
        .collect();
    pcds.sort();
    assert!(pcds.len() >= 9, "1 s at 10 Hz: {}", pcds.len());
    let lines: Vec<Value> = std::fs::read_to_string(frames_dir.join("boxes.jsonl"))
        .unwrap()
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect();
    assert_eq!(lines.len(), pcds.len(), "one box line per frame");

    for (path, line) in pcds.iter().zip(&lines) {
        let cloud = lidarflow_files::pcd::decode(&std::fs::read(path).unwrap()).unwrap();
        assert_eq!(line["sequence"].as_u64(), cloud.sequence);
        assert_eq!(line["boxes_received"], true);
        let points = &cloud.points;
        // The filter ran: nothing nearer than 1 m or farther than 40 m survives (a
        // 10 cm voxel's centroid may sit up to its diagonal, 0.18 m, off the crop).
        assert!(points.iter().all(|p| (0.8..=40.2).contains(&p.range_m())));
        // The ground stage labelled every point one way or the other; a street scan
        // within 40 m is about a quarter road and sidewalk (the rest: facades, cars,
        // trees), which the segmenter's own tests score against the ground truth.
        let ground = points.iter().filter(|p| p.label == label::GROUND).count();
        let obstacles = points
            .iter()
            .filter(|p| p.label == label::NOT_GROUND)
            .count();
        assert_eq!(ground + obstacles, points.len(), "every point labelled");
        assert!(
            ground > points.len() / 10 && obstacles > 100,
            "{ground} ground, {obstacles} not"
        );
        // Cluster ids only on obstacle points, and exactly the boxes' ids.
        assert!(points
            .iter()
            .all(|p| p.cluster == 0 || p.label == label::NOT_GROUND));
        let boxes = line["boxes"].as_array().unwrap();
        assert!(
            boxes.len() >= 3,
            "a street has cars, poles, trees: {}",
            boxes.len()
        );
        let max_id = points.iter().map(|p| p.cluster).max().unwrap_or(0);
        assert_eq!(usize::from(max_id), boxes.len());
        for b in boxes {
            let id = b["id"].as_u64().unwrap() as u16;
            let members = points.iter().filter(|p| p.cluster == id).count();
            assert_eq!(b["points"].as_u64(), Some(members as u64), "box {id}");
            let c = b["centroid"].as_array().unwrap();
            let lo = b["aabb_min"].as_array().unwrap();
            let hi = b["aabb_max"].as_array().unwrap();
            for axis in 0..3 {
                let (c, lo, hi) = (
                    c[axis].as_f64().unwrap(),
                    lo[axis].as_f64().unwrap(),
                    hi[axis].as_f64().unwrap(),
                );
                assert!(lo <= c + 1e-4 && c <= hi + 1e-4, "centroid inside its box");
            }
        }
    }
}
