//! The results: a markdown table, socket/iceoryx2 ratios, and the same as JSON.

use std::fmt::Write;

use serde::Serialize;
use serde_json::{json, Value};

use crate::record::{ChildReport, Summary};
use crate::{BenchArgs, Mode, Transport, POINT_BYTES};

/// What every latency includes, printed with the results.
pub const INCLUDED: &str = "\
Latency = subscriber's CLOCK_MONOTONIC when it has the frame in hand - publisher's \
CLOCK_MONOTONIC stamp taken right before it writes the frame's payload. Publisher and \
subscriber are separate processes; the publisher sends one frame per period and writes \
each frame's payload once, a memcpy from a prepared buffer, in both transports.
- iceoryx2 (lidarflow-bus FramePublisher::publish_slice): loan a shared-memory sample, \
copy the points into it, stamp the header (published_ns), send, notify the event; the \
subscriber wakes (or polls) and receive() hands it the sample, read in place (no copy).
- socket (Unix stream): copy the points into the send buffer, stamp, one write_all of \
a 32-byte header + the payload (the kernel copies it in); the subscriber read()s all of \
it into a preallocated buffer (the kernel copies it out); the clock stops after the \
last byte is in that buffer.
'total' includes the payload write; 'hop' starts at the stamp after it.";

/// The machine the numbers were taken on.
#[derive(Debug, Clone, Serialize)]
pub struct Machine {
    pub nproc: usize,
    pub cpu_model: String,
    pub kernel: String,
    pub load_average: String,
}

impl Machine {
    pub fn probe() -> Self {
        let nproc = std::thread::available_parallelism().map_or(1, |n| n.get());
        let cpu_model = std::fs::read_to_string("/proc/cpuinfo")
            .ok()
            .and_then(|info| {
                info.lines()
                    .find(|l| l.starts_with("model name"))
                    .and_then(|l| l.split_once(':'))
                    .map(|(_, v)| v.trim().to_string())
            })
            .unwrap_or_else(|| "unknown".to_string());
        let read = |path: &str| {
            std::fs::read_to_string(path)
                .map(|s| s.trim().to_string())
                .unwrap_or_else(|_| "unknown".to_string())
        };
        Self {
            nproc,
            cpu_model,
            kernel: read("/proc/sys/kernel/osrelease"),
            load_average: read("/proc/loadavg"),
        }
    }

    pub fn describe(&self) -> String {
        format!(
            "machine: {} CPUs (nproc), {}, Linux {}, load average at start: {}",
            self.nproc, self.cpu_model, self.kernel, self.load_average
        )
    }
}

/// Microseconds, from a histogram's nanoseconds.
fn us(ns: u64) -> f64 {
    ns as f64 / 1000.0
}

/// p50 / p99 / max, microseconds.
#[derive(Debug, Clone, Copy, Serialize)]
pub struct Micros {
    pub p50_us: f64,
    pub p99_us: f64,
    pub max_us: f64,
    pub mean_us: f64,
}

impl From<&Summary> for Micros {
    fn from(s: &Summary) -> Self {
        Self {
            p50_us: us(s.p50_ns),
            p99_us: us(s.p99_ns),
            max_us: us(s.max_ns),
            mean_us: s.mean_ns / 1000.0,
        }
    }
}

/// One measured (transport, mode, size).
#[derive(Debug, Clone, Serialize)]
pub struct Row {
    pub transport: Transport,
    pub mode: Mode,
    pub points: usize,
    pub bytes: usize,
    pub frames: u64,
    pub lost: u64,
    pub corrupt: u64,
    /// Before the payload write -> in hand.
    pub total: Micros,
    /// After the payload write -> in hand.
    pub hop: Micros,
    pub wait: String,
}

impl Row {
    pub fn new(transport: Transport, mode: Mode, points: usize, report: &ChildReport) -> Self {
        Self {
            transport,
            mode,
            points,
            bytes: points * POINT_BYTES,
            frames: report.total.count,
            lost: report.lost,
            corrupt: report.corrupt,
            total: Micros::from(&report.total),
            hop: Micros::from(&report.hop),
            wait: report.wait.clone(),
        }
    }
}

/// socket / iceoryx2 at one size and mode.
#[derive(Debug, Clone, Serialize)]
pub struct Ratio {
    pub points: usize,
    /// The iceoryx2 mode; the socket row compared is the same mode (`sleep` for
    /// `waitset`).
    pub mode: Mode,
    pub total_p50: f64,
    pub total_p99: f64,
    pub hop_p50: f64,
    pub hop_p99: f64,
}

fn find(rows: &[Row], transport: Transport, mode: Mode, points: usize) -> Option<&Row> {
    rows.iter()
        .find(|r| r.transport == transport && r.mode == mode && r.points == points)
}

pub fn ratios(rows: &[Row]) -> Vec<Ratio> {
    let mut out = Vec::new();
    for ice in rows.iter().filter(|r| r.transport == Transport::Iceoryx2) {
        let socket_mode = match ice.mode {
            Mode::Waitset | Mode::Fanin | Mode::Listener => Mode::Sleep,
            other => other,
        };
        if let Some(socket) = find(rows, Transport::Socket, socket_mode, ice.points) {
            out.push(Ratio {
                points: ice.points,
                mode: ice.mode,
                total_p50: socket.total.p50_us / ice.total.p50_us,
                total_p99: socket.total.p99_us / ice.total.p99_us,
                hop_p50: socket.hop.p50_us / ice.hop.p50_us,
                hop_p99: socket.hop.p99_us / ice.hop.p99_us,
            });
        }
    }
    out.sort_by_key(|r| (r.points, r.mode as u8));
    out
}

fn table(out: &mut String, rows: &[Row], pick: impl Fn(&Row) -> Micros) {
    let _ = writeln!(
        out,
        "| transport | mode | points | bytes | frames | p50 us | p99 us | max us |"
    );
    let _ = writeln!(out, "|---|---|---:|---:|---:|---:|---:|---:|");
    for r in rows {
        let m = pick(r);
        let _ = writeln!(
            out,
            "| {} | {} | {} | {} | {} | {:.1} | {:.1} | {:.1} |",
            r.transport.name(),
            r.mode.name(),
            r.points,
            r.bytes,
            r.frames,
            m.p50_us,
            m.p99_us,
            m.max_us
        );
    }
}

pub fn markdown(rows: &[Row]) -> String {
    let mut out = String::new();
    let _ = writeln!(
        out,
        "Total: publisher's stamp before it writes the payload -> subscriber has the frame"
    );
    let _ = writeln!(out);
    table(&mut out, rows, |r| r.total);
    let _ = writeln!(out);
    let _ = writeln!(
        out,
        "Hop only: publisher's stamp after it wrote the payload -> subscriber has the frame \
         (iceoryx2: send + notify + wake-up + receive; socket: write + wake-ups + read)"
    );
    let _ = writeln!(out);
    table(&mut out, rows, |r| r.hop);

    let ratios = ratios(rows);
    if !ratios.is_empty() {
        let _ = writeln!(out);
        let _ = writeln!(out, "socket / iceoryx2 (higher = iceoryx2 faster):");
        let _ = writeln!(out);
        let _ = writeln!(
            out,
            "| points | mode | total p50 | total p99 | hop p50 | hop p99 |"
        );
        let _ = writeln!(out, "|---:|---|---:|---:|---:|---:|");
        for r in &ratios {
            let mode = match r.mode {
                Mode::Waitset => "waitset (socket: sleep)",
                Mode::Fanin => "fanin (socket: sleep)",
                Mode::Listener => "listener (socket: sleep)",
                other => other.name(),
            };
            let _ = writeln!(
                out,
                "| {} | {} | {:.1}x | {:.1}x | {:.1}x | {:.1}x |",
                r.points, mode, r.total_p50, r.total_p99, r.hop_p50, r.hop_p99
            );
        }
    }
    versus(
        &mut out,
        rows,
        (Mode::Sleep, Mode::Listener),
        "lidarflow's wait (sleep) / iceoryx2's listener wait (listener), iceoryx2 \
         (below 1.0x = lidarflow's faster):",
    );
    versus(
        &mut out,
        rows,
        (Mode::Fanin, Mode::Sleep),
        "two-input node (fanin) / one-input node (sleep), iceoryx2 (1.0x = the same):",
    );
    for r in rows.iter().filter(|r| r.lost > 0 || r.corrupt > 0) {
        let _ = writeln!(
            out,
            "\nwarning: {} {} {} points: {} frames lost, {} with a wrong payload stamp",
            r.transport.name(),
            r.mode.name(),
            r.points,
            r.lost,
            r.corrupt
        );
    }
    let _ = writeln!(out);
    for (transport, mode, wait) in waits(rows) {
        let _ = writeln!(out, "- {transport} {mode}: {wait}");
    }
    out
}

/// The hop of iceoryx2 mode `a` over mode `b` at each frame size both ran.
fn versus(out: &mut String, rows: &[Row], (a, b): (Mode, Mode), title: &str) {
    let pairs: Vec<(&Row, &Row)> = rows
        .iter()
        .filter(|r| r.transport == Transport::Iceoryx2 && r.mode == a)
        .filter_map(|ra| find(rows, Transport::Iceoryx2, b, ra.points).map(|rb| (ra, rb)))
        .collect();
    if pairs.is_empty() {
        return;
    }
    let _ = writeln!(out);
    let _ = writeln!(out, "{title}");
    let _ = writeln!(out);
    let _ = writeln!(out, "| points | hop p50 | hop p99 | hop max |");
    let _ = writeln!(out, "|---:|---:|---:|---:|");
    for (ra, rb) in pairs {
        let _ = writeln!(
            out,
            "| {} | {:.2}x | {:.2}x | {:.2}x |",
            ra.points,
            ra.hop.p50_us / rb.hop.p50_us,
            ra.hop.p99_us / rb.hop.p99_us,
            ra.hop.max_us / rb.hop.max_us
        );
    }
}

/// How each (transport, mode) subscriber waited, once each.
fn waits(rows: &[Row]) -> Vec<(&'static str, &'static str, &str)> {
    let mut out: Vec<(&'static str, &'static str, &str)> = Vec::new();
    for r in rows {
        let key = (r.transport.name(), r.mode.name());
        if !out.iter().any(|(t, m, _)| (*t, *m) == key) {
            out.push((key.0, key.1, &r.wait));
        }
    }
    out
}

pub fn json(machine: &Machine, args: &BenchArgs, rows: &[Row], leftover_shm: &[String]) -> Value {
    json!({
        "benchmark": "hop-latency",
        "machine": machine,
        "config": {
            "frames": args.frames,
            "warmup": args.warmup,
            "period_us": args.period_us,
            "sizes": args.sizes,
            "point_bytes": POINT_BYTES,
        },
        "included": INCLUDED,
        "results": rows,
        "ratios_socket_over_iceoryx2": ratios(rows),
        "leftover_shm_files": leftover_shm,
    })
}
