//! Totals per stage across a run, the JSON report, and the text table.

use std::fmt::Write;

use hdrhistogram::Histogram;
use serde::{Deserialize, Serialize};

use crate::new_histogram;
use crate::recorder::{decode_payload, FrameRecord, StatsError, StatsHeader};
use crate::resources::ResourceReport;

/// Shortest stats interval a frame rate is computed over, seconds.
const MIN_RATE_INTERVAL_S: f64 = 0.5;

/// Everything the launcher knows about one node over a run, across its restarts.
pub struct StageTotals {
    /// Node name.
    pub name: String,
    /// Node kind.
    pub kind: String,
    /// The node's `budget_ms`, if set.
    pub budget_ms: Option<f64>,
    /// True when no node consumes this one's output: its end-to-end times count.
    pub is_leaf: bool,
    /// Leaves: the end-to-end budget checked here (the node's own or the graph's), ms.
    pub end_to_end_budget_ms: Option<f64>,
    /// Counters summed over every interval received.
    pub counters: StatsHeader,
    /// Times the launcher restarted the node.
    pub restarts: u64,
    /// Times the launcher found the node hung (no stats, or no frame finished while
    /// frames arrived) and killed it.
    pub hangs: u64,
    /// Frames per second over the last interval received.
    pub rate_hz: f64,
    processing: Histogram<u64>,
    end_to_end: Histogram<u64>,
    queue: Histogram<u64>,
    /// Per-frame records kept (when [`Self::keep_records`] asked for them).
    records: Vec<FrameRecord>,
    /// Most records kept; 0 keeps none (a long-running `run` must not grow).
    record_limit: usize,
    /// Records beyond the limit, not kept.
    records_skipped: u64,
    /// Latest (pid, CPU ns, peak RSS kB) of the current incarnation.
    usage: (u32, u64, u64),
    /// CPU ns of earlier incarnations (restarts), and their largest peak RSS.
    usage_before: (u64, u64),
}

impl StageTotals {
    /// Empty totals for a node.
    pub fn new(name: &str, kind: &str, budget_ms: Option<f64>, is_leaf: bool) -> Self {
        Self {
            name: name.to_string(),
            kind: kind.to_string(),
            budget_ms,
            is_leaf,
            end_to_end_budget_ms: None,
            counters: StatsHeader::default(),
            restarts: 0,
            hangs: 0,
            rate_hz: 0.0,
            processing: new_histogram(),
            end_to_end: new_histogram(),
            queue: new_histogram(),
            records: Vec::new(),
            record_limit: 0,
            records_skipped: 0,
            usage: (0, 0, 0),
            usage_before: (0, 0),
        }
    }

    /// Keeps up to `limit` per-frame records from now on (for `profile`'s timelines).
    pub fn keep_records(&mut self, limit: usize) {
        self.record_limit = limit;
    }

    /// The per-frame records kept, in arrival order.
    pub fn records(&self) -> &[FrameRecord] {
        &self.records
    }

    /// Records not kept because the limit was reached.
    pub fn records_skipped(&self) -> u64 {
        self.records_skipped
    }

    /// Processing time per frame, ns (received -> published).
    pub fn processing(&self) -> &Histogram<u64> {
        &self.processing
    }

    /// Queueing delay before the stage, ns (producer's publish -> this stage's receive).
    pub fn queue(&self) -> &Histogram<u64> {
        &self.queue
    }

    /// Age of frames when the stage finished them, ns.
    pub fn end_to_end(&self) -> &Histogram<u64> {
        &self.end_to_end
    }

    /// CPU seconds of all the node's incarnations, and its largest peak RSS in MB.
    pub fn usage(&self) -> (f64, f64) {
        let cpu_ns = self.usage_before.0 + self.usage.1;
        let rss_kb = self.usage_before.1.max(self.usage.2);
        (cpu_ns as f64 / 1e9, rss_kb as f64 / 1024.0)
    }

    /// Adds one interval a node sent.
    pub fn merge(&mut self, header: &StatsHeader, payload: &[u8]) -> Result<(), StatsError> {
        let (limit, records) = (self.record_limit, &mut self.records);
        let mut skipped = 0;
        let decoded = decode_payload(header, payload, |r| {
            if records.len() < limit {
                records.push(r);
            } else if limit > 0 {
                skipped += 1;
            }
        })?;
        self.records_skipped += skipped;
        // The histograms share lidarflow's bounds, so adding cannot fail; a foreign
        // sender with other bounds is reported as malformed.
        let bad = |e| StatsError::Decode {
            node_id: header.node_id,
            reason: format!("{e:?}"),
        };
        self.processing.add(&decoded.processing).map_err(bad)?;
        self.end_to_end.add(&decoded.end_to_end).map_err(bad)?;
        self.queue.add(&decoded.queue).map_err(bad)?;
        if header.pid != self.usage.0 {
            self.usage_before.0 += self.usage.1;
            self.usage_before.1 = self.usage_before.1.max(self.usage.2);
        }
        self.usage = (header.pid, header.cpu_ns, header.max_rss_kb);
        let c = &mut self.counters;
        c.frames_in += header.frames_in;
        c.frames_out += header.frames_out;
        c.dropped += header.dropped;
        c.misses += header.misses;
        c.end_to_end_misses += header.end_to_end_misses;
        c.errors += header.errors;
        c.lost_packets += header.lost_packets;
        c.bad_packets += header.bad_packets;
        c.kernel_drops += header.kernel_drops;
        c.flags |= header.flags;
        let seconds = header.until_ns.saturating_sub(header.since_ns) as f64 / 1e9;
        // A node's last interval ends when it stops and may be a few milliseconds
        // long; a rate over it would be noise, so keep the last full interval's.
        if seconds >= MIN_RATE_INTERVAL_S {
            self.rate_hz = header.frames_out as f64 / seconds;
        }
        Ok(())
    }

    /// The stage's report row.
    pub fn report(&self) -> StageReport {
        let (cpu_s, max_rss_mb) = self.usage();
        StageReport {
            name: self.name.clone(),
            kind: self.kind.clone(),
            frames_in: self.counters.frames_in,
            frames_out: self.counters.frames_out,
            rate_hz: self.rate_hz,
            dropped: self.counters.dropped,
            errors: self.counters.errors,
            lost_packets: self.counters.lost_packets,
            bad_packets: self.counters.bad_packets,
            kernel_drops: self.counters.kernel_drops,
            restarts: self.restarts,
            hangs: self.hangs,
            budget_ms: self.budget_ms,
            misses: self.counters.misses,
            processing: LatencySummary::of(&self.processing),
            queueing: (!self.queue.is_empty()).then(|| LatencySummary::of(&self.queue)),
            end_to_end: self.is_leaf.then(|| LatencySummary::of(&self.end_to_end)),
            end_to_end_misses: self.counters.end_to_end_misses,
            end_to_end_budget_ms: self.end_to_end_budget_ms,
            cpu_s,
            max_rss_mb,
        }
    }
}

/// Percentiles of a latency distribution, milliseconds.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
pub struct LatencySummary {
    /// Samples recorded.
    pub count: u64,
    /// Mean, ms.
    pub mean_ms: f64,
    /// Median, ms.
    pub p50_ms: f64,
    /// 90th percentile, ms.
    pub p90_ms: f64,
    /// 99th percentile, ms.
    pub p99_ms: f64,
    /// 99.9th percentile, ms.
    pub p999_ms: f64,
    /// Largest, ms.
    pub max_ms: f64,
}

impl LatencySummary {
    /// Summarises a nanosecond histogram.
    pub fn of(h: &Histogram<u64>) -> Self {
        let ms = |ns: u64| ns as f64 / 1e6;
        Self {
            count: h.len(),
            mean_ms: if h.is_empty() { 0.0 } else { h.mean() / 1e6 },
            p50_ms: ms(h.value_at_quantile(0.5)),
            p90_ms: ms(h.value_at_quantile(0.9)),
            p99_ms: ms(h.value_at_quantile(0.99)),
            p999_ms: ms(h.value_at_quantile(0.999)),
            max_ms: ms(h.max()),
        }
    }
}

/// One stage's row in the report.
#[derive(Debug, Clone, Serialize)]
pub struct StageReport {
    /// Node name.
    pub name: String,
    /// Node kind.
    pub kind: String,
    /// Frames received (sources: produced).
    pub frames_in: u64,
    /// Frames finished.
    pub frames_out: u64,
    /// Frames per second over the last second.
    pub rate_hz: f64,
    /// Frames lost before this node (sequence gaps).
    pub dropped: u64,
    /// Frames the node failed to handle.
    pub errors: u64,
    /// Sources: sensor packets that never arrived.
    pub lost_packets: u64,
    /// Sources: packets refused (not valid data, or from another sender).
    pub bad_packets: u64,
    /// Live UDP sources: datagrams the kernel dropped for a full receive buffer.
    pub kernel_drops: u64,
    /// Restarts by the launcher.
    pub restarts: u64,
    /// Times the launcher found the node hung and killed it.
    pub hangs: u64,
    /// The node's budget, ms.
    pub budget_ms: Option<f64>,
    /// Frames over budget.
    pub misses: u64,
    /// Processing time per frame (received -> published).
    pub processing: LatencySummary,
    /// Consumers: how long frames waited between the producer's publish and this
    /// stage's receive (scheduling, a busy machine, or the stage still on the last
    /// frame); `None` for sources.
    pub queueing: Option<LatencySummary>,
    /// Age of frames when this leaf finished them (source complete -> done).
    pub end_to_end: Option<LatencySummary>,
    /// Frames older than the end-to-end budget when this leaf finished them.
    pub end_to_end_misses: u64,
    /// Leaves: the end-to-end budget checked here, ms.
    pub end_to_end_budget_ms: Option<f64>,
    /// CPU time (user + system) of the node's process(es), seconds.
    pub cpu_s: f64,
    /// Peak resident memory of the node's process, MB.
    pub max_rss_mb: f64,
}

/// The whole run, as `--report FILE.json` writes it.
#[derive(Debug, Clone, Serialize)]
pub struct Report {
    /// Graph name.
    pub graph: String,
    /// lidarflow version that ran it.
    pub version: String,
    /// Seconds the run lasted.
    pub duration_s: f64,
    /// The graph's end-to-end budget, ms.
    pub end_to_end_budget_ms: Option<f64>,
    /// One row per node, in graph order.
    pub stages: Vec<StageReport>,
    /// Memory, file descriptors and shared memory sampled over the run, with the
    /// verdict on whether they stayed flat (`lidarflow run` fills it).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub resources: Option<ResourceReport>,
}

/// Formats an optional millisecond value for the table.
fn ms_cell(v: Option<f64>) -> String {
    v.map_or_else(|| "-".to_string(), |v| format!("{v:.2}"))
}

/// The table's last column: the counters that are usually zero, shown when they are not.
fn notes(s: &StageReport) -> String {
    let mut notes = Vec::new();
    if s.lost_packets > 0 {
        notes.push(format!("{} packets lost", s.lost_packets));
    }
    if s.bad_packets > 0 {
        notes.push(format!("{} bad packets", s.bad_packets));
    }
    if s.kernel_drops > 0 {
        notes.push(format!("{} dropped by the kernel", s.kernel_drops));
    }
    if s.errors > 0 {
        notes.push(format!("{} errors", s.errors));
    }
    if s.hangs > 0 {
        notes.push(format!("{} hangs", s.hangs));
    }
    notes.join(", ")
}

/// The live table `run` prints once a second, and the final summary.
pub fn render_table(report: &Report) -> String {
    let mut out = String::new();
    let _ = writeln!(
        out,
        "{:<14} {:<11} {:>8} {:>8} {:>6} {:>8} {:>8} {:>8} {:>8} {:>7} {:>6} {:>5} {:>4}",
        "stage",
        "kind",
        "in",
        "out",
        "hz",
        "p50 ms",
        "p99 ms",
        "max ms",
        "queue99",
        "budget",
        "miss",
        "drop",
        "rst"
    );
    for s in &report.stages {
        let p = &s.processing;
        let have = p.count > 0;
        let line = format!(
            "{:<14} {:<11} {:>8} {:>8} {:>6.1} {:>8} {:>8} {:>8} {:>8} {:>7} {:>6} {:>5} {:>4}  {}",
            s.name,
            s.kind,
            s.frames_in,
            s.frames_out,
            s.rate_hz,
            ms_cell(have.then_some(p.p50_ms)),
            ms_cell(have.then_some(p.p99_ms)),
            ms_cell(have.then_some(p.max_ms)),
            ms_cell(s.queueing.as_ref().map(|q| q.p99_ms)),
            ms_cell(s.budget_ms),
            s.misses,
            s.dropped,
            s.restarts,
            notes(s),
        );
        let _ = writeln!(out, "{}", line.trim_end());
    }
    for s in &report.stages {
        let Some(e) = &s.end_to_end else { continue };
        let have = e.count > 0;
        let _ = writeln!(
            out,
            "end-to-end -> {:<12} p50 {:>8} p99 {:>8} max {:>8} ms  budget {:>7}  misses {}",
            s.name,
            ms_cell(have.then_some(e.p50_ms)),
            ms_cell(have.then_some(e.p99_ms)),
            ms_cell(have.then_some(e.max_ms)),
            ms_cell(s.end_to_end_budget_ms.or(report.end_to_end_budget_ms)),
            s.end_to_end_misses,
        );
    }
    out
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]
    use super::*;
    use crate::StageRecorder;

    const MS: u64 = 1_000_000;

    fn interval(rec: &mut StageRecorder, now: u64) -> (StatsHeader, Vec<u8>) {
        let (h, b) = rec.take_interval(now).unwrap();
        (h, b.to_vec())
    }

    #[test]
    fn totals_survive_a_restart_by_summing_intervals() {
        let mut totals = StageTotals::new("relay", "passthrough", Some(1.0), true);
        // First incarnation: 10 frames of 0.5 ms.
        let mut first = StageRecorder::new(1, 100, Some(MS), Some(100 * MS), 0);
        for i in 0..10 {
            first.frame_received(i, MS / 4);
            first.frame_done(i * 100 * MS, i * 100 * MS + MS / 2, 5 * MS);
        }
        let (h, b) = interval(&mut first, 1_000 * MS);
        totals.merge(&h, &b).unwrap();
        // Second incarnation: 10 frames of 2 ms, all misses.
        let mut second = StageRecorder::new(1, 101, Some(MS), Some(100 * MS), 0);
        for i in 0..10 {
            second.frame_received(i, MS / 4);
            second.frame_done(i * 100 * MS, i * 100 * MS + 2 * MS, 5 * MS);
        }
        let (h, b) = interval(&mut second, 1_000 * MS);
        totals.merge(&h, &b).unwrap();

        let r = totals.report();
        assert_eq!((r.frames_in, r.frames_out, r.misses), (20, 20, 10));
        assert!((r.processing.max_ms - 2.0).abs() < 0.01);
        assert!((r.processing.p50_ms - 0.5).abs() < 0.01);
        assert!((r.rate_hz - 10.0).abs() < 1e-9);
        assert_eq!(r.end_to_end.unwrap().count, 20);
    }

    #[test]
    fn table_shows_every_stage_and_the_leaf_end_to_end_row() {
        let mut src = StageTotals::new("lidar", "synthetic", None, false);
        let leaf = StageTotals::new("rec", "record", Some(5.0), true);
        src.counters.frames_out = 7;
        let report = Report {
            graph: "g".into(),
            version: "0".into(),
            duration_s: 1.0,
            end_to_end_budget_ms: Some(40.0),
            stages: vec![src.report(), leaf.report()],
            resources: None,
        };
        let table = render_table(&report);
        assert!(
            table.lines().all(|l| l == l.trim_end()),
            "no trailing blanks"
        );
        assert!(table
            .lines()
            .any(|l| l.starts_with("lidar") && l.contains(" 7 ")));
        assert!(table
            .lines()
            .any(|l| l.starts_with("rec ") && l.contains("5.00")));
        assert!(table.contains("end-to-end -> rec"));
        assert!(table.contains("40.00"));
        assert!(!table.contains("end-to-end -> lidar"));
        let json = serde_json::to_string(&report).unwrap();
        assert!(json.contains("\"p99_ms\""));
    }
}

#[cfg(test)]
mod notes_tests {
    use super::*;

    #[test]
    fn unusual_counters_show_as_notes() {
        let mut src = StageTotals::new("lidar", "velodyne", None, false);
        src.counters.lost_packets = 3;
        src.counters.bad_packets = 2;
        src.counters.kernel_drops = 4;
        let report = Report {
            graph: "g".into(),
            version: "0".into(),
            duration_s: 1.0,
            end_to_end_budget_ms: None,
            stages: vec![src.report()],
            resources: None,
        };
        let table = render_table(&report);
        assert!(
            table.contains("3 packets lost, 2 bad packets, 4 dropped by the kernel"),
            "{table}"
        );
    }
}
