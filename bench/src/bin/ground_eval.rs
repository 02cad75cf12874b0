//! `ground-eval`: ground segmentation accuracy and speed on the simulated street.
//!
//! Simulates N seconds of the street drive (genuine VLP-16 packets), decodes them, pairs
//! every decoded point with the simulator's ground truth, segments every frame with
//! RANSAC and with the zone method, and prints ground precision / recall / F1 overall,
//! per frame and per class, and the time per frame (p50 / p99 / max) on the VLP-16
//! frames and on dense frames (consecutive sweeps merged to `--dense-points`). With
//! `--write-frames DIR` it also writes the frames as `.npy` for `bench/segment/compare.py`,
//! and `--json FILE` writes everything it printed.

use lidarflow_bench::percentile;
use std::path::{Path, PathBuf};
use std::time::Instant;

use anyhow::{bail, Context};
use clap::Parser;
use lidarflow_cloud::{label, Point};
use lidarflow_segment::{segment, Method, RansacParams, Workspace, ZoneParams};
use lidarflow_sim::{Class, Echo, GroundTruth, PacketSimulator, Scene, Trajectory, Vlp16Config};
use lidarflow_velodyne::{Decoder, DecoderConfig, FrameInfo, FrameSink, Model, PointSink};

#[derive(Parser)]
#[command(about = "Ground segmentation accuracy and speed on the simulated street")]
struct Args {
    /// Seconds of street to simulate (10 frames per second).
    #[arg(long, default_value_t = 10.0)]
    seconds: f64,
    /// Street layout seed.
    #[arg(long, default_value_t = 7)]
    scene_seed: u64,
    /// RANSAC inlier distance, metres (also Open3D's distance_threshold in compare.py).
    #[arg(long, default_value_t = lidarflow_segment::ransac::DEFAULT_RANSAC_DISTANCE_M)]
    ransac_distance_m: f32,
    /// RANSAC iteration cap (also Open3D's num_iterations).
    #[arg(long, default_value_t = lidarflow_segment::ransac::DEFAULT_RANSAC_ITERATIONS)]
    ransac_iterations: u32,
    /// RANSAC's largest plane tilt, degrees (90 = any plane, as Open3D).
    #[arg(long, default_value_t = lidarflow_segment::ransac::DEFAULT_RANSAC_MAX_TILT_DEG)]
    ransac_max_tilt_deg: f32,
    /// Zone method: largest curb step kept as ground, metres (0 = plain Patchwork++ GLE).
    #[arg(long, default_value_t = lidarflow_segment::zones::DEFAULT_MAX_STEP_M)]
    zones_max_step_m: f32,
    /// Zone method: ground thickness, metres.
    #[arg(long, default_value_t = lidarflow_segment::zones::DEFAULT_GROUND_THICKNESS_M)]
    zones_ground_thickness_m: f32,
    /// Zone method: seed band above the lowest points, metres.
    #[arg(long, default_value_t = lidarflow_segment::zones::DEFAULT_SEED_HEIGHT_M)]
    zones_seed_height_m: f32,
    /// Zone method: obstacle clearance of the obstacle-foot test, metres (0 = off).
    #[arg(long, default_value_t = lidarflow_segment::zones::DEFAULT_OBSTACLE_CLEARANCE_M)]
    zones_obstacle_clearance_m: f32,
    /// Points of each dense frame (consecutive sweeps merged); 0 skips them.
    #[arg(long, default_value_t = 130_000)]
    dense_points: usize,
    /// Times each frame is segmented for the timing (the labels come from the first).
    #[arg(long, default_value_t = 3)]
    repeats: usize,
    /// Write the frames (xyz, class) as .npy files here, for compare.py.
    #[arg(long)]
    write_frames: Option<PathBuf>,
    /// Write the results as JSON here.
    #[arg(long)]
    json: Option<PathBuf>,
}

/// One decoded frame with the truth class of every point.
struct Frame {
    points: Vec<Point>,
    classes: Vec<Class>,
    first_point_ns: u64,
}

/// Collects decoded points, pairing each with the next returned firing's truth.
struct Collect {
    truth: Vec<Class>,
    cursor: usize,
    points: Vec<Point>,
    classes: Vec<Class>,
    frames: Vec<Frame>,
    unpaired: usize,
}

impl PointSink for Collect {
    fn push(&mut self, point: Point) -> bool {
        match self.truth.get(self.cursor) {
            Some(&class) => {
                self.points.push(point);
                self.classes.push(class);
            }
            None => self.unpaired += 1,
        }
        self.cursor += 1;
        true
    }
}

impl FrameSink for Collect {
    fn finish(&mut self, frame: &FrameInfo) {
        let points = std::mem::take(&mut self.points);
        let classes = std::mem::take(&mut self.classes);
        if !frame.partial {
            self.frames.push(Frame {
                points,
                classes,
                first_point_ns: frame.first_point_ns,
            });
        }
    }
}

/// Simulates and decodes `seconds` of the street; only whole revolutions are kept.
fn street_frames(seconds: f64, scene_seed: u64) -> anyhow::Result<(Vec<Frame>, PacketSimulator)> {
    let mut sim = PacketSimulator::new(
        Scene::street(scene_seed),
        Trajectory::street(),
        Vlp16Config::default(),
    )
    .map_err(|e| anyhow::anyhow!("simulator: {e}"))?;
    let mut decoder = Decoder::new(DecoderConfig::new(Model::Vlp16))?;
    let mut sink = Collect {
        truth: Vec::with_capacity(384),
        cursor: 0,
        points: Vec::new(),
        classes: Vec::new(),
        frames: Vec::new(),
        unpaired: 0,
    };
    let packets = (seconds * PacketSimulator::packets_per_second()).ceil() as u64;
    let mut packet = [0u8; 1206];
    let mut truth = [GroundTruth::default(); 384];
    for _ in 0..packets {
        let stamp = sim.next_packet(&mut packet, &mut truth);
        // The decoder emits the returned firings in (block, channel) order.
        sink.truth.clear();
        sink.truth.extend(
            truth
                .iter()
                .filter(|t| t.echo == Echo::Hit)
                .map(|t| t.class),
        );
        sink.cursor = 0;
        decoder.push_packet(&packet, stamp.capture_ns, &mut sink);
        if sink.cursor != sink.truth.len() {
            bail!(
                "packet {}: decoded {} points but the truth has {} returns",
                stamp.index,
                sink.cursor,
                sink.truth.len()
            );
        }
    }
    decoder.flush(&mut sink);
    if sink.unpaired > 0 {
        bail!("{} decoded points had no truth", sink.unpaired);
    }
    Ok((sink.frames, sim))
}

/// Consecutive frames merged into the first one's sensor frame until `points` points.
fn dense_frames(frames: &[Frame], sim: &PacketSimulator, points: usize) -> Vec<Frame> {
    let mut dense = Vec::new();
    let mut at = 0;
    while at < frames.len() {
        let base = sim.pose_at_ns(frames[at].first_point_ns);
        let mut merged = Frame {
            points: Vec::with_capacity(points),
            classes: Vec::with_capacity(points),
            first_point_ns: frames[at].first_point_ns,
        };
        let mut next = at;
        while next < frames.len() && merged.points.len() < points {
            let pose = sim.pose_at_ns(frames[next].first_point_ns);
            for (p, &c) in frames[next].points.iter().zip(&frames[next].classes) {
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
                merged.classes.push(c);
            }
            next += 1;
        }
        if merged.points.len() == points {
            dense.push(merged);
        }
        at = next;
    }
    dense
}

/// A synthetic cloud with one clear plane and its true unit normal.
struct PlaneCloud {
    points: Vec<Point>,
    normal: [f32; 3],
}

/// Five clouds of 30 000 points, each a 40 × 40 m plane tilted 2-10° (60 % of the
/// points, gaussian noise σ = 1 cm) under a 0.3-2.8 m slab of uniform clutter (40 %),
/// made with a fixed seed.
fn clear_plane_clouds() -> Vec<PlaneCloud> {
    let mut state = 0x5EED_u64;
    let mut uniform = move || {
        // SplitMix64, then the top 53 bits as a double in [0, 1).
        state = state.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = state;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        ((z ^ (z >> 31)) >> 11) as f64 / (1u64 << 53) as f64
    };
    (0..5)
        .map(|k| {
            let tilt = (2.0 + 2.0 * k as f64).to_radians();
            let heading = (70.0 * k as f64).to_radians();
            let n = [
                tilt.sin() * heading.cos(),
                tilt.sin() * heading.sin(),
                tilt.cos(),
            ];
            let mut points = Vec::with_capacity(30_000);
            for i in 0..30_000 {
                let (x, y) = (40.0 * uniform() - 20.0, 40.0 * uniform() - 20.0);
                let ground_z = -(n[0] * x + n[1] * y) / n[2] - 1.73;
                let z = if i % 5 < 3 {
                    // Box-Muller.
                    let g = (-2.0 * (1.0 - uniform()).ln()).sqrt()
                        * (std::f64::consts::TAU * uniform()).cos();
                    ground_z + 0.01 * g / n[2]
                } else {
                    ground_z + 0.3 + 2.5 * uniform()
                };
                points.push(Point::at(x as f32, y as f32, z as f32));
            }
            PlaneCloud {
                points,
                normal: [n[0] as f32, n[1] as f32, n[2] as f32],
            }
        })
        .collect()
}

/// Class groups the report breaks down.
const GROUPS: [(&str, &[Class]); 8] = [
    ("road", &[Class::Road]),
    ("sidewalk", &[Class::Sidewalk]),
    ("curb", &[Class::Curb]),
    ("building", &[Class::Building]),
    ("car", &[Class::Car]),
    ("pedestrian", &[Class::Pedestrian]),
    ("pole+sign", &[Class::Pole, Class::TrafficSign]),
    ("tree", &[Class::Trunk, Class::Vegetation]),
];

/// Ground confusion counts.
#[derive(Clone, Copy, Default, serde::Serialize)]
struct Confusion {
    tp: u64,
    fp: u64,
    fn_: u64,
    tn: u64,
}

impl Confusion {
    fn add(&mut self, truth_ground: bool, said_ground: bool) {
        match (truth_ground, said_ground) {
            (true, true) => self.tp += 1,
            (false, true) => self.fp += 1,
            (true, false) => self.fn_ += 1,
            (false, false) => self.tn += 1,
        }
    }
    fn precision(&self) -> f64 {
        ratio(self.tp, self.tp + self.fp)
    }
    fn recall(&self) -> f64 {
        ratio(self.tp, self.tp + self.fn_)
    }
    fn f1(&self) -> f64 {
        ratio(2 * self.tp, 2 * self.tp + self.fp + self.fn_)
    }
}

fn ratio(a: u64, b: u64) -> f64 {
    if b == 0 {
        f64::NAN
    } else {
        a as f64 / b as f64
    }
}

/// Results of one method.
#[derive(Default, serde::Serialize)]
struct MethodReport {
    name: String,
    overall: Confusion,
    /// Fraction of each group's points labelled ground.
    groups: Vec<(String, u64, f64)>,
    frame_f1: Vec<f64>,
    frame_sidewalk_recall: Vec<f64>,
    vlp16_ms: Vec<f64>,
    dense_ms: Vec<f64>,
    /// Plane normal of each VLP-16 frame.
    normals: Vec<[f32; 4]>,
}

fn evaluate(
    name: &str,
    method: &Method,
    frames: &[Frame],
    dense: &[Frame],
    repeats: usize,
) -> anyhow::Result<MethodReport> {
    let mut ws = Workspace::new();
    let mut out = Vec::new();
    let mut report = MethodReport {
        name: name.to_string(),
        ..MethodReport::default()
    };
    let mut group_counts = vec![(0u64, 0u64); GROUPS.len()];
    for frame in frames {
        out.resize(frame.points.len(), Point::default());
        let mut model = None;
        for _ in 0..repeats.max(1) {
            let start = Instant::now();
            let m = segment(method, &frame.points, &mut out, &mut ws)?;
            report.vlp16_ms.push(start.elapsed().as_secs_f64() * 1e3);
            model.get_or_insert(m);
        }
        if let Some(m) = model {
            report.normals.push(m.plane);
        }
        let mut confusion = Confusion::default();
        let mut sidewalk = Confusion::default();
        for (p, &class) in out.iter().zip(&frame.classes) {
            let said = p.label == label::GROUND;
            confusion.add(class.is_ground(), said);
            if class == Class::Sidewalk {
                sidewalk.add(true, said);
            }
            if let Some(g) = GROUPS.iter().position(|(_, cs)| cs.contains(&class)) {
                group_counts[g].0 += 1;
                group_counts[g].1 += u64::from(said);
            }
        }
        report.overall.tp += confusion.tp;
        report.overall.fp += confusion.fp;
        report.overall.fn_ += confusion.fn_;
        report.overall.tn += confusion.tn;
        report.frame_f1.push(confusion.f1());
        report.frame_sidewalk_recall.push(sidewalk.recall());
    }
    report.groups = GROUPS
        .iter()
        .zip(&group_counts)
        .map(|((g, _), &(n, said))| (g.to_string(), n, ratio(said, n)))
        .collect();
    for frame in dense {
        out.resize(frame.points.len(), Point::default());
        for _ in 0..repeats.max(1) {
            let start = Instant::now();
            segment(method, &frame.points, &mut out, &mut ws)?;
            report.dense_ms.push(start.elapsed().as_secs_f64() * 1e3);
        }
    }
    Ok(report)
}

/// Writes a little-endian .npy array (format 1.0).
fn write_npy(path: &Path, descr: &str, shape: &[usize], bytes: &[u8]) -> anyhow::Result<()> {
    let shape = match shape {
        [n] => format!("({n},)"),
        dims => format!(
            "({})",
            dims.iter()
                .map(usize::to_string)
                .collect::<Vec<_>>()
                .join(", ")
        ),
    };
    let mut header = format!("{{'descr': '{descr}', 'fortran_order': False, 'shape': {shape}, }}");
    while (10 + header.len() + 1) % 64 != 0 {
        header.push(' ');
    }
    header.push('\n');
    let mut data = Vec::with_capacity(10 + header.len() + bytes.len());
    data.extend_from_slice(b"\x93NUMPY\x01\x00");
    data.extend_from_slice(&(header.len() as u16).to_le_bytes());
    data.extend_from_slice(header.as_bytes());
    data.extend_from_slice(bytes);
    std::fs::write(path, data).with_context(|| format!("cannot write {}", path.display()))
}

fn write_frames(dir: &Path, prefix: &str, frames: &[Frame]) -> anyhow::Result<()> {
    std::fs::create_dir_all(dir).with_context(|| format!("cannot create {}", dir.display()))?;
    for (i, f) in frames.iter().enumerate() {
        let xyz: Vec<u8> = f
            .points
            .iter()
            .flat_map(|p| [p.x, p.y, p.z])
            .flat_map(f32::to_le_bytes)
            .collect();
        write_npy(
            &dir.join(format!("{prefix}_{i:04}_xyz.npy")),
            "<f4",
            &[f.points.len(), 3],
            &xyz,
        )?;
        let classes: Vec<u8> = f.classes.iter().map(|&c| c as u8).collect();
        write_npy(
            &dir.join(format!("{prefix}_{i:04}_class.npy")),
            "|u1",
            &[f.points.len()],
            &classes,
        )?;
    }
    Ok(())
}

fn print_report(reports: &[MethodReport], frames: usize, dense: usize, points: f64) {
    println!(
        "{frames} VLP-16 frames (mean {points:.0} points), {dense} dense frames; ground = road, sidewalk, curb"
    );
    println!();
    println!(
        "{:<8} {:>9} {:>9} {:>9} {:>12} {:>12} {:>14}",
        "method", "precision", "recall", "F1", "frame F1 min", "frame F1 p50", "sidewalk rec."
    );
    for r in reports {
        println!(
            "{:<8} {:>9.4} {:>9.4} {:>9.4} {:>12.4} {:>12.4} {:>14.4}",
            r.name,
            r.overall.precision(),
            r.overall.recall(),
            r.overall.f1(),
            percentile(&r.frame_f1, 0.0),
            percentile(&r.frame_f1, 0.5),
            r.groups[1].2,
        );
    }
    println!();
    println!("fraction of each class labelled ground (ground classes: recall; others: false-positive rate)");
    print!("{:<8}", "method");
    for (g, _) in GROUPS {
        print!(" {g:>10}");
    }
    println!();
    print!("{:<8}", "points");
    for (g, _) in GROUPS.iter().enumerate() {
        print!(" {:>10}", reports[0].groups[g].1);
    }
    println!();
    for r in reports {
        print!("{:<8}", r.name);
        for g in &r.groups {
            print!(" {:>10.4}", g.2);
        }
        println!();
    }
    println!();
    println!("time per frame, ms, single thread (p50 / p99 / max)");
    for r in reports {
        println!(
            "{:<8} VLP-16 {:>7.3} / {:>7.3} / {:>7.3}    dense {:>7.3} / {:>7.3} / {:>7.3}",
            r.name,
            percentile(&r.vlp16_ms, 0.5),
            percentile(&r.vlp16_ms, 0.99),
            percentile(&r.vlp16_ms, 1.0),
            percentile(&r.dense_ms, 0.5),
            percentile(&r.dense_ms, 0.99),
            percentile(&r.dense_ms, 1.0),
        );
    }
}

fn main() -> anyhow::Result<()> {
    let args = Args::parse();
    let (frames, sim) = street_frames(args.seconds, args.scene_seed)?;
    if frames.is_empty() {
        bail!("no whole frame in {} s", args.seconds);
    }
    let dense = if args.dense_points > 0 {
        dense_frames(&frames, &sim, args.dense_points)
    } else {
        Vec::new()
    };
    let ransac = Method::Ransac(RansacParams {
        distance_m: args.ransac_distance_m,
        iterations: args.ransac_iterations,
        max_tilt_deg: args.ransac_max_tilt_deg,
        ..RansacParams::default()
    });
    let zones = Method::Zones(ZoneParams {
        max_step_m: args.zones_max_step_m,
        ground_thickness_m: args.zones_ground_thickness_m,
        obstacle_clearance_m: args.zones_obstacle_clearance_m,
        seed_height_m: args.zones_seed_height_m,
        ..ZoneParams::default()
    });
    // RANSAC with every plane admissible: the same model as Open3D's segment_plane.
    let ransac_any = Method::Ransac(RansacParams {
        distance_m: args.ransac_distance_m,
        iterations: args.ransac_iterations,
        max_tilt_deg: 90.0,
        ..RansacParams::default()
    });
    let reports = [
        evaluate("ransac", &ransac, &frames, &dense, args.repeats)?,
        evaluate("ransac90", &ransac_any, &frames, &dense, args.repeats)?,
        evaluate("zones", &zones, &frames, &dense, args.repeats)?,
    ];
    let planes = clear_plane_clouds();
    let mut plane_results = Vec::new();
    {
        let mut ws = Workspace::new();
        for cloud in &planes {
            let mut out = vec![Point::default(); cloud.points.len()];
            let mut times = Vec::new();
            let mut model = None;
            for _ in 0..args.repeats.max(1) {
                let start = Instant::now();
                let m = segment(&ransac_any, &cloud.points, &mut out, &mut ws)?;
                times.push(start.elapsed().as_secs_f64() * 1e3);
                model.get_or_insert(m);
            }
            let plane = model.map_or([0.0; 4], |m| m.plane);
            let cos = (0..3)
                .map(|i| f64::from(plane[i]) * f64::from(cloud.normal[i]))
                .sum::<f64>()
                .abs()
                .min(1.0);
            plane_results.push(serde_json::json!({
                "truth": cloud.normal,
                "plane": plane,
                "angle_to_truth_deg": cos.acos().to_degrees(),
                "ms": times,
            }));
        }
    }
    let mean_points =
        frames.iter().map(|f| f.points.len()).sum::<usize>() as f64 / frames.len() as f64;
    print_report(&reports, frames.len(), dense.len(), mean_points);
    println!();
    println!("one clear plane (synthetic, 60 % inliers with 1 cm noise): RANSAC normal vs truth");
    for (i, r) in plane_results.iter().enumerate() {
        println!(
            "  cloud {i}: {:.3} deg, {:.3} ms",
            r["angle_to_truth_deg"].as_f64().unwrap_or(f64::NAN),
            r["ms"]
                .as_array()
                .and_then(|a| a.first())
                .and_then(|v| v.as_f64())
                .unwrap_or(f64::NAN)
        );
    }
    if let Some(dir) = &args.write_frames {
        write_frames(dir, "vlp16", &frames)?;
        write_frames(dir, "dense", &dense)?;
        write_frames(
            dir,
            "plane",
            &planes
                .iter()
                .map(|c| Frame {
                    classes: vec![Class::Unlabelled; c.points.len()],
                    points: c.points.clone(),
                    first_point_ns: 0,
                })
                .collect::<Vec<_>>(),
        )?;
        println!("\nframes written to {}", dir.display());
    }
    if let Some(path) = &args.json {
        let json = serde_json::json!({
            "seconds": args.seconds,
            "scene_seed": args.scene_seed,
            "ransac_distance_m": args.ransac_distance_m,
            "ransac_iterations": args.ransac_iterations,
            "ransac_max_tilt_deg": args.ransac_max_tilt_deg,
            "zones_max_step_m": args.zones_max_step_m,
            "zones_obstacle_clearance_m": args.zones_obstacle_clearance_m,
            "vlp16_frames": frames.len(),
            "dense_frames": dense.len(),
            "mean_points": mean_points,
            "repeats": args.repeats,
            "methods": reports.iter().map(|r| serde_json::json!({
                "name": r.name,
                "precision": r.overall.precision(),
                "recall": r.overall.recall(),
                "f1": r.overall.f1(),
                "confusion": r.overall,
                "groups": r.groups,
                "frame_f1": r.frame_f1,
                "frame_sidewalk_recall": r.frame_sidewalk_recall,
                "vlp16_ms": r.vlp16_ms,
                "dense_ms": r.dense_ms,
                "planes": r.normals,
            })).collect::<Vec<_>>(),
            "clear_planes": plane_results,
        });
        std::fs::write(path, serde_json::to_string_pretty(&json)?)
            .with_context(|| format!("cannot write {}", path.display()))?;
    }
    Ok(())
}
