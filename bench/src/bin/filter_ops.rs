//! Times each `lidarflow-filter` step alone (and one typical chain) on point files,
//! single-threaded, and writes every result for `bench/filter/compare.py` to check
//! against Open3D. See `bench/filter/README.md`.
//!
//! Input: raw point files (`LFPT`, u64 count, 24-byte `Point`s), as written by
//! `cargo run --release -p lidarflow-filter --example make_frames`.

use lidarflow_bench::thread_cpu_ns;
use std::io::Write;
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use anyhow::{bail, Context, Result};
use clap::Parser;
use lidarflow_cloud::Point;
use lidarflow_filter::{apply, Step, Workspace};
use serde::Serialize;

/// Magic of the raw point files.
const MAGIC: &[u8; 4] = b"LFPT";

/// Bytes of one point in the files (and in memory).
const POINT_BYTES: usize = 24;

/// Calls made before timing: the workspace grows to the frame, caches warm up.
const WARMUP_CALLS: usize = 3;

/// Per-op filter benchmark over point files.
#[derive(Parser, Debug)]
#[command(name = "filter_ops", about)]
struct Cli {
    /// Point files to filter (each one is a frame).
    #[arg(long, required = true, num_args = 1..)]
    input: Vec<PathBuf>,
    /// Folder for results: `rust_<frame>_<op>.bin` and `rust_timings.json`.
    #[arg(long)]
    out: PathBuf,
    /// Fewest timed repetitions per op.
    #[arg(long, default_value_t = 30)]
    min_reps: usize,
    /// Most timed repetitions per op.
    #[arg(long, default_value_t = 1000)]
    max_reps: usize,
    /// Time spent per op at most once `min_reps` are done, seconds.
    #[arg(long, default_value_t = 1.0)]
    budget_s: f64,
    /// Run only these ops (default: all).
    #[arg(long, num_args = 1..)]
    ops: Vec<String>,
}

/// The operations, with the parameters `compare.py` gives Open3D (same f32 values).
fn ops() -> Vec<(&'static str, Vec<Step>)> {
    let body = Step::CropBox {
        min_m: [-2.5, -1.2, -2.0],
        max_m: [2.5, 1.2, 0.5],
        keep_inside: false,
    };
    vec![
        ("remove_invalid", vec![Step::RemoveInvalid]),
        (
            "crop_range",
            vec![Step::CropRange {
                min_m: 1.0,
                max_m: 50.0,
            }],
        ),
        (
            "crop_box_keep",
            vec![Step::CropBox {
                min_m: [-20.0, -10.0, -3.0],
                max_m: [20.0, 10.0, 3.0],
                keep_inside: true,
            }],
        ),
        ("crop_box_remove", vec![body]),
        (
            "crop_height",
            vec![Step::CropHeight {
                min_z_m: -1.5,
                max_z_m: 2.0,
            }],
        ),
        ("voxel_0.1", vec![Step::Voxel { leaf_m: 0.1 }]),
        ("every_4", vec![Step::EveryK { k: 4 }]),
        (
            "random_0.25",
            vec![Step::Random {
                keep_fraction: 0.25,
                seed: 1,
            }],
        ),
        (
            "statistical_20_2",
            vec![Step::Statistical {
                k: 20,
                std_ratio: 2.0,
            }],
        ),
        (
            "radius_0.5_3",
            vec![Step::Radius {
                radius_m: 0.5,
                min_neighbors: 3,
            }],
        ),
        (
            "chain",
            vec![
                Step::RemoveInvalid,
                body,
                Step::Voxel { leaf_m: 0.1 },
                Step::Statistical {
                    k: 20,
                    std_ratio: 2.0,
                },
            ],
        ),
    ]
}

#[derive(Serialize)]
struct OpResult {
    frame: String,
    op: String,
    points_in: usize,
    points_out: usize,
    times_ns: Vec<u64>,
    /// Thread CPU time per call (empty where /proc/thread-self/schedstat is missing).
    cpu_ns: Vec<u64>,
}

fn read_points(path: &Path) -> Result<Vec<Point>> {
    let bytes = std::fs::read(path).with_context(|| format!("reading {}", path.display()))?;
    if bytes.len() < 12 || &bytes[..4] != MAGIC {
        bail!("{} is not an LFPT point file", path.display());
    }
    let mut count = [0u8; 8];
    count.copy_from_slice(&bytes[4..12]);
    let count = usize::try_from(u64::from_le_bytes(count))?;
    let body = &bytes[12..];
    if body.len() != count * POINT_BYTES {
        bail!(
            "{}: {} points announced, {} bytes follow",
            path.display(),
            count,
            body.len()
        );
    }
    let f32_at = |c: &[u8], o: usize| f32::from_le_bytes([c[o], c[o + 1], c[o + 2], c[o + 3]]);
    Ok(body
        .chunks_exact(POINT_BYTES)
        .map(|c| Point {
            x: f32_at(c, 0),
            y: f32_at(c, 4),
            z: f32_at(c, 8),
            intensity: u16::from_le_bytes([c[12], c[13]]),
            ring: c[14],
            return_index: c[15],
            time_offset_ns: u32::from_le_bytes([c[16], c[17], c[18], c[19]]),
            cluster: u16::from_le_bytes([c[20], c[21]]),
            label: c[22],
            sensor: c[23],
        })
        .collect())
}

fn write_points(path: &Path, points: &[Point]) -> Result<()> {
    let mut bytes = Vec::with_capacity(12 + points.len() * POINT_BYTES);
    bytes.extend_from_slice(MAGIC);
    bytes.extend_from_slice(&(points.len() as u64).to_le_bytes());
    for p in points {
        bytes.extend_from_slice(&p.x.to_le_bytes());
        bytes.extend_from_slice(&p.y.to_le_bytes());
        bytes.extend_from_slice(&p.z.to_le_bytes());
        bytes.extend_from_slice(&p.intensity.to_le_bytes());
        bytes.push(p.ring);
        bytes.push(p.return_index);
        bytes.extend_from_slice(&p.time_offset_ns.to_le_bytes());
        bytes.extend_from_slice(&p.cluster.to_le_bytes());
        bytes.push(p.label);
        bytes.push(p.sensor);
    }
    std::fs::File::create(path)
        .and_then(|mut f| f.write_all(&bytes))
        .with_context(|| format!("writing {}", path.display()))
}

fn percentile_us(sorted_ns: &[u64], q: f64) -> f64 {
    if sorted_ns.is_empty() {
        return 0.0;
    }
    let at = ((sorted_ns.len() - 1) as f64 * q).round() as usize;
    sorted_ns[at] as f64 / 1e3
}

fn main() -> Result<()> {
    let cli = Cli::parse();
    std::fs::create_dir_all(&cli.out)?;
    let budget = Duration::from_secs_f64(cli.budget_s);
    let mut results = Vec::new();
    println!(
        "SIMD: {} (LIDARFLOW_SIMD=off for the baseline build)",
        lidarflow_cloud::simd::level()
    );
    println!(
        "{:<8} {:<18} {:>8} {:>8} {:>6} {:>10} {:>10} {:>10} {:>10}",
        "frame", "op", "in", "out", "reps", "p50 us", "p99 us", "CPU p50 us", "CPU min us"
    );
    for path in &cli.input {
        let frame = path
            .file_stem()
            .map(|s| s.to_string_lossy().into_owned())
            .unwrap_or_default();
        let input = read_points(path)?;
        let mut out = vec![Point::default(); input.len()];
        for (name, steps) in ops() {
            if !cli.ops.is_empty() && !cli.ops.iter().any(|o| o == name) {
                continue;
            }
            // A fresh workspace per op, warmed up, as a node runs one chain.
            let mut ws = Workspace::new();
            let mut n = 0;
            for _ in 0..WARMUP_CALLS {
                n = apply(&steps, &input, &mut out, &mut ws)?;
            }
            let mut times_ns = Vec::new();
            let mut cpu_ns = Vec::new();
            let started = Instant::now();
            while times_ns.len() < cli.max_reps
                && (times_ns.len() < cli.min_reps || started.elapsed() < budget)
            {
                let cpu = thread_cpu_ns();
                let t = Instant::now();
                n = apply(&steps, &input, &mut out, &mut ws)?;
                times_ns.push(t.elapsed().as_nanos() as u64);
                if let (Some(a), Some(b)) = (cpu, thread_cpu_ns()) {
                    cpu_ns.push(b.saturating_sub(a));
                }
                std::hint::black_box(&out);
            }
            write_points(&cli.out.join(format!("rust_{frame}_{name}.bin")), &out[..n])?;
            let mut sorted = times_ns.clone();
            sorted.sort_unstable();
            let mut cpu_sorted = cpu_ns.clone();
            cpu_sorted.sort_unstable();
            println!(
                "{:<8} {:<18} {:>8} {:>8} {:>6} {:>10.1} {:>10.1} {:>10.1} {:>10.1}",
                frame,
                name,
                input.len(),
                n,
                sorted.len(),
                percentile_us(&sorted, 0.5),
                percentile_us(&sorted, 0.99),
                percentile_us(&cpu_sorted, 0.5),
                percentile_us(&cpu_sorted, 0.0)
            );
            results.push(OpResult {
                frame: frame.clone(),
                op: name.to_owned(),
                points_in: input.len(),
                points_out: n,
                times_ns,
                cpu_ns,
            });
        }
    }
    let json = serde_json::to_string(&results)?;
    std::fs::write(cli.out.join("rust_timings.json"), json)?;
    Ok(())
}
