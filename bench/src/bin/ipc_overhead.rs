//! `ipc_overhead`: what lidarflow's processes and shared memory cost a frame.
//!
//! The same capture, the same chain (the graph's `filter`, `ground` and `cluster`
//! nodes, read through `lidarflow-kinds`), frame for frame: once called in one thread
//! of one process at the recorded pace (no IPC; each stage into its own buffer, as each
//! node writes its own loaned sample), and once as the graph ran under `lidarflow
//! profile --speed 1` (four processes, iceoryx2), read from that run's `frames.csv`.
//! Frames are paired by sequence number (both decode with the same decoder), and per
//! frame the graph's end-to-end time (source complete -> cluster done) is set against
//! the in-process sum of the three stages.

use lidarflow_bench::{percentile, thread_cpu_ns};
use std::collections::HashMap;
use std::path::PathBuf;
use std::time::{Duration, Instant};

use anyhow::{bail, Context};
use clap::Parser;
use lidarflow_cloud::{ClusterBox, Point};
use lidarflow_velodyne::{Decoder, DecoderConfig, FrameInfo, FrameSink, PointSink};

#[derive(Parser)]
#[command(about = "The chain in one process against the same chain as a graph, per frame")]
struct Args {
    /// The capture both ran.
    #[arg(long)]
    pcap: PathBuf,
    /// The graph file whose filter, ground and cluster nodes are run.
    #[arg(long)]
    graph: PathBuf,
    /// The `lidarflow profile` output folder of the graph's run on the capture.
    #[arg(long)]
    profile: PathBuf,
    /// The leaf stage whose end-to-end age is the graph's time per frame.
    #[arg(long, default_value = "cluster")]
    leaf: String,
    /// Frames to run in process (the first N of the capture).
    #[arg(long)]
    frames: Option<usize>,
    /// Write the per-frame pairs as JSON here.
    #[arg(long)]
    json: Option<PathBuf>,
}

#[derive(Default)]
struct Collect {
    points: Vec<Point>,
    frames: Vec<(u64, u64, Vec<Point>)>,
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
        self.frames.push((frame.index, frame.last_point_ns, points));
    }
}

fn main() -> anyhow::Result<()> {
    let args = Args::parse();
    use lidarflow_kinds::{
        cluster::ClusterParams, filter::FilterParams, ground::GroundParams,
        velodyne::VelodyneParams,
    };
    let graph = lidarflow_kinds::load(&args.graph).map_err(|e| anyhow::anyhow!("{e}"))?;
    let sensor = graph.first::<VelodyneParams>().cloned();
    let filter = graph.first::<FilterParams>().map(|p| p.steps.clone());
    let ground = graph.first::<GroundParams>().map(|p| p.method);
    let cluster = graph
        .first::<ClusterParams>()
        .map(|p| (p.method, p.box_fit, p.max_clusters));
    let (Some(sensor), Some(filter), Some(ground), Some((method, box_fit, max_clusters))) =
        (sensor, filter, ground, cluster)
    else {
        bail!(
            "{} has no velodyne -> filter -> ground -> cluster chain",
            args.graph.display()
        );
    };

    // Decode the capture as the graph's velodyne node does (its model and settings).
    let file =
        std::fs::File::open(&args.pcap).with_context(|| format!("{}", args.pcap.display()))?;
    let mut reader = lidarflow_pcap::Reader::new(std::io::BufReader::new(file))?;
    let mut config = DecoderConfig::new(sensor.model);
    config.return_mode = sensor.return_mode;
    config.cut_azimuth_deg = sensor.cut_angle_deg;
    config.fov_deg = sensor.fov_deg;
    config.min_range_m = sensor.min_range_m;
    config.max_range_m = sensor.max_range_m;
    let mut decoder = Decoder::new(config)?;
    let mut sink = Collect::default();
    while let Some(packet) = reader.next_udp(&lidarflow_pcap::Filter::ANY) {
        let packet = packet?;
        if packet.dst.port() == 2368 {
            decoder.push_packet(packet.payload, packet.timestamp_ns, &mut sink);
        }
    }
    decoder.flush(&mut sink);
    let mut frames = sink.frames;
    if let Some(n) = args.frames {
        frames.truncate(n);
    }
    let max_points = frames.iter().map(|f| f.2.len()).max().unwrap_or(0);
    let mut filtered = vec![Point::default(); max_points];
    let mut grounded = vec![Point::default(); max_points];
    let mut clustered = vec![Point::default(); max_points];
    let mut boxes = vec![ClusterBox::default(); max_clusters];
    let mut fws = lidarflow_filter::Workspace::new();
    let mut gws = lidarflow_segment::Workspace::new();
    let mut cws = lidarflow_cluster::Workspace::new();

    // At the recorded pace: frame i is processed when it would have completed.
    let first_ns = frames.first().map_or(0, |f| f.1);
    let start = Instant::now();
    let mut in_process: HashMap<u64, f64> = HashMap::new();
    let mut cpu_ns = 0u64;
    for (index, last_point_ns, points) in &frames {
        let due = Duration::from_nanos(last_point_ns.saturating_sub(first_ns));
        if let Some(wait) = due.checked_sub(start.elapsed()) {
            std::thread::sleep(wait);
        }
        let cpu = thread_cpu_ns().unwrap_or(0);
        let t = Instant::now();
        let n = lidarflow_filter::apply(&filter, points, &mut filtered, &mut fws)?;
        lidarflow_segment::segment(&ground, &filtered[..n], &mut grounded, &mut gws)?;
        lidarflow_cluster::cluster(
            &method,
            box_fit,
            &grounded[..n],
            &mut clustered,
            &mut boxes,
            &mut cws,
        )?;
        in_process.insert(*index, t.elapsed().as_secs_f64() * 1e3);
        cpu_ns += thread_cpu_ns().unwrap_or(0).saturating_sub(cpu);
    }
    let in_process_cpu_ms = cpu_ns as f64 / 1e6 / frames.len().max(1) as f64;
    // The graph's CPU per frame: every process of the chain but the source (the
    // in-process run is handed decoded frames), from its report.
    let report_path = args.profile.join("report.json");
    let report: serde_json::Value = serde_json::from_str(
        &std::fs::read_to_string(&report_path)
            .with_context(|| format!("{}", report_path.display()))?,
    )?;
    let stages = report["stages"]
        .as_array()
        .context("report.json has no stages")?;
    let chain_cpu_s: f64 = stages
        .iter()
        .filter(|s| s["input"].is_string())
        .filter_map(|s| s["cpu_s"].as_f64())
        .sum();
    let graph_frames = stages
        .iter()
        .find(|s| s["name"] == args.leaf.as_str())
        .and_then(|s| s["frames_out"].as_u64())
        .unwrap_or(0);
    let graph_cpu_ms = chain_cpu_s * 1e3 / graph_frames.max(1) as f64;

    // The graph's run: the leaf's age per frame.
    let csv_path = args.profile.join("frames.csv");
    let csv =
        std::fs::read_to_string(&csv_path).with_context(|| format!("{}", csv_path.display()))?;
    let mut graph_ms: HashMap<u64, f64> = HashMap::new();
    for line in csv.lines().skip(1) {
        let cells: Vec<&str> = line.split(',').collect();
        if cells.len() == 6 && cells[0] == args.leaf {
            graph_ms.insert(cells[1].parse()?, cells[5].parse()?);
        }
    }
    let mut pairs: Vec<(u64, f64, f64)> = in_process
        .iter()
        .filter_map(|(seq, a)| graph_ms.get(seq).map(|g| (*seq, *a, *g)))
        .collect();
    pairs.sort_by_key(|p| p.0);
    if pairs.is_empty() {
        bail!(
            "no frame of {} matched the in-process run",
            csv_path.display()
        );
    }
    let a: Vec<f64> = pairs.iter().map(|p| p.1).collect();
    let g: Vec<f64> = pairs.iter().map(|p| p.2).collect();
    let d: Vec<f64> = pairs.iter().map(|p| p.2 - p.1).collect();
    println!(
        "{} frames paired (of {} in process, {} in the graph)",
        pairs.len(),
        in_process.len(),
        graph_ms.len()
    );
    println!(
        "{:<34} {:>9} {:>9} {:>9}",
        "ms per frame", "p50", "p99", "max"
    );
    for (name, v) in [
        ("in one process (sum of 3 stages)", &a),
        ("graph, 4 processes (end to end)", &g),
        ("graph - in process (same frame)", &d),
    ] {
        println!(
            "{name:<34} {:>9.3} {:>9.3} {:>9.3}",
            percentile(v, 0.5),
            percentile(v, 0.99),
            percentile(v, 1.0)
        );
    }
    println!(
        "CPU per frame: in process {in_process_cpu_ms:.3} ms, graph {graph_cpu_ms:.3} ms (its {} consumer processes, idle wake-ups and stats included): {:.3} ({:+.1} %)",
        stages.iter().filter(|s| s["input"].is_string()).count(),
        graph_cpu_ms / in_process_cpu_ms,
        (graph_cpu_ms / in_process_cpu_ms - 1.0) * 100.0
    );
    let ratio = |q: f64| percentile(&g, q) / percentile(&a, q);
    println!(
        "graph / in process: p50 {:.3} ({:+.1} %), p99 {:.3} ({:+.1} %)",
        ratio(0.5),
        (ratio(0.5) - 1.0) * 100.0,
        ratio(0.99),
        (ratio(0.99) - 1.0) * 100.0
    );
    if let Some(path) = &args.json {
        let json = serde_json::json!({
            "frames": pairs.len(),
            "in_process_ms": {"p50": percentile(&a, 0.5), "p99": percentile(&a, 0.99), "max": percentile(&a, 1.0)},
            "graph_ms": {"p50": percentile(&g, 0.5), "p99": percentile(&g, 0.99), "max": percentile(&g, 1.0)},
            "difference_ms": {"p50": percentile(&d, 0.5), "p99": percentile(&d, 0.99), "max": percentile(&d, 1.0)},
            "ratio_p50": ratio(0.5),
            "ratio_p99": ratio(0.99),
            "in_process_cpu_ms_per_frame": in_process_cpu_ms,
            "graph_cpu_ms_per_frame": graph_cpu_ms,
            "pairs": pairs,
        });
        std::fs::write(path, serde_json::to_string_pretty(&json)?)?;
    }
    Ok(())
}
