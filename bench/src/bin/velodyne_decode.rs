//! `velodyne_decode`: decode throughput of `lidarflow-velodyne` on the packets of a pcap held
//! in memory, with allocations per packet counted, and an optional per-point dump for the
//! agreement check against velodyne-decoder (`bench/velodyne/compare.py`).
//!
//! What a pass times: `Decoder::push_packet` for every data packet of the capture, in
//! capture order, into a sink that keeps the current frame's points in a preallocated
//! `Vec<Point>` (cleared, never freed, at each frame end), then `Decoder::flush`. Reading
//! the file, copying the payloads and cloning a fresh decoder are outside the clock.
#![allow(unsafe_code)]

use std::alloc::{GlobalAlloc, Layout, System};
use std::fs::File;
use std::io::{BufReader, BufWriter, Write};
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicU64, Ordering};
use std::time::Instant;

use anyhow::{bail, Context};
use clap::Parser;
use lidarflow_bench::RoomSink;
use lidarflow_pcap::{Filter, Reader};
use lidarflow_velodyne::{
    Counters, Decoder, DecoderConfig, FrameEnd, FrameInfo, FrameSink, Model, Point, PointSink,
    DATA_PACKET_LEN,
};
use serde_json::json;

/// Counts every allocation (and reallocation) the process makes. The binary has one
/// thread, so the count between two reads is what the code in between allocated.
struct CountingAllocator;

static ALLOCATIONS: AtomicU64 = AtomicU64::new(0);

// SAFETY: every method forwards to `System` with the caller's arguments unchanged, so
// `System`'s guarantees hold; the added counter neither allocates nor touches the memory
// handed out.
unsafe impl GlobalAlloc for CountingAllocator {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        ALLOCATIONS.fetch_add(1, Ordering::Relaxed);
        // SAFETY: same contract as our caller's (non-zero-size layout).
        unsafe { System.alloc(layout) }
    }

    unsafe fn alloc_zeroed(&self, layout: Layout) -> *mut u8 {
        ALLOCATIONS.fetch_add(1, Ordering::Relaxed);
        // SAFETY: as `alloc`.
        unsafe { System.alloc_zeroed(layout) }
    }

    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        ALLOCATIONS.fetch_add(1, Ordering::Relaxed);
        // SAFETY: `ptr` came from this allocator, i.e. from `System`, with `layout`.
        unsafe { System.realloc(ptr, layout, new_size) }
    }

    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        // SAFETY: `ptr` came from this allocator, i.e. from `System`, with `layout`.
        unsafe { System.dealloc(ptr, layout) }
    }
}

#[global_allocator]
static GLOBAL: CountingAllocator = CountingAllocator;

/// Points one frame can hold: a dual-return VLP-16 at 300 rpm (its slowest) fires
/// 0.2 s / 55.296 µs ≈ 3617 sequences × 16 lasers × 2 returns ≈ 115 740 points per
/// revolution; rounded up to a power of two. 3 MiB of `Point`s.
const FRAME_CAPACITY_POINTS: usize = 131_072;

/// Default measured passes: enough for a p99 over passes to mean something (it is the
/// second-slowest of 100) while a 20 s simulated capture stays under ~15 s in total.
const DEFAULT_PASSES: usize = 100;

/// Default warm-up passes, not counted: caches, branch predictors and page faults of the
/// first touch of the frame buffer settle in the first pass.
const DEFAULT_WARMUP: usize = 3;

/// Arguments.
#[derive(Parser)]
#[command(about = "Decode throughput of lidarflow-velodyne on a pcap held in memory")]
struct Args {
    /// Capture to decode (pcap or pcapng).
    pcap: PathBuf,
    /// Sensor model.
    #[arg(long, default_value = "VLP-16")]
    model: String,
    /// Measured passes over all packets.
    #[arg(long, default_value_t = DEFAULT_PASSES)]
    passes: usize,
    /// Warm-up passes before the measured ones.
    #[arg(long, default_value_t = DEFAULT_WARMUP)]
    warmup: usize,
    /// Write every point of one extra (untimed) pass here, little-endian records of 32
    /// bytes: frame u32, packet u32, x f32, y f32, z f32, time_offset_ns u32,
    /// intensity u16, ring u8, return_index u8, pad u32 (`numpy` dtype in compare.py).
    #[arg(long)]
    dump: Option<PathBuf>,
    /// Also write the results as JSON here.
    #[arg(long)]
    json: Option<PathBuf>,
}

/// The data packets of a capture, copied into one buffer.
struct Packets {
    bytes: Vec<u8>,
    stamps_ns: Vec<u64>,
    /// UDP datagrams of another length (position packets, foreign traffic), not kept.
    skipped: u64,
}

impl Packets {
    fn len(&self) -> usize {
        self.stamps_ns.len()
    }

    fn iter(&self) -> impl Iterator<Item = (&[u8], u64)> {
        self.bytes
            .chunks_exact(DATA_PACKET_LEN)
            .zip(self.stamps_ns.iter().copied())
    }
}

/// Every UDP payload of `DATA_PACKET_LEN` bytes, as velodyne-decoder's `read_pcap` keeps.
fn read_packets(path: &Path) -> anyhow::Result<Packets> {
    let file = File::open(path).with_context(|| format!("cannot open {}", path.display()))?;
    let mut reader = Reader::new(BufReader::new(file))
        .with_context(|| format!("{} is not a pcap capture", path.display()))?;
    let mut packets = Packets {
        bytes: Vec::new(),
        stamps_ns: Vec::new(),
        skipped: 0,
    };
    while let Some(packet) = reader.next_udp(&Filter::ANY) {
        let packet = packet.with_context(|| format!("reading {}", path.display()))?;
        if packet.payload.len() == DATA_PACKET_LEN {
            packets.bytes.extend_from_slice(packet.payload);
            packets.stamps_ns.push(packet.timestamp_ns);
        } else {
            packets.skipped += 1;
        }
    }
    if packets.len() == 0 {
        bail!("{}: no {DATA_PACKET_LEN}-byte UDP payloads", path.display());
    }
    Ok(packets)
}

/// The dump sink: every point with its frame and packet, and every frame's summary.
struct DumpSink<W: Write> {
    out: W,
    packet: u32,
    frame: u32,
    frames: Vec<FrameInfo>,
    error: Option<std::io::Error>,
}

impl<W: Write> PointSink for DumpSink<W> {
    fn push(&mut self, p: Point) -> bool {
        let mut record = [0u8; 32];
        record[0..4].copy_from_slice(&self.frame.to_le_bytes());
        record[4..8].copy_from_slice(&self.packet.to_le_bytes());
        record[8..12].copy_from_slice(&p.x.to_le_bytes());
        record[12..16].copy_from_slice(&p.y.to_le_bytes());
        record[16..20].copy_from_slice(&p.z.to_le_bytes());
        record[20..24].copy_from_slice(&p.time_offset_ns.to_le_bytes());
        record[24..26].copy_from_slice(&p.intensity.to_le_bytes());
        record[26] = p.ring;
        record[27] = p.return_index;
        if let Err(e) = self.out.write_all(&record) {
            self.error.get_or_insert(e);
        }
        true
    }
}

impl<W: Write> FrameSink for DumpSink<W> {
    fn finish(&mut self, frame: &FrameInfo) {
        self.frames.push(*frame);
        self.frame += 1;
    }
}

/// One measured pass.
struct Pass {
    seconds: f64,
    points: u64,
    frames: u64,
    allocations: u64,
}

fn run_pass(template: &Decoder, packets: &Packets, sink: &mut RoomSink) -> Pass {
    let mut decoder = template.clone();
    sink.reset();
    let allocations_before = ALLOCATIONS.load(Ordering::Relaxed);
    let started = Instant::now();
    for (payload, stamp_ns) in packets.iter() {
        decoder.push_packet(payload, stamp_ns, sink);
    }
    decoder.flush(sink);
    let seconds = started.elapsed().as_secs_f64();
    let allocations = ALLOCATIONS.load(Ordering::Relaxed) - allocations_before;
    Pass {
        seconds,
        points: sink.points_total,
        frames: sink.frames,
        allocations,
    }
}

/// Nearest-rank percentile of sorted values (`q` in 0..=1).
fn percentile(sorted: &[f64], q: f64) -> f64 {
    if sorted.is_empty() {
        return f64::NAN;
    }
    let rank = (q * sorted.len() as f64).ceil() as usize;
    sorted[rank.clamp(1, sorted.len()) - 1]
}

fn dump(
    template: &Decoder,
    packets: &Packets,
    path: &Path,
) -> anyhow::Result<(Vec<FrameInfo>, Counters)> {
    let file = File::create(path).with_context(|| format!("cannot create {}", path.display()))?;
    let mut decoder = template.clone();
    let mut sink = DumpSink {
        out: BufWriter::new(file),
        packet: 0,
        frame: 0,
        frames: Vec::new(),
        error: None,
    };
    for (index, (payload, stamp_ns)) in packets.iter().enumerate() {
        sink.packet = u32::try_from(index).unwrap_or(u32::MAX);
        decoder.push_packet(payload, stamp_ns, &mut sink);
    }
    decoder.flush(&mut sink);
    if let Some(e) = sink.error.take() {
        return Err(e).with_context(|| format!("writing {}", path.display()));
    }
    sink.out
        .flush()
        .with_context(|| format!("writing {}", path.display()))?;
    Ok((sink.frames, *decoder.counters()))
}

fn end_name(end: FrameEnd) -> &'static str {
    match end {
        FrameEnd::Cut => "cut",
        FrameEnd::EndOfInput => "end_of_input",
        FrameEnd::TimeGap => "time_gap",
    }
}

/// CPUs this process may run on (`taskset` shows here), from /proc.
fn cpus_allowed() -> String {
    std::fs::read_to_string("/proc/self/status")
        .ok()
        .and_then(|s| {
            s.lines().find_map(|l| {
                l.strip_prefix("Cpus_allowed_list:")
                    .map(|v| v.trim().to_owned())
            })
        })
        .unwrap_or_else(|| "unknown".to_owned())
}

fn main() -> anyhow::Result<()> {
    let args = Args::parse();
    if args.passes == 0 {
        bail!("--passes must be at least 1");
    }
    let model: Model = args
        .model
        .parse()
        .map_err(|e| anyhow::anyhow!("--model {}: {e}", args.model))?;
    let packets = read_packets(&args.pcap)?;
    let template = Decoder::new(DecoderConfig::new(model)).context("decoder configuration")?;

    let mut sink = RoomSink::new(FRAME_CAPACITY_POINTS);
    let mut passes = Vec::with_capacity(args.passes);
    let mut warmup_allocations = 0;
    for i in 0..args.warmup + args.passes {
        let pass = run_pass(&template, &packets, &mut sink);
        if i < args.warmup {
            warmup_allocations += pass.allocations;
        } else {
            passes.push(pass);
        }
    }
    let (points, frames) = (passes[0].points, passes[0].frames);
    if passes
        .iter()
        .any(|p| p.points != points || p.frames != frames)
    {
        bail!("passes decoded different point or frame counts: the decoder is not deterministic");
    }
    let mut seconds: Vec<f64> = passes.iter().map(|p| p.seconds).collect();
    seconds.sort_by(f64::total_cmp);
    let measured_allocations: u64 = passes.iter().map(|p| p.allocations).sum();
    let packet_count = packets.len() as u64;
    let allocations_per_packet =
        measured_allocations as f64 / (packet_count * args.passes as u64) as f64;

    let (p50_s, p99_s, max_s, min_s) = (
        percentile(&seconds, 0.50),
        percentile(&seconds, 0.99),
        percentile(&seconds, 1.0),
        percentile(&seconds, 0.0),
    );
    let rate = |s: f64| points as f64 / s;
    println!("lidarflow-velodyne decode, {}", args.pcap.display());
    println!(
        "  {} data packets in memory ({} other UDP datagrams skipped), {model}, cut 0 deg, no range limits",
        packet_count, packets.skipped
    );
    println!(
        "  {} passes (+{} warm-up) of {points} points, {frames} frames; cpus allowed: {}",
        args.passes,
        args.warmup,
        cpus_allowed()
    );
    println!(
        "  pass time ms: p50 {:.3}  p99 {:.3}  max {:.3}  (min {:.3})",
        p50_s * 1e3,
        p99_s * 1e3,
        max_s * 1e3,
        min_s * 1e3
    );
    println!(
        "  points/s at that pass time: p50 {:.1} M  p99 {:.1} M  max {:.1} M  (best {:.1} M)",
        rate(p50_s) / 1e6,
        rate(p99_s) / 1e6,
        rate(max_s) / 1e6,
        rate(min_s) / 1e6
    );
    println!(
        "  ns per packet at p50: {:.0}; allocations: {} in {} measured passes = {:.6} per packet ({} in warm-up)",
        p50_s * 1e9 / packet_count as f64,
        measured_allocations,
        args.passes,
        allocations_per_packet,
        warmup_allocations
    );

    let mut dumped = serde_json::Value::Null;
    if let Some(path) = &args.dump {
        let (frame_infos, counters) = dump(&template, &packets, path)?;
        let dumped_points: usize = frame_infos.iter().map(|f| f.points).sum();
        if dumped_points as u64 != points {
            bail!("dump pass decoded {dumped_points} points, timed passes {points}");
        }
        println!(
            "  dumped {dumped_points} points of {} frames to {}",
            frame_infos.len(),
            path.display()
        );
        dumped = json!({
            "file": path.display().to_string(),
            "record_bytes": 32,
            "frames": frame_infos.iter().map(|f| json!({
                "index": f.index,
                "points": f.points,
                "packets": f.packets,
                "partial": f.partial,
                "end": end_name(f.end),
            })).collect::<Vec<_>>(),
            "counters": {
                "data_packets": counters.data_packets,
                "points": counters.points,
                "zero_range_points": counters.zero_range_points,
                "out_of_range_points": counters.out_of_range_points,
                "rejected": counters.rejected.total(),
                "product_id_mismatches": counters.product_id_mismatches,
                "azimuth_jumps": counters.azimuth_jumps,
                "lost_packets": counters.lost_packets,
            },
        });
    }

    if let Some(path) = &args.json {
        let value = json!({
            "decoder": "lidarflow-velodyne",
            "capture": args.pcap.display().to_string(),
            "model": model.name(),
            "packets": packet_count,
            "skipped_datagrams": packets.skipped,
            "passes": args.passes,
            "warmup": args.warmup,
            "points_per_pass": points,
            "frames_per_pass": frames,
            "cpus_allowed": cpus_allowed(),
            "simd": lidarflow_cloud::simd::level(),
            "pass_seconds": seconds,
            "pass_s": {"p50": p50_s, "p99": p99_s, "max": max_s, "min": min_s},
            "points_per_s": {"p50": rate(p50_s), "p99": rate(p99_s), "max": rate(max_s), "best": rate(min_s)},
            "allocations_measured": measured_allocations,
            "allocations_warmup": warmup_allocations,
            "allocations_per_packet": allocations_per_packet,
            "dump": dumped,
        });
        let text = serde_json::to_string_pretty(&value)?;
        std::fs::write(path, text).with_context(|| format!("cannot write {}", path.display()))?;
    }
    Ok(())
}
