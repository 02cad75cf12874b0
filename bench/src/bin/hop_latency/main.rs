//! Publish -> receive latency of one frame hop between two processes: iceoryx2 shared
//! memory (lidarflow-bus) against a copying baseline (a Unix domain stream socket).
//!
//! The parent process is the publisher; for every (transport, mode, frame size) it
//! re-executes itself as the subscriber child (`hop-latency subscribe ...`, hidden),
//! which records each frame's latency into a histogram and prints its summary as one
//! JSON line on stdout. See `bench/README.md` for what exactly is measured.

mod child;
mod ice;
mod record;
mod report;
mod shm;
mod uds;

use std::io::{BufRead, BufReader};
use std::path::PathBuf;
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use anyhow::{anyhow, bail, Context, Result};
use clap::{Args, Parser, Subcommand, ValueEnum};
use lidarflow_cloud::Point;
use serde::{Deserialize, Serialize};

use crate::child::ChildGuard;
use crate::record::ChildReport;
use crate::report::Row;

/// Frames measured per size when `--frames` is not given: enough for a p99 that rests
/// on ten samples.
const DEFAULT_FRAMES: u64 = 1000;

/// Frames sent first and not counted: page faults on the first pass over every
/// preallocated sample, connection set-up, caches.
const DEFAULT_WARMUP: u64 = 50;

/// Publisher period, microseconds: 500 Hz, far faster than any LiDAR (10-20 Hz) yet
/// slow enough that the subscriber is idle (asleep, or spinning on an empty queue)
/// when each frame arrives instead of draining a backlog.
const DEFAULT_PERIOD_US: u64 = 2000;

/// Frame sizes, points: a small packet group, a VLP-16 frame (28 800), an OS1-64 at
/// 2048 columns (131 072), and a dense 128-beam sensor.
const DEFAULT_SIZES: &str = "1000,30000,130000,500000";

/// Bytes of one point on both transports.
const POINT_BYTES: usize = std::mem::size_of::<Point>();

/// Cross-process publish -> receive latency: iceoryx2 frames vs. a Unix socket.
#[derive(Parser, Debug)]
#[command(name = "hop-latency", version, about)]
struct Cli {
    #[command(flatten)]
    bench: BenchArgs,
    #[command(subcommand)]
    command: Option<Hidden>,
}

#[derive(Args, Debug)]
struct BenchArgs {
    /// Frames measured per (transport, mode, size), after the warm-up.
    #[arg(long, default_value_t = DEFAULT_FRAMES)]
    frames: u64,
    /// Frames sent first and not counted.
    #[arg(long, default_value_t = DEFAULT_WARMUP)]
    warmup: u64,
    /// Frame sizes in points, comma separated.
    #[arg(long, value_delimiter = ',', default_value = DEFAULT_SIZES)]
    sizes: Vec<usize>,
    /// Publisher period, microseconds (the publisher also always waits at least half a
    /// period after a send returns, so a frame slower than the period does not queue).
    #[arg(long, default_value_t = DEFAULT_PERIOD_US)]
    period_us: u64,
    /// Transports to measure, comma separated.
    #[arg(long, value_delimiter = ',', default_value = "iceoryx2,socket")]
    transports: Vec<Transport>,
    /// Subscriber modes, comma separated (`waitset` and `fanin` are iceoryx2 only).
    #[arg(
        long,
        value_delimiter = ',',
        default_value = "sleep,listener,waitset,fanin,poll"
    )]
    modes: Vec<Mode>,
    /// Also write the results as JSON to this file.
    #[arg(long)]
    json: Option<PathBuf>,
}

#[derive(Subcommand, Debug)]
enum Hidden {
    /// Internal: the subscriber side of one measurement (started by the parent).
    #[command(hide = true)]
    Subscribe(SubscribeArgs),
}

/// What the parent tells the subscriber child.
#[derive(Args, Debug, Clone)]
struct SubscribeArgs {
    #[arg(long)]
    transport: Transport,
    #[arg(long)]
    mode: Mode,
    #[arg(long)]
    points: usize,
    /// Warm-up frames (sequences below this are not recorded).
    #[arg(long)]
    warmup: u64,
    /// Frames after the warm-up.
    #[arg(long)]
    frames: u64,
    /// iceoryx2 graph name of this run.
    #[arg(long)]
    graph: String,
    /// iceoryx2 topic (publishing node) name, or the socket's abstract name.
    #[arg(long)]
    endpoint: String,
    /// The parent's pid: the child exits if it is not its parent any more.
    #[arg(long)]
    parent_pid: i32,
}

/// How frames travel.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
enum Transport {
    /// lidarflow-bus: iceoryx2 shared memory, zero copy.
    Iceoryx2,
    /// Unix domain stream socket: the bytes are copied in and out of the kernel.
    Socket,
}

/// How the subscriber waits for a frame.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
enum Mode {
    /// Block in the kernel: iceoryx2 `FrameSubscriber::wait` (one select(2) on the event
    /// listener's descriptor, then its pending notifications), socket a blocking `read`.
    Sleep,
    /// Block in the iceoryx2 event listener's own `timed_wait` (iceoryx2 only): what
    /// `FrameSubscriber::wait` did before it made its own select(2), the baseline of
    /// `sleep`.
    Listener,
    /// Block in an iceoryx2 `WaitSet` with the event listener attached (iceoryx2 only).
    Waitset,
    /// Block in lidarflow's fan-in wait (`lidarflow_bus::AnyInput`: one select(2) over
    /// two inputs' listeners, the second input idle), as a `merge` node waits
    /// (iceoryx2 only): the cost of a two-input node against `sleep`'s one input.
    Fanin,
    /// Busy-loop: iceoryx2 `receive()`, socket a nonblocking `read` loop.
    Poll,
}

impl Transport {
    fn name(self) -> &'static str {
        match self {
            Transport::Iceoryx2 => "iceoryx2",
            Transport::Socket => "socket",
        }
    }
}

impl Mode {
    fn name(self) -> &'static str {
        match self {
            Mode::Sleep => "sleep",
            Mode::Listener => "listener",
            Mode::Waitset => "waitset",
            Mode::Fanin => "fanin",
            Mode::Poll => "poll",
        }
    }
}

fn main() -> Result<()> {
    let cli = Cli::parse();
    // iceoryx2's warnings ("no config file was loaded", normal here) would bury the
    // table; IOX2_LOG_LEVEL still overrides.
    iceoryx2::prelude::set_log_level_from_env_or(iceoryx2::prelude::LogLevel::Error);
    match cli.command {
        Some(Hidden::Subscribe(args)) => child::run_subscriber(&args),
        None => run_bench(&cli.bench),
    }
}

/// One measurement to make.
struct Case {
    transport: Transport,
    mode: Mode,
    points: usize,
}

fn run_bench(args: &BenchArgs) -> Result<()> {
    if args.frames == 0 {
        bail!("--frames must be at least 1");
    }
    if args.sizes.contains(&0) {
        bail!("--sizes must all be at least 1 point");
    }
    let graph = format!("hop-latency-{}", std::process::id());
    // What earlier runs that were killed left behind (their graph names differ).
    shm::remove_dead_bench_nodes();
    let shm_before = shm::iceoryx2_files();

    let machine = report::Machine::probe();
    println!("{}", machine.describe());
    println!();
    println!("{}", report::INCLUDED);
    println!();

    let mut cases = Vec::new();
    for &points in &args.sizes {
        for &transport in &args.transports {
            for &mode in &args.modes {
                if transport == Transport::Socket
                    && matches!(mode, Mode::Waitset | Mode::Fanin | Mode::Listener)
                {
                    continue;
                }
                cases.push(Case {
                    transport,
                    mode,
                    points,
                });
            }
        }
    }

    let outcome = run_cases(args, &graph, &cases);
    // Whatever happened, remove what a killed child left of this run.
    let cleanup = lidarflow_bus::remove_dead_nodes(&graph);
    let rows = outcome?;
    if !cleanup.failed.is_empty() {
        eprintln!("warning: shared-memory cleanup: {:?}", cleanup.failed);
    }

    println!();
    let table = report::markdown(&rows);
    println!("{table}");

    let leftover = shm::new_files(&shm_before, &shm::iceoryx2_files());
    if leftover.is_empty() {
        println!("iceoryx2 files (/dev/shm, node and service dirs): none left by this run");
    } else {
        println!("iceoryx2 files this run left behind: {leftover:?}");
    }

    if let Some(path) = &args.json {
        let json = report::json(&machine, args, &rows, &leftover);
        let text = serde_json::to_string_pretty(&json)?;
        std::fs::write(path, text + "\n")
            .with_context(|| format!("cannot write {}", path.display()))?;
        println!("wrote {}", path.display());
    }
    Ok(())
}

fn run_cases(args: &BenchArgs, graph: &str, cases: &[Case]) -> Result<Vec<Row>> {
    // One iceoryx2 node for the publisher side of every case; it also catches Ctrl-C
    // and SIGTERM so the loop below can stop and clean up instead of dying mid-send.
    let node = lidarflow_bus::open_node(graph, "publisher", true)?;
    let mut rows = Vec::with_capacity(cases.len());
    for (index, case) in cases.iter().enumerate() {
        eprint!(
            "running {:>8} {:>7} {:>7} points ... ",
            case.transport.name(),
            case.mode.name(),
            case.points
        );
        let started = Instant::now();
        let report = run_case(args, graph, &node, index, case);
        if report.is_err() {
            eprintln!("failed");
        }
        let report = report.with_context(|| {
            format!(
                "{} {} {} points",
                case.transport.name(),
                case.mode.name(),
                case.points
            )
        })?;
        eprintln!("{:.1} s", started.elapsed().as_secs_f64());
        rows.push(Row::new(case.transport, case.mode, case.points, &report));
    }
    Ok(rows)
}

/// What the publisher loop needs to pace itself and stop on Ctrl-C.
struct Pacer<'a> {
    node: &'a lidarflow_bus::Node,
    period: Duration,
    next: Instant,
}

impl<'a> Pacer<'a> {
    fn new(node: &'a lidarflow_bus::Node, period_us: u64) -> Self {
        Self {
            node,
            period: Duration::from_micros(period_us),
            next: Instant::now(),
        }
    }

    /// Sleeps until the next frame is due: one period after the previous start, and at
    /// least half a period after the previous send returned.
    fn wait_for_next(&mut self) -> Result<()> {
        if lidarflow_bus::termination_requested(self.node) {
            bail!("interrupted");
        }
        let now = Instant::now();
        self.next = (self.next + self.period).max(now + self.period / 2);
        std::thread::sleep(self.next.saturating_duration_since(now));
        Ok(())
    }
}

fn run_case(
    args: &BenchArgs,
    graph: &str,
    node: &lidarflow_bus::Node,
    index: usize,
    case: &Case,
) -> Result<ChildReport> {
    let endpoint = match case.transport {
        Transport::Iceoryx2 => format!("run{index}"),
        Transport::Socket => format!("lidarflow-{graph}-{index}"),
    };
    let sub_args = SubscribeArgs {
        transport: case.transport,
        mode: case.mode,
        points: case.points,
        warmup: args.warmup,
        frames: args.frames,
        graph: graph.to_string(),
        endpoint,
        parent_pid: std::process::id() as i32,
    };
    let total = args.warmup + args.frames;
    let points = ice::prepared_points(case.points);
    let mut pacer = Pacer::new(node, args.period_us);
    match case.transport {
        Transport::Iceoryx2 => {
            let publisher = ice::Publisher::create(node, graph, &sub_args.endpoint, case.points)?;
            let (_guard, mut lines) = spawn_subscriber(&sub_args)?;
            wait_ready(&mut lines)?;
            publisher.run(points, total, &mut pacer)?;
            read_report(&mut lines)
        }
        Transport::Socket => {
            let listener = uds::bind(&sub_args.endpoint)?;
            let (_guard, mut lines) = spawn_subscriber(&sub_args)?;
            wait_ready(&mut lines)?;
            let mut publisher = uds::Publisher::accept(&listener, &points)?;
            publisher.run(total, &mut pacer)?;
            drop(publisher);
            read_report(&mut lines)
        }
    }
}

type ChildLines = std::io::Lines<BufReader<std::process::ChildStdout>>;

/// Starts this executable as the subscriber child; the guard kills it if we bail.
fn spawn_subscriber(args: &SubscribeArgs) -> Result<(ChildGuard, ChildLines)> {
    let exe = std::env::current_exe().context("cannot find my own executable")?;
    let mut command = Command::new(exe);
    command
        .arg("subscribe")
        .args(["--transport", args.transport.name()])
        .args(["--mode", args.mode.name()])
        .args(["--points", &args.points.to_string()])
        .args(["--warmup", &args.warmup.to_string()])
        .args(["--frames", &args.frames.to_string()])
        .args(["--graph", &args.graph])
        .args(["--endpoint", &args.endpoint])
        .args(["--parent-pid", &args.parent_pid.to_string()])
        .stdin(Stdio::null())
        .stdout(Stdio::piped())
        .stderr(Stdio::inherit());
    let mut child = command
        .spawn()
        .context("cannot start the subscriber child")?;
    let stdout = child
        .stdout
        .take()
        .ok_or_else(|| anyhow!("subscriber child has no stdout"))?;
    Ok((ChildGuard::new(child), BufReader::new(stdout).lines()))
}

fn next_line(lines: &mut ChildLines, what: &str) -> Result<String> {
    match lines.next() {
        Some(line) => Ok(line?),
        None => bail!("subscriber child exited before {what} (see its error above)"),
    }
}

fn wait_ready(lines: &mut ChildLines) -> Result<()> {
    let line = next_line(lines, "it was ready")?;
    if line.trim() != child::READY {
        bail!(
            "subscriber child said `{line}` instead of `{}`",
            child::READY
        );
    }
    Ok(())
}

fn read_report(lines: &mut ChildLines) -> Result<ChildReport> {
    let line = next_line(lines, "it reported")?;
    serde_json::from_str(&line).with_context(|| format!("bad report from the child: {line}"))
}
