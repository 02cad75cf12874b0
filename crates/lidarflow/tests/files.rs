//! Point cloud files end to end: a `file` source playing a folder of files of every
//! format into a `record` sink of another format, and `lidarflow export --format`.
#![allow(clippy::unwrap_used, clippy::expect_used)]

use std::path::{Path, PathBuf};
use std::process::{Command, Output};
use std::sync::Mutex;

use crate::common::{read_report, scratch, stage, LIDARFLOW};
use lidarflow_cloud::Point;
use lidarflow_files::{read_file, write_file, Format};

static SERIAL: Mutex<()> = Mutex::new(());

fn lidarflow(args: &[&str]) -> Output {
    Command::new(LIDARFLOW).args(args).output().unwrap()
}

fn ok(args: &[&str]) -> String {
    let out = lidarflow(args);
    let text = format!(
        "{}{}",
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(out.status.success(), "lidarflow {args:?} failed:\n{text}");
    text
}

/// A cloud of `n` points with every field set (intensity within KITTI's 0..255).
fn cloud(n: usize, seed: u32) -> Vec<Point> {
    (0..n as u32)
        .map(|i| Point {
            intensity: ((i * 7 + seed) % 256) as u16,
            ring: (i % 16) as u8,
            time_offset_ns: i * 1000,
            label: (i % 3) as u8,
            cluster: (i % 5) as u16,
            ..Point::at(
                (i as f32 * 0.1 + seed as f32).sin() * 20.0,
                (i as f32 * 0.07).cos() * 15.0,
                i as f32 * 0.001,
            )
        })
        .collect()
}

/// The files of `dir` with extension `ext`, sorted by name.
fn files_in(dir: &Path, ext: &str) -> Vec<PathBuf> {
    let mut files: Vec<PathBuf> = std::fs::read_dir(dir)
        .unwrap()
        .map(|e| e.unwrap().path())
        .filter(|p| p.extension().is_some_and(|e| e == ext))
        .collect();
    files.sort();
    files
}

/// x, y, z of two clouds agree within `tol_m`, point by point.
fn same_xyz(a: &[Point], b: &[Point], tol_m: f32) -> bool {
    a.len() == b.len()
        && a.iter().zip(b).all(|(p, q)| {
            (p.x - q.x).abs() <= tol_m && (p.y - q.y).abs() <= tol_m && (p.z - q.z).abs() <= tol_m
        })
}

fn write_graph(dir: &Path, name: &str, source: &str, record_format: &str) -> PathBuf {
    let text = format!(
        "name = \"{name}\"\n\n[nodes.play]\nkind = \"file\"\n{source}\n\n\
         [nodes.rec]\nkind = \"record\"\ninput = \"play\"\ndir = \"out\"\nformat = \"{record_format}\"\n"
    );
    let path = dir.join("graph.toml");
    std::fs::write(&path, text).unwrap();
    path
}

#[test]
fn a_folder_of_every_format_plays_into_a_recording_of_another() {
    let _turn = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    let dir = scratch("files-folder");
    let input = dir.join("in");
    std::fs::create_dir_all(&input).unwrap();
    // One file per format, named so that name order is format order; sizes differ so
    // the topic must be sized by the biggest (the PLY).
    let sizes = [300, 120, 90, 2500, 80, 60, 200, 150, 110, 70];
    let mut written = Vec::new();
    for (i, (format, n)) in Format::ALL.into_iter().zip(sizes).enumerate() {
        let path = input.join(format!("{i:02}_{}.{}", format.name(), format.extension()));
        let points = cloud(n, i as u32);
        write_file(&path, Some(format), &points).unwrap();
        // What the file holds, read back by the library (the reference for the graph).
        written.push(read_file(&path, None).unwrap());
    }
    // Leftovers a recorder or a user could leave: not played.
    std::fs::write(input.join(".frame_x.pcd.tmp"), b"partial").unwrap();
    std::fs::write(input.join("README.md"), b"notes").unwrap();

    let name = format!("files-a-{}", std::process::id());
    let graph = write_graph(&dir, &name, "path = \"in\"\nspeed = \"max\"", "ply");
    let check = ok(&["check", graph.to_str().unwrap()]);
    assert!(
        check.contains("2500"),
        "max_points from the biggest file:\n{check}"
    );
    let report_path = dir.join("report.json");
    let out = ok(&[
        "run",
        graph.to_str().unwrap(),
        "--quiet",
        "--report",
        report_path.to_str().unwrap(),
    ]);
    assert!(out.contains("all sources finished"), "{out}");
    let report = read_report(&report_path);
    assert_eq!(stage(&report, "play")["frames_out"], 10, "{report:#}");
    assert_eq!(stage(&report, "rec")["frames_out"], 10, "{report:#}");
    assert_eq!(stage(&report, "rec")["dropped"], 0);

    let recorded = files_in(&dir.join("out"), "ply");
    assert_eq!(recorded.len(), 10, "{recorded:?}");
    for (i, (path, want)) in recorded.iter().zip(&written).enumerate() {
        let name = path.file_name().unwrap().to_string_lossy().into_owned();
        // Sequence i, sensor time i / 10 Hz.
        assert_eq!(name, format!("frame_{i:08}_{}.ply", i as u64 * 100_000_000));
        let got = read_file(path, None).unwrap();
        // PLY keeps every field, so the frame is exactly what the input file held.
        assert_eq!(&got, want, "frame {i} ({})", Format::ALL[i]);
    }
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn a_glob_loops_for_a_number_of_frames_with_stamps_from_the_rate() {
    let _turn = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    let dir = scratch("files-loop");
    let input = dir.join("kitti");
    std::fs::create_dir_all(&input).unwrap();
    for i in 0..3 {
        write_file(
            &input.join(format!("{i:06}.bin")),
            None,
            &cloud(50 + i * 10, i as u32),
        )
        .unwrap();
    }
    write_file(&input.join("other.pcd"), None, &cloud(5, 0)).unwrap();
    let name = format!("files-b-{}", std::process::id());
    let graph = write_graph(
        &dir,
        &name,
        "path = \"kitti/*.bin\"\nspeed = \"max\"\nloop = true\nframes = 8\nrate_hz = 20",
        "pcd-compressed",
    );
    let out = ok(&["run", graph.to_str().unwrap(), "--quiet"]);
    assert!(out.contains("all sources finished"), "{out}");
    let recorded = files_in(&dir.join("out"), "pcd");
    assert_eq!(recorded.len(), 8, "{recorded:?}");
    for (i, path) in recorded.iter().enumerate() {
        let cloud = lidarflow_files::pcd::decode(&std::fs::read(path).unwrap()).unwrap();
        assert_eq!(cloud.sequence, Some(i as u64));
        assert_eq!(cloud.first_point_ns, Some(i as u64 * 50_000_000), "20 Hz");
        assert_eq!(cloud.points.len(), 50 + (i % 3) * 10, "file {} of 3", i % 3);
    }
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn export_writes_every_format_with_the_same_points() {
    let _turn = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    let dir = scratch("files-export");
    let sim = dir.join("sim");
    ok(&[
        "sim",
        "--scene",
        "street",
        "--seconds",
        "1",
        "--out",
        sim.to_str().unwrap(),
    ]);
    let capture = sim.join("capture.pcap");
    let export = |format: &str| {
        let out = dir.join(format);
        ok(&[
            "export",
            capture.to_str().unwrap(),
            "--model",
            "VLP-16",
            "--out",
            out.to_str().unwrap(),
            "--format",
            format,
        ]);
        out
    };
    let reference: Vec<Vec<Point>> = files_in(&export("pcd"), "pcd")
        .iter()
        .map(|p| read_file(p, None).unwrap())
        .collect();
    assert!(reference.len() >= 9, "1 s at 10 Hz: {}", reference.len());
    for format in Format::ALL {
        let frames = files_in(&export(format.name()), format.extension());
        assert_eq!(frames.len(), reference.len(), "{format}");
        let tol_m = if matches!(format, Format::Las | Format::Laz) {
            // Half a 0.1 mm LAS step, plus f32 rounding at up to 100 m.
            0.6e-4
        } else {
            0.0
        };
        for (path, want) in frames.iter().zip(&reference) {
            let got = read_file(path, Some(format)).unwrap();
            assert!(same_xyz(&got, want, tol_m), "{format}: {}", path.display());
            if !matches!(format, Format::Xyz | Format::Kitti) {
                let rings = |c: &[Point]| {
                    c.iter()
                        .map(|p| (p.ring, p.time_offset_ns))
                        .collect::<Vec<_>>()
                };
                assert_eq!(rings(&got), rings(want), "{format}");
            }
        }
    }
    let bad = lidarflow(&[
        "export",
        capture.to_str().unwrap(),
        "--model",
        "VLP-16",
        "--format",
        "e57",
    ]);
    assert!(!bad.status.success());
    let text = String::from_utf8_lossy(&bad.stderr);
    assert!(
        text.contains("pcd-compressed"),
        "the formats are listed: {text}"
    );
    let no_out = lidarflow(&[
        "export",
        capture.to_str().unwrap(),
        "--model",
        "VLP-16",
        "--format",
        "las",
    ]);
    assert_eq!(no_out.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&no_out.stderr).contains("--out"));
    std::fs::remove_dir_all(&dir).unwrap();
}
