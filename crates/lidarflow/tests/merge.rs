//! Several sensors, one frame: a `merge` node's sync policy as processes, and the
//! two-LiDAR rig merged in the robot frame.
#![allow(clippy::unwrap_used, clippy::expect_used)]

use crate::common;

use std::path::Path;
use std::time::Duration;

use crate::common::{finish, graph_file, lidarflow, scratch, start_run};
use lidarflow_cloud::{label, Point};

/// Every recorded frame of `dir`, in sequence order.
fn recorded(dir: &Path) -> Vec<Vec<Point>> {
    let mut files: Vec<_> = std::fs::read_dir(dir)
        .unwrap()
        .map(|e| e.unwrap().path())
        .filter(|p| p.extension().is_some_and(|e| e == "pcd"))
        .collect();
    files.sort();
    files
        .iter()
        .map(|p| {
            lidarflow_files::pcd::decode(&std::fs::read(p).unwrap())
                .unwrap()
                .points
        })
        .collect()
}

/// Points of input `sensor` in a merged frame.
fn of_sensor(frame: &[Point], sensor: u8) -> usize {
    frame.iter().filter(|p| p.sensor == sensor).count()
}

#[test]
fn a_killed_sensor_is_merged_without_then_picked_up_again() {
    let dir = scratch("merge-kill");
    let out = dir.join("frames");
    let body = format!(
        "[nodes.a]\nkind = \"synthetic\"\nrate_hz = 10\nrings = 8\ncolumns = 100\n\
         [nodes.b]\nkind = \"synthetic\"\nrate_hz = 10\nrings = 4\ncolumns = 100\n\
         restart = \"always\"\n\
         [nodes.m]\nkind = \"merge\"\ninputs = [\"a\", \"b\"]\n\
         [nodes.rec]\nkind = \"record\"\ninput = \"m\"\ndir = \"{}\"\n",
        out.display()
    );
    let (_, graph) = graph_file(&dir, "merge-kill", &body);
    let report = dir.join("report.json");
    let run = start_run(&graph, &report, &["--duration", "7"]);
    let b = common::wait_for_node(&graph, "b");
    std::thread::sleep(Duration::from_millis(2500));
    nix::sys::signal::kill(
        nix::unistd::Pid::from_raw(b),
        nix::sys::signal::Signal::SIGKILL,
    )
    .unwrap();
    let (code, log) = finish(run, Duration::from_secs(30));
    assert_eq!(code, 0, "{log}");
    assert!(
        log.contains("input `b` is late: sending without it (frames flagged incomplete)"),
        "{log}"
    );
    assert!(log.contains("input `b` sends again: merging it"), "{log}");

    let frames = recorded(&out);
    assert!(
        frames.len() >= 50,
        "{} frames recorded\n{log}",
        frames.len()
    );
    // Whole sweeps only: all of a's points and all of b's (each synthetic sweep of the
    // same size), or none of one of them (a set that went out without it).
    let sweep = |sensor: u8| frames.iter().map(|f| of_sensor(f, sensor)).max().unwrap();
    let (a_points, b_points) = (sweep(0), sweep(1));
    assert!(
        a_points > b_points && b_points > 100,
        "{a_points} {b_points}"
    );
    for f in &frames {
        assert!(
            [0, a_points].contains(&of_sensor(f, 0)),
            "a cut short\n{log}"
        );
        assert!(
            [0, b_points].contains(&of_sensor(f, 1)),
            "b cut short\n{log}"
        );
        assert!(!f.is_empty());
    }
    // b was merged, then went missing while it was down (a restart backoff and a
    // process start: a went on alone), then was merged again. Frames without one
    // sensor elsewhere are sets whose sweeps fell out of the window (two free-running
    // sensors' phases; after b's restart they are new).
    let has_b: Vec<bool> = frames.iter().map(|f| of_sensor(f, 1) > 0).collect();
    let (mut outage, mut run_start) = ((0, 0), None);
    for (i, &b) in has_b.iter().chain(std::iter::once(&true)).enumerate() {
        match (b, run_start) {
            (false, None) => run_start = Some(i),
            (true, Some(start)) => {
                if i - start > outage.1 {
                    outage = (start, i - start);
                }
                run_start = None;
            }
            _ => {}
        }
    }
    let (start, len) = outage;
    assert!(len >= 1, "no frame without b\n{log}");
    assert!(
        has_b[..start].iter().any(|&b| b),
        "b before it was killed\n{log}"
    );
    let after = has_b[start + len..].iter().filter(|&&b| b).count();
    assert!(
        after >= 10,
        "b merged {after} times after its restart\n{log}"
    );
    let incomplete_frames = frames
        .iter()
        .filter(|f| of_sensor(f, 0) == 0 || of_sensor(f, 1) == 0)
        .count();
    // The merge counted them: its summary line names the incomplete sets.
    let summary = log
        .lines()
        .find(|l| l.contains("[m] merged"))
        .unwrap_or_else(|| panic!("no merge summary\n{log}"));
    let incomplete: usize = summary
        .split(" incomplete")
        .next()
        .and_then(|s| s.rsplit(' ').next())
        .and_then(|n| n.parse().ok())
        .unwrap_or_else(|| panic!("{summary}"));
    assert!(
        incomplete >= incomplete_frames,
        "{summary} vs {incomplete_frames}"
    );
}

#[test]
fn two_lidars_merge_into_one_robot_frame_and_one_ground() {
    let dir = scratch("two-lidars");
    let sim = dir.join("sim");
    lidarflow(&[
        "sim",
        "--rig",
        "two-lidars",
        "--seconds",
        "4",
        "--out",
        sim.to_str().unwrap(),
    ]);
    // graphs/two-lidars.toml, with its paths pointing at this simulation.
    let shipped = std::fs::read_to_string(
        Path::new(env!("CARGO_MANIFEST_DIR")).join("../../graphs/two-lidars.toml"),
    )
    .unwrap();
    let out = dir.join("frames");
    let body: String = shipped
        .lines()
        .filter(|l| !l.starts_with("name ="))
        .map(|l| {
            l.replace("../target/two-lidars/", &format!("{}/", sim.display()))
                .replace(
                    "\"two-lidars-front.json\"",
                    &format!("\"{}/front/metadata.json\"", sim.display()),
                )
                .replace("../target/two-lidars-frames", &out.display().to_string())
        })
        .collect::<Vec<_>>()
        .join("\n");
    assert!(body.contains(sim.to_str().unwrap()), "{body}");
    // The graph's copy of the simulated sensor's metadata is what the simulator writes.
    assert_eq!(
        std::fs::read_to_string(sim.join("front/metadata.json")).unwrap(),
        std::fs::read_to_string(
            Path::new(env!("CARGO_MANIFEST_DIR")).join("../../graphs/two-lidars-front.json")
        )
        .unwrap(),
        "graphs/two-lidars-front.json is out of date: copy the simulator's metadata.json"
    );
    let (_, graph) = graph_file(&dir, "two-lidars", &body);
    let report = dir.join("report.json");
    let (code, log) = finish(
        start_run(&graph, &report, &["--duration", "9"]),
        Duration::from_secs(60),
    );
    assert_eq!(code, 0, "{log}");
    let frames = recorded(&out);
    assert!(frames.len() >= 25, "{} frames\n{log}", frames.len());
    // The two replays start together and their sweeps pair up: nearly every merged
    // frame holds both sensors (the first and last may not).
    let complete = frames
        .iter()
        .filter(|f| of_sensor(f, 0) > 10_000 && of_sensor(f, 1) > 10_000)
        .count();
    assert!(
        complete + 3 >= frames.len(),
        "{complete} of {} frames hold both sensors\n{log}",
        frames.len()
    );
    // The robot frame's origin is on the road (the rig's base): the road is z = 0
    // there. Each sensor's road points, found by the ground stage, lie on it within
    // 2 cm: one surface for both, where a mount off by a few centimetres, or one not
    // applied, would put them apart.
    for sensor in [0u8, 1] {
        let road: Vec<f32> = frames
            .iter()
            .flatten()
            .filter(|p| p.sensor == sensor && p.label == label::GROUND)
            .filter(|p| p.y.abs() < 4.5 && p.x > -15.0 && p.x < 25.0)
            .map(|p| p.z)
            .collect();
        assert!(
            road.len() > 10_000,
            "sensor {sensor}: {} road points",
            road.len()
        );
        let within = road.iter().filter(|z| z.abs() <= 0.02).count();
        let share = within as f64 / road.len() as f64;
        assert!(
            share > 0.95,
            "sensor {sensor}: {:.1} % of {} road points within 2 cm of the road",
            share * 100.0,
            road.len()
        );
        let mut sorted = road.clone();
        sorted.sort_by(f32::total_cmp);
        let median = sorted[sorted.len() / 2];
        eprintln!(
            "sensor {sensor}: {:.2} % of {} road points within 2 cm of the road, median z \
             {:+.4} m; {complete} of {} frames hold both sensors",
            share * 100.0,
            road.len(),
            median,
            frames.len()
        );
        assert!(
            median.abs() < 0.01,
            "sensor {sensor}: median road z {median} m"
        );
    }
}
