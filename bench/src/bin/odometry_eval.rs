//! LiDAR odometry on the simulator's street drive, against its ground truth.
//!
//! `odometry_eval run` simulates a VLP-16 driving down the street (genuine packets,
//! decoded by `lidarflow-velodyne`), runs `lidarflow-register`'s odometry on every frame
//! (single thread), and prints the time per frame (p50 / p99 / max), ATE and RPE over
//! 10 m, the verdicts and the map's memory along the drive. With `--out DIR` it also
//! writes the decoded frames as `.npy` (for `bench/register/compare.py`, which runs the
//! kiss-icp package on the very same frames), the ground truth and our trajectory as
//! TUM files, and a JSON summary. `odometry_eval eval --est A --truth B` evaluates any
//! TUM trajectory the same way (compare.py uses it for kiss-icp's, so both are scored
//! by one implementation).
//!
//! `odometry_eval run --sensor os1-64 [--turns]` simulates an OS1-64 instead (packets
//! decoded by `lidarflow-ouster`, with the simulator's 100 Hz IMU packets decoded by
//! `decode_imu`) and runs the odometry twice on the same frames, without and with the
//! gyro prediction (`OdometryConfig::use_imu`), printing both side by side. `--turns`
//! drives `Trajectory::street_turns` (hard lane changes) instead of the gentle weave.

use std::fs;
use std::io::Write;
use std::path::{Path, PathBuf};
use std::time::Instant;

use anyhow::{bail, Context, Result};
use clap::{Parser, Subcommand, ValueEnum};
use lidarflow_cloud::{ImuSample, Point};
use lidarflow_register::traj::{self, Ate, Rpe};
use lidarflow_register::{Metric, Odometry, OdometryConfig, Pose, Quality};
use lidarflow_sim::{
    GroundTruth, OusterConfig, OusterSimulator, PacketSimulator, Scene, Trajectory, Vlp16Config,
};
use lidarflow_velodyne::{Decoder, DecoderConfig, FrameInfo, FrameSink, Model, PointSink};

/// Seconds of drive when `--seconds` is not given: 150 m at the sim's 5 m/s, long enough
/// for fifteen-odd disjoint 10 m segments and for the map to reach its working size
/// (100 m of eviction radius).
const DEFAULT_SECONDS: f64 = 30.0;

/// Segment length of the relative pose error, metres (the 10 m).
const RPE_SEGMENT_M: f64 = 10.0;

/// Odometry on the simulator's street drive against its ground truth.
#[derive(Parser, Debug)]
#[command(name = "odometry_eval", version, about)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand, Debug)]
enum Command {
    /// Simulate, decode, run the odometry, evaluate.
    Run(RunArgs),
    /// Evaluate a TUM trajectory against a TUM ground truth (ATE, RPE over 10 m).
    Eval {
        /// Estimated trajectory (TUM).
        #[arg(long)]
        est: PathBuf,
        /// Ground truth (TUM).
        #[arg(long)]
        truth: PathBuf,
        /// Print one JSON object instead of text.
        #[arg(long)]
        json: bool,
    },
}

#[derive(clap::Args, Debug)]
struct RunArgs {
    /// Seconds of drive to simulate.
    #[arg(long, default_value_t = DEFAULT_SECONDS)]
    seconds: f64,
    /// Street layout and noise seed.
    #[arg(long, default_value_t = 7)]
    seed: u64,
    /// ICP error metric.
    #[arg(long, value_enum, default_value_t = MetricArg::PointToPlane)]
    metric: MetricArg,
    /// Do not motion-compensate scans.
    #[arg(long)]
    no_deskew: bool,
    /// Write frames (.npy), trajectories (TUM) and a JSON summary here.
    #[arg(long)]
    out: Option<PathBuf>,
    /// With `--out`, write only the trajectories and the summary, not the frames.
    #[arg(long)]
    no_frames: bool,
    /// Run the odometry this many times over the same frames; each frame's time is the
    /// minimum over the runs (the machine is shared: the minimum is the least disturbed).
    #[arg(long, default_value_t = 1)]
    repeat: u32,
    /// Simulated sensor; `os1-64` runs the odometry without and with its IMU.
    #[arg(long, value_enum, default_value_t = SensorArg::Vlp16)]
    sensor: SensorArg,
    /// Drive the street with hard lane changes (`Trajectory::street_turns`) instead of
    /// the gentle weave.
    #[arg(long)]
    turns: bool,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
enum SensorArg {
    /// Velodyne VLP-16 (no IMU).
    Vlp16,
    /// Ouster OS1-64, 1024x10, with its 100 Hz IMU.
    #[value(name = "os1-64")]
    Os164,
}

#[derive(Debug, Clone, Copy, ValueEnum)]
enum MetricArg {
    PointToPoint,
    PointToPlane,
}

struct Frame {
    points: Vec<Point>,
    start_ns: u64,
    end_ns: u64,
}

struct Collect {
    current: Vec<Point>,
    frames: Vec<Frame>,
}

impl PointSink for Collect {
    fn push(&mut self, point: Point) -> bool {
        self.current.push(point);
        true
    }
}

impl FrameSink for Collect {
    fn finish(&mut self, frame: &FrameInfo) {
        let points = std::mem::take(&mut self.current);
        // Only whole revolutions: the stream's first and last frames are partial.
        if !frame.partial {
            self.frames.push(Frame {
                points,
                start_ns: frame.first_point_ns,
                end_ns: frame.last_point_ns,
            });
        }
    }
}

/// The street drive `--turns` selects.
fn trajectory(turns: bool) -> Trajectory {
    if turns {
        Trajectory::street_turns()
    } else {
        Trajectory::street()
    }
}

/// Simulated, decoded street frames and the simulator (for the truth).
fn simulate(seconds: f64, seed: u64, turns: bool) -> Result<(Vec<Frame>, PacketSimulator)> {
    let config = Vlp16Config {
        seed,
        ..Vlp16Config::default()
    };
    let mut sim = PacketSimulator::new(Scene::street(seed), trajectory(turns), config)
        .map_err(|e| anyhow::anyhow!("simulator: {e}"))?;
    let mut decoder = Decoder::new(DecoderConfig::new(Model::Vlp16))?;
    let mut sink = Collect {
        current: Vec::new(),
        frames: Vec::new(),
    };
    let packets = (seconds * PacketSimulator::packets_per_second()).ceil() as u64;
    let mut packet = [0u8; lidarflow_sim::DATA_PACKET_BYTES];
    let mut truth = [GroundTruth::default(); lidarflow_sim::RETURNS_PER_PACKET];
    for _ in 0..packets {
        let stamp = sim.next_packet(&mut packet, &mut truth);
        decoder.push_packet(&packet, stamp.capture_ns, &mut sink);
    }
    decoder.flush(&mut sink);
    Ok((sink.frames, sim))
}

fn to_pose(p: &lidarflow_sim::Pose) -> Pose {
    Pose {
        translation_m: p.position_m,
        rotation_xyzw: p.quaternion_xyzw(),
    }
}

/// Collects the Ouster decoder's whole frames.
struct OusterCollect {
    current: Vec<Point>,
    frames: Vec<Frame>,
}

impl lidarflow_ouster::PointSink for OusterCollect {
    fn push(&mut self, point: Point) -> bool {
        self.current.push(point);
        true
    }
}

impl lidarflow_ouster::FrameSink for OusterCollect {
    fn finish(&mut self, frame: &lidarflow_ouster::FrameInfo) {
        let points = std::mem::take(&mut self.current);
        if !frame.partial {
            self.frames.push(Frame {
                points,
                start_ns: frame.first_column_ns,
                end_ns: frame.last_column_ns,
            });
        }
    }
}

/// Simulated OS1-64 street frames (decoded by `lidarflow-ouster`), the IMU samples over
/// the drive (the simulator's 100 Hz packets through `decode_imu`, turned into the sensor
/// frame by the metadata's `imu_to_sensor_transform`) and the simulator.
fn simulate_ouster(
    seconds: f64,
    seed: u64,
    turns: bool,
) -> Result<(Vec<Frame>, Vec<ImuSample>, OusterSimulator)> {
    let config = OusterConfig {
        seed,
        ..OusterConfig::default()
    };
    let mut sim = OusterSimulator::new(Scene::street(seed), trajectory(turns), config)
        .map_err(|e| anyhow::anyhow!("simulator: {e}"))?;
    let info = lidarflow_ouster::SensorInfo::from_json(&sim.metadata_json())?;
    let mut decoder =
        lidarflow_ouster::Decoder::new(&info, lidarflow_ouster::DecoderConfig::default())?;
    let mut sink = OusterCollect {
        current: Vec::new(),
        frames: Vec::new(),
    };
    let packets = (seconds * sim.packets_per_second()).ceil() as u64;
    let mut packet = vec![0u8; sim.packet_bytes()];
    let mut truth = vec![GroundTruth::default(); sim.pixels_per_packet()];
    let mut last_capture_ns = 0;
    for _ in 0..packets {
        let stamp = sim
            .next_packet(&mut packet, &mut truth)
            .map_err(|e| anyhow::anyhow!("simulator: {e:?}"))?;
        decoder.push_packet(&packet, stamp.capture_ns, &mut sink);
        last_capture_ns = stamp.capture_ns;
    }
    decoder.flush(&mut sink);
    let mut imu = Vec::new();
    let mut bytes = [0u8; lidarflow_sim::OUSTER_IMU_PACKET_BYTES];
    for index in 0.. {
        let t_ns = sim.imu_time_ns(index);
        if t_ns > last_capture_ns {
            break;
        }
        sim.imu_packet(t_ns, &mut bytes);
        let sample = lidarflow_ouster::decode_imu(&bytes)
            .map_err(|e| anyhow::anyhow!("IMU packet {index}: {e:?}"))?;
        imu.push(lidarflow_ouster::imu_in_sensor_frame(
            &sample,
            &info.imu_to_sensor_transform,
        ));
    }
    Ok((sink.frames, imu, sim))
}

fn percentile(sorted: &[f64], q: f64) -> f64 {
    if sorted.is_empty() {
        return f64::NAN;
    }
    let i = ((sorted.len() - 1) as f64 * q).round() as usize;
    sorted[i]
}

fn run(args: &RunArgs) -> Result<()> {
    if args.sensor == SensorArg::Os164 {
        return run_with_and_without_imu(args);
    }
    let t0 = Instant::now();
    let (frames, sim) = simulate(args.seconds, args.seed, args.turns)?;
    if frames.len() < 3 {
        bail!("only {} whole frames in {} s", frames.len(), args.seconds);
    }
    let points: usize = frames.iter().map(|f| f.points.len()).sum();
    println!(
        "street drive: {} s, seed {}, {} frames, {:.0} points/frame (simulated and decoded in {:.1} s)",
        args.seconds,
        args.seed,
        frames.len(),
        points as f64 / frames.len() as f64,
        t0.elapsed().as_secs_f64()
    );
    let config = OdometryConfig {
        metric: match args.metric {
            MetricArg::PointToPoint => Metric::PointToPoint,
            MetricArg::PointToPlane => Metric::PointToPlane,
        },
        deskew: !args.no_deskew,
        ..OdometryConfig::default()
    };
    let truth_poses: Vec<(u64, Pose)> = frames
        .iter()
        .map(|f| (f.end_ns, to_pose(&sim.pose_at_ns(f.end_ns))))
        .collect();
    let mut best_ms = vec![f64::INFINITY; frames.len()];
    let mut cpu_ms_total = f64::INFINITY;
    let mut last_run = None;
    for _ in 0..args.repeat.max(1) {
        let run = run_odometry(&frames, &truth_poses, &[], config)?;
        for (b, t) in best_ms.iter_mut().zip(&run.times_ms) {
            *b = b.min(*t);
        }
        cpu_ms_total = cpu_ms_total.min(run.cpu_ms);
        last_run = Some(run);
    }
    let Some(run) = last_run else {
        bail!("no run");
    };
    let OdometryRun {
        est,
        truth,
        verdicts,
        iterations,
        memory,
        mut structure,
        ..
    } = run;
    structure.sort_by(f64::total_cmp);
    let times_ms = best_ms;
    let mut sorted = times_ms.clone();
    sorted.sort_by(f64::total_cmp);
    let mean = times_ms.iter().sum::<f64>() / times_ms.len() as f64;
    let (p50, p99, max) = (
        percentile(&sorted, 0.5),
        percentile(&sorted, 0.99),
        percentile(&sorted, 1.0),
    );
    let ate = traj::ate_rmse(&est, &truth)?;
    let rpe = traj::rpe_percent(&est, &truth, RPE_SEGMENT_M)?;
    let cpu_mean = if cpu_ms_total.is_finite() {
        cpu_ms_total / frames.len() as f64
    } else {
        f64::NAN
    };
    println!(
        "lidarflow-register ({:?}, deskew {}, best of {} runs): wall time per frame mean {mean:.2} ms, p50 {p50:.2} ms, p99 {p99:.2} ms, max {max:.2} ms; CPU {cpu_mean:.2} ms/frame; {:.1} ICP iterations/frame",
        config.metric,
        config.deskew,
        args.repeat.max(1),
        iterations as f64 / frames.len() as f64
    );
    print_errors("lidarflow-register", &ate, &rpe);
    println!(
        "verdicts: good {}, not converged {}, not enough structure {}, diverged {}",
        verdicts[0], verdicts[1], verdicts[2], verdicts[3]
    );
    println!(
        "structure score per frame: min {:.4}, p5 {:.4}, median {:.4} (NotEnoughStructure below {})",
        percentile(&structure, 0.0),
        percentile(&structure, 0.05),
        percentile(&structure, 0.5),
        config.min_structure
    );
    println!("map along the drive (t s: voxels, points, MiB reserved):");
    for (t, v, p, b) in &memory {
        println!(
            "  {t:6.1}: {v:7} {p:8} {:7.1}",
            *b as f64 / (1 << 20) as f64
        );
    }
    if let Some(dir) = &args.out {
        fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
        if !args.no_frames {
            write_frames(dir, &frames)?;
        }
        write_tum(&dir.join("truth_tum.txt"), &truth)?;
        write_tum(&dir.join("ours_tum.txt"), &est)?;
        let summary = serde_json::json!({
            "tool": "lidarflow-register",
            "metric": format!("{:?}", config.metric),
            "frames": frames.len(),
            "seconds": args.seconds,
            "seed": args.seed,
            "repeat": args.repeat.max(1),
            "time_ms": {"mean": mean, "p50": p50, "p99": p99, "max": max},
            "cpu_ms": {"mean": cpu_mean},
            "ate_rmse_m": ate.rmse_m,
            "rpe_percent": rpe.translation_percent,
            "rpe_deg_per_m": rpe.rotation_deg_per_m,
            "rpe_segments": rpe.segments,
        });
        fs::write(
            dir.join("ours_summary.json"),
            serde_json::to_string_pretty(&summary)?,
        )?;
        println!(
            "wrote frames, truth_tum.txt, ours_tum.txt, ours_summary.json to {}",
            dir.display()
        );
    }
    Ok(())
}

/// One pass of the odometry over the frames.
struct OdometryRun {
    est: Vec<(u64, Pose)>,
    truth: Vec<(u64, Pose)>,
    times_ms: Vec<f64>,
    /// CPU time of this thread over the whole pass (`/proc/thread-self/schedstat`;
    /// NaN where that file does not exist).
    cpu_ms: f64,
    verdicts: [usize; 5],
    iterations: u64,
    /// Frames whose predicted rotation came from the gyro.
    imu_predicted_frames: u64,
    /// Each frame's `Registration::structure`.
    structure: Vec<f64>,
    /// (seconds into the drive, voxels, points, bytes reserved).
    memory: Vec<(f64, usize, usize, usize)>,
}

/// This thread's CPU time so far, ns (Linux; `None` elsewhere).
fn thread_cpu_ns() -> Option<u64> {
    let text = fs::read_to_string("/proc/thread-self/schedstat").ok()?;
    text.split_whitespace().next()?.parse().ok()
}

/// One pass of the odometry over `frames`; before each frame it is given the `imu`
/// samples read up to that frame's end (what a live mapper has by then).
fn run_odometry(
    frames: &[Frame],
    truth: &[(u64, Pose)],
    imu: &[ImuSample],
    config: OdometryConfig,
) -> Result<OdometryRun> {
    let mut odometry = Odometry::new(config)?;
    let mut next_imu = 0;
    let mut run = OdometryRun {
        est: Vec::with_capacity(frames.len()),
        truth: truth.to_vec(),
        imu_predicted_frames: 0,
        times_ms: Vec::with_capacity(frames.len()),
        cpu_ms: f64::NAN,
        verdicts: [0; 5],
        iterations: 0,
        structure: Vec::with_capacity(frames.len()),
        memory: Vec::new(),
    };
    let cpu0 = thread_cpu_ns();
    for (k, f) in frames.iter().enumerate() {
        while let Some(sample) = imu.get(next_imu).filter(|s| s.gyro_stamp_ns <= f.end_ns) {
            odometry.add_imu(sample);
            next_imu += 1;
        }
        let start = Instant::now();
        let r = odometry.register_frame(&f.points, f.start_ns, f.end_ns);
        run.times_ms.push(start.elapsed().as_secs_f64() * 1e3);
        run.iterations += u64::from(r.iterations);
        run.structure.push(r.structure);
        run.verdicts[match r.quality {
            Quality::Good => 0,
            Quality::NotConverged => 1,
            Quality::NotEnoughStructure => 2,
            Quality::Diverged => 3,
            Quality::NoConsensus => 4,
        }] += 1;
        run.est.push((f.end_ns, r.pose));
        if k % 50 == 49 || k + 1 == frames.len() {
            let map = odometry.map();
            run.memory.push((
                (f.end_ns - frames[0].end_ns) as f64 * 1e-9,
                map.voxel_count(),
                map.point_count(),
                map.memory_bytes(),
            ));
        }
    }
    if let (Some(a), Some(b)) = (cpu0, thread_cpu_ns()) {
        run.cpu_ms = (b - a) as f64 * 1e-6;
    }
    run.imu_predicted_frames = odometry.imu_predicted_frames();
    Ok(run)
}

/// One column of the side-by-side table: a run, its ATE and RPE, its sorted frame times.
type Column = (OdometryRun, Ate, Rpe, Vec<f64>);

/// `--sensor os1-64`: the same frames without and with the gyro prediction, side by side.
fn run_with_and_without_imu(args: &RunArgs) -> Result<()> {
    if args.out.is_some() {
        bail!("--out is for the VLP-16 comparison with kiss-icp; not with --sensor os1-64");
    }
    let t0 = Instant::now();
    let (frames, imu, sim) = simulate_ouster(args.seconds, args.seed, args.turns)?;
    if frames.len() < 3 {
        bail!("only {} whole frames in {} s", frames.len(), args.seconds);
    }
    let points: usize = frames.iter().map(|f| f.points.len()).sum();
    let truth: Vec<(u64, Pose)> = frames
        .iter()
        .map(|f| (f.end_ns, to_pose(&sim.pose_at_ns(f.end_ns))))
        .collect();
    // The truth's own rates, to say how hard the drive is.
    let mut max_yaw_rate = 0.0f64;
    let mut max_rate_change = 0.0f64;
    for w in imu.windows(2) {
        let (a, b) = (f64::from(w[0].gyro_radps[2]), f64::from(w[1].gyro_radps[2]));
        max_yaw_rate = max_yaw_rate.max(a.abs());
        max_rate_change = max_rate_change.max((b - a).abs());
    }
    println!(
        "OS1-64 {}: {} s, seed {}, {} frames, {:.0} points/frame, {} IMU samples (max |yaw rate| {:.2} rad/s, largest change between 10 ms samples {:.2} rad/s; simulated and decoded in {:.1} s)",
        if args.turns { "street drive with lane changes (--turns)" } else { "street drive" },
        args.seconds,
        args.seed,
        frames.len(),
        points as f64 / frames.len() as f64,
        imu.len(),
        max_yaw_rate,
        max_rate_change,
        t0.elapsed().as_secs_f64()
    );
    let base = OdometryConfig {
        metric: match args.metric {
            MetricArg::PointToPoint => Metric::PointToPoint,
            MetricArg::PointToPlane => Metric::PointToPlane,
        },
        deskew: !args.no_deskew,
        ..OdometryConfig::default()
    };
    let mut columns = Vec::new();
    for use_imu in [false, true] {
        let config = OdometryConfig { use_imu, ..base };
        let mut best_ms = vec![f64::INFINITY; frames.len()];
        let mut last = None;
        for _ in 0..args.repeat.max(1) {
            let run = run_odometry(&frames, &truth, &imu, config)?;
            for (b, t) in best_ms.iter_mut().zip(&run.times_ms) {
                *b = b.min(*t);
            }
            last = Some(run);
        }
        let Some(run) = last else {
            bail!("no run");
        };
        best_ms.sort_by(f64::total_cmp);
        let ate = traj::ate_rmse(&run.est, &run.truth)?;
        let rpe = traj::rpe_percent(&run.est, &run.truth, RPE_SEGMENT_M)?;
        columns.push((run, ate, rpe, best_ms));
    }
    println!(
        "lidarflow-register ({:?}, deskew {}, best of {} runs per column)",
        base.metric,
        base.deskew,
        args.repeat.max(1)
    );
    println!();
    println!("| | without IMU | with IMU (use_imu) |");
    println!("|---|---|---|");
    let row = |name: &str, f: &dyn Fn(&Column) -> String| {
        println!("| {name} | {} | {} |", f(&columns[0]), f(&columns[1]));
    };
    row("ATE RMSE", &|c| format!("{:.3} m", c.1.rmse_m));
    row("ATE max", &|c| format!("{:.3} m", c.1.max_m));
    row("RPE 10 m", &|c| format!("{:.3} %", c.2.translation_percent));
    row("RPE rotation", &|c| {
        format!("{:.4} deg/m", c.2.rotation_deg_per_m)
    });
    row("RPE segments", &|c| c.2.segments.to_string());
    row("verdicts good / not conv. / structure / diverged", &|c| {
        let v = c.0.verdicts;
        format!("{} / {} / {} / {}", v[0], v[1], v[2], v[3])
    });
    row("ICP iterations / frame", &|c| {
        format!("{:.1}", c.0.iterations as f64 / frames.len() as f64)
    });
    row("frames predicted by the gyro", &|c| {
        c.0.imu_predicted_frames.to_string()
    });
    row("time / frame p50 / p99 / max", &|c| {
        format!(
            "{:.2} / {:.2} / {:.2} ms",
            percentile(&c.3, 0.5),
            percentile(&c.3, 0.99),
            percentile(&c.3, 1.0)
        )
    });
    Ok(())
}

fn print_errors(name: &str, ate: &Ate, rpe: &Rpe) {
    println!(
        "{name}: ATE RMSE {:.3} m (max {:.3} m, {} poses); RPE over {} m: {:.3} % and {:.4} deg/m ({} segments)",
        ate.rmse_m, ate.max_m, ate.pairs, rpe.segment_m, rpe.translation_percent, rpe.rotation_deg_per_m, rpe.segments
    );
}

fn write_tum(path: &Path, poses: &[(u64, Pose)]) -> Result<()> {
    let mut out = Vec::new();
    out.extend_from_slice(b"# t x y z qx qy qz qw (world_from_sensor at the frame's last point)\n");
    traj::write_tum(&mut out, poses)?;
    fs::write(path, out).with_context(|| format!("writing {}", path.display()))
}

/// A NumPy `.npy` (format 1.0) of little-endian values with the given dtype and shape.
fn write_npy(path: &Path, descr: &str, shape: &[usize], data: &[u8]) -> Result<()> {
    let dims = match shape {
        [n] => format!("({n},)"),
        _ => format!(
            "({})",
            shape
                .iter()
                .map(|d| d.to_string())
                .collect::<Vec<_>>()
                .join(", ")
        ),
    };
    let mut header = format!("{{'descr': '{descr}', 'fortran_order': False, 'shape': {dims}, }}");
    // Magic (6) + version (2) + length (2) + header + '\n' is a multiple of 64.
    while (10 + header.len() + 1) % 64 != 0 {
        header.push(' ');
    }
    header.push('\n');
    let mut f = fs::File::create(path).with_context(|| format!("creating {}", path.display()))?;
    f.write_all(b"\x93NUMPY\x01\x00")?;
    f.write_all(&(header.len() as u16).to_le_bytes())?;
    f.write_all(header.as_bytes())?;
    f.write_all(data)?;
    Ok(())
}

/// `frames_points.npy` (N × 4 float32: x, y, z in metres as decoded, time after the
/// frame start in seconds), `frames_offsets.npy` (F + 1 int64: frame k is rows offsets[k]..offsets[k+1])
/// and `frames_stamps.npy` (F × 2 int64: first and last point time, ns).
fn write_frames(dir: &Path, frames: &[Frame]) -> Result<()> {
    let mut points = Vec::new();
    let mut offsets = vec![0i64];
    let mut stamps = Vec::new();
    for f in frames {
        for p in &f.points {
            for v in [p.x, p.y, p.z, (f64::from(p.time_offset_ns) * 1e-9) as f32] {
                points.extend_from_slice(&v.to_le_bytes());
            }
        }
        let last = offsets.last().copied().unwrap_or(0);
        offsets.push(last + f.points.len() as i64);
        stamps.push(f.start_ns as i64);
        stamps.push(f.end_ns as i64);
    }
    let n = offsets.last().copied().unwrap_or(0) as usize;
    write_npy(&dir.join("frames_points.npy"), "<f4", &[n, 4], &points)?;
    let bytes = |v: &[i64]| v.iter().flat_map(|x| x.to_le_bytes()).collect::<Vec<u8>>();
    write_npy(
        &dir.join("frames_offsets.npy"),
        "<i8",
        &[offsets.len()],
        &bytes(&offsets),
    )?;
    write_npy(
        &dir.join("frames_stamps.npy"),
        "<i8",
        &[frames.len(), 2],
        &bytes(&stamps),
    )?;
    Ok(())
}

fn eval(est: &Path, truth: &Path, json: bool) -> Result<()> {
    let read = |p: &Path| -> Result<Vec<(u64, Pose)>> {
        let text = fs::read_to_string(p).with_context(|| format!("reading {}", p.display()))?;
        traj::parse_tum(&text).with_context(|| format!("parsing {}", p.display()))
    };
    let (e, t) = (read(est)?, read(truth)?);
    let ate = traj::ate_rmse(&e, &t)?;
    let rpe = traj::rpe_percent(&e, &t, RPE_SEGMENT_M)?;
    if json {
        println!(
            "{}",
            serde_json::json!({
                "ate_rmse_m": ate.rmse_m, "ate_max_m": ate.max_m, "poses": ate.pairs,
                "rpe_percent": rpe.translation_percent, "rpe_deg_per_m": rpe.rotation_deg_per_m,
                "rpe_segments": rpe.segments,
            })
        );
    } else {
        print_errors(&est.display().to_string(), &ate, &rpe);
    }
    Ok(())
}

fn main() -> Result<()> {
    match Cli::parse().command {
        Command::Run(args) => run(&args),
        Command::Eval { est, truth, json } => eval(&est, &truth, json),
    }
}
