//! `lidarflow profile`: run a graph as on the robot (one process per node, shared
//! memory), fed from a capture or the simulator, and write what its latency was.
//!
//! The graph actually run is written to `DIR/graph.toml` (the original with the source
//! overridden, and `base_dir` pointing back at the original's folder so its relative
//! paths still resolve), so a report always says exactly what was measured. Exit
//! status: 0 when every budget held, 1 when one was missed more often than
//! `--allow-miss`, 2 on errors. `--compare A.json B.json` compares two reports.

use std::io::{IsTerminal, Write};
use std::path::{Path, PathBuf};
use std::process::ExitCode;

use anyhow::{bail, Context};
use lidarflow_graph::Graph;
use lidarflow_kinds::sources::{self, Source, Speed};
use lidarflow_kinds::synthetic::SyntheticParams;
use lidarflow_profile::profile::{self, Machine, ProfileReport, RunInfo, StageInput};
use lidarflow_profile::{html, render_table, StageTotals};

use crate::run::{launch, StopReason};
use crate::ConfigError;

/// Most per-frame records kept per stage (32 bytes each: 64 MB at most per stage), about
/// 55 hours at 10 Hz; a longer profile keeps its histograms whole and says how many
/// frames its timelines lack.
pub const MAX_RECORDS_PER_STAGE: usize = 2_000_000;

/// Exit status when a budget was missed more often than allowed.
const EXIT_MISSED: u8 = 1;
/// Exit status for errors (a bad graph or command line, a node that failed).
const EXIT_ERROR: u8 = 2;

/// Arguments of `lidarflow profile`.
#[derive(clap::Args)]
pub struct ProfileArgs {
    /// The graph file (TOML).
    #[arg(required_unless_present = "compare")]
    pub graph: Option<PathBuf>,
    /// Replay this capture through the graph's sensor source.
    #[arg(long, value_name = "FILE.pcap", conflicts_with = "sim")]
    pub pcap: Option<PathBuf>,
    /// Feed the graph's sensor source from the simulator: `street` or `room`.
    #[arg(long, value_name = "SCENE")]
    pub sim: Option<String>,
    /// Stop after the source has produced this many frames.
    #[arg(long, value_name = "N", conflicts_with = "duration")]
    pub frames: Option<u64>,
    /// Stop after this long (wall clock): `60s`, `2m`, `90` (seconds).
    #[arg(long, value_name = "TIME", value_parser = parse_duration_s)]
    pub duration: Option<f64>,
    /// Replay pace: `1` as recorded, `2.5`, or `max` (as fast as the graph takes frames,
    /// dropping none). Default: the graph's own.
    #[arg(long, value_name = "1|max")]
    pub speed: Option<String>,
    /// Folder for report.json, report.html, frames.csv and the graph as run.
    #[arg(long, value_name = "DIR", required_unless_present = "compare")]
    pub out: Option<PathBuf>,
    /// Largest fraction of a stage's (or a path's) frames that may miss the budget
    /// before the exit status is 1: `0.1%` or `0.001`.
    #[arg(long, value_name = "FRACTION", default_value = "0", value_parser = parse_fraction)]
    pub allow_miss: f64,
    /// Compare two reports instead: per stage, the change in p50 and p99, with a verdict
    /// that waits for a change larger than the runs' own noise. Exit 1 if any got slower.
    #[arg(long, num_args = 2, value_names = ["A.json", "B.json"])]
    pub compare: Option<Vec<PathBuf>>,
    /// No progress line.
    #[arg(long)]
    pub quiet: bool,
    #[command(flatten)]
    pub wake: crate::wake_latency::WakeLatencyArgs,
}

/// `60s`, `2m`, `1h`, `500ms` or a bare number of seconds.
fn parse_duration_s(text: &str) -> Result<f64, String> {
    let t = text.trim();
    let (number, scale) = if let Some(n) = t.strip_suffix("ms") {
        (n, 1e-3)
    } else if let Some(n) = t.strip_suffix('s') {
        (n, 1.0)
    } else if let Some(n) = t.strip_suffix('m') {
        (n, 60.0)
    } else if let Some(n) = t.strip_suffix('h') {
        (n, 3600.0)
    } else {
        (t, 1.0)
    };
    match number.trim().parse::<f64>() {
        Ok(v) if v > 0.0 && v.is_finite() => Ok(v * scale),
        _ => Err(format!(
            "`{text}` is not a duration; write e.g. 60s, 2m, 500ms or 90"
        )),
    }
}

/// `0.1%` or `0.001`: a fraction in [0, 1].
fn parse_fraction(text: &str) -> Result<f64, String> {
    let t = text.trim();
    let value = match t.strip_suffix('%') {
        Some(p) => p.trim().parse::<f64>().map(|v| v / 100.0),
        None => t.parse::<f64>(),
    };
    match value {
        Ok(v) if (0.0..=1.0).contains(&v) => Ok(v),
        _ => Err(format!(
            "`{text}` is not a fraction; write e.g. 0.1% or 0.001 (0 to 100 %)"
        )),
    }
}

/// Runs `lidarflow profile`.
pub fn profile(args: &ProfileArgs) -> anyhow::Result<ExitCode> {
    if let Some(files) = &args.compare {
        return compare(&files[0], &files[1]);
    }
    let (Some(graph_path), Some(out)) = (&args.graph, &args.out) else {
        bail!(ConfigError(
            "profile needs a GRAPH and --out DIR (or --compare A.json B.json)".into()
        ));
    };
    let original = crate::load_graph(graph_path)?;
    // Held until the replay ends, like `run`'s; taken before anything is written.
    let _wake = args.wake.hold()?;
    std::fs::create_dir_all(out)
        .with_context(|| format!("cannot create the output folder {}", out.display()))?;
    let (text, input) = effective_graph(graph_path, &original, args)?;
    let run_path = out.join("graph.toml");
    std::fs::write(&run_path, text)
        .with_context(|| format!("cannot write {}", run_path.display()))?;
    // Validated again as written, so what runs is what the report names.
    let graph = crate::load_graph(&run_path)?;
    let source = graph
        .nodes
        .iter()
        .find(|n| n.is_source())
        .map(|n| n.name.clone())
        .unwrap_or_default();
    let rate_hz = sensor_rate_hz(&graph);
    let expected = expected_frames(&graph, args, rate_hz);
    let load_at_start = load_average();
    let started = std::time::Instant::now();
    let tty = std::io::stderr().is_terminal();
    let mut last_line = 0u64;
    let quiet = args.quiet;
    let mut progress = |_: &Graph, totals: &[StageTotals], elapsed_ns: u64| {
        if quiet {
            return;
        }
        let secs = elapsed_ns / 1_000_000_000;
        if !tty && secs < last_line + 5 {
            return;
        }
        last_line = secs;
        let done = totals
            .iter()
            .find(|t| t.name == source)
            .map_or(0, |t| t.counters.frames_out);
        let line = progress_line(done, expected, elapsed_ns as f64 / 1e9);
        if tty {
            eprint!("\r\x1b[2K{line}");
        } else {
            eprintln!("{line}");
        }
        let _ = std::io::stderr().flush();
    };
    let outcome = launch(
        &run_path,
        args.duration,
        MAX_RECORDS_PER_STAGE,
        crate::resources::DEFAULT_SAMPLE_EVERY_S,
        &crate::run::PrefixArgs::default(),
        &mut progress,
    )?;
    if tty && !quiet {
        eprintln!();
    }
    let duration_s = started.elapsed().as_secs_f64();
    let info = RunInfo {
        version: env!("CARGO_PKG_VERSION").to_string(),
        graph: graph.name.clone(),
        graph_file: graph_path.display().to_string(),
        input,
        speed: speed_word(&graph),
        machine: Machine {
            load_at_start,
            load_at_end: load_average(),
            cpu_latency_us: args.wake.cpu_latency_us,
            ..machine()
        },
        duration_s,
        sensor_rate_hz: rate_hz,
        stopped: outcome.reason.describe().to_string(),
        failed_nodes: outcome
            .failed
            .iter()
            .chain(outcome.lost.iter().map(|(node, _)| node))
            .cloned()
            .collect(),
    };
    let stages: Vec<StageInput<'_>> = outcome
        .totals
        .iter()
        .zip(&graph.nodes)
        .map(|(totals, node)| StageInput {
            totals,
            input: node.input().map(usize::from),
        })
        .collect();
    let report = profile::build(
        info,
        &stages,
        graph.end_to_end_budget.map(|d| d.as_secs_f64() * 1e3),
        args.allow_miss,
    );
    write_outputs(out, &report, &outcome.totals)?;

    println!(
        "lidarflow profile: `{}` ({}, speed {}) stopped ({}) after {:.1} s: {} frames, {:.1} frames/s{}",
        graph.name,
        report.run.input,
        report.run.speed,
        report.run.stopped,
        report.run.duration_s,
        report.source_frames,
        report.frames_per_second,
        report
            .real_time_multiple
            .map_or(String::new(), |m| format!(" ({m:.1}x real time)"))
    );
    print!("{}", render_table(&outcome.report));
    for s in &report.stages {
        for line in &s.diagnosis {
            println!("note: {}: {line}", s.name);
        }
    }
    println!(
        "wrote {0}/report.json, {0}/report.html, {0}/frames.csv, {0}/graph.toml",
        out.display()
    );
    if outcome.reason == StopReason::Signal {
        eprintln!("lidarflow: profile interrupted; the report covers the run until then");
    }
    if outcome.reason == StopReason::ConfigRefused {
        // As `run`: a node refused its configuration, which no restart can fix.
        eprintln!("lidarflow: a node refused its configuration (see its log above)");
        return Ok(ExitCode::from(EXIT_ERROR));
    }
    if report.source_frames == 0 {
        eprintln!(
            "lidarflow: the source `{source}` produced no frame, so nothing was measured (see its log above)"
        );
        return Ok(ExitCode::from(EXIT_ERROR));
    }
    for (node, why) in &outcome.lost {
        tracing::error!("lidarflow: node `{node}` {why}");
    }
    if !report.run.failed_nodes.is_empty() {
        eprintln!(
            "lidarflow: node(s) failed (not restarted, crash-looping, or failing every frame): {}",
            report.run.failed_nodes.join(", ")
        );
        return Ok(ExitCode::from(EXIT_ERROR));
    }
    if report.verdict.passed {
        println!("every budget held");
        Ok(ExitCode::SUCCESS)
    } else {
        for f in &report.verdict.failures {
            println!("BUDGET MISSED: {f}");
        }
        Ok(ExitCode::from(EXIT_MISSED))
    }
}

/// "312/600 frames (52 %), 98.4 frames/s, ~3 s left"
fn progress_line(done: u64, expected: Option<u64>, elapsed_s: f64) -> String {
    let fps = if elapsed_s > 0.0 {
        done as f64 / elapsed_s
    } else {
        0.0
    };
    match expected {
        Some(total) if total > 0 => {
            let left = total.saturating_sub(done);
            let eta = if fps > 0.0 {
                format!(", ~{:.0} s left", left as f64 / fps)
            } else {
                String::new()
            };
            format!(
                "profile: {done}/~{total} frames ({:.0} %), {fps:.1} frames/s, {elapsed_s:.0} s{eta}",
                (done as f64 / total as f64 * 100.0).min(100.0)
            )
        }
        _ => format!("profile: {done} frames, {fps:.1} frames/s, {elapsed_s:.0} s"),
    }
}

/// The graph file with the command line's overrides, and a description of the input.
fn effective_graph(
    path: &Path,
    graph: &Graph,
    args: &ProfileArgs,
) -> anyhow::Result<(String, String)> {
    let text = std::fs::read_to_string(path)
        .with_context(|| format!("cannot read graph file `{}`", path.display()))?;
    let mut doc: toml::Table =
        toml::from_str(&text).map_err(|e| ConfigError(format!("{}: {e}", path.display())))?;
    let folder = std::fs::canonicalize(&graph.base_dir).unwrap_or_else(|_| graph.base_dir.clone());
    doc.insert(
        "base_dir".into(),
        toml::Value::String(folder.display().to_string()),
    );
    let sources: Vec<_> = graph.nodes.iter().filter(|n| n.is_source()).collect();
    let sensor: Vec<_> = sources
        .iter()
        .filter(|n| sources::of(&n.kind).is_some())
        .collect();
    let wants_source = args.pcap.is_some() || args.sim.is_some();
    if wants_source && sensor.len() != 1 {
        bail!(ConfigError(format!(
            "--pcap/--sim feed the graph's sensor source, but {} has {} velodyne/ouster source(s); \
             profile it without them (it runs its own sources)",
            path.display(),
            sensor.len()
        )));
    }
    let nodes = doc
        .get_mut("nodes")
        .and_then(toml::Value::as_table_mut)
        .context("the graph has no [nodes] table")?;
    let mut input = String::new();
    for node in &sources {
        let Some(table) = nodes
            .get_mut(&node.name)
            .and_then(toml::Value::as_table_mut)
        else {
            continue;
        };
        let is_sensor = sources::of(&node.kind).is_some();
        if is_sensor {
            const UDP_ONLY: [&str; 3] = ["recv_buffer_bytes", "multicast_group", "sensor_address"];
            if let Some(pcap) = &args.pcap {
                let file = std::fs::canonicalize(pcap).map_err(|e| {
                    ConfigError(format!("cannot open the capture {}: {e}", pcap.display()))
                })?;
                for key in UDP_ONLY.iter().chain(&["seconds", "seed"]) {
                    table.remove(*key);
                }
                table.insert(
                    "source".into(),
                    toml::Value::String(format!("pcap://{}", file.display())),
                );
            } else if let Some(scene) = &args.sim {
                for key in UDP_ONLY.iter().chain(&["loop"]) {
                    table.remove(*key);
                }
                table.insert(
                    "source".into(),
                    toml::Value::String(format!("sim://{scene}")),
                );
            }
            let source = table
                .get("source")
                .and_then(toml::Value::as_str)
                .unwrap_or("?")
                .to_string();
            if let Some(speed) = &args.speed {
                if source.starts_with("udp://") {
                    bail!(ConfigError(format!(
                        "--speed applies to pcap and sim sources; `{}` reads a live sensor ({source})",
                        node.name
                    )));
                }
                let value = if speed == "max" {
                    toml::Value::String("max".into())
                } else {
                    let factor: f64 = speed.parse().map_err(|_| {
                        ConfigError(format!(
                            "--speed must be a number or `max`, found `{speed}`"
                        ))
                    })?;
                    toml::Value::Float(factor)
                };
                table.insert("speed".into(), value);
            }
            input = source;
        } else {
            if wants_source || args.speed.is_some() {
                // Already refused above for --pcap/--sim; a synthetic source has its own pace.
                if args.speed.is_some() {
                    bail!(ConfigError(format!(
                        "--speed applies to velodyne/ouster pcap and sim sources; `{}` is {} (set its rate in the graph)",
                        node.name,
                        node.kind.name()
                    )));
                }
            }
            if input.is_empty() {
                input = format!("{} node `{}`", node.kind.name(), node.name);
            }
        }
        if let Some(frames) = args.frames {
            let frames = i64::try_from(frames)
                .map_err(|_| ConfigError(format!("--frames {frames} is too large")))?;
            table.insert("frames".into(), toml::Value::Integer(frames));
        }
    }
    let body = toml::to_string(&doc).context("cannot write the profiled graph")?;
    let header = format!(
        "# Written by `lidarflow profile` from {}: the graph as profiled.\n",
        path.display()
    );
    Ok((header + &body, input))
}

/// Frames per second of recorded time the graph's first source produces.
fn sensor_rate_hz(graph: &Graph) -> Option<f64> {
    graph.nodes.iter().find_map(|n| n.kind.params().rate_hz())
}

/// About how many frames the source will produce, for the progress line.
fn expected_frames(graph: &Graph, args: &ProfileArgs, rate_hz: Option<f64>) -> Option<u64> {
    if let Some(n) = args.frames {
        return Some(n);
    }
    let rate = rate_hz?;
    let node = graph.nodes.iter().find(|n| n.is_source())?;
    if let Some(p) = node.kind.get::<SyntheticParams>() {
        return p.frames;
    }
    let source = sources::of(&node.kind)?;
    let recorded_s = match source {
        Source::Pcap(p) if !p.looping => capture_span_s(&p.path)?,
        Source::Sim(s) => s.seconds?,
        _ => return args.duration.map(|d| (d * rate) as u64),
    };
    let by_duration = args
        .duration
        .and_then(|d| speed_factor(source).map(|f| d * f));
    let seconds = by_duration.map_or(recorded_s, |d| d.min(recorded_s));
    Some((seconds * rate).round() as u64)
}

fn speed_factor(source: &Source) -> Option<f64> {
    let speed = match source {
        Source::Pcap(p) => p.speed,
        Source::Bag(b) => b.speed,
        Source::Sim(s) => s.speed,
        Source::Udp(_) => return Some(1.0),
    };
    match speed {
        Speed::Factor(f) => Some(f),
        Speed::Max => None,
    }
}

/// Seconds between a capture's first and last packet (read once, headers only matter).
fn capture_span_s(path: &Path) -> Option<f64> {
    let mut reader = lidarflow_kinds::velodyne::open_capture(path).ok()?;
    let filter = lidarflow_pcap::Filter::ANY;
    let (mut first, mut last) = (None, 0u64);
    while let Some(Ok(p)) = reader.next_udp(&filter) {
        first.get_or_insert(p.timestamp_ns);
        last = p.timestamp_ns;
    }
    Some(last.saturating_sub(first?) as f64 / 1e9)
}

fn speed_word(graph: &Graph) -> String {
    graph
        .nodes
        .iter()
        .find_map(|n| sources::of(&n.kind))
        .map_or("1".to_string(), |s| match s {
            Source::Udp(_) => "live".to_string(),
            Source::Pcap(p) => speed_text(p.speed),
            Source::Bag(b) => speed_text(b.speed),
            Source::Sim(s) => speed_text(s.speed),
        })
}

fn speed_text(speed: Speed) -> String {
    match speed {
        Speed::Max => "max".to_string(),
        Speed::Factor(f) => format!("{f}"),
    }
}

/// Cores, CPU model, kernel and memory of this machine.
fn machine() -> Machine {
    let read = |p: &str| std::fs::read_to_string(p).unwrap_or_default();
    let cpuinfo = read("/proc/cpuinfo");
    let cpu_model = cpuinfo
        .lines()
        .find_map(|l| l.strip_prefix("model name"))
        .and_then(|l| l.split_once(':'))
        .map_or_else(|| "unknown".to_string(), |(_, m)| m.trim().to_string());
    let memory_mb = read("/proc/meminfo")
        .lines()
        .find_map(|l| l.strip_prefix("MemTotal:"))
        .and_then(|l| l.split_whitespace().next()?.parse::<u64>().ok())
        .map_or(0, |kb| kb / 1024);
    Machine {
        cores: std::thread::available_parallelism().map_or(0, usize::from),
        cpu_model,
        kernel: read("/proc/sys/kernel/osrelease").trim().to_string(),
        memory_mb,
        load_at_start: [0.0; 3],
        load_at_end: [0.0; 3],
        cpuidle_driver: read("/sys/devices/system/cpu/cpuidle/current_driver")
            .trim()
            .to_string(),
        cpu_latency_us: None,
        simd: lidarflow_cloud::simd::level().to_string(),
    }
}

fn load_average() -> [f64; 3] {
    let text = std::fs::read_to_string("/proc/loadavg").unwrap_or_default();
    let mut out = [0.0; 3];
    for (slot, word) in out.iter_mut().zip(text.split_whitespace()) {
        *slot = word.parse().unwrap_or(0.0);
    }
    out
}

fn write_outputs(dir: &Path, report: &ProfileReport, totals: &[StageTotals]) -> anyhow::Result<()> {
    let json = serde_json::to_string_pretty(report).context("cannot encode the report")?;
    let write = |name: &str, bytes: &[u8]| {
        let path = dir.join(name);
        std::fs::write(&path, bytes).with_context(|| format!("cannot write {}", path.display()))
    };
    write("report.json", json.as_bytes())?;
    let series: Vec<html::Series<'_>> = totals
        .iter()
        .map(|t| html::Series {
            records: t.records(),
            processing: t.processing(),
        })
        .collect();
    write("report.html", html::render(report, &series).as_bytes())?;
    let mut csv = String::from("stage,sequence,done_s,processing_ms,queue_ms,age_ms\n");
    let t0 = totals
        .iter()
        .flat_map(|t| t.records().iter().map(|r| r.done_ns))
        .min()
        .unwrap_or(0);
    for t in totals {
        for r in t.records() {
            csv.push_str(&format!(
                "{},{},{:.6},{:.4},{:.4},{:.4}\n",
                t.name,
                r.sequence,
                r.done_ns.saturating_sub(t0) as f64 / 1e9,
                f64::from(r.processing_ns) / 1e6,
                f64::from(r.queue_ns) / 1e6,
                r.age_ns as f64 / 1e6
            ));
        }
    }
    write("frames.csv", csv.as_bytes())
}

/// `--compare A.json B.json`.
fn compare(a: &Path, b: &Path) -> anyhow::Result<ExitCode> {
    let read = |p: &Path| -> anyhow::Result<ProfileReport> {
        let text = std::fs::read_to_string(p)
            .map_err(|e| ConfigError(format!("cannot read {}: {e}", p.display())))?;
        serde_json::from_str(&text).map_err(|e| {
            ConfigError(format!(
                "{} is not a lidarflow profile report.json: {e}",
                p.display()
            ))
            .into()
        })
    };
    let (ra, rb) = (read(a)?, read(b)?);
    if ra.run.graph != rb.run.graph {
        println!(
            "note: A profiled graph `{}`, B `{}`; comparing the stages with the same names",
            ra.run.graph, rb.run.graph
        );
    }
    if ra.run.machine.cpu_model != rb.run.machine.cpu_model
        || ra.run.machine.cores != rb.run.machine.cores
    {
        println!(
            "note: different machines (A: {} cores, {}; B: {} cores, {})",
            ra.run.machine.cores,
            ra.run.machine.cpu_model,
            rb.run.machine.cores,
            rb.run.machine.cpu_model
        );
    }
    let (la, lb) = (ra.run.machine.cpu_latency_us, rb.run.machine.cpu_latency_us);
    if la != lb {
        let held = |l: Option<u32>| l.map_or_else(|| "no".to_string(), |us| format!("a {us} us"));
        println!(
            "note: A held {} CPU wake-up limit, B {} (--cpu-latency-us): waking from deep \
             idle costs the stages time, so some of any change comes from that",
            held(la),
            held(lb)
        );
    }
    let (sa, sb) = (&ra.run.machine.simd, &rb.run.machine.simd);
    if sa != sb && !sa.is_empty() && !sb.is_empty() {
        println!(
            "note: A's hot loops ran with SIMD {sa}, B's with {sb} (LIDARFLOW_SIMD): the \
             filter stage takes about twice as long without SIMD"
        );
    }
    let rows = profile::compare(&ra, &rb);
    if rows.is_empty() {
        bail!(ConfigError(format!(
            "{} and {} have no stage in common",
            a.display(),
            b.display()
        )));
    }
    print!("{}", profile::render_compare(&rows));
    println!(
        "A = {} ({}), B = {} ({}); a change is called only when it exceeds {:.0} % and the runs' blocks differ by a rank test at 1 %",
        a.display(),
        ra.run.input,
        b.display(),
        rb.run.input,
        profile::MIN_CHANGE * 100.0
    );
    let slower: Vec<_> = rows
        .iter()
        .filter(|r| r.p50 == profile::Change::Slower || r.p99 == profile::Change::Slower)
        .map(|r| r.what.as_str())
        .collect();
    if slower.is_empty() {
        println!("no stage got clearly slower");
        Ok(ExitCode::SUCCESS)
    } else {
        println!("SLOWER: {}", slower.join(", "));
        Ok(ExitCode::from(EXIT_MISSED))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn durations_and_fractions_parse_as_people_write_them() {
        assert_eq!(parse_duration_s("60s"), Ok(60.0));
        assert_eq!(parse_duration_s("2m"), Ok(120.0));
        assert_eq!(parse_duration_s("90"), Ok(90.0));
        assert_eq!(parse_duration_s("500ms"), Ok(0.5));
        assert!(parse_duration_s("soon").is_err());
        assert!(parse_duration_s("-1s").is_err());
        assert_eq!(parse_fraction("0.1%"), Ok(0.001));
        assert_eq!(parse_fraction("0.02"), Ok(0.02));
        assert!(parse_fraction("120%").is_err());
        assert!(parse_fraction("lots").is_err());
    }

    #[test]
    fn the_progress_line_says_how_far_and_how_long() {
        let line = progress_line(300, Some(600), 3.0);
        assert!(line.contains("300/~600"), "{line}");
        assert!(
            line.contains("(50 %)") && line.contains("100.0 frames/s"),
            "{line}"
        );
        assert!(line.contains("~3 s left"), "{line}");
        assert!(progress_line(5, None, 1.0).contains("5 frames"));
    }
}
