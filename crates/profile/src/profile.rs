//! `lidarflow profile`'s report: per stage and per source-to-leaf path, the budget
//! verdict, and the noise-aware comparison of two reports.

use serde::{Deserialize, Serialize};

use crate::recorder::FrameRecord;
use crate::report::{LatencySummary, StageTotals};

/// Time blocks each stage's frames are split into for [`compare`]: enough for a rank
/// test to see a shift (10 against 10 blocks), few enough that each block's p99 rests on
/// dozens of frames in a 60 s run at 10 Hz.
pub const BLOCKS: usize = 10;

/// Smallest change of a percentile [`compare`] calls a change at all (3 %): below it a
/// difference is not worth a verdict even when it is consistent.
pub const MIN_CHANGE: f64 = 0.03;

/// The two-sided significance level of [`compare`]'s rank test (1 %).
pub const SIGNIFICANCE_Z: f64 = 2.576;

/// Queueing delay (p99, ms) above which a stage's wait is worth a diagnosis line.
const QUEUE_NOTE_MS: f64 = 1.0;

/// The machine a profile ran on.
#[derive(Debug, Clone, Default, Serialize, Deserialize, PartialEq)]
pub struct Machine {
    /// CPUs available to the run.
    pub cores: usize,
    /// CPU model name (`/proc/cpuinfo`).
    pub cpu_model: String,
    /// Kernel release.
    pub kernel: String,
    /// Total memory, MB.
    pub memory_mb: u64,
    /// 1, 5 and 15 minute load averages when the run started.
    pub load_at_start: [f64; 3],
    /// The same when it ended.
    pub load_at_end: [f64; 3],
    /// The kernel's cpuidle driver (`/sys/devices/system/cpu/cpuidle/current_driver`:
    /// `none` where idle CPUs just halt, as on many VMs); empty when unknown.
    #[serde(default)]
    pub cpuidle_driver: String,
    /// The CPU wake-up latency limit the run held (`--cpu-latency-us`), microseconds;
    /// none if it held none. Waking from deep idle costs the stages time (README,
    /// "Deploy on a robot").
    #[serde(default)]
    pub cpu_latency_us: Option<u32>,
    /// The instruction set the hot loops ran with (`lidarflow_cloud::simd::level`:
    /// `avx2`, `neon` or `baseline`); empty when unknown (older reports).
    #[serde(default)]
    pub simd: String,
}

/// The percentiles of one time block of a stage's frames.
#[derive(Debug, Clone, Copy, Default, Serialize, Deserialize, PartialEq)]
pub struct Block {
    /// Frames in the block.
    pub count: usize,
    /// Median, ms.
    pub p50_ms: f64,
    /// 99th percentile, ms.
    pub p99_ms: f64,
}

/// One stage in the profile.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct StageProfile {
    /// Node name.
    pub name: String,
    /// Node kind.
    pub kind: String,
    /// The node it reads from (`None` for a source).
    pub input: Option<String>,
    /// The node's budget, ms.
    pub budget_ms: Option<f64>,
    /// Frames received (sources: produced).
    pub frames_in: u64,
    /// Frames finished.
    pub frames_out: u64,
    /// Frames lost before this stage (sequence gaps).
    pub dropped: u64,
    /// Frames the stage failed to handle.
    pub errors: u64,
    /// Restarts by the launcher.
    pub restarts: u64,
    /// Frames over `budget_ms`.
    pub misses: u64,
    /// Misses plus drops over frames (drops count: a dropped frame held no budget).
    pub miss_fraction: f64,
    /// Processing time per frame (received -> published).
    pub processing: LatencySummary,
    /// Consumers: the wait between the producer's publish and this stage's receive.
    pub queueing: Option<LatencySummary>,
    /// CPU time of the node's process(es), s.
    pub cpu_s: f64,
    /// CPU time per finished frame, ms (includes the node's idle wake-ups).
    pub cpu_ms_per_frame: f64,
    /// Peak resident memory of the node's process, MB.
    pub max_rss_mb: f64,
    /// Processing time in [`BLOCKS`] consecutive blocks of frames (for [`compare`]).
    pub blocks: Vec<Block>,
    /// What the numbers say, in words (a slow stage, a busy machine, drops).
    pub diagnosis: Vec<String>,
}

/// One stage's share of a frame's end-to-end time.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
pub struct Part {
    /// Stage name.
    pub stage: String,
    /// Waiting before the stage, ms.
    pub queue_ms: f64,
    /// Processing in the stage, ms.
    pub processing_ms: f64,
}

/// One frame's way through a path.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
pub struct FrameBreakdown {
    /// Why this frame is shown (`p50`, `p99`, `worst 1`, ...).
    pub label: String,
    /// The frame's sequence number.
    pub sequence: u64,
    /// Its age at the leaf, ms.
    pub age_ms: f64,
    /// Per consumer stage on the path, source side first.
    pub parts: Vec<Part>,
}

/// A source-to-leaf path (e.g. lidar -> filter -> ground -> cluster).
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct PathProfile {
    /// The leaf node.
    pub leaf: String,
    /// The nodes from the source to the leaf.
    pub nodes: Vec<String>,
    /// Age of frames at the leaf (source complete -> leaf done).
    pub end_to_end: LatencySummary,
    /// The graph's end-to-end budget, ms.
    pub budget_ms: Option<f64>,
    /// Frames older than the budget at the leaf.
    pub misses: u64,
    /// Frames the source produced that never reached the leaf's output.
    pub lost: u64,
    /// Misses plus lost frames over the source's frames.
    pub miss_fraction: f64,
    /// End-to-end in [`BLOCKS`] consecutive blocks of frames.
    pub blocks: Vec<Block>,
    /// The mean share of each stage, then the p50, p90 and p99 frames and the worst.
    pub breakdown: Vec<FrameBreakdown>,
}

/// The verdict against the budgets.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
pub struct Verdict {
    /// Every budget held within `allow_miss`.
    pub passed: bool,
    /// The largest miss fraction allowed.
    pub allow_miss: f64,
    /// One line per budget that did not hold.
    pub failures: Vec<String>,
}

/// Everything `lidarflow profile` writes to `report.json`.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct ProfileReport {
    /// What ran, on what, and how it ended (flattened into the top level of the JSON).
    #[serde(flatten)]
    pub run: RunInfo,
    /// Frames the source(s) produced.
    pub source_frames: u64,
    /// Source frames per wall second, from the first frame to the last.
    pub frames_per_second: f64,
    /// `frames_per_second / sensor_rate_hz`: how much faster than real time it ran.
    pub real_time_multiple: Option<f64>,
    /// Per stage, in graph order.
    pub stages: Vec<StageProfile>,
    /// Per source-to-leaf path.
    pub paths: Vec<PathProfile>,
    /// Per-frame records not kept (the run exceeded the record limit).
    pub records_skipped: u64,
    /// The budget verdict.
    pub verdict: Verdict,
}

/// One stage as the launcher saw it, with its place in the graph.
pub struct StageInput<'a> {
    /// Its totals (with per-frame records kept).
    pub totals: &'a StageTotals,
    /// Index of its input in the same slice.
    pub input: Option<usize>,
}

/// The part of the report that comes from the command line, the machine and the
/// launcher rather than from the stages' numbers.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct RunInfo {
    /// lidarflow version.
    pub version: String,
    /// Graph name.
    pub graph: String,
    /// The graph file as given.
    pub graph_file: String,
    /// What fed the source (`pcap://...`, `sim://street`, or the graph's own source).
    pub input: String,
    /// Replay speed (`1`, `max`, ...).
    pub speed: String,
    /// The machine.
    pub machine: Machine,
    /// Wall seconds the graph ran.
    pub duration_s: f64,
    /// The sensor's frame rate, Hz (frames per second of recorded time).
    pub sensor_rate_hz: Option<f64>,
    /// Why the run stopped.
    pub stopped: String,
    /// Nodes that failed and were not restarted.
    pub failed_nodes: Vec<String>,
}

/// Builds the report from the run's totals; paths whose leaf has no budget of its own
/// use `end_to_end_budget_ms`, and the verdict allows `allow_miss` of the frames.
pub fn build(
    run: RunInfo,
    stages: &[StageInput<'_>],
    end_to_end_budget_ms: Option<f64>,
    allow_miss: f64,
) -> ProfileReport {
    let stage_profiles: Vec<StageProfile> =
        stages.iter().map(|s| stage_profile(s, stages)).collect();
    let source_frames: u64 = stages
        .iter()
        .filter(|s| s.input.is_none())
        .map(|s| s.totals.counters.frames_out)
        .sum();
    let paths: Vec<PathProfile> = (0..stages.len())
        .filter(|&i| stages[i].totals.is_leaf && stages[i].input.is_some())
        .map(|leaf| {
            let budget = stages[leaf].totals.end_to_end_budget_ms;
            path_profile(leaf, stages, budget.or(end_to_end_budget_ms))
        })
        .collect();
    let records_skipped = stages.iter().map(|s| s.totals.records_skipped()).sum();
    let frames_per_second = source_rate_hz(stages).unwrap_or(if run.duration_s > 0.0 {
        source_frames as f64 / run.duration_s
    } else {
        0.0
    });
    let verdict = verdict(&stage_profiles, &paths, &run.failed_nodes, allow_miss);
    ProfileReport {
        real_time_multiple: run
            .sensor_rate_hz
            .filter(|r| *r > 0.0)
            .map(|r| frames_per_second / r),
        run,
        source_frames,
        frames_per_second,
        stages: stage_profiles,
        paths,
        records_skipped,
        verdict,
    }
}

/// Frames per second between the sources' first and last frame (start-up and drain
/// excluded: they are the launcher's, not the graph's throughput).
fn source_rate_hz(stages: &[StageInput<'_>]) -> Option<f64> {
    let done = stages
        .iter()
        .filter(|s| s.input.is_none())
        .flat_map(|s| s.totals.records().iter().map(|r| r.done_ns));
    let (mut n, mut first, mut last) = (0u64, u64::MAX, 0u64);
    for t in done {
        n += 1;
        first = first.min(t);
        last = last.max(t);
    }
    (n >= 2 && last > first).then(|| (n - 1) as f64 / ((last - first) as f64 / 1e9))
}

fn stage_profile(s: &StageInput<'_>, all: &[StageInput<'_>]) -> StageProfile {
    let t = s.totals;
    let r = t.report();
    let (cpu_s, max_rss_mb) = t.usage();
    let frames = r.frames_out + r.dropped;
    let miss_fraction = if frames == 0 {
        0.0
    } else {
        (r.misses + r.dropped) as f64 / frames as f64
    };
    let processing_ms: Vec<(u64, f64)> = t
        .records()
        .iter()
        .map(|rec| (rec.done_ns, f64::from(rec.processing_ns) / 1e6))
        .collect();
    let mut profile = StageProfile {
        name: t.name.clone(),
        kind: t.kind.clone(),
        input: s.input.map(|i| all[i].totals.name.clone()),
        budget_ms: t.budget_ms,
        frames_in: r.frames_in,
        frames_out: r.frames_out,
        dropped: r.dropped,
        errors: r.errors,
        restarts: r.restarts,
        misses: r.misses,
        miss_fraction,
        processing: r.processing,
        queueing: r.queueing,
        cpu_s,
        cpu_ms_per_frame: if r.frames_out > 0 {
            cpu_s * 1e3 / r.frames_out as f64
        } else {
            0.0
        },
        max_rss_mb,
        blocks: blocks(processing_ms),
        diagnosis: Vec::new(),
    };
    profile.diagnosis = diagnose(&profile);
    profile
}

/// Reads a stage's numbers the way a person would: is the stage slow, or is the
/// machine busy (frames wait before the stage while its own work stays short)?
pub fn diagnose(s: &StageProfile) -> Vec<String> {
    let mut out = Vec::new();
    let p = &s.processing;
    if let Some(budget) = s.budget_ms {
        if s.misses > 0 {
            out.push(format!(
                "{} of {} frames took longer than the {budget} ms budget (p99 {:.2} ms, max {:.2} ms): this stage's own work is too slow here",
                s.misses, s.frames_out, p.p99_ms, p.max_ms
            ));
        }
    }
    if let Some(q) = &s.queueing {
        if q.p99_ms > QUEUE_NOTE_MS && q.p99_ms > p.p99_ms {
            out.push(format!(
                "frames waited up to {:.2} ms (p99) before this stage, longer than it works on them (p99 {:.2} ms): the machine is busy (other processes, too few cores) or the stage is still on the previous frame, not slow itself",
                q.p99_ms, p.p99_ms
            ));
        }
    }
    if s.dropped > 0 {
        out.push(format!(
            "{} frames were dropped before this stage: it (or the hop into it) fell behind its input",
            s.dropped
        ));
    }
    if s.errors > 0 {
        out.push(format!(
            "{} frames failed in this stage (see its log)",
            s.errors
        ));
    }
    if s.restarts > 0 {
        out.push(format!("restarted {} time(s)", s.restarts));
    }
    out
}

/// Splits `(time, value)` samples into [`BLOCKS`] consecutive blocks by time and
/// takes each block's percentiles.
pub fn blocks(mut samples: Vec<(u64, f64)>) -> Vec<Block> {
    samples.sort_by_key(|s| s.0);
    if samples.len() < BLOCKS {
        return Vec::new();
    }
    let n = samples.len();
    (0..BLOCKS)
        .map(|b| {
            let mut values: Vec<f64> = samples[b * n / BLOCKS..(b + 1) * n / BLOCKS]
                .iter()
                .map(|s| s.1)
                .collect();
            values.sort_by(f64::total_cmp);
            Block {
                count: values.len(),
                p50_ms: quantile(&values, 0.5),
                p99_ms: quantile(&values, 0.99),
            }
        })
        .collect()
}

/// The `q` quantile of sorted values (nearest rank, as hdrhistogram reports).
fn quantile(sorted: &[f64], q: f64) -> f64 {
    if sorted.is_empty() {
        return 0.0;
    }
    let rank = ((q * sorted.len() as f64).ceil() as usize).clamp(1, sorted.len());
    sorted[rank - 1]
}

fn path_profile(leaf: usize, stages: &[StageInput<'_>], budget_ms: Option<f64>) -> PathProfile {
    let mut chain = vec![leaf];
    while let Some(input) = stages[*chain.last().unwrap_or(&leaf)].input {
        if chain.contains(&input) {
            break;
        }
        chain.push(input);
    }
    chain.reverse();
    let source = &stages[chain[0]].totals;
    let leaf_totals = stages[leaf].totals;
    let report = leaf_totals.report();
    let produced = source.counters.frames_out;
    let lost = produced.saturating_sub(leaf_totals.counters.frames_out);
    let miss_fraction = if produced == 0 {
        0.0
    } else {
        ((report.end_to_end_misses + lost) as f64 / produced as f64).min(1.0)
    };
    let ages: Vec<(u64, f64)> = leaf_totals
        .records()
        .iter()
        .map(|r| (r.done_ns, r.age_ns as f64 / 1e6))
        .collect();
    PathProfile {
        leaf: leaf_totals.name.clone(),
        nodes: chain
            .iter()
            .map(|&i| stages[i].totals.name.clone())
            .collect(),
        end_to_end: crate::report::LatencySummary::of(leaf_totals.end_to_end()),
        budget_ms,
        misses: report.end_to_end_misses,
        lost,
        miss_fraction,
        blocks: blocks(ages),
        breakdown: breakdown(&chain, stages),
    }
}

/// The mean frame's split into stages, then the p50, p90, p99 frames and the five
/// oldest, each split from its own records (joined by sequence number).
fn breakdown(chain: &[usize], stages: &[StageInput<'_>]) -> Vec<FrameBreakdown> {
    let consumers = &chain[1..];
    let Some(&leaf) = chain.last() else {
        return Vec::new();
    };
    let lookup: Vec<std::collections::HashMap<u64, FrameRecord>> = consumers
        .iter()
        .map(|&i| {
            stages[i]
                .totals
                .records()
                .iter()
                .map(|r| (r.sequence, *r))
                .collect()
        })
        .collect();
    let name = |k: usize| stages[consumers[k]].totals.name.clone();
    let split = |sequence: u64| -> Option<Vec<Part>> {
        lookup
            .iter()
            .enumerate()
            .map(|(k, map)| {
                map.get(&sequence).map(|r| Part {
                    stage: name(k),
                    queue_ms: f64::from(r.queue_ns) / 1e6,
                    processing_ms: f64::from(r.processing_ns) / 1e6,
                })
            })
            .collect()
    };
    // Only frames every stage of the path recorded (a restart can lose records).
    let mut whole: Vec<(f64, u64, Vec<Part>)> = stages[leaf]
        .totals
        .records()
        .iter()
        .filter_map(|r| split(r.sequence).map(|p| (r.age_ns as f64 / 1e6, r.sequence, p)))
        .collect();
    if whole.is_empty() {
        return Vec::new();
    }
    let n = whole.len() as f64;
    let mean_parts = (0..consumers.len())
        .map(|k| Part {
            stage: name(k),
            queue_ms: whole.iter().map(|w| w.2[k].queue_ms).sum::<f64>() / n,
            processing_ms: whole.iter().map(|w| w.2[k].processing_ms).sum::<f64>() / n,
        })
        .collect();
    let mut out = vec![FrameBreakdown {
        label: "mean".to_string(),
        sequence: 0,
        age_ms: whole.iter().map(|w| w.0).sum::<f64>() / n,
        parts: mean_parts,
    }];
    whole.sort_by(|a, b| a.0.total_cmp(&b.0));
    let at = |q: f64| {
        let rank = ((q * whole.len() as f64).ceil() as usize).clamp(1, whole.len());
        &whole[rank - 1]
    };
    for (label, q) in [("p50", 0.5), ("p90", 0.9), ("p99", 0.99)] {
        let w = at(q);
        out.push(FrameBreakdown {
            label: label.to_string(),
            sequence: w.1,
            age_ms: w.0,
            parts: w.2.clone(),
        });
    }
    for (i, w) in whole.iter().rev().take(5).enumerate() {
        out.push(FrameBreakdown {
            label: format!("worst {}", i + 1),
            sequence: w.1,
            age_ms: w.0,
            parts: w.2.clone(),
        });
    }
    out
}

/// Every budget against `allow_miss`: a stage's own budget (misses and drops over its
/// frames), and each path's end-to-end budget (misses and lost frames over the source's).
fn verdict(
    stages: &[StageProfile],
    paths: &[PathProfile],
    failed_nodes: &[String],
    allow_miss: f64,
) -> Verdict {
    let mut failures = Vec::new();
    let pct = |f: f64| format!("{:.2} %", f * 100.0);
    for s in stages {
        if s.miss_fraction > allow_miss {
            let what = match s.budget_ms {
                Some(b) => format!("its {b} ms budget"),
                None => "no budget, but frames were dropped".to_string(),
            };
            failures.push(format!(
                "{}: {} misses and {} dropped of {} frames ({}; allowed {}), {what}",
                s.name,
                s.misses,
                s.dropped,
                s.frames_out + s.dropped,
                pct(s.miss_fraction),
                pct(allow_miss)
            ));
        }
    }
    for p in paths {
        if p.miss_fraction > allow_miss {
            failures.push(format!(
                "end to end -> {}: {} frames over the {} ms budget and {} never finished ({}; allowed {})",
                p.leaf,
                p.misses,
                p.budget_ms.map_or("-".to_string(), |b| b.to_string()),
                p.lost,
                pct(p.miss_fraction),
                pct(allow_miss)
            ));
        }
    }
    for n in failed_nodes {
        failures.push(format!("{n}: the node failed and was not restarted"));
    }
    Verdict {
        passed: failures.is_empty(),
        allow_miss,
        failures,
    }
}

/// How a percentile moved between two reports.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
pub enum Change {
    /// Consistently higher in B, by more than [`MIN_CHANGE`].
    Slower,
    /// Consistently lower in B, by more than [`MIN_CHANGE`].
    Faster,
    /// Within the run-to-run noise, or too small to matter.
    NoClearChange,
    /// Too few frames in one report to judge.
    TooFewFrames,
}

/// One row of the comparison.
#[derive(Debug, Clone, Serialize)]
pub struct CompareRow {
    /// Stage name, or `end to end -> LEAF`.
    pub what: String,
    /// A's p50 and B's, ms.
    pub p50_ms: (f64, f64),
    /// A's p99 and B's, ms.
    pub p99_ms: (f64, f64),
    /// Verdict on the p50.
    pub p50: Change,
    /// Verdict on the p99.
    pub p99: Change,
}

/// Compares B against A, per stage and per path present in both.
///
/// A percentile is called changed only when (1) it moved by more than [`MIN_CHANGE`]
/// and (2) the per-block values of the two runs are separated by a two-sided
/// Mann-Whitney rank test at the 1 % level (10 blocks against 10; normal approximation
/// with continuity correction). Blocks see drift and bursts within a run, which one
/// number per run cannot; a change smaller than the runs' own spread is "no clear change".
pub fn compare(a: &ProfileReport, b: &ProfileReport) -> Vec<CompareRow> {
    let mut rows = Vec::new();
    for sa in &a.stages {
        let Some(sb) = b.stages.iter().find(|s| s.name == sa.name) else {
            continue;
        };
        rows.push(row(
            sa.name.clone(),
            (&sa.processing, &sa.blocks),
            (&sb.processing, &sb.blocks),
        ));
    }
    for pa in &a.paths {
        let Some(pb) = b.paths.iter().find(|p| p.leaf == pa.leaf) else {
            continue;
        };
        rows.push(row(
            format!("end to end -> {}", pa.leaf),
            (&pa.end_to_end, &pa.blocks),
            (&pb.end_to_end, &pb.blocks),
        ));
    }
    rows
}

fn row(
    what: String,
    (la, ba): (&LatencySummary, &[Block]),
    (lb, bb): (&LatencySummary, &[Block]),
) -> CompareRow {
    let judge = |whole: (f64, f64), pick: fn(&Block) -> f64| {
        if ba.len() < BLOCKS || bb.len() < BLOCKS {
            return Change::TooFewFrames;
        }
        let xa: Vec<f64> = ba.iter().map(pick).collect();
        let xb: Vec<f64> = bb.iter().map(pick).collect();
        let z = rank_sum_z(&xa, &xb);
        let relative = if whole.0 > 0.0 {
            (whole.1 - whole.0) / whole.0
        } else {
            0.0
        };
        if z >= SIGNIFICANCE_Z && relative > MIN_CHANGE {
            Change::Slower
        } else if z <= -SIGNIFICANCE_Z && relative < -MIN_CHANGE {
            Change::Faster
        } else {
            Change::NoClearChange
        }
    };
    CompareRow {
        p50: judge((la.p50_ms, lb.p50_ms), |b| b.p50_ms),
        p99: judge((la.p99_ms, lb.p99_ms), |b| b.p99_ms),
        p50_ms: (la.p50_ms, lb.p50_ms),
        p99_ms: (la.p99_ms, lb.p99_ms),
        what,
    }
}

/// Mann-Whitney z of B against A: positive when B's values rank higher. Ties share
/// their mean rank; normal approximation with continuity correction.
pub fn rank_sum_z(a: &[f64], b: &[f64]) -> f64 {
    let (na, nb) = (a.len() as f64, b.len() as f64);
    if a.is_empty() || b.is_empty() {
        return 0.0;
    }
    // U of B: pairs where b > a, ties half.
    let mut u = 0.0;
    for &y in b {
        for &x in a {
            if y > x {
                u += 1.0;
            } else if y == x {
                u += 0.5;
            }
        }
    }
    let mean = na * nb / 2.0;
    let sd = (na * nb * (na + nb + 1.0) / 12.0).sqrt();
    if sd == 0.0 {
        return 0.0;
    }
    let d = u - mean;
    let corrected = if d > 0.5 {
        d - 0.5
    } else if d < -0.5 {
        d + 0.5
    } else {
        0.0
    };
    corrected / sd
}

/// The comparison as a table.
pub fn render_compare(rows: &[CompareRow]) -> String {
    use std::fmt::Write;
    let mut out = String::new();
    let _ = writeln!(
        out,
        "{:<24} {:>9} {:>9} {:>8}  {:<16} {:>9} {:>9} {:>8}  {:<16}",
        "stage",
        "A p50",
        "B p50",
        "change",
        "p50 verdict",
        "A p99",
        "B p99",
        "change",
        "p99 verdict"
    );
    let pct = |(a, b): (f64, f64)| {
        if a > 0.0 {
            format!("{:+.1}%", (b - a) / a * 100.0)
        } else {
            "-".to_string()
        }
    };
    let word = |c: Change| match c {
        Change::Slower => "SLOWER",
        Change::Faster => "faster",
        Change::NoClearChange => "no clear change",
        Change::TooFewFrames => "too few frames",
    };
    for r in rows {
        let _ = writeln!(
            out,
            "{:<24} {:>9.3} {:>9.3} {:>8}  {:<16} {:>9.3} {:>9.3} {:>8}  {}",
            r.what,
            r.p50_ms.0,
            r.p50_ms.1,
            pct(r.p50_ms),
            word(r.p50),
            r.p99_ms.0,
            r.p99_ms.1,
            pct(r.p99_ms),
            word(r.p99)
        );
    }
    out
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]
    use super::*;

    fn summary(p50: f64, p99: f64) -> LatencySummary {
        LatencySummary {
            count: 100,
            mean_ms: p50,
            p50_ms: p50,
            p90_ms: p99,
            p99_ms: p99,
            p999_ms: p99,
            max_ms: p99,
        }
    }

    fn stage(name: &str, p50: f64, blocks: Vec<Block>) -> StageProfile {
        StageProfile {
            name: name.into(),
            kind: "filter".into(),
            input: None,
            budget_ms: Some(5.0),
            frames_in: 100,
            frames_out: 100,
            dropped: 0,
            errors: 0,
            restarts: 0,
            misses: 0,
            miss_fraction: 0.0,
            processing: summary(p50, p50 * 2.0),
            queueing: None,
            cpu_s: 0.0,
            cpu_ms_per_frame: 0.0,
            max_rss_mb: 0.0,
            blocks,
            diagnosis: vec![],
        }
    }

    fn report(stages: Vec<StageProfile>) -> ProfileReport {
        ProfileReport {
            run: RunInfo {
                version: "0".into(),
                graph: "g".into(),
                graph_file: "g.toml".into(),
                input: "sim://street".into(),
                speed: "1".into(),
                machine: Machine::default(),
                duration_s: 1.0,
                sensor_rate_hz: Some(10.0),
                stopped: "all sources finished".into(),
                failed_nodes: vec![],
            },
            source_frames: 100,
            frames_per_second: 100.0,
            real_time_multiple: Some(10.0),
            stages,
            paths: vec![],
            records_skipped: 0,
            verdict: Verdict {
                passed: true,
                allow_miss: 0.0,
                failures: vec![],
            },
        }
    }

    /// Blocks around `level` with a spread of +-`noise` (a fixed zig-zag, reproducible).
    fn noisy_blocks(level: f64, noise: f64) -> Vec<Block> {
        (0..BLOCKS)
            .map(|i| {
                let wiggle = if i % 2 == 0 { 1.0 } else { -1.0 } * noise * (i as f64 / 9.0);
                Block {
                    count: 60,
                    p50_ms: level + wiggle,
                    p99_ms: 2.0 * (level + wiggle),
                }
            })
            .collect()
    }

    #[test]
    fn a_consistent_slowdown_is_called_slower_and_noise_is_not() {
        let a = report(vec![stage("filter", 1.0, noisy_blocks(1.0, 0.05))]);
        let slower = report(vec![stage("filter", 1.3, noisy_blocks(1.3, 0.05))]);
        let rows = compare(&a, &slower);
        assert_eq!((rows[0].p50, rows[0].p99), (Change::Slower, Change::Slower));
        let rows = compare(&slower, &a);
        assert_eq!(rows[0].p50, Change::Faster);
        // The same level with a different wiggle: overlapping blocks, no verdict.
        let same = report(vec![stage("filter", 1.01, noisy_blocks(1.01, 0.2))]);
        assert_eq!(compare(&a, &same)[0].p50, Change::NoClearChange);
        // Separated but tiny (1 %): not worth a verdict.
        let tiny = report(vec![stage("filter", 1.01, noisy_blocks(1.01, 0.0))]);
        let flat = report(vec![stage("filter", 1.0, noisy_blocks(1.0, 0.0))]);
        assert_eq!(compare(&flat, &tiny)[0].p50, Change::NoClearChange);
        // Missing blocks: no verdict either way.
        let few = report(vec![stage("filter", 3.0, vec![])]);
        assert_eq!(compare(&a, &few)[0].p50, Change::TooFewFrames);
        let table = render_compare(&compare(&a, &slower));
        assert!(
            table.contains("SLOWER") && table.contains("+30.0%"),
            "{table}"
        );
    }

    #[test]
    fn rank_sum_is_symmetric_and_zero_for_identical_samples() {
        let a = [1.0, 2.0, 3.0, 4.0, 5.0];
        let b = [6.0, 7.0, 8.0, 9.0, 10.0];
        let z = rank_sum_z(&a, &b);
        assert!(z > 2.0, "{z}");
        assert!((rank_sum_z(&b, &a) + z).abs() < 1e-12);
        assert_eq!(rank_sum_z(&a, &a), 0.0);
        assert_eq!(rank_sum_z(&[], &a), 0.0);
    }

    #[test]
    fn blocks_split_by_time_and_need_enough_frames() {
        let samples: Vec<(u64, f64)> = (0..100u64).rev().map(|i| (i, i as f64)).collect();
        let b = blocks(samples);
        assert_eq!(b.len(), BLOCKS);
        assert_eq!(b[0].count, 10);
        assert_eq!(b[0].p50_ms, 4.0, "first block holds times 0..9");
        assert_eq!(b[9].p99_ms, 99.0);
        assert!(blocks(vec![(0, 1.0); 9]).is_empty());
    }

    #[test]
    fn diagnosis_tells_a_busy_machine_from_a_slow_stage() {
        let mut busy = stage("ground", 1.0, vec![]);
        busy.queueing = Some(summary(2.0, 12.0));
        let said = diagnose(&busy);
        assert!(
            said.iter().any(|l| l.contains("machine is busy")),
            "{said:?}"
        );
        assert!(!said.iter().any(|l| l.contains("too slow")));
        let mut slow = stage("ground", 6.0, vec![]);
        slow.misses = 40;
        slow.queueing = Some(summary(0.05, 0.1));
        let said = diagnose(&slow);
        assert!(said.iter().any(|l| l.contains("too slow")), "{said:?}");
        assert!(!said.iter().any(|l| l.contains("machine is busy")));
    }

    #[test]
    fn the_verdict_allows_the_given_miss_fraction_and_counts_drops() {
        let mut s = stage("cluster", 1.0, vec![]);
        s.misses = 1;
        s.dropped = 1;
        s.miss_fraction = 2.0 / 101.0;
        let v = verdict(std::slice::from_ref(&s), &[], &[], 0.0);
        assert!(!v.passed);
        assert!(
            v.failures[0].contains("1 misses and 1 dropped of 101"),
            "{:?}",
            v.failures
        );
        assert!(verdict(std::slice::from_ref(&s), &[], &[], 0.02).passed);
        assert!(!verdict(&[], &[], &["x".to_string()], 1.0).passed);
    }
}
