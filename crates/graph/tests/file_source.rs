//! `file` sources and the `record` format: file lists resolved and topics sized from the
//! files' headers when the graph loads, problems reported at the `path` value.
#![allow(clippy::unwrap_used, clippy::expect_used)]

use std::path::{Path, PathBuf};

use lidarflow_cloud::Point;
use lidarflow_files::{write_file, Format};
use lidarflow_kinds::parse;
use lidarflow_kinds::record::DEFAULT_RECORD_FORMAT;
use lidarflow_kinds::sources::Speed;

/// A fresh scratch folder for one test.
fn scratch(test: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("lidarflow-graph-{test}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

fn cloud(n: usize) -> Vec<Point> {
    (0..n).map(|i| Point::at(i as f32, 1.0, 2.0)).collect()
}

fn graph(dir: &Path, source: &str) -> Result<lidarflow_graph::Graph, lidarflow_graph::Diagnostics> {
    let text = format!(
        "name = \"files\"\n[nodes.play]\nkind = \"file\"\n{source}\n\
         [nodes.rec]\nkind = \"record\"\ninput = \"play\"\ndir = \"out\"\nformat = \"laz\"\n"
    );
    parse(&text, &dir.join("g.toml"))
}

#[test]
fn a_folder_is_played_sorted_and_sized_by_its_biggest_file() {
    let dir = scratch("folder");
    let scans = dir.join("scans");
    std::fs::create_dir_all(&scans).unwrap();
    write_file(&scans.join("b.ply"), None, &cloud(70)).unwrap();
    write_file(
        &scans.join("a.pcd"),
        Some(Format::PcdCompressed),
        &cloud(30),
    )
    .unwrap();
    write_file(&scans.join("c.bin"), None, &cloud(5)).unwrap();
    std::fs::write(scans.join("notes.md"), "not a cloud").unwrap();
    std::fs::write(scans.join(".frame_9.pcd.tmp"), "half written").unwrap();
    let g = graph(&dir, "path = \"scans\"\nspeed = \"max\"").unwrap();
    let Some(p) = g.nodes[0].kind.get::<lidarflow_kinds::file::FileParams>() else {
        panic!("{:?}", g.nodes[0].kind)
    };
    let names: Vec<_> = p
        .files
        .iter()
        .map(|f| f.file_name().unwrap().to_string_lossy().into_owned())
        .collect();
    assert_eq!(names, ["a.pcd", "b.ply", "c.bin"]);
    assert_eq!(p.max_points, 70);
    assert_eq!(g.nodes[0].max_points, 70);
    assert_eq!(g.nodes[1].max_points, 70, "carried down the chain");
    assert_eq!((p.rate_hz, p.speed, p.looping), (10.0, Speed::Max, false));
    assert!(g.is_batch());
    let Some(r) = g.nodes[1]
        .kind
        .get::<lidarflow_kinds::record::RecordParams>()
    else {
        panic!()
    };
    assert_eq!(r.format, Format::Laz);
    assert_ne!(DEFAULT_RECORD_FORMAT, Format::Laz);

    // A glob, a format, and max_points that skips the headers.
    let g = graph(
        &dir,
        "path = \"scans/*.p?d\"\nformat = \"pcd\"\nrate_hz = 5\nloop = true\nmax_points = 1000",
    )
    .unwrap();
    let Some(p) = g.nodes[0].kind.get::<lidarflow_kinds::file::FileParams>() else {
        panic!()
    };
    assert_eq!(p.files, [scans.join("a.pcd")]);
    assert_eq!((p.max_points, p.rate_hz, p.looping), (1000, 5.0, true));
    assert!(!g.is_batch());
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn missing_and_broken_files_are_reported_at_the_path() {
    let dir = scratch("broken");
    let err = graph(&dir, "path = \"nowhere\"").unwrap_err();
    assert_eq!(err.items.len(), 1, "{err}");
    assert_eq!((err.items[0].line, err.items[0].column), (4, 8));
    assert!(
        err.items[0]
            .message
            .contains("is not a file, a folder, or a glob"),
        "{err}"
    );

    std::fs::create_dir_all(dir.join("empty")).unwrap();
    let err = graph(&dir, "path = \"empty\"\nformat = \"kitti\"").unwrap_err();
    assert!(
        err.items[0].message.contains("holds no .bin files"),
        "{err}"
    );

    std::fs::write(dir.join("cut.bin"), [0u8; 17]).unwrap();
    let err = graph(&dir, "path = \"cut.bin\"").unwrap_err();
    assert!(
        err.items[0]
            .message
            .contains("not a whole number of 16-byte points"),
        "{err}"
    );

    let err = graph(&dir, "path = \"cut.bin\"\nformat = \"pcd_binary\"").unwrap_err();
    assert!(
        err.items[0]
            .message
            .contains("unknown point cloud format `pcd_binary`"),
        "{err}"
    );
    let err = graph(&dir, "rate_hz = 10").unwrap_err();
    assert!(err.items[0].message.contains("has no `path`"), "{err}");
    std::fs::remove_dir_all(&dir).unwrap();
}

/// Regression: a PCD header claiming 2e9 points over a 10-byte body passed `check`
/// ("912000.0 MB per topic ... ok"), then the node aborted allocating 48 GB.
#[test]
fn abort_from_a_file_header_is_refused_at_the_path() {
    let dir = scratch("header-lie");
    std::fs::write(
        dir.join("big.pcd"),
        b"VERSION 0.7\nFIELDS x y z\nSIZE 4 4 4\nTYPE F F F\nCOUNT 1 1 1\nWIDTH 2000000000\n\
HEIGHT 1\nPOINTS 2000000000\nDATA binary\n0123456789",
    )
    .unwrap();
    let err = graph(&dir, "path = \"big.pcd\"").unwrap_err();
    assert_eq!(err.items.len(), 1, "{err}");
    assert_eq!((err.items[0].line, err.items[0].column), (4, 8));
    let message = &err.items[0].message;
    assert!(
        message.contains("big.pcd")
            && message.contains("claims 2000000000 points")
            && message.contains("hold at most 0"),
        "{err}"
    );
    std::fs::write(
        dir.join("big.ply"),
        b"ply\nformat binary_little_endian 1.0\nelement vertex 4294967295\nproperty float x\n\
property float y\nproperty float z\nend_header\n0123456789",
    )
    .unwrap();
    let err = graph(&dir, "path = \"big.ply\"").unwrap_err();
    assert!(
        err.items[0].message.contains("claims 4294967295 points"),
        "{err}"
    );
    std::fs::remove_dir_all(&dir).unwrap();
}
