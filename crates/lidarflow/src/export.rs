//! `lidarflow export`: decode a capture into one point cloud file per frame (binary PCD
//! unless `--format` names another format).

use std::path::PathBuf;
use std::process::ExitCode;
use std::time::Instant;

use anyhow::Context;
use lidarflow_cloud::{FrameHeader, Point, PointSink};
use lidarflow_files::{Encoder, Format};
use lidarflow_kinds::ouster::{OUSTER_IMU_PORT, OUSTER_LIDAR_PORT};
use lidarflow_pcap::Filter;
use lidarflow_velodyne::{
    Decoder, DecoderConfig, FrameInfo, FrameSink, Model, PacketOutcome, ReturnMode, DATA_PACKET_LEN,
};

use crate::ConfigError;
use lidarflow_kinds::sources::{BagPacketReader, BagPackets};
use lidarflow_kinds::velodyne::{open_capture, read_calibration};

/// What `export` writes per frame: a point cloud format, or nothing (`none`: decode
/// and count only, for timing the decoder).
#[derive(Clone, Copy, PartialEq, Eq, Debug)]
pub struct OutputFormat(pub Option<Format>);

/// Parses `--format`: a point cloud format name or `none`.
fn parse_output_format(s: &str) -> Result<OutputFormat, String> {
    if s == "none" {
        return Ok(OutputFormat(None));
    }
    s.parse::<Format>()
        .map(|f| OutputFormat(Some(f)))
        .map_err(|_| format!("expected one of {} or none", Format::names().join(", ")))
}

/// Arguments of `lidarflow export`.
#[derive(clap::Args)]
pub struct ExportArgs {
    /// The capture to decode.
    pub capture: PathBuf,
    /// Sensor model: VLP-16, Puck Hi-Res, VLP-32C, HDL-32E, or an Ouster (OS0-*, OS1-*,
    /// OS2-*: then --metadata is needed; --metadata alone also means Ouster).
    #[arg(long, required_unless_present = "metadata")]
    pub model: Option<String>,
    /// Ouster sensor metadata JSON (`curl http://<sensor>/api/v1/sensor/metadata`).
    #[arg(long)]
    pub metadata: Option<PathBuf>,
    /// Folder for the frames (created if missing); needed unless `--format none`.
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// What to write per frame: pcd (binary), pcd-ascii, pcd-compressed, ply, ply-ascii,
    /// xyz, csv, las, laz, kitti, or none (decode and count only).
    #[arg(long, default_value = "pcd", value_parser = parse_output_format)]
    pub format: OutputFormat,
    /// VeloView XML or ROS YAML calibration file.
    #[arg(long)]
    pub calibration: Option<PathBuf>,
    /// Return mode, if the packets' own byte is not to be trusted: strongest, last, dual.
    #[arg(long)]
    pub return_mode: Option<String>,
    /// Azimuth at which frames are cut, degrees.
    #[arg(long, default_value_t = 0.0)]
    pub cut_angle_deg: f32,
    /// Drop points nearer than this, metres.
    #[arg(long, default_value_t = lidarflow_kinds::velodyne::DEFAULT_MIN_RANGE_M)]
    pub min_range_m: f32,
    /// Decode only packets sent to this UDP port (default: 2368 data and 8308 position;
    /// Ouster: the metadata's lidar port, 7502).
    #[arg(long)]
    pub port: Option<u16>,
    /// A ROS 2 bag's topic of packet messages (the capture is a bag: its folder, or a
    /// .db3 or .mcap file; default /velodyne_packets, Ouster /ouster/lidar_packets).
    #[arg(long)]
    pub topic: Option<String>,
}

/// Where export reads packets: a pcap, or a ROS 2 bag's packet messages.
enum Capture {
    Pcap(Box<lidarflow_pcap::Reader<std::io::BufReader<std::fs::File>>>),
    /// The bag, and the port its packets count as sent to.
    Bag(Box<BagPacketReader>, u16),
}

impl Capture {
    /// Opens `args.capture`: a bag (a folder, `.db3` or `.mcap`) of `kind` messages on
    /// `--topic` (else `default_topic`), their packets as sent to `port`; else a pcap.
    fn open(
        args: &ExportArgs,
        kind: BagPackets,
        default_topic: &str,
        port: u16,
    ) -> anyhow::Result<Self> {
        let path = &args.capture;
        let bag = path.is_dir()
            || matches!(
                path.extension().and_then(|e| e.to_str()),
                Some("db3" | "mcap")
            );
        if !bag {
            if args.topic.is_some() {
                return Err(ConfigError(format!(
                    "--topic: {} is a pcap capture, not a ROS 2 bag (a folder, .db3 or .mcap)",
                    path.display()
                ))
                .into());
            }
            return Ok(Capture::Pcap(Box::new(open_capture(path)?)));
        }
        let topic = args.topic.as_deref().unwrap_or(default_topic);
        Ok(Capture::Bag(
            Box::new(BagPacketReader::open(path, topic, kind)?),
            port,
        ))
    }

    /// Says how many bag messages were skipped as unreadable, if any.
    fn report_unreadable(&self) {
        if let Capture::Bag(reader, _) = self {
            let (n, why) = reader.unreadable();
            if n > 0 {
                println!("skipped {n} unreadable bag messages (the last: {why})");
            }
        }
    }

    /// The next packet (payload, capture time, destination port) passing `filter`.
    fn next(&mut self, filter: &Filter) -> Option<anyhow::Result<(&[u8], u64, u16)>> {
        match self {
            Capture::Pcap(reader) => reader.next_udp(filter).map(|packet| {
                packet
                    .map(|p| (p.payload, p.timestamp_ns, p.dst.port()))
                    .map_err(anyhow::Error::from)
            }),
            Capture::Bag(reader, port) => {
                let port = *port;
                reader
                    .next_packet()
                    .transpose()
                    .map(|packet| packet.map(|(t, p)| (p, t, port)))
            }
        }
    }
}

/// Collects one frame's points, then writes them when the decoder closes the frame.
struct FileSink {
    /// The frame's points are `points[..len]`; the rest is room offered to the decoder
    /// (`spare`), grown when it runs short, so a decoder writes points in place.
    points: Vec<Point>,
    len: usize,
    encoded: Vec<u8>,
    encoder: Encoder,
    /// Where and how frames are written; `None` counts only.
    out: Option<(PathBuf, Format)>,
    frames: u64,
    partial: u64,
    written_points: u64,
    error: Option<anyhow::Error>,
}

/// One point path for both drivers: points are collected until the frame ends.
impl PointSink for FileSink {
    fn push(&mut self, point: Point) -> bool {
        self.room(1)[0] = point;
        self.len += 1;
        true
    }

    fn push_slice(&mut self, points: &[Point]) -> usize {
        self.room(points.len())[..points.len()].copy_from_slice(points);
        self.len += points.len();
        points.len()
    }

    fn spare(&mut self) -> &mut [Point] {
        self.room(EXPORT_ROOM_POINTS)
    }

    fn commit(&mut self, n: usize) {
        self.len = (self.len + n).min(self.points.len());
    }
}

/// Room a file sink offers at least: more than a packet's points of any sensor.
const EXPORT_ROOM_POINTS: usize = 4_096;

impl FrameSink for FileSink {
    fn finish(&mut self, frame: &FrameInfo) {
        self.write_frame(
            frame.index,
            frame.first_point_ns,
            frame.last_point_ns,
            frame.partial,
        );
    }
}

impl lidarflow_ouster::FrameSink for FileSink {
    fn finish(&mut self, frame: &lidarflow_ouster::FrameInfo) {
        self.write_frame(
            frame.index,
            frame.first_column_ns,
            frame.last_column_ns,
            frame.partial,
        );
    }
}

impl FileSink {
    /// The room after the frame's points, at least `n` (grown by doubling).
    fn room(&mut self, n: usize) -> &mut [Point] {
        let needed = self.len + n;
        if self.points.len() < needed {
            let grown = needed.max(2 * self.points.len());
            self.points.resize(grown, Point::default());
        }
        &mut self.points[self.len..]
    }

    /// Writes the collected points as frame `index` and starts the next frame.
    fn write_frame(&mut self, index: u64, first_point_ns: u64, last_point_ns: u64, partial: bool) {
        self.frames += 1;
        self.partial += u64::from(partial);
        let points = &self.points[..self.len];
        self.written_points += points.len() as u64;
        if let (Some((dir, format)), None) = (&self.out, &self.error) {
            let header = FrameHeader {
                sequence: index,
                first_point_ns,
                last_point_ns,
                point_count: points.len() as u32,
                ..FrameHeader::default()
            };
            let path = dir.join(format!(
                "frame_{index:06}_{first_point_ns}.{}",
                format.extension()
            ));
            let written = self
                .encoder
                .encode(*format, &header, points, &mut self.encoded)
                .map_err(anyhow::Error::new)
                .and_then(|()| std::fs::write(&path, &self.encoded).map_err(anyhow::Error::new));
            if let Err(e) = written {
                self.error = Some(e.context(format!("cannot write {}", path.display())));
            }
        }
        self.len = 0;
    }
}

/// Velodyne's data and position ports (the sensors' defaults).
const VELODYNE_DATA_PORT: u16 = 2368;
const VELODYNE_POSITION_PORT: u16 = 8308;

/// Distinct (payload bytes, port) pairs a [`Census`] keeps apart; more are lumped.
const CENSUS_KINDS: usize = 64;

/// A capture's UDP packets by payload length and destination port: what `export` says
/// the capture holds when the decoder accepted none of its packets (a Velodyne capture
/// exported with Ouster metadata once exited 0 with 0 frames).
#[derive(Debug, Default)]
struct Census {
    total: u64,
    kinds: std::collections::BTreeMap<(usize, u16), u64>,
    other: u64,
}

impl Census {
    /// Counts one packet.
    fn add(&mut self, bytes: usize, port: u16) {
        self.total += 1;
        let full = self.kinds.len() >= CENSUS_KINDS;
        match self.kinds.get_mut(&(bytes, port)) {
            Some(n) => *n += 1,
            None if full => self.other += 1,
            None => {
                self.kinds.insert((bytes, port), 1);
            }
        }
    }

    /// The most common kinds, most common first: "1206-byte packets on port 2368 (3846)".
    fn describe(&self) -> String {
        let mut kinds: Vec<(&(usize, u16), &u64)> = self.kinds.iter().collect();
        kinds.sort_by(|a, b| b.1.cmp(a.1));
        let mut parts: Vec<String> = kinds
            .iter()
            .take(3)
            .map(|((bytes, port), n)| format!("{bytes}-byte packets on port {port} ({n})"))
            .collect();
        let rest = self.total - kinds.iter().take(3).map(|(_, n)| **n).sum::<u64>();
        if rest > 0 {
            parts.push(format!("{rest} others"));
        }
        parts.join(", ")
    }

    /// The most common (bytes, port), if any.
    fn commonest(&self) -> Option<(usize, u16)> {
        self.kinds.iter().max_by_key(|(_, n)| **n).map(|(k, _)| *k)
    }
}

/// True when `--model` names an Ouster sensor (OS0/OS1/OS2, OS-1-64, ...).
fn is_ouster_model(model: &str) -> bool {
    model
        .to_ascii_uppercase()
        .replace(['-', ' ', '_'], "")
        .starts_with("OS")
}

/// Decodes the capture, writes the frames, prints a summary.
pub fn export(args: &ExportArgs) -> anyhow::Result<ExitCode> {
    let model_name = args.model.as_deref().unwrap_or("");
    if args.metadata.is_some() || is_ouster_model(model_name) {
        return export_ouster(args);
    }
    let model: Model = model_name
        .parse()
        .map_err(|e: lidarflow_velodyne::UnknownModel| ConfigError(e.to_string()))?;
    let mut config = DecoderConfig::new(model);
    config.cut_azimuth_deg = args.cut_angle_deg;
    config.min_range_m = args.min_range_m;
    config.return_mode = match args.return_mode.as_deref() {
        None => None,
        Some("strongest") => Some(ReturnMode::Strongest),
        Some("last") => Some(ReturnMode::Last),
        Some("dual") => Some(ReturnMode::Dual),
        Some(other) => {
            return Err(ConfigError(format!(
                "--return-mode `{other}`: expected strongest, last or dual"
            ))
            .into())
        }
    };
    if let Some(path) = &args.calibration {
        config.calibration = Some(read_calibration(path)?);
    }
    let mut decoder = Decoder::new(config).map_err(|e| ConfigError(e.to_string()))?;
    let mut sink = FileSink::new(out_dir(args)?);
    let mut reader = Capture::open(
        args,
        BagPackets::VelodyneScan,
        "/velodyne_packets",
        args.port.unwrap_or(VELODYNE_DATA_PORT),
    )?;
    let filter = Filter {
        dst_port: args.port,
        src_addr: None,
    };
    let started = Instant::now();
    let mut damage = None;
    let mut skipped_ports = 0u64;
    let mut warned = false;
    let mut census = Census::default();
    loop {
        let (payload, timestamp_ns, port) = match reader.next(&filter) {
            Some(Ok(packet)) => packet,
            Some(Err(e)) => {
                damage = Some(e);
                break;
            }
            None => break,
        };
        census.add(payload.len(), port);
        if args.port.is_none() && !matches!(port, VELODYNE_DATA_PORT | VELODYNE_POSITION_PORT) {
            skipped_ports += 1;
            continue;
        }
        if let PacketOutcome::Rejected(_) = decoder.push_packet(payload, timestamp_ns, &mut sink) {
            // Counted by reason in the decoder; summarised below.
        }
        if let Some(warning) = decoder.take_warning() {
            if !warned {
                eprintln!("lidarflow: {warning}");
                warned = true;
            }
        }
        if let Some(e) = sink.error.take() {
            return Err(e);
        }
    }
    decoder.flush(&mut sink);
    reader.report_unreadable();
    if let Some(e) = sink.error.take() {
        return Err(e);
    }
    let elapsed = started.elapsed().as_secs_f64();
    let c = decoder.counters();
    println!(
        "{}: {} frames ({} partial), {} points, {} data packets, {} position packets in {:.2} s ({:.1} M points/s)",
        args.capture.display(),
        sink.frames,
        sink.partial,
        sink.written_points,
        c.data_packets,
        c.position_packets,
        elapsed,
        sink.written_points as f64 / elapsed.max(1e-9) / 1e6
    );
    let r = &c.rejected;
    if r.total() > 0 || skipped_ports > 0 {
        println!(
            "skipped: {} wrong length, {} bad block flag, {} azimuth out of range, {} unknown return mode, \
             {} timestamp out of range, {} on other ports",
            r.wrong_length,
            r.bad_block_flag,
            r.azimuth_out_of_range,
            r.unknown_return_mode,
            r.timestamp_out_of_range,
            skipped_ports
        );
    }
    if let (Some(out), Some(format)) = (&args.out, args.format.0) {
        println!("frames written to {} as {format}", out.display());
    }
    if let Some(e) = damage {
        // Every frame before the damage was exported; the error says where it is.
        return Err(e.context(format!("capture {}", args.capture.display())));
    }
    // Position packets alone are a valid (pointless) capture; refused packets alone are
    // the wrong decoder or port.
    if c.data_packets == 0 && census.total > c.position_packets {
        let port = args.port.unwrap_or(VELODYNE_DATA_PORT);
        let guess = match census.commonest() {
            Some((_, OUSTER_LIDAR_PORT | OUSTER_IMU_PORT)) => {
                ": an Ouster capture? export it with --metadata SENSOR.json"
            }
            Some((bytes, _)) if bytes != DATA_PACKET_LEN => ": not a Velodyne capture?",
            _ => "",
        };
        anyhow::bail!(
            "{}: 0 of {} packets are {model_name} data packets (expected {}-byte packets on \
             port {port}; found {}{guess})",
            args.capture.display(),
            census.total,
            DATA_PACKET_LEN,
            census.describe()
        );
    }
    Ok(ExitCode::SUCCESS)
}

impl FileSink {
    fn new(out: Option<(PathBuf, Format)>) -> FileSink {
        FileSink {
            points: vec![Point::default(); 120_000],
            len: 0,
            encoded: Vec::new(),
            encoder: Encoder::default(),
            out,
            frames: 0,
            partial: 0,
            written_points: 0,
            error: None,
        }
    }
}

/// The frames folder, created, and the format, when files are asked for.
fn out_dir(args: &ExportArgs) -> anyhow::Result<Option<(PathBuf, Format)>> {
    Ok(match (args.format.0, &args.out) {
        (Some(format), Some(dir)) => {
            std::fs::create_dir_all(dir)
                .with_context(|| format!("cannot create {}", dir.display()))?;
            Some((dir.clone(), format))
        }
        (Some(format), None) => {
            return Err(ConfigError(format!(
                "--format {format} writes one file per frame: name the folder with --out \
                 (or pass --format none to decode and count only)"
            ))
            .into())
        }
        (None, _) => None,
    })
}

/// `export` of an Ouster capture with its metadata JSON.
fn export_ouster(args: &ExportArgs) -> anyhow::Result<ExitCode> {
    use lidarflow_ouster::{Decoder, DecoderConfig, SensorInfo};
    let Some(path) = &args.metadata else {
        return Err(ConfigError(format!(
            "--model {}: an Ouster capture needs its --metadata JSON ({})",
            args.model.as_deref().unwrap_or("?"),
            lidarflow_kinds::ouster::METADATA_HOWTO
        ))
        .into());
    };
    if args.calibration.is_some() || args.return_mode.is_some() {
        return Err(ConfigError(
            "--calibration and --return-mode are Velodyne options; the Ouster metadata says both"
                .to_string(),
        )
        .into());
    }
    let text = std::fs::read_to_string(path)
        .with_context(|| format!("cannot read the metadata {}", path.display()))?;
    let info = SensorInfo::from_json(&text)
        .map_err(|e| ConfigError(format!("metadata {}: {e}", path.display())))?;
    let mut decoder = Decoder::new(&info, DecoderConfig::default())
        .map_err(|e| ConfigError(format!("metadata {}: {e}", path.display())))?;
    let lidar_port = args.port.unwrap_or_else(|| {
        info.udp_port_lidar
            .filter(|&p| p != 0)
            .unwrap_or(OUSTER_LIDAR_PORT)
    });
    let mut sink = FileSink::new(out_dir(args)?);
    let mut reader = Capture::open(
        args,
        BagPackets::OusterPacket,
        "/ouster/lidar_packets",
        lidar_port,
    )?;
    let started = Instant::now();
    let mut damage = None;
    let mut warned = false;
    let (mut imu_packets, mut skipped_ports) = (0u64, 0u64);
    let mut census = Census::default();
    loop {
        let (payload, timestamp_ns, port) = match reader.next(&Filter::ANY) {
            Some(Ok(packet)) => packet,
            Some(Err(e)) => {
                damage = Some(e);
                break;
            }
            None => break,
        };
        census.add(payload.len(), port);
        if port != lidar_port {
            if payload.len() == lidarflow_ouster::IMU_PACKET_BYTES {
                imu_packets += 1;
            } else {
                skipped_ports += 1;
            }
            continue;
        }
        decoder.push_packet(payload, timestamp_ns, &mut sink);
        if let Some(warning) = decoder.take_warning() {
            if !warned {
                eprintln!("lidarflow: {warning}");
                warned = true;
            }
        }
        if let Some(e) = sink.error.take() {
            return Err(e);
        }
    }
    decoder.flush(&mut sink);
    reader.report_unreadable();
    if let Some(e) = sink.error.take() {
        return Err(e);
    }
    let elapsed = started.elapsed().as_secs_f64();
    let c = decoder.counters();
    println!(
        "{}: {} frames ({} partial), {} points, {} lidar packets, {} IMU packets, {} lost packets in {:.2} s ({:.1} M points/s)",
        args.capture.display(),
        sink.frames,
        sink.partial,
        sink.written_points,
        c.lidar_packets,
        c.imu_packets + imu_packets,
        c.missing_packets,
        elapsed,
        sink.written_points as f64 / elapsed.max(1e-9) / 1e6
    );
    let r = &c.rejected;
    if r.total() > 0 || skipped_ports > 0 {
        println!(
            "skipped: {} wrong length, {} wrong packet type, {} CRC mismatch, {} serial mismatch, \
             {} measurement id out of range, {skipped_ports} on other ports",
            r.wrong_length,
            r.wrong_packet_type,
            r.crc_mismatch,
            r.serial_mismatch,
            r.measurement_id_out_of_range
        );
    }
    if let (Some(out), Some(format)) = (&args.out, args.format.0) {
        println!("frames written to {} as {format}", out.display());
    }
    if let Some(e) = damage {
        return Err(e.context(format!("capture {}", args.capture.display())));
    }
    // IMU packets alone are a valid capture; refused packets alone are the wrong
    // metadata, decoder or port.
    let all_imu = c.imu_packets + imu_packets;
    if c.lidar_packets == 0 && census.total > all_imu {
        let expected = decoder.packet_format().packet_bytes;
        let guess = match census.commonest() {
            Some((DATA_PACKET_LEN, _) | (_, VELODYNE_DATA_PORT | VELODYNE_POSITION_PORT)) => {
                ": a Velodyne capture? export it with --model VLP-16 (or its model)"
            }
            Some((bytes, _)) if bytes != expected => ": metadata of another sensor or mode?",
            _ => "",
        };
        anyhow::bail!(
            "{}: 0 of {} packets are Ouster lidar packets for this metadata (expected \
             {expected}-byte packets on port {lidar_port}; found {}{guess})",
            args.capture.display(),
            census.total,
            census.describe()
        );
    }
    Ok(ExitCode::SUCCESS)
}
