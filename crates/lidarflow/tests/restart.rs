//! What a restarted stage keeps: a recorder killed with `kill -9` and restarted by the
//! launcher keeps the `boxes.jsonl` lines it had written, and appends whole lines after
//! them; a mapper killed mid-drive leaves its map checkpoint, and its successor carries
//! the trajectory on in the same map frame after a gap line; and what the recorder's
//! `fsync` key costs per frame (`measure_record_fsync_cost`, run by
//! hand: `cargo test --release -p lidarflow --test e2e restart::measure -- --ignored --nocapture`).
#![allow(clippy::unwrap_used, clippy::expect_used)]

use std::path::Path;
use std::process::Child;
use std::sync::Mutex;
use std::time::{Duration, Instant};

use lidarflow_register::{traj, Pose};
use nix::sys::signal::{kill, Signal};
use nix::unistd::Pid;
use serde_json::Value;

use crate::common;
use crate::common::{graph_file, node_pid, read_report, scratch, stage, wait_for_node};

/// The tests run whole graphs on a 2-core machine: one at a time.
static SERIAL: Mutex<()> = Mutex::new(());

/// SIGTERM, then the exit code and stderr (the launcher stops within 2 s).
fn stop(child: Child) -> (i32, String) {
    kill(Pid::from_raw(child.id() as i32), Signal::SIGTERM).unwrap();
    let out = child.wait_with_output().unwrap();
    (
        out.status.code().unwrap_or(-1),
        String::from_utf8_lossy(&out.stderr).into_owned(),
    )
}

/// Waits up to `limit` for `what` to hold.
fn wait_until(limit: Duration, what: &str, mut done: impl FnMut() -> bool) {
    let start = Instant::now();
    while !done() {
        assert!(start.elapsed() < limit, "{what}: not within {limit:?}");
        std::thread::sleep(Duration::from_millis(20));
    }
}

/// The sequence numbers of the whole lines of `boxes.jsonl` (each must parse); a half
/// last line fails when `strict`, and is left out otherwise.
fn box_sequences(path: &Path, strict: bool) -> Vec<u64> {
    let mut text = std::fs::read_to_string(path).unwrap_or_default();
    if strict {
        assert!(text.is_empty() || text.ends_with('\n'), "a half last line");
    }
    text.truncate(text.rfind('\n').map_or(0, |at| at + 1));
    text.lines()
        .map(|l| {
            let v: Value = serde_json::from_str(l).unwrap_or_else(|e| panic!("{l:?}: {e}"));
            v["sequence"].as_u64().unwrap()
        })
        .collect()
}

#[test]
fn a_killed_recorder_keeps_the_box_lines_it_wrote_before_the_kill() {
    let _turn = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    let dir = scratch("restart-record");
    let (_, graph) = graph_file(
        &dir,
        "t-rec-restart",
        "\n[nodes.lidar]\nkind = \"synthetic\"\nrate_hz = 20\nrings = 8\ncolumns = 360\n\n\
         [nodes.cluster]\nkind = \"cluster\"\ninput = \"lidar\"\n\n\
         [nodes.rec]\nkind = \"record\"\ninput = \"cluster\"\ndir = \"frames\"\nevery = 10\n",
    );
    let boxes = dir.join("frames/boxes.jsonl");
    // A line a previous recorder was killed in the middle of: cut back at start.
    std::fs::create_dir_all(dir.join("frames")).unwrap();
    std::fs::write(
        &boxes,
        "{\"sequence\":7,\"first_point_ns\":1,\"boxes_received\":true,\"boxes\":[]}\n{\"seq",
    )
    .unwrap();
    let report_path = dir.join("report.json");
    let run = common::start_run(&graph, &report_path, &[]);
    let victim = wait_for_node(&graph, "rec");
    // 20 Hz: 20 lines take a second; allow a loaded machine ten.
    wait_until(Duration::from_secs(10), "20 box lines", || {
        box_sequences(&boxes, false).len() >= 21
    });
    kill(Pid::from_raw(victim), Signal::SIGKILL).unwrap();
    let before = box_sequences(&boxes, false);
    wait_until(Duration::from_secs(5), "a new recorder", || {
        node_pid(&graph, "rec").is_some_and(|p| p != victim)
    });
    wait_until(Duration::from_secs(10), "20 more box lines", || {
        box_sequences(&boxes, false).len() >= before.len() + 20
    });
    let (code, log) = stop(run);
    assert_eq!(code, 0, "{log}");
    assert!(
        log.contains("boxes.jsonl: cut 5 bytes of a half-written last line"),
        "{log}"
    );
    let after = box_sequences(&boxes, true);
    assert_eq!(
        after[..before.len()],
        before[..],
        "the lines from before the kill are all there, unchanged"
    );
    assert_eq!(after[0], 7, "and the earlier run's whole line");
    // The restarted recorder carries on: its lines follow the old ones, frames in order
    // with one run missing (those published while it was down).
    let new = &after[before.len()..];
    assert!(new[0] > *before.last().unwrap(), "{before:?} then {new:?}");
    assert!(after[1..].windows(2).all(|w| w[1] > w[0]), "{after:?}");
    let gaps = after[1..].windows(2).filter(|w| w[1] != w[0] + 1).count();
    assert!(gaps <= 1, "one gap, at the kill: {after:?}");
    let report = read_report(&report_path);
    assert_eq!(stage(&report, "rec")["restarts"], 1, "{report:#}");
}

/// p50 and p99 of the recorder's per-frame time with each `fsync`, on the disk the
/// scratch folder is on (the temporary folder; set TMPDIR to measure another disk).
#[test]
#[ignore = "a measurement: run by hand with --nocapture"]
fn measure_record_fsync_cost() {
    let _turn = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    for fsync in ["\"never\"", "10", "\"frame\""] {
        let dir = scratch("restart-fsync");
        let (_, graph) = graph_file(
            &dir,
            "t-fsync",
            &format!(
                "\n[nodes.lidar]\nkind = \"synthetic\"\nrate_hz = 10\nframes = 150\n\n\
                 [nodes.cluster]\nkind = \"cluster\"\ninput = \"lidar\"\n\n\
                 [nodes.rec]\nkind = \"record\"\ninput = \"cluster\"\ndir = \"frames\"\n\
                 fsync = {fsync}\n"
            ),
        );
        let report_path = dir.join("report.json");
        let out = common::start_run(&graph, &report_path, &[])
            .wait_with_output()
            .unwrap();
        assert!(
            out.status.success(),
            "{}",
            String::from_utf8_lossy(&out.stderr)
        );
        let report = read_report(&report_path);
        let p = &stage(&report, "rec")["processing"];
        let frame_bytes = std::fs::read_dir(dir.join("frames"))
            .unwrap()
            .filter_map(|e| e.ok())
            .find(|e| e.file_name().to_string_lossy().ends_with(".pcd"))
            .map_or(0, |e| e.metadata().unwrap().len());
        eprintln!(
            "fsync = {fsync:<8} frames {:>4}  p50 {:>7.3} ms  p99 {:>7.3} ms  max {:>7.3} ms  ({} kB per frame file)",
            p["count"],
            p["p50_ms"].as_f64().unwrap(),
            p["p99_ms"].as_f64().unwrap(),
            p["max_ms"].as_f64().unwrap(),
            frame_bytes / 1000
        );
    }
}

/// The truth at `t` (interpolated), if `t` is within it.
fn truth_at(truth: &[(u64, Pose)], t: u64) -> Option<Pose> {
    traj::associate(&[(t, Pose::IDENTITY)], truth)
        .first()
        .map(|(_, _, g)| *g)
}

fn distance_m(a: &Pose, b: &Pose) -> f64 {
    (0..3)
        .map(|i| (a.translation_m[i] - b.translation_m[i]).powi(2))
        .sum::<f64>()
        .sqrt()
}

#[test]
fn a_killed_mapper_resumes_its_drive_in_the_same_map_frame() {
    let _turn = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    let dir = scratch("restart-mapper");
    let sim = dir.join("sim");
    common::lidarflow(&["sim", "--seconds", "20", "--out", sim.to_str().unwrap()]);
    // At the recorded pace, so the kill lands mid-drive and the drive goes on without
    // the mapper while it restarts.
    let (_, graph) = graph_file(
        &dir,
        "t-map-restart",
        &format!(
            "\n[nodes.lidar]\nkind = \"velodyne\"\nmodel = \"VLP-16\"\n\
             source = \"pcap://{}\"\nspeed = 1\n\n\
             [nodes.filter]\nkind = \"filter\"\ninput = \"lidar\"\nremove_invalid = true\n\
             crop_range_m = [1.0, 100]\n\n\
             [nodes.mapper]\nkind = \"mapper\"\ninput = \"filter\"\n\
             trajectory = \"out/trajectory.tum\"\nmap = \"out/map.pcd\"\ncheckpoint_s = 2\n",
            sim.join("capture.pcap").display()
        ),
    );
    let (trajectory, map, marker) = (
        dir.join("out/trajectory.tum"),
        dir.join("out/map.pcd"),
        dir.join("out/map.pcd.drive"),
    );
    let poses = || {
        std::fs::read_to_string(&trajectory)
            .ok()
            .and_then(|text| {
                // Only whole lines: the mapper may be writing the last one.
                let whole = &text[..text.rfind('\n').map_or(0, |at| at + 1)];
                traj::parse_tum(whole).ok()
            })
            .unwrap_or_default()
    };
    let report_path = dir.join("report.json");
    let run = common::start_run(&graph, &report_path, &[]);
    let victim = wait_for_node(&graph, "mapper");
    // 6 s of poses (the drive is 20 s), and a checkpoint written (every 2 s).
    wait_until(Duration::from_secs(30), "60 poses and a checkpoint", || {
        poses().len() >= 60
            && std::fs::read_to_string(&marker).is_ok_and(|m| m.contains("checkpoint_stamp_ns"))
    });
    kill(Pid::from_raw(victim), Signal::SIGKILL).unwrap();
    let before = poses();
    // (a) The map is on disk, whole, before the graph stops.
    let checkpoint = lidarflow_files::pcd::decode(&std::fs::read(&map).unwrap()).unwrap();
    assert!(
        checkpoint.points.len() > 50_000,
        "{} points in the checkpoint",
        checkpoint.points.len()
    );
    wait_until(Duration::from_secs(5), "a new mapper", || {
        node_pid(&graph, "mapper").is_some_and(|p| p != victim)
    });
    // The pcap ends by itself; the launcher then stops the graph.
    let out = run.wait_with_output().unwrap();
    let log = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{log}");
    assert!(
        log.contains("resuming an unfinished drive: map checkpoint"),
        "{log}"
    );
    assert!(!marker.exists(), "a clean stop ends the drive");

    // (c) One gap line, after the poses written before the kill.
    let text = std::fs::read_to_string(&trajectory).unwrap();
    let gaps: Vec<&str> = text.lines().filter(|l| l.starts_with("# gap:")).collect();
    assert_eq!(gaps.len(), 1, "{text}");
    assert!(
        gaps[0].contains("re-localised in the map checkpoint: same map frame"),
        "{}",
        gaps[0]
    );
    let (head, tail) = text.split_at(text.find("# gap:").unwrap());
    let (head, tail) = (
        traj::parse_tum(head).unwrap(),
        traj::parse_tum(tail).unwrap(),
    );
    assert_eq!(
        head[..before.len()],
        before[..],
        "the poses before the kill are kept"
    );
    assert!(tail.len() >= 40, "{} poses after the restart", tail.len());
    assert!(tail[0].0 > head.last().unwrap().0);

    // (b) The same map frame: every pose, before and after the gap, is where the truth
    // says (the map frame is the sensor's at the first pose); the mapper's drift over
    // 20 s is centimetres, a restart at the origin would be off by tens of metres.
    let truth =
        traj::parse_tum(&std::fs::read_to_string(sim.join("trajectory.tum")).unwrap()).unwrap();
    let origin = truth_at(&truth, head[0].0).unwrap();
    let mut worst = [0.0f64; 2];
    for (part, poses) in [&head, &tail].into_iter().enumerate() {
        for (t, pose) in poses {
            let Some(world) = truth_at(&truth, *t) else {
                continue;
            };
            let expected = origin.inverse().compose(&world);
            worst[part] = worst[part].max(distance_m(pose, &expected));
        }
    }
    let (last, first_after) = (head.last().unwrap(), tail[0]);
    eprintln!(
        "mapper restart: {} poses before, {} after a {:.2} s gap; {} m from the truth before, {} m after",
        head.len(),
        tail.len(),
        (first_after.0 - last.0) as f64 / 1e9,
        worst[0],
        worst[1]
    );
    assert!(
        worst[0] < 1.0 && worst[1] < 1.5,
        "{worst:?} m from the truth"
    );
    assert!(first_after.1.translation_m[0] > 20.0, "{:?}", first_after.1);
    // The final map holds the drive before and after the kill.
    let final_map = lidarflow_files::pcd::decode(&std::fs::read(&map).unwrap()).unwrap();
    let reach = final_map
        .points
        .iter()
        .map(|p| p.x)
        .fold(f32::MIN, f32::max);
    assert!(
        final_map.points.len() > checkpoint.points.len() && reach > 150.0,
        "{} points reaching x = {reach} m",
        final_map.points.len()
    );
}
