//! `chain_eval`: the perception chain filter -> ground -> cluster of a graph file,
//! timed stage by stage on simulated VLP-16 street frames, single thread.
//!
//! Runs the `filter`, `ground` and `cluster` nodes of `graphs/vlp16.toml` with their
//! parameters (checked against the file's text),
//! simulates `--seconds` of the street drive (genuine VLP-16 packets from
//! `lidarflow-sim`, decoded by `lidarflow-velodyne`), and runs the three stages on every
//! whole frame `--repeats` times, each stage into its own output as the nodes do.
//! Prints p50 / p99 / max per stage and for the chain (the sum of the three stages of
//! one run), in wall time and in the thread's CPU time.
//!
//! With `--write DIR` it writes the frames (`frames_xyz.npy`, `frames_len.npy`) and
//! `rust.json` (parameters, per-run times and per-frame counts) for
//! `bench/chain/compare.py`, which runs Open3D's equivalent chain on the same points.

use lidarflow_bench::{percentile, thread_cpu_ns};
use std::path::{Path, PathBuf};
use std::time::Instant;

use anyhow::{bail, Context};
use clap::Parser;
use lidarflow_cloud::{label, ClusterBox, Point};
use lidarflow_filter::Step;
use lidarflow_sim::{Echo, GroundTruth, PacketSimulator, Scene, Trajectory, Vlp16Config};
use lidarflow_velodyne::{Decoder, DecoderConfig, FrameInfo, FrameSink, Model, PointSink};

#[derive(Parser)]
#[command(about = "The filter -> ground -> cluster chain of a graph, timed per stage")]
struct Args {
    /// Graph file whose filter, ground and cluster nodes are run.
    #[arg(long, default_value = "graphs/vlp16.toml")]
    graph: PathBuf,
    /// Seconds of street to simulate (10 frames per second).
    #[arg(long, default_value_t = 32.0)]
    seconds: f64,
    /// Street layout seed.
    #[arg(long, default_value_t = 7)]
    scene_seed: u64,
    /// Timed runs of the chain on each frame (after one warm-up pass over all frames).
    #[arg(long, default_value_t = 3)]
    repeats: usize,
    /// Write the frames and the timings here (for bench/chain/compare.py).
    #[arg(long)]
    write: Option<PathBuf>,
    /// Write one line per frame with hashes of the stages' outputs (labels, cluster
    /// ids, boxes) here: two builds' files differ where their results do.
    #[arg(long)]
    digest: Option<PathBuf>,
}

/// FNV-1a over bytes (a digest to compare runs, not a security hash).
fn fnv(hash: u64, bytes: &[u8]) -> u64 {
    bytes.iter().fold(hash, |h, &b| {
        (h ^ u64::from(b)).wrapping_mul(0x100_0000_01b3)
    })
}

const FNV_START: u64 = 0xcbf2_9ce4_8422_2325;

/// Collects decoded frames (whole revolutions only).
#[derive(Default)]
struct Collect {
    points: Vec<Point>,
    frames: Vec<Vec<Point>>,
}

impl PointSink for Collect {
    fn push(&mut self, point: Point) -> bool {
        self.points.push(point);
        true
    }
}

impl FrameSink for Collect {
    fn finish(&mut self, frame: &FrameInfo) {
        let points = std::mem::take(&mut self.points);
        if !frame.partial {
            self.frames.push(points);
        }
    }
}

/// Simulates and decodes `seconds` of the street.
fn street_frames(seconds: f64, scene_seed: u64) -> anyhow::Result<Vec<Vec<Point>>> {
    let mut sim = PacketSimulator::new(
        Scene::street(scene_seed),
        Trajectory::street(),
        Vlp16Config::default(),
    )
    .map_err(|e| anyhow::anyhow!("simulator: {e}"))?;
    let mut decoder = Decoder::new(DecoderConfig::new(Model::Vlp16))?;
    let mut sink = Collect::default();
    let packets = (seconds * PacketSimulator::packets_per_second()).ceil() as u64;
    let mut packet = [0u8; 1206];
    let mut truth = [GroundTruth::default(); 384];
    for _ in 0..packets {
        let stamp = sim.next_packet(&mut packet, &mut truth);
        let before = sink.points.len();
        let hits = truth.iter().filter(|t| t.echo == Echo::Hit).count();
        decoder.push_packet(&packet, stamp.capture_ns, &mut sink);
        // A frame may finish inside the packet; only a packet wholly inside one frame
        // can be checked this way.
        let after = sink.points.len();
        if after >= before && after - before > hits {
            bail!("packet {}: more points than returns", stamp.index);
        }
    }
    decoder.flush(&mut sink);
    Ok(sink.frames)
}

/// The chain's three stages as the graph's nodes configure them.
struct Chain {
    filter: Vec<Step>,
    ground: lidarflow_segment::Method,
    cluster: lidarflow_cluster::Method,
    box_fit: lidarflow_cluster::BoxFit,
    max_clusters: usize,
}

/// The chain a graph file configures: its (first) `filter`, `ground` and `cluster`
/// nodes, read through `lidarflow-kinds`, so the benchmark runs exactly what
/// `lidarflow run` would, defaults included.
fn load_chain(path: &Path) -> anyhow::Result<Chain> {
    use lidarflow_kinds::{cluster::ClusterParams, filter::FilterParams, ground::GroundParams};
    let graph = lidarflow_kinds::load(path).map_err(|e| anyhow::anyhow!("{e}"))?;
    let filter = graph.first::<FilterParams>().map(|p| p.steps.clone());
    let ground = graph.first::<GroundParams>().map(|p| p.method);
    let cluster = graph
        .first::<ClusterParams>()
        .map(|p| (p.method, p.box_fit, p.max_clusters));
    let (Some(filter), Some(ground), Some((cluster, box_fit, max_clusters))) =
        (filter, ground, cluster)
    else {
        bail!(
            "{} has no filter -> ground -> cluster chain",
            path.display()
        );
    };
    Ok(Chain {
        filter,
        ground,
        cluster,
        box_fit,
        max_clusters,
    })
}

/// Runs `f`: its result, wall ms, CPU ms (NaN when unmeasurable).
fn measure<T>(f: impl FnOnce() -> T) -> (T, f64, f64) {
    let cpu = thread_cpu_ns();
    let start = Instant::now();
    let r = f();
    let wall = start.elapsed().as_secs_f64() * 1e3;
    let cpu_ms = match (cpu, thread_cpu_ns()) {
        (Some(a), Some(b)) => b.saturating_sub(a) as f64 * 1e-6,
        _ => f64::NAN,
    };
    (r, wall, cpu_ms)
}

/// Per-run times of one stage, ms.
#[derive(Default, serde::Serialize)]
struct StageTimes {
    wall_ms: Vec<f64>,
    cpu_ms: Vec<f64>,
}

/// Counts of one frame through the chain.
#[derive(Default, Clone, Copy, serde::Serialize)]
struct FrameCounts {
    points: usize,
    filtered: usize,
    ground: usize,
    candidates: usize,
    clusters: usize,
    clustered_points: usize,
}

#[derive(serde::Serialize)]
struct Report {
    graph: String,
    seconds: f64,
    scene_seed: u64,
    repeats: usize,
    filter: String,
    ground: String,
    cluster: String,
    /// The crop parameters compare.py mirrors.
    crop_box_min_m: [f32; 3],
    crop_box_max_m: [f32; 3],
    crop_range_m: [f32; 2],
    tolerance_m: f32,
    min_cluster_points: u32,
    max_cluster_points: u32,
    stages: Vec<(String, StageTimes)>,
    frames: Vec<FrameCounts>,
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

fn main() -> anyhow::Result<()> {
    let args = Args::parse();
    let chain = load_chain(&args.graph)?;
    let started = Instant::now();
    let frames = street_frames(args.seconds, args.scene_seed)?;
    if frames.is_empty() {
        bail!("no whole frame in {} s", args.seconds);
    }
    let max_points = frames.iter().map(Vec::len).max().unwrap_or(0);
    let mean_points = frames.iter().map(Vec::len).sum::<usize>() as f64 / frames.len() as f64;
    println!(
        "SIMD: {} (LIDARFLOW_SIMD=off for the baseline build)",
        lidarflow_cloud::simd::level()
    );
    println!(
        "graph {}: filter {:?}\n  ground {:?}\n  cluster {:?}, {:?}, {} boxes",
        args.graph.display(),
        chain.filter,
        chain.ground,
        chain.cluster,
        chain.box_fit,
        chain.max_clusters
    );
    println!(
        "simulated and decoded {} s (seed {}): {} whole frames, mean {:.0} points, in {:.1} s",
        args.seconds,
        args.scene_seed,
        frames.len(),
        mean_points,
        started.elapsed().as_secs_f64()
    );

    // Each stage writes its own output, as each node loans its own sample.
    let mut filtered = vec![Point::default(); max_points];
    let mut grounded = vec![Point::default(); max_points];
    let mut clustered = vec![Point::default(); max_points];
    let mut boxes = vec![ClusterBox::default(); chain.max_clusters];
    let mut fws = lidarflow_filter::Workspace::new();
    let mut gws = lidarflow_segment::Workspace::new();
    let mut cws = lidarflow_cluster::Workspace::new();
    let names = ["filter", "ground", "cluster", "chain"];
    let mut times: Vec<StageTimes> = names.iter().map(|_| StageTimes::default()).collect();
    let mut counts = vec![FrameCounts::default(); frames.len()];
    let mut digest = String::new();
    for pass in 0..=args.repeats {
        for (fi, frame) in frames.iter().enumerate() {
            let (n, w0, c0) =
                measure(|| lidarflow_filter::apply(&chain.filter, frame, &mut filtered, &mut fws));
            let n = n?;
            let (model, w1, c1) = measure(|| {
                lidarflow_segment::segment(&chain.ground, &filtered[..n], &mut grounded, &mut gws)
            });
            let model = model?;
            let (r, w2, c2) = measure(|| {
                lidarflow_cluster::cluster(
                    &chain.cluster,
                    chain.box_fit,
                    &grounded[..n],
                    &mut clustered,
                    &mut boxes,
                    &mut cws,
                )
            });
            let r = r?;
            if pass == 0 {
                // Warm-up pass (grows the workspaces); record the counts.
                counts[fi] = FrameCounts {
                    points: frame.len(),
                    filtered: n,
                    ground: model.ground_points,
                    candidates: r.candidate_points,
                    clusters: r.clusters,
                    clustered_points: r.clustered_points,
                };
                let labels: Vec<u8> = grounded[..n].iter().map(|p| p.label).collect();
                let ids: Vec<u8> = clustered[..n]
                    .iter()
                    .flat_map(|p| p.cluster.to_le_bytes())
                    .collect();
                let box_bytes: Vec<u8> = boxes[..r.clusters]
                    .iter()
                    .flat_map(|b| {
                        let mut v = vec![b.id as f32, b.point_count as f32];
                        v.extend(b.centroid.iter().chain(&b.aabb_min).chain(&b.aabb_max));
                        v.extend(b.obb_center.iter().chain(&b.obb_size));
                        v.push(b.obb_yaw_rad);
                        v.into_iter().flat_map(f32::to_le_bytes)
                    })
                    .collect();
                digest.push_str(&format!(
                    "{fi} filtered {n} ground {} labels {:016x} clusters {} ids {:016x} boxes {:016x}\n",
                    model.ground_points,
                    fnv(FNV_START, &labels),
                    r.clusters,
                    fnv(FNV_START, &ids),
                    fnv(FNV_START, &box_bytes)
                ));
                debug_assert_eq!(
                    grounded[..n]
                        .iter()
                        .filter(|p| p.label == label::GROUND)
                        .count(),
                    model.ground_points
                );
                continue;
            }
            for (t, (w, c)) in
                times
                    .iter_mut()
                    .zip([(w0, c0), (w1, c1), (w2, c2), (w0 + w1 + w2, c0 + c1 + c2)])
            {
                t.wall_ms.push(w);
                t.cpu_ms.push(c);
            }
        }
    }
    let mean = |f: fn(&FrameCounts) -> usize| {
        counts.iter().map(f).sum::<usize>() as f64 / counts.len() as f64
    };
    println!(
        "per frame (mean): {:.0} points -> filter {:.0} -> ground {:.0}, not ground {:.0} -> {:.1} clusters of {:.0} points",
        mean(|c| c.points),
        mean(|c| c.filtered),
        mean(|c| c.ground),
        mean(|c| c.candidates),
        mean(|c| c.clusters),
        mean(|c| c.clustered_points)
    );
    println!(
        "\nlidarflow, single thread, {} frames x {} runs: ms per frame",
        frames.len(),
        args.repeats
    );
    println!("| stage | wall p50 | wall p99 | wall max | CPU p50 | CPU p99 | CPU max |");
    println!("|---|---:|---:|---:|---:|---:|---:|");
    for (name, t) in names.iter().zip(&times) {
        println!(
            "| {name} | {:.3} | {:.3} | {:.3} | {:.3} | {:.3} | {:.3} |",
            percentile(&t.wall_ms, 0.5),
            percentile(&t.wall_ms, 0.99),
            percentile(&t.wall_ms, 1.0),
            percentile(&t.cpu_ms, 0.5),
            percentile(&t.cpu_ms, 0.99),
            percentile(&t.cpu_ms, 1.0),
        );
    }

    // The tail: frames that are slow in every run (their data), or the machine's noise?
    // Each frame's best run of each stage is what the frame itself costs.
    let frame_count = frames.len();
    let best = |t: &StageTimes, fi: usize| {
        (0..args.repeats)
            .map(|r| t.cpu_ms[r * frame_count + fi])
            .fold(f64::INFINITY, f64::min)
    };
    let bests: Vec<Vec<f64>> = times
        .iter()
        .map(|t| (0..frame_count).map(|fi| best(t, fi)).collect())
        .collect();
    println!(
        "\neach frame's best of its {} runs, CPU ms (the frames' own cost, less the machine's noise)",
        args.repeats
    );
    println!("| stage | p50 | p99 | max |");
    println!("|---|---:|---:|---:|");
    for (name, b) in names.iter().zip(&bests) {
        println!(
            "| {name} | {:.3} | {:.3} | {:.3} |",
            percentile(b, 0.5),
            percentile(b, 0.99),
            percentile(b, 1.0)
        );
    }
    let mut slowest: Vec<usize> = (0..frame_count).collect();
    slowest.sort_by(|&a, &b| bests[3][b].total_cmp(&bests[3][a]));
    println!(
        "slowest frames by that cost: frame: chain = filter + ground + cluster ms; points, \
         not ground, clusters (mean frame: {:.0}, {:.0}, {:.1})",
        mean(|c| c.points),
        mean(|c| c.candidates),
        mean(|c| c.clusters)
    );
    for &fi in slowest.iter().take(5) {
        let c = counts[fi];
        println!(
            "  {fi}: {:.2} = {:.2} + {:.2} + {:.2} ms; {}, {}, {}",
            bests[3][fi],
            bests[0][fi],
            bests[1][fi],
            bests[2][fi],
            c.points,
            c.candidates,
            c.clusters
        );
    }

    if let Some(path) = &args.digest {
        std::fs::write(path, &digest).with_context(|| format!("writing {}", path.display()))?;
    }
    if let Some(dir) = &args.write {
        std::fs::create_dir_all(dir)?;
        let xyz: Vec<u8> = frames
            .iter()
            .flatten()
            .flat_map(|p| [p.x, p.y, p.z])
            .flat_map(f32::to_le_bytes)
            .collect();
        let total = frames.iter().map(Vec::len).sum::<usize>();
        write_npy(&dir.join("frames_xyz.npy"), "<f4", &[total, 3], &xyz)?;
        let lens: Vec<u8> = frames
            .iter()
            .flat_map(|f| (f.len() as i64).to_le_bytes())
            .collect();
        write_npy(&dir.join("frames_len.npy"), "<i8", &[frames.len()], &lens)?;
        let mut crop_box = ([0.0; 3], [0.0; 3]);
        let mut crop_range = [0.0, f32::INFINITY];
        for step in &chain.filter {
            match *step {
                Step::CropBox {
                    min_m,
                    max_m,
                    keep_inside: false,
                } => crop_box = (min_m, max_m),
                Step::CropRange { min_m, max_m } => crop_range = [min_m, max_m],
                Step::RemoveInvalid => {}
                other => bail!("compare.py mirrors no {} step", other.name()),
            }
        }
        let (tolerance_m, min_cluster_points, max_cluster_points) = match chain.cluster {
            lidarflow_cluster::Method::Euclidean(p) => (p.tolerance_m, p.min_points, p.max_points),
            // Open3D has no ring bridging or object merge: its stand-in is Euclidean
            // clustering at the same (horizontal) tolerance and size filter.
            lidarflow_cluster::Method::RingBridging(p) => {
                (p.tolerance_m, p.min_points, p.max_points)
            }
            _ => bail!("compare.py mirrors Euclidean clustering and ring bridging only"),
        };
        let report = Report {
            graph: args.graph.display().to_string(),
            seconds: args.seconds,
            scene_seed: args.scene_seed,
            repeats: args.repeats,
            filter: format!("{:?}", chain.filter),
            ground: format!("{:?}", chain.ground),
            cluster: format!("{:?}, {:?}", chain.cluster, chain.box_fit),
            crop_box_min_m: crop_box.0,
            crop_box_max_m: crop_box.1,
            crop_range_m: crop_range,
            tolerance_m,
            min_cluster_points,
            max_cluster_points,
            stages: names
                .iter()
                .map(|s| s.to_string())
                .zip(std::mem::take(&mut times))
                .collect(),
            frames: counts,
        };
        std::fs::write(dir.join("rust.json"), serde_json::to_string(&report)?)?;
        println!("wrote {}", dir.display());
    }
    Ok(())
}
