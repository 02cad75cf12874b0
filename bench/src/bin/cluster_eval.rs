//! `cluster_eval`: obstacle clustering accuracy and speed on the simulated street.
//!
//! Simulates the street drive (genuine VLP-16 packets), decodes them, pairs every
//! decoded point with the simulator's ground truth, and labels ground from the truth
//! (road, sidewalk, curb = ground), so the score is the clusterer's alone; with
//! `--ground zones` also through the full chain of `graphs/vlp16.toml` (its filter
//! steps, then the zone ground segmenter, then the clusterer; read from the file).
//! Decoding, the chain and the scoring are `lidarflow-simeval`'s, which the accuracy
//! test of `lidarflow-cluster` (`crates/cluster/tests/recall.rs`) runs too. Then:
//!
//! - accuracy: on every `--eval-every`-th frame, clusters (DBSCAN and Euclidean, a few
//!   settings) are matched to the ground-truth cars and pedestrians within
//!   `--max-range-m`: an object is found when a cluster centroid lies within
//!   `--match-m` (in x, y) of the centroid of the object's visible points (one cluster
//!   per object, nearest first). Recall per class; precision per class over the
//!   clusters whose points are mostly that class.
//! - speed: DBSCAN, Euclidean clustering and normal estimation on `--timing-frames`
//!   VLP-16 frames and on dense frames (consecutive sweeps merged into one sensor frame,
//!   `--dense-points` points), each run `--repeats` times, single thread.
//!
//! With `--write DIR` it writes those timing frames and our labels and normals as
//! `.npy` plus `rust.json`, for `bench/cluster/compare.py` (Open3D on the same points).

use lidarflow_bench::{percentile, thread_cpu_ns};
use std::path::{Path, PathBuf};
use std::time::Instant;

use anyhow::{bail, Context};
use clap::Parser;
use lidarflow_cloud::{label, ClusterBox, Point};
use lidarflow_cluster::{
    cluster, estimate_normals, BoxFit, ClusterResult, DbscanParams, EuclideanParams, Method,
    NormalWorkspace, ObjectMergeParams, RingBridgingParams, Workspace,
};
use lidarflow_sim::PacketSimulator;
use lidarflow_simeval::objects::{ClassScore, Matching, ObjectScore};
use lidarflow_simeval::{street_frames, Chain, Frame};

#[derive(Parser)]
#[command(about = "Obstacle clustering accuracy and speed on the simulated street")]
struct Args {
    /// Seconds of street to simulate (10 frames per second).
    #[arg(long, default_value_t = 60.0)]
    seconds: f64,
    /// Street layout seed.
    #[arg(long, default_value_t = 7)]
    scene_seed: u64,
    /// Score every N-th frame.
    #[arg(long, default_value_t = 5)]
    eval_every: usize,
    /// Objects and clusters farther than this (x, y from the sensor) are not scored, m.
    #[arg(long, default_value_t = 30.0)]
    max_range_m: f64,
    /// A cluster centroid this close (x, y) to an object's centroid finds it, m.
    #[arg(long, default_value_t = 0.5)]
    match_m: f64,
    /// DBSCAN eps for the timing and the Open3D comparison, m.
    #[arg(long, default_value_t = lidarflow_cluster::DEFAULT_EPS_M)]
    eps_m: f32,
    /// DBSCAN min_points for the timing and the Open3D comparison.
    #[arg(long, default_value_t = lidarflow_cluster::DEFAULT_DBSCAN_MIN_POINTS)]
    min_points: u32,
    /// Euclidean tolerance for the timing (no size filter there, so Open3D's DBSCAN
    /// with min_points 1 computes the same partition), m.
    #[arg(long, default_value_t = lidarflow_cluster::DEFAULT_TOLERANCE_M)]
    tolerance_m: f32,
    /// Normal estimation: neighbours (Open3D max_nn).
    #[arg(long, default_value_t = 20)]
    normal_k: usize,
    /// Normal estimation: search radius, m.
    #[arg(long, default_value_t = 1.0)]
    normal_radius_m: f32,
    /// VLP-16 frames timed (spread over the drive).
    #[arg(long, default_value_t = 10)]
    timing_frames: usize,
    /// Points of each dense frame (consecutive sweeps merged); 0 skips them.
    #[arg(long, default_value_t = 130_000)]
    dense_points: usize,
    /// Dense frames timed.
    #[arg(long, default_value_t = 3)]
    dense_frames: usize,
    /// Runs of each operation on each timed frame.
    #[arg(long, default_value_t = 10)]
    repeats: usize,
    /// Settings scored for accuracy: `dbscan:EPS:MIN_POINTS`,
    /// `euclidean:TOLERANCE:MIN_POINTS:MAX_POINTS` or
    /// `bridging:TOLERANCE:RING_GAPS:MIN_POINTS:MAX_POINTS` (ring spacing 2°, the
    /// VLP-16's) with an optional `:merge` (the default object merge) or
    /// `:merge:GAP:PART_WIDTH:OVERLAP:LENGTH:WIDTH:HEIGHT:MIN_RANGE`, comma separated.
    #[arg(
        long,
        value_delimiter = ',',
        default_value = "dbscan:0.3:3,dbscan:0.4:3,dbscan:0.5:3,euclidean:0.4:3:20000,euclidean:0.5:10:20000,euclidean:0.6:3:20000,bridging:0.4:1.5:3:20000,bridging:0.5:1.5:3:20000,bridging:0.5:1.5:10:20000,bridging:0.3:1.5:3:20000,bridging:0.34:1.5:3:20000,bridging:0.3:1.5:3:20000:merge,bridging:0.34:1.5:3:20000:merge,bridging:0.35:1.5:3:20000:merge"
    )]
    settings: Vec<String>,
    /// Where the ground labels come from, comma separated: `truth` (road, sidewalk,
    /// curb), or `zones` (the chain of graphs/vlp16.toml: remove_invalid, the body crop
    /// box, crop range 0.5-60 m, then the zone segmenter with sensor height 1.73 m).
    #[arg(long, value_delimiter = ',', default_value = "truth,zones")]
    ground: Vec<String>,
    /// Write the timed frames, our labels and normals here (for compare.py).
    #[arg(long)]
    write: Option<PathBuf>,
    /// Write the results as JSON here.
    #[arg(long)]
    json: Option<PathBuf>,
    /// Print one line per missed object (>= min points visible) to stderr: its range,
    /// points, how many are ground-labelled, and the clusters its points are in.
    #[arg(long)]
    explain_misses: bool,
}

/// Consecutive frames merged into the first one's sensor frame (true trajectory, pose
/// at each frame's first point) until `points` points.
fn dense_frames(
    frames: &[Frame],
    sim: &PacketSimulator,
    points: usize,
    wanted: usize,
) -> Vec<Frame> {
    let mut dense = Vec::new();
    let mut at = frames.len() / 4;
    while at < frames.len() && dense.len() < wanted {
        let base = sim.pose_at_ns(frames[at].first_point_ns);
        let mut merged = Frame {
            points: Vec::with_capacity(points),
            truth: Vec::with_capacity(points),
            first_point_ns: frames[at].first_point_ns,
            last_point_ns: frames[at].last_point_ns,
        };
        let mut next = at;
        while next < frames.len() && merged.points.len() < points {
            let pose = sim.pose_at_ns(frames[next].first_point_ns);
            for (p, &t) in frames[next].points.iter().zip(&frames[next].truth) {
                if merged.points.len() == points {
                    break;
                }
                let world = pose.sensor_to_world([f64::from(p.x), f64::from(p.y), f64::from(p.z)]);
                let s = base.world_to_sensor(world);
                merged.points.push(Point {
                    x: s[0] as f32,
                    y: s[1] as f32,
                    z: s[2] as f32,
                    ..*p
                });
                merged.truth.push(t);
            }
            next += 1;
        }
        if merged.points.len() == points {
            dense.push(merged);
        }
        // Leave a gap so the dense frames show different parts of the street.
        at = next + 20;
    }
    dense
}

/// Accuracy of one setting over the scored frames.
#[derive(Default, serde::Serialize)]
struct Accuracy {
    setting: String,
    /// Where the ground labels came from (`truth` or `zones`).
    ground: String,
    #[serde(flatten)]
    score: ObjectScore,
    mean_ms: f64,
}

/// `dbscan:EPS:MIN` or `euclidean:TOL:MIN:MAX`.
fn parse_setting(text: &str) -> anyhow::Result<Method> {
    let parts: Vec<&str> = text.split(':').collect();
    let method = match parts.as_slice() {
        ["dbscan", eps, min] => Method::Dbscan(DbscanParams {
            eps_m: eps.parse()?,
            min_points: min.parse()?,
        }),
        ["euclidean", tol, min, max] => Method::Euclidean(EuclideanParams {
            tolerance_m: tol.parse()?,
            min_points: min.parse()?,
            max_points: max.parse()?,
        }),
        ["bridging", tol, gaps, min, max, merge @ ..] => {
            let object_merge = match merge {
                [] => None,
                ["merge"] => Some(ObjectMergeParams::default()),
                ["merge", gap, part, overlap, length, width, height, min_range] => {
                    Some(ObjectMergeParams {
                        max_gap_m: gap.parse()?,
                        min_part_width_m: part.parse()?,
                        min_overlap: overlap.parse()?,
                        max_length_m: length.parse()?,
                        max_width_m: width.parse()?,
                        max_height_m: height.parse()?,
                        min_range_m: min_range.parse()?,
                    })
                }
                _ => bail!("setting {text:?}: after MAX, expected nothing, `merge` or `merge:GAP:PART_WIDTH:OVERLAP:LENGTH:WIDTH:HEIGHT:MIN_RANGE`"),
            };
            Method::RingBridging(RingBridgingParams {
                tolerance_m: tol.parse()?,
                ring_gaps: gaps.parse()?,
                min_points: min.parse()?,
                max_points: max.parse()?,
                object_merge,
                ..RingBridgingParams::default()
            })
        }
        _ => bail!(
            "setting {text:?} is not dbscan:EPS:MIN, euclidean:TOL:MIN:MAX or bridging:TOL:GAPS:MIN:MAX"
        ),
    };
    lidarflow_cluster::validate(&method)?;
    Ok(method)
}

fn method_name(m: &Method) -> String {
    match m {
        Method::Euclidean(p) => format!(
            "euclidean tol {} m, size {}..={}",
            p.tolerance_m, p.min_points, p.max_points
        ),
        Method::Dbscan(p) => format!("dbscan eps {} m, min_points {}", p.eps_m, p.min_points),
        Method::RingBridging(p) => {
            let merge = p.object_merge.map_or(String::new(), |m| {
                format!(
                    ", merge gap {} part {} overlap {} fits {}x{}x{} from {} m",
                    m.max_gap_m,
                    m.min_part_width_m,
                    m.min_overlap,
                    m.max_length_m,
                    m.max_width_m,
                    m.max_height_m,
                    m.min_range_m
                )
            });
            format!(
                "bridging tol {} m, {} ring gaps, size {}..={}{merge}",
                p.tolerance_m, p.ring_gaps, p.min_points, p.max_points
            )
        }
    }
}

/// Timings of one operation, ms.
#[derive(Default, serde::Serialize)]
struct Timing {
    operation: String,
    frame_kind: String,
    points_in: Vec<usize>,
    /// Wall clock per run.
    ms: Vec<f64>,
    /// CPU time of this thread per run (from /proc/thread-self/schedstat; empty where
    /// that file is missing): unlike wall time, not inflated when the run is preempted.
    cpu_ms: Vec<f64>,
    clusters: Vec<usize>,
}

/// Runs `f`, returning its result, wall ms and CPU ms (if measurable).
fn measure<T>(f: impl FnOnce() -> T) -> (T, f64, Option<f64>) {
    let cpu = thread_cpu_ns();
    let start = Instant::now();
    let r = f();
    let wall = start.elapsed().as_secs_f64() * 1e3;
    let cpu_ms = match (cpu, thread_cpu_ns()) {
        (Some(a), Some(b)) => Some(b.saturating_sub(a) as f64 * 1e-6),
        _ => None,
    };
    (r, wall, cpu_ms)
}

/// The non-ground points of a frame, in order (what Open3D gets).
fn non_ground(frame: &Frame) -> Vec<Point> {
    frame
        .points
        .iter()
        .filter(|p| p.label == label::NOT_GROUND)
        .copied()
        .collect()
}

/// Writes a little-endian `.npy` (version 1.0) of `shape` with dtype `descr`.
fn write_npy(path: &Path, descr: &str, shape: &[usize], data: &[u8]) -> anyhow::Result<()> {
    let dims: Vec<String> = shape.iter().map(|d| d.to_string()).collect();
    let shape = if dims.len() == 1 {
        format!("({},)", dims[0])
    } else {
        format!("({})", dims.join(", "))
    };
    let mut header = format!("{{'descr': '{descr}', 'fortran_order': False, 'shape': {shape}, }}");
    while (10 + header.len() + 1) % 64 != 0 {
        header.push(' ');
    }
    header.push('\n');
    let mut bytes = b"\x93NUMPY\x01\x00".to_vec();
    bytes.extend_from_slice(&(header.len() as u16).to_le_bytes());
    bytes.extend_from_slice(header.as_bytes());
    bytes.extend_from_slice(data);
    std::fs::write(path, bytes).with_context(|| format!("writing {}", path.display()))
}

fn f32_bytes(values: impl Iterator<Item = f32>) -> Vec<u8> {
    values.flat_map(f32::to_le_bytes).collect()
}

fn i32_bytes(values: impl Iterator<Item = i32>) -> Vec<u8> {
    values.flat_map(i32::to_le_bytes).collect()
}

#[derive(serde::Serialize)]
struct Report {
    seconds: f64,
    scene_seed: u64,
    frames: usize,
    mean_points: f64,
    mean_non_ground: f64,
    max_range_m: f64,
    match_m: f64,
    accuracy: Vec<Accuracy>,
    eps_m: f32,
    min_points: u32,
    tolerance_m: f32,
    normal_k: usize,
    normal_radius_m: f32,
    repeats: usize,
    timings: Vec<Timing>,
    timed_frames: Vec<String>,
}

fn main() -> anyhow::Result<()> {
    let args = Args::parse();
    let started = Instant::now();
    let (frames, sim) = street_frames(args.seconds, args.scene_seed)?;
    if frames.is_empty() {
        bail!("no whole frame in {} s", args.seconds);
    }
    let mean_points =
        frames.iter().map(|f| f.points.len()).sum::<usize>() as f64 / frames.len() as f64;
    let mean_non_ground = frames
        .iter()
        .map(|f| {
            f.points
                .iter()
                .filter(|p| p.label == label::NOT_GROUND)
                .count()
        })
        .sum::<usize>() as f64
        / frames.len() as f64;
    println!(
        "simulated and decoded {} s: {} whole frames, mean {:.0} points ({:.0} non-ground), in {:.1} s",
        args.seconds,
        frames.len(),
        mean_points,
        mean_non_ground,
        started.elapsed().as_secs_f64()
    );

    // Accuracy.
    let settings = args
        .settings
        .iter()
        .map(|s| parse_setting(s))
        .collect::<anyhow::Result<Vec<Method>>>()?;
    let mut ws = Workspace::new();
    let mut out = vec![Point::default(); frames.iter().map(|f| f.points.len()).max().unwrap_or(0)];
    let mut boxes = vec![ClusterBox::default(); usize::from(u16::MAX)];
    let mut accuracy = Vec::new();
    let matching = Matching {
        max_range_m: args.max_range_m,
        match_m: args.match_m,
        explain_misses: args.explain_misses,
    };
    let scored: Vec<&Frame> = frames.iter().step_by(args.eval_every.max(1)).collect();
    let mut sources: Vec<(String, Vec<Frame>)> = Vec::new();
    let mut chain =
        Chain::from_graph(&Path::new(env!("CARGO_MANIFEST_DIR")).join("../graphs/vlp16.toml"))?;
    for source in &args.ground {
        match source.as_str() {
            "truth" => sources.push((source.clone(), Vec::new())),
            "zones" => {
                let chained = scored
                    .iter()
                    .map(|f| chain.ground(f))
                    .collect::<anyhow::Result<Vec<Frame>>>()?;
                sources.push((source.clone(), chained));
            }
            other => bail!("--ground {other:?}: expected truth or zones"),
        }
    }
    for (source, chained) in &sources {
        let set: Vec<&Frame> = if source == "truth" {
            scored.clone()
        } else {
            chained.iter().collect()
        };
        for method in &settings {
            let mut acc = Accuracy {
                setting: method_name(method),
                ground: source.clone(),
                ..Accuracy::default()
            };
            let mut total_ms = 0.0;
            for frame in &set {
                let start = Instant::now();
                let r = cluster(
                    method,
                    BoxFit::LShape,
                    &frame.points,
                    &mut out,
                    &mut boxes,
                    &mut ws,
                )?;
                total_ms += start.elapsed().as_secs_f64() * 1e3;
                let n = frame.points.len();
                acc.score.add_frame(
                    frame,
                    &out[..n],
                    &boxes[..r.clusters],
                    method.min_points(),
                    &matching,
                );
            }
            acc.mean_ms = total_ms / acc.score.frames.max(1) as f64;
            accuracy.push(acc);
        }
    }
    println!(
        "\naccuracy: {} frames (every {}th), objects within {} m, match within {} m (x, y); ground from the truth or from the chain filter -> zones",
        accuracy.first().map_or(0, |a| a.score.frames),
        args.eval_every,
        args.max_range_m,
        args.match_m
    );
    println!("| ground | setting | car recall (all) | car recall (>= min pts) | car precision | ped recall (all) | ped recall (>= min pts) | ped precision | clusters <= range (other) | ms/frame |");
    println!("|---|---|---:|---:|---:|---:|---:|---:|---:|---:|");
    let mut diagnostics = Vec::new();
    for Accuracy {
        setting,
        ground,
        score: a,
        mean_ms,
    } in &accuracy
    {
        let why = |c: &ClassScore| {
            format!(
                "missed {}: {} unclustered, {} merged, {} split/offset; unmatched clusters {}: {} split, {} other",
                c.objects_dense - c.found_dense,
                c.missed_unclustered,
                c.missed_merged,
                c.missed_offset,
                c.clusters - c.clusters_matched,
                c.unmatched_split,
                c.unmatched_other
            )
        };
        diagnostics.push(format!(
            "{ground} / {setting}: car {} | ped {}",
            why(&a.car),
            why(&a.pedestrian)
        ));
        println!(
            "| {ground} | {setting} | {:.3} ({}/{}) | {:.3} ({}/{}) | {:.3} ({}/{}) | {:.3} ({}/{}) | {:.3} ({}/{}) | {:.3} ({}/{}) | {} ({}) | {mean_ms:.2} |",
            a.car.recall(), a.car.found, a.car.objects,
            a.car.recall_dense(), a.car.found_dense, a.car.objects_dense,
            a.car.precision(), a.car.clusters_matched, a.car.clusters,
            a.pedestrian.recall(), a.pedestrian.found, a.pedestrian.objects,
            a.pedestrian.recall_dense(), a.pedestrian.found_dense, a.pedestrian.objects_dense,
            a.pedestrian.precision(), a.pedestrian.clusters_matched, a.pedestrian.clusters,
            a.clusters_in_range, a.clusters_other
        );
    }

    for d in &diagnostics {
        println!("- {d}");
    }

    // Speed.
    let step = (frames.len() / args.timing_frames.max(1)).max(1);
    let vlp: Vec<&Frame> = frames
        .iter()
        .step_by(step)
        .take(args.timing_frames)
        .collect();
    let dense = if args.dense_points > 0 {
        dense_frames(&frames, &sim, args.dense_points, args.dense_frames)
    } else {
        Vec::new()
    };
    let dbscan = Method::Dbscan(DbscanParams {
        eps_m: args.eps_m,
        min_points: args.min_points,
    });
    let euclid = Method::Euclidean(EuclideanParams {
        tolerance_m: args.tolerance_m,
        min_points: 1,
        max_points: u32::MAX,
    });
    let mut timings = Vec::new();
    let mut timed_frames = Vec::new();
    let mut nws = NormalWorkspace::new();
    let mut normals = vec![[0.0f32; 3]; args.dense_points.max(out.len())];
    out.resize(normals.len(), Point::default());
    if let Some(dir) = &args.write {
        std::fs::create_dir_all(dir)?;
    }
    let kinds: [(&str, Vec<&Frame>); 2] = [("vlp16", vlp), ("dense", dense.iter().collect())];
    for (kind, set) in kinds.iter() {
        let mut t_db = Timing {
            operation: "dbscan+boxes".into(),
            frame_kind: kind.to_string(),
            ..Timing::default()
        };
        let mut t_db_labels = Timing {
            operation: "dbscan labels only".into(),
            frame_kind: kind.to_string(),
            ..Timing::default()
        };
        let mut t_eu = Timing {
            operation: "euclidean+boxes".into(),
            frame_kind: kind.to_string(),
            ..Timing::default()
        };
        let mut t_n = Timing {
            operation: "normals".into(),
            frame_kind: kind.to_string(),
            ..Timing::default()
        };
        for (fi, frame) in set.iter().enumerate() {
            // Open3D gets exactly these points; so do we (ground points would be
            // skipped anyway, but the copy keeps the comparison 1:1).
            let input = non_ground(frame);
            let n = input.len();
            let mut once = |m: &Method,
                            keep_boxes: bool|
             -> anyhow::Result<(f64, Option<f64>, ClusterResult)> {
                let b: &mut [ClusterBox] = if keep_boxes { &mut boxes } else { &mut [] };
                let (r, wall, cpu) =
                    measure(|| cluster(m, BoxFit::LShape, &input, &mut out, b, &mut ws));
                Ok((wall, cpu, r?))
            };
            // Warm-up (grows the workspace).
            once(&dbscan, true)?;
            once(&euclid, true)?;
            let record = |t: &mut Timing, wall: f64, cpu: Option<f64>, count: usize, n: usize| {
                t.ms.push(wall);
                t.cpu_ms.extend(cpu);
                t.clusters.push(count);
                t.points_in.push(n);
            };
            for _ in 0..args.repeats {
                let (wall, cpu, r) = once(&dbscan, true)?;
                record(&mut t_db, wall, cpu, r.clusters, n);
                let (wall, cpu, r) = once(&dbscan, false)?;
                record(&mut t_db_labels, wall, cpu, r.truncated_clusters, n);
                let (wall, cpu, r) = once(&euclid, true)?;
                record(&mut t_eu, wall, cpu, r.clusters, n);
                let (nr, wall, cpu) = measure(|| {
                    estimate_normals(
                        &frame.points,
                        args.normal_k,
                        args.normal_radius_m,
                        &mut normals,
                        &mut nws,
                    )
                });
                record(&mut t_n, wall, cpu, nr?.estimated, frame.points.len());
            }
            let name = format!("{kind}_{fi}");
            if let Some(dir) = &args.write {
                let all = &frame.points;
                write_npy(
                    &dir.join(format!("{name}_all.npy")),
                    "<f4",
                    &[all.len(), 3],
                    &f32_bytes(all.iter().flat_map(|p| [p.x, p.y, p.z])),
                )?;
                write_npy(
                    &dir.join(format!("{name}_nonground.npy")),
                    "<f4",
                    &[n, 3],
                    &f32_bytes(input.iter().flat_map(|p| [p.x, p.y, p.z])),
                )?;
                for (m, tag) in [(&dbscan, "dbscan"), (&euclid, "euclid")] {
                    let r = cluster(m, BoxFit::LShape, &input, &mut out, &mut boxes, &mut ws)?;
                    if r.truncated_clusters > 0 {
                        bail!("{name}: {} clusters truncated", r.truncated_clusters);
                    }
                    write_npy(
                        &dir.join(format!("{name}_{tag}.npy")),
                        "<i4",
                        &[n],
                        &i32_bytes(out[..n].iter().map(|p| i32::from(p.cluster) - 1)),
                    )?;
                }
                estimate_normals(
                    all,
                    args.normal_k,
                    args.normal_radius_m,
                    &mut normals,
                    &mut nws,
                )?;
                write_npy(
                    &dir.join(format!("{name}_normals.npy")),
                    "<f4",
                    &[all.len(), 3],
                    &f32_bytes(normals[..all.len()].iter().flatten().copied()),
                )?;
            }
            timed_frames.push(name);
        }
        timings.extend([t_db, t_db_labels, t_eu, t_n]);
    }
    println!(
        "\nspeed, single thread, {} runs per frame: wall p50 / p99 / max ms, CPU p50 ms",
        args.repeats
    );
    println!("| operation | frames | points in (mean) | p50 ms | p99 ms | max ms | CPU p50 ms |");
    println!("|---|---|---:|---:|---:|---:|---:|");
    for t in &timings {
        if t.ms.is_empty() {
            continue;
        }
        let mean_in = t.points_in.iter().sum::<usize>() as f64 / t.points_in.len() as f64;
        println!(
            "| {} | {} | {:.0} | {:.3} | {:.3} | {:.3} | {:.3} |",
            t.operation,
            t.frame_kind,
            mean_in,
            percentile(&t.ms, 0.5),
            percentile(&t.ms, 0.99),
            percentile(&t.ms, 1.0),
            percentile(&t.cpu_ms, 0.5)
        );
    }

    let report = Report {
        seconds: args.seconds,
        scene_seed: args.scene_seed,
        frames: frames.len(),
        mean_points,
        mean_non_ground,
        max_range_m: args.max_range_m,
        match_m: args.match_m,
        accuracy,
        eps_m: args.eps_m,
        min_points: args.min_points,
        tolerance_m: args.tolerance_m,
        normal_k: args.normal_k,
        normal_radius_m: args.normal_radius_m,
        repeats: args.repeats,
        timings,
        timed_frames,
    };
    let json = serde_json::to_string_pretty(&report)?;
    if let Some(dir) = &args.write {
        std::fs::write(dir.join("rust.json"), &json)?;
    }
    if let Some(path) = &args.json {
        std::fs::write(path, &json).with_context(|| format!("writing {}", path.display()))?;
    }
    Ok(())
}
