//! The `record` sink writes behind the frame loop (`crates/kinds/src/record/writer.rs`):
//! every frame handed to its writer thread reaches the disk, whole and in order, even
//! when the node stops right after; and in steady state neither the frame loop nor the
//! writer thread allocates (a counting global allocator sees every thread).
#![allow(clippy::unwrap_used, clippy::expect_used)]

use std::path::{Path, PathBuf};

use lidarflow_kinds::passthrough::{Passthrough, PassthroughParams};
use lidarflow_kinds::record::{Record, RecordFsync, RecordParams, WRITE_BEHIND_FRAMES};
use lidarflow_node::testing::{allocations_in, CountingAllocator, TransformHarness};
use lidarflow_node::{Point, Sink};

#[global_allocator]
static GLOBAL: CountingAllocator = CountingAllocator;

/// Most allocations one log line may make (the recorder's "the disk is slower than the
/// frames", at most one per 5 s): far fewer than one per frame of the test.
const LOG_LINE_ALLOCATIONS: u64 = 8;

/// The allocation count is the process's: the tests take turns.
static SERIAL: std::sync::Mutex<()> = std::sync::Mutex::new(());

/// The passthrough kind with no work: the harness's way to hand the recorder
/// shared-memory frames.
fn copy() -> Passthrough {
    Passthrough::new(&PassthroughParams {
        work_ms: 0.0,
        sleep_ms: 0.0,
    })
}

/// A VLP-16 sweep's worth of points, different for each frame `k`.
fn sweep(k: usize) -> Vec<Point> {
    (0..28_000)
        .map(|i| Point {
            x: k as f32 + i as f32 * 1e-3,
            y: -(i as f32) * 2e-3,
            z: 0.25,
            intensity: (i % 256) as u16,
            ring: (i % 16) as u8,
            time_offset_ns: i as u32 * 3_000,
            ..Point::default()
        })
        .collect()
}

fn scratch(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("lidarflow-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    dir
}

fn params(dir: &Path, fsync: RecordFsync) -> RecordParams {
    RecordParams {
        dir: dir.to_path_buf(),
        every: 1,
        format: lidarflow_files::Format::Pcd,
        fsync,
    }
}

/// The frame files of `dir`, sorted by name (so by sequence).
fn frame_files(dir: &Path) -> Vec<PathBuf> {
    let mut files: Vec<_> = std::fs::read_dir(dir)
        .unwrap()
        .map(|e| e.unwrap().path())
        .filter(|p| p.extension().is_some_and(|e| e == "pcd"))
        .collect();
    files.sort();
    files
}

/// Sends `points` through the harness and hands the frame to `record`.
fn record_one(h: &mut TransformHarness, record: &mut Record, points: &[Point]) {
    h.send(points).unwrap();
    assert!(h.step(&mut copy()).unwrap());
    let frame = h.output().unwrap().expect("the copy's frame");
    record.consume(h.context(), &frame).unwrap();
}

#[test]
fn every_frame_handed_over_is_written_whole_and_in_order_even_at_a_stop() {
    let _turn = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    for fsync in [RecordFsync::Never, RecordFsync::Frame] {
        let dir = scratch(&format!("record-behind-{fsync:?}"));
        let mut h = TransformHarness::new(30_000).unwrap();
        let mut record = Record::without_boxes(&params(&dir, fsync)).unwrap();
        // More frames than the writer holds in flight, and the stop right after the
        // last: `finish` must write what it still holds.
        let frames = 3 * WRITE_BEHIND_FRAMES + 1;
        let sweeps: Vec<_> = (0..frames).map(sweep).collect();
        for points in &sweeps {
            record_one(&mut h, &mut record, points);
        }
        record.finish(h.context());
        let files = frame_files(&dir);
        assert_eq!(files.len(), frames, "{fsync:?}: {files:?}");
        for (k, (path, points)) in files.iter().zip(&sweeps).enumerate() {
            let name = path.file_name().unwrap().to_string_lossy();
            assert!(name.starts_with(&format!("frame_{k:08}_")), "{name}");
            let read = lidarflow_files::read_file(path, None).unwrap();
            assert_eq!(read.len(), points.len(), "{name}");
            assert!(
                read.iter().zip(points).all(|(a, b)| a.x == b.x
                    && a.y == b.y
                    && a.z == b.z
                    && a.intensity == b.intensity
                    && a.ring == b.ring
                    && a.time_offset_ns == b.time_offset_ns),
                "{name}: the points written are the frame's"
            );
        }
        let leftovers = std::fs::read_dir(&dir)
            .unwrap()
            .filter(|e| {
                e.as_ref()
                    .unwrap()
                    .file_name()
                    .to_string_lossy()
                    .ends_with(".tmp")
            })
            .count();
        assert_eq!(leftovers, 0, "no temporary file is left");
        std::fs::remove_dir_all(&dir).unwrap();
    }
}

#[test]
fn recording_behind_allocates_nothing_per_frame_after_warm_up() {
    let _turn = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    const FRAMES: usize = 40;
    let points = sweep(1);
    // The harness alone (its loans: iceoryx2's small block per sample), for comparison.
    let mut bare = TransformHarness::new(30_000).unwrap();
    for _ in 0..WRITE_BEHIND_FRAMES + 2 {
        bare.send(&points).unwrap();
        bare.step(&mut copy()).unwrap();
        drop(bare.output().unwrap());
    }
    let harness_only = allocations_in(|| {
        for _ in 0..FRAMES {
            bare.send(&points).unwrap();
            bare.step(&mut copy()).unwrap();
            drop(bare.output().unwrap());
        }
    });

    let dir = scratch("record-behind-alloc");
    let mut h = TransformHarness::new(30_000).unwrap();
    let mut record = Record::without_boxes(&params(&dir, RecordFsync::Never)).unwrap();
    // Warm-up: each job's buffers grow to a frame once.
    for _ in 0..2 * WRITE_BEHIND_FRAMES {
        record_one(&mut h, &mut record, &points);
    }
    // The count covers the writer thread too: `finish` waits for its last write.
    let waits_before = record.disk_waits();
    let with_record = allocations_in(|| {
        for _ in 0..FRAMES {
            record_one(&mut h, &mut record, &points);
        }
        record.finish(h.context());
    });
    assert_eq!(frame_files(&dir).len(), 2 * WRITE_BEHIND_FRAMES + FRAMES);
    let waits = record.disk_waits() - waits_before;
    // When this machine's disk fell behind, the recorder waited and said so once (a
    // rate-limited log line, which may allocate a few blocks); never once per frame.
    let allowed = if waits == 0 { 0 } else { LOG_LINE_ALLOCATIONS };
    assert!(
        with_record <= harness_only + allowed,
        "recording {FRAMES} frames allocated {with_record}, the harness alone {harness_only} \
         ({waits} waits for the disk)"
    );
    std::fs::remove_dir_all(&dir).unwrap();
}
