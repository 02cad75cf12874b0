//! `ouster_decode`: decode throughput of `lidarflow-ouster` on real Ouster packets held in
//! memory, and a per-point dump for the XYZ agreement check against ouster-sdk
//! (`bench/ouster/compare.py`, which runs ouster-sdk on the same packets in the same run).
//!
//! `bench`: each stream is one real frame of a 128-channel capture replayed with its frame
//! id advanced by one per repetition (patched outside the clock), so every repetition is a
//! new frame for the frame assembler. Timed: `Decoder::push_packet` for the frame's
//! packets into a sink that writes points into a preallocated `Vec<Point>` (what a node
//! writing into a loaned iceoryx2 sample does). The `2048x10` stream is synthetic: the
//! OS-2-128 frame's 64 packets plus a copy with measurement ids + 1024, with metadata
//! edited to lidar mode 2048x10, i.e. the packet rate and point rate of an OS-128
//! 2048x10 sensor (2.6 M points/s when every pixel returns).
//!
//! `dump`: every point of every frame of a capture, for `compare.py`.

use std::fs::File;
use std::io::{BufReader, BufWriter, Write};
use std::path::{Path, PathBuf};
use std::time::Instant;

use anyhow::{bail, Context};
use clap::{Parser, Subcommand};
use lidarflow_bench::RoomSink;
use lidarflow_ouster::{
    Decoder, DecoderConfig, FrameInfo, FrameSink, HeaderType, PacketFormat, Point, PointSink,
    Profile, SensorInfo,
};
use lidarflow_pcap::{Filter, Reader};
use serde_json::json;

#[derive(Parser)]
#[command(about = "lidarflow-ouster decode throughput and point dump")]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Time the decoder on the 128-channel streams; print one JSON line per stream.
    Bench {
        /// Folder with the Ouster captures (`../shared/data/ouster`).
        #[arg(long)]
        data: PathBuf,
        /// Seconds of decoding per stream (at least `--min-frames` frames).
        #[arg(long, default_value_t = 3.0)]
        seconds: f64,
        /// Fewest frames per stream.
        #[arg(long, default_value_t = 50)]
        min_frames: usize,
        /// Only streams whose name contains this.
        #[arg(long)]
        only: Option<String>,
    },
    /// Decode a capture and write every point (see `compare.py` for the format).
    Dump {
        /// Folder with the Ouster captures.
        #[arg(long)]
        data: PathBuf,
        /// Capture file stem, e.g. `os2-128_single_RNG19_fw2.3.0_1024x10`.
        #[arg(long)]
        capture: String,
        /// Output file.
        #[arg(long)]
        out: PathBuf,
    },
}

/// Every UDP datagram of a capture: destination port, capture time (ns), payload.
type Datagrams = Vec<(u16, u64, Vec<u8>)>;

/// A capture's metadata text and datagrams.
fn read_capture(data: &Path, stem: &str) -> anyhow::Result<(String, Datagrams)> {
    let meta_path = data.join(format!("{stem}.json"));
    let metadata =
        std::fs::read_to_string(&meta_path).with_context(|| meta_path.display().to_string())?;
    let pcap_path = data.join(format!("{stem}.pcap"));
    let file = File::open(&pcap_path).with_context(|| pcap_path.display().to_string())?;
    let mut reader = Reader::new(BufReader::new(file))?;
    let mut out = Vec::new();
    while let Some(packet) = reader.next_udp(&Filter::ANY) {
        let packet = packet?;
        out.push((
            packet.dst.port(),
            packet.timestamp_ns,
            packet.payload.to_vec(),
        ));
    }
    Ok((metadata, out))
}

fn format_of(info: &SensorInfo) -> PacketFormat {
    PacketFormat::new(
        info.profile,
        info.header_type,
        usize::from(info.pixels_per_column),
        usize::from(info.columns_per_packet),
    )
}

/// Write `frame_id` into a packet's header (or every column header, legacy).
fn set_frame_id(format: &PacketFormat, packet: &mut [u8], frame_id: u32) {
    if format.profile == Profile::Legacy {
        for c in 0..format.columns_per_packet {
            let at = c * format.column_bytes + 10;
            packet[at..at + 2].copy_from_slice(&(frame_id as u16).to_le_bytes());
        }
    } else if format.header_type == HeaderType::Fusa {
        packet[4..8].copy_from_slice(&frame_id.to_le_bytes());
    } else {
        packet[2..4].copy_from_slice(&(frame_id as u16).to_le_bytes());
    }
}

/// A benchmark stream: metadata and the packets of one frame.
struct Stream {
    name: String,
    metadata: String,
    packets: Vec<Vec<u8>>,
    /// Sensor packets per second this stream stands for.
    sensor_packets_per_s: f64,
}

fn streams(data: &Path) -> anyhow::Result<Vec<Stream>> {
    let mut out = Vec::new();
    for (name, stem) in [
        (
            "os2-128 RNG19 single 1024x10",
            "os2-128_single_RNG19_fw2.3.0_1024x10",
        ),
        (
            "os0-128 RNG15 low-data 1024x10",
            "os0-128_lowdata_RNG15_fw2.3.0_1024x10",
        ),
        (
            "os1-128 FUSA RNG15 dual 1024x10 (8-packet partial frames)",
            "os1-128_fusa_lowdata_dual_fw3.1_1024x10",
        ),
    ] {
        let (metadata, all) = read_capture(data, stem)?;
        let packets: Vec<Vec<u8>> = all
            .into_iter()
            .filter(|(port, _, _)| *port == 7502)
            .map(|(_, _, p)| p)
            .collect();
        out.push(Stream {
            name: name.into(),
            metadata,
            packets,
            sensor_packets_per_s: 640.0,
        });
    }
    // Synthetic OS-128 2048x10 from the OS-2-128 frame.
    let (metadata, all) = read_capture(data, "os2-128_single_RNG19_fw2.3.0_1024x10")?;
    let mut doc: serde_json::Value = serde_json::from_str(&metadata)?;
    doc["lidar_mode"] = json!("2048x10");
    doc["data_format"]["columns_per_frame"] = json!(2048);
    doc["data_format"]["column_window"] = json!([0, 2047]);
    let info = SensorInfo::from_json(&doc.to_string())?;
    let format = format_of(&info);
    let base: Vec<Vec<u8>> = all
        .into_iter()
        .filter(|(port, _, _)| *port == 7502)
        .map(|(_, _, p)| p)
        .collect();
    let mut packets = base.clone();
    for p in &base {
        let mut q = p.clone();
        for c in 0..format.columns_per_packet {
            let at = format.packet_header_bytes + c * format.column_bytes;
            let mid = u16::from_le_bytes([q[at + 8], q[at + 9]]) + 1024;
            q[at + 8..at + 10].copy_from_slice(&mid.to_le_bytes());
            let ts = u64::from_le_bytes(q[at..at + 8].try_into()?) + 50_000_000;
            q[at..at + 8].copy_from_slice(&ts.to_le_bytes());
        }
        packets.push(q);
    }
    out.push(Stream {
        name: "os2-128 RNG19 single 2048x10 (synthetic)".into(),
        metadata: doc.to_string(),
        packets,
        sensor_packets_per_s: 1280.0,
    });
    Ok(out)
}

fn percentile(sorted: &[f64], q: f64) -> f64 {
    if sorted.is_empty() {
        return 0.0;
    }
    let i = ((sorted.len() - 1) as f64 * q).round() as usize;
    sorted[i.min(sorted.len() - 1)]
}

fn bench(data: &Path, seconds: f64, min_frames: usize, only: Option<&str>) -> anyhow::Result<()> {
    for stream in streams(data)? {
        if only.is_some_and(|o| !stream.name.contains(o)) {
            continue;
        }
        let info = SensorInfo::from_json(&stream.metadata)?;
        let format = format_of(&info);
        let mut decoder = Decoder::new(&info, DecoderConfig::default())?;
        let capacity =
            usize::from(info.pixels_per_column) * usize::from(info.columns_per_frame) * 2;
        let mut sink = RoomSink::new(capacity);
        let mut packets = stream.packets.clone();
        let base_id = lidarflow_ouster::LidarPacket::parse(&format, &packets[0])?.frame_id();
        let mut per_frame_ms = Vec::new();
        let mut busy_s = 0.0;
        let warmup = 5;
        let mut points_measured = 0u64;
        let mut packets_measured = 0u64;
        let mut rep = 0u32;
        while rep < warmup || per_frame_ms.len() < min_frames || busy_s < seconds {
            let frame_id = base_id.wrapping_add(rep);
            for p in packets.iter_mut() {
                set_frame_id(&format, p, frame_id);
            }
            let points_before = sink.points_total;
            let t0 = Instant::now();
            for p in &packets {
                decoder.push_packet(p, 0, &mut sink);
            }
            let dt = t0.elapsed().as_secs_f64();
            if rep >= warmup {
                per_frame_ms.push(dt * 1e3);
                busy_s += dt;
                points_measured += sink.points_total - points_before;
                packets_measured += packets.len() as u64;
            }
            rep += 1;
        }
        decoder.flush(&mut sink);
        let c = decoder.counters();
        if c.rejected.total() + c.late_packets + c.duplicate_packets != 0 {
            bail!("{}: packets were not all accepted: {c:?}", stream.name);
        }
        let mut sorted = per_frame_ms.clone();
        sorted.sort_by(f64::total_cmp);
        let per_packet_s = busy_s / packets_measured as f64;
        let line = json!({
            "tool": "lidarflow-ouster",
            "stream": stream.name,
            "frames": per_frame_ms.len(),
            "packets": packets_measured,
            "points": points_measured,
            "points_per_frame": points_measured as f64 / per_frame_ms.len() as f64,
            "seconds": busy_s,
            "points_per_s": points_measured as f64 / busy_s,
            "packets_per_s": packets_measured as f64 / busy_s,
            "frame_ms_p50": percentile(&sorted, 0.5),
            "frame_ms_p99": percentile(&sorted, 0.99),
            "frame_ms_max": sorted.last().copied().unwrap_or(0.0),
            "sensor_packets_per_s": stream.sensor_packets_per_s,
            "core_fraction_at_sensor_rate": per_packet_s * stream.sensor_packets_per_s,
            "checksum": sink.checksum,
        });
        println!("{line}");
    }
    Ok(())
}

/// Every point, per frame: `u32 frame_id, u32 n`, then n × (`f32 x, y, z, u16
/// intensity, u8 ring, u8 return_index, u32 time_offset_ns`), little-endian.
struct DumpSink {
    out: BufWriter<File>,
    points: Vec<Point>,
    error: Option<std::io::Error>,
}

impl PointSink for DumpSink {
    fn push(&mut self, point: Point) -> bool {
        self.points.push(point);
        true
    }
}

impl FrameSink for DumpSink {
    fn finish(&mut self, frame: &FrameInfo) {
        let mut write = || -> std::io::Result<()> {
            self.out.write_all(&frame.frame_id.to_le_bytes())?;
            self.out
                .write_all(&(self.points.len() as u32).to_le_bytes())?;
            for p in &self.points {
                for v in [p.x, p.y, p.z] {
                    self.out.write_all(&v.to_le_bytes())?;
                }
                self.out.write_all(&p.intensity.to_le_bytes())?;
                self.out.write_all(&[p.ring, p.return_index])?;
                self.out.write_all(&p.time_offset_ns.to_le_bytes())?;
            }
            Ok(())
        };
        if let Err(e) = write() {
            self.error.get_or_insert(e);
        }
        self.points.clear();
    }
}

fn dump(data: &Path, stem: &str, out: &Path) -> anyhow::Result<()> {
    let (metadata, all) = read_capture(data, stem)?;
    let info = SensorInfo::from_json(&metadata)?;
    let mut decoder = Decoder::new(&info, DecoderConfig::default())?;
    let file = File::create(out).with_context(|| out.display().to_string())?;
    let mut sink = DumpSink {
        out: BufWriter::new(file),
        points: Vec::new(),
        error: None,
    };
    for (_, ts, payload) in &all {
        decoder.push_packet(payload, *ts, &mut sink);
    }
    decoder.flush(&mut sink);
    while let Some(w) = decoder.take_warning() {
        eprintln!("{stem}: warning: {w}");
    }
    if let Some(e) = sink.error {
        return Err(e.into());
    }
    sink.out.flush()?;
    let c = decoder.counters();
    eprintln!(
        "{stem}: {} frames, {} points, {} lidar + {} IMU packets",
        c.frames, c.points, c.lidar_packets, c.imu_packets
    );
    Ok(())
}

fn main() -> anyhow::Result<()> {
    match Cli::parse().command {
        Command::Bench {
            data,
            seconds,
            min_frames,
            only,
        } => bench(&data, seconds, min_frames, only.as_deref()),
        Command::Dump { data, capture, out } => dump(&data, &capture, &out),
    }
}
