//! `ouster`: decode an Ouster sensor's lidar packets, live, replayed or simulated, into
//! point frames written into shared memory.

mod params;
pub use params::*;

use anyhow::Context;
use lidarflow_ouster::{
    Decoder, DecoderConfig, DropReason, FrameInfo, FrameSink, PacketOutcome, SensorInfo,
};
use lidarflow_pcap::Pacer;
use lidarflow_profile::clock::{monotonic_ns, realtime_ns};

use crate::sources::{
    next_udp, open_udp, pacer_speed, wait_until_due, FrameDone, Next, PcapInput, ShmSink, SimScene,
    SimSource, Source, DATAGRAM_BYTES,
};
use crate::udp::{any_sender_warning, UdpInput};
use crate::Stage;

/// UDP port Ouster sensors send lidar packets to, unless the metadata names another.
pub const LIDAR_PORT: u16 = OUSTER_LIDAR_PORT;
/// UDP port Ouster sensors send IMU packets to, unless the metadata names another.
pub const IMU_PORT: u16 = OUSTER_IMU_PORT;

/// Runs the node: opens the source, decodes every packet, publishes every frame.
pub fn run(stage: &mut Stage<'_>, params: &OusterParams) -> anyhow::Result<()> {
    let publisher = stage.publisher()?;
    let mut input = Input::open(&params.source, params.info.as_deref())?;
    if let Source::Udp(udp) = &params.source {
        if udp.sensor_address.is_none() {
            // Ouster sensors take their address from DHCP or link-local: no default to name.
            let warning = any_sender_warning(udp.bind, "<the sensor's IPv4 address>");
            tracing::warn!("[{}] {warning}", stage.node.name);
        }
    }
    let info = match (&params.info, &input) {
        (Some(info), _) => SensorInfo::clone(info),
        (None, Input::Sim(sim)) => SensorInfo::from_json(&sim.simulator.metadata_json())
            .context("the simulator's metadata")?,
        (None, _) => anyhow::bail!("node `{}` has no metadata", stage.node.name),
    };
    let mut decoder = Decoder::new(&info, DecoderConfig::default())
        .context("the decoder refused the sensor metadata")?;
    let (lidar_port, imu_port) = ports(&info);
    let mut buf = vec![0u8; DATAGRAM_BYTES];
    let mut sink = ShmSink::new(stage, &publisher, params.frames);
    let mut imu_port_packets = 0u64;
    let mut reported_rejects = 0;
    let mut reported_lost = 0;
    loop {
        if sink.stage.stopping() || sink.limit_reached() {
            break;
        }
        let now_ns = monotonic_ns();
        sink.stage.tick(now_ns);
        input.count_kernel_drops(sink.stage, now_ns);
        let (len, host_time_ns) = match input.next(&mut buf, sink.stage)? {
            Next::Packet { port, .. } if port == imu_port && port != lidar_port => {
                imu_port_packets += 1;
                continue;
            }
            Next::Packet {
                len, host_time_ns, ..
            } => (len, host_time_ns),
            Next::Idle => continue,
            Next::End => {
                decoder.flush(&mut sink);
                break;
            }
        };
        sink.received_ns = monotonic_ns();
        let outcome = decoder.push_packet(&buf[..len], host_time_ns, &mut sink);
        // The decoder explains each kind of mismatch once; say it before the
        // (rate-limited) per-packet lines, which would otherwise hold it back.
        if let Some(warning) = decoder.take_warning() {
            tracing::warn!("[{}] {warning}", sink.stage.node.name);
        }
        if let PacketOutcome::Rejected(reason) = outcome {
            sink.stage.log_limited(&format_args!(
                "packet refused ({} so far): {reason}",
                decoder.counters().rejected.total()
            ));
        }
        if let PacketOutcome::Dropped(reason) = outcome {
            let why = match reason {
                DropReason::LateFrame => "its frame was already sent (late)",
                DropReason::Duplicate => "its place in the frame was already filled (duplicate)",
            };
            sink.stage.log_limited(&format_args!(
                "packet dropped: {why} ({} late, {} duplicate so far)",
                decoder.counters().late_packets,
                decoder.counters().duplicate_packets
            ));
        }
        // Refused, late and duplicate packets all arrived and were not used: the table's
        // "bad packets" note counts them (the closing line says which was which).
        let c = decoder.counters();
        let unused = c.rejected.total() + c.late_packets + c.duplicate_packets;
        sink.stage.recorder.bad_packets(unused - reported_rejects);
        reported_rejects = unused;
        sink.stage
            .recorder
            .lost_packets(c.missing_packets - reported_lost);
        reported_lost = c.missing_packets;
    }
    let foreign = input.foreign_packets();
    report(sink.stage, &decoder, imu_port_packets, foreign);
    let c = decoder.counters();
    if c.lidar_packets == 0 && c.rejected.total() > 0 {
        anyhow::bail!(
            "none of the {} packets fit the metadata ({}): is it this sensor's? \
             (get it from the sensor: {})",
            c.rejected.total(),
            describe_info(&info),
            METADATA_HOWTO
        );
    }
    Ok(())
}

/// Lidar and IMU ports: the metadata's, else the factory ones.
fn ports(info: &SensorInfo) -> (u16, u16) {
    (
        info.udp_port_lidar
            .filter(|&p| p != 0)
            .unwrap_or(LIDAR_PORT),
        info.udp_port_imu.filter(|&p| p != 0).unwrap_or(IMU_PORT),
    )
}

/// "OS-1-64 serial 123, 1024x10, RNG19_RFL8_SIG16_NIR16" for messages.
fn describe_info(info: &SensorInfo) -> String {
    format!(
        "{} serial {}, {} columns x {} channels, {}",
        if info.prod_line.is_empty() {
            "unknown product"
        } else {
            &info.prod_line
        },
        info.serial_number,
        info.columns_per_frame,
        info.pixels_per_column,
        info.profile
    )
}

/// Prints the decoder's totals when the node stops (they explain every lost point).
fn report(stage: &Stage<'_>, decoder: &Decoder, imu_port_packets: u64, foreign: u64) {
    let c = decoder.counters();
    let r = &c.rejected;
    tracing::info!(
        "[{}] {} lidar packets, {} IMU packets, {} refused ({} wrong length, {} wrong packet type, \
         {} CRC mismatch of {} checked, {} serial mismatch, {} measurement id out of range), \
         {} from other addresses, {} late, {} duplicate, {} lost packets, {} missing columns; \
         {} frames ({} partial), {} points ({} over max_points, {} no-return pixels)",
        stage.node.name,
        c.lidar_packets,
        c.imu_packets + imu_port_packets,
        r.total(),
        r.wrong_length,
        r.wrong_packet_type,
        r.crc_mismatch,
        c.crc_checked,
        r.serial_mismatch,
        r.measurement_id_out_of_range,
        foreign,
        c.late_packets,
        c.duplicate_packets,
        c.missing_packets,
        c.missing_columns,
        c.frames,
        c.partial_frames,
        c.points,
        c.overflow_points,
        c.zero_range_returns,
    );
}

/// Points go through the shared `PointSink` of `ShmSink` (the decoder writes each
/// column into the loaned sample's spare room); a finished frame is sent.
impl FrameSink for ShmSink<'_, '_> {
    fn finish(&mut self, frame: &FrameInfo) {
        let done = FrameDone {
            sequence: frame.index,
            first_point_ns: frame.first_column_ns,
            last_point_ns: frame.last_column_ns,
            partial: frame.partial,
            overflow_points: frame.overflow_points as u64,
        };
        self.send(&done, "set `max_points` higher");
    }
}

/// Where packets come from.
enum Input {
    /// The socket and the port it listens on.
    Udp(UdpInput, u16),
    Pcap(Box<PcapInput>),
    Sim(Box<SimInput>),
}

impl Input {
    fn open(source: &Source, info: Option<&SensorInfo>) -> anyhow::Result<Self> {
        Ok(match source {
            Source::Udp(udp) => Input::Udp(open_udp(udp)?, udp.bind.port()),
            Source::Pcap(pcap) => {
                let (lidar, imu) = info.map_or((LIDAR_PORT, IMU_PORT), ports);
                Input::Pcap(Box::new(PcapInput::open(pcap, &[lidar, imu])?))
            }
            Source::Sim(sim) => Input::Sim(Box::new(SimInput::open(sim)?)),
        })
    }

    fn next(&mut self, buf: &mut [u8], stage: &mut Stage<'_>) -> anyhow::Result<Next> {
        match self {
            Input::Udp(udp, port) => next_udp(udp, *port, buf, stage),
            Input::Pcap(pcap) => pcap.next(buf, stage),
            Input::Sim(sim) => sim.next(buf, stage),
        }
    }

    fn foreign_packets(&self) -> u64 {
        match self {
            Input::Udp(udp, _) => udp.from_others,
            _ => 0,
        }
    }

    /// Live input: counts and reports what the kernel dropped for a full buffer.
    fn count_kernel_drops(&mut self, stage: &mut Stage<'_>, now_ns: u64) {
        if let Input::Udp(udp, _) = self {
            crate::udp::count_kernel_drops(udp, stage, now_ns);
        }
    }
}

/// The simulator: an OS1-64 in lidar mode 1024x10 driving through its scene, encoding
/// genuine lidar packets.
struct SimInput {
    simulator: lidarflow_sim::OusterSimulator,
    truth: Vec<lidarflow_sim::GroundTruth>,
    packet: Vec<u8>,
    pacer: Pacer,
    start_ns: u64,
    end_epoch_ns: Option<u64>,
}

impl SimInput {
    fn open(sim: &SimSource) -> anyhow::Result<Self> {
        let simulator = new_ouster_simulator(
            sim.scene,
            sim.seed,
            realtime_ns(),
            OusterSimLayout::default(),
        )?;
        let start_epoch_ns = simulator.config().start_epoch_ns;
        Ok(Self {
            truth: vec![lidarflow_sim::GroundTruth::default(); simulator.pixels_per_packet()],
            packet: vec![0; simulator.packet_bytes()],
            simulator,
            pacer: Pacer::new(pacer_speed(sim.speed)?),
            start_ns: monotonic_ns(),
            end_epoch_ns: sim
                .seconds
                .map(|s| start_epoch_ns.saturating_add(lidarflow_graph::seconds_to_ns(s))),
        })
    }

    fn next(&mut self, buf: &mut [u8], stage: &mut Stage<'_>) -> anyhow::Result<Next> {
        let stamp = self
            .simulator
            .next_packet(&mut self.packet, &mut self.truth)
            .context("the simulator's packet buffer")?;
        if self.end_epoch_ns.is_some_and(|end| stamp.capture_ns > end) {
            return Ok(Next::End);
        }
        let len = self.packet.len().min(buf.len());
        buf[..len].copy_from_slice(&self.packet[..len]);
        if !wait_until_due(stage, &mut self.pacer, self.start_ns, stamp.capture_ns) {
            return Ok(Next::Idle);
        }
        Ok(Next::Packet {
            len,
            host_time_ns: stamp.capture_ns,
            port: LIDAR_PORT,
        })
    }
}

/// The simulated Ouster's beam and column layout: channels and lidar mode.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct OusterSimLayout {
    /// Channels (rows): 16, 32, 64 or 128.
    pub channels: u16,
    /// Columns per rotation: 512, 1024 or 2048.
    pub columns_per_frame: u16,
    /// Rotations per second: 10 or 20 (2048 columns: 10).
    pub frames_per_second: u16,
}

impl Default for OusterSimLayout {
    /// An OS1-64 in 1024x10, the sensor the `sim://` source simulates.
    fn default() -> Self {
        let config = lidarflow_sim::OusterConfig::default();
        Self {
            channels: config.channels,
            columns_per_frame: config.columns_per_frame,
            frames_per_second: config.frames_per_second,
        }
    }
}

/// An Ouster simulator of `layout` in `scene`, its clock starting at `start_epoch_ns`.
pub fn new_ouster_simulator(
    scene: SimScene,
    seed: u64,
    start_epoch_ns: u64,
    layout: OusterSimLayout,
) -> anyhow::Result<lidarflow_sim::OusterSimulator> {
    let (scene, trajectory) =
        lidarflow_sim::scene_and_trajectory(scene, seed, lidarflow_sim::StreetStart::default());
    let config = lidarflow_sim::OusterConfig {
        seed,
        start_epoch_ns,
        channels: layout.channels,
        columns_per_frame: layout.columns_per_frame,
        frames_per_second: layout.frames_per_second,
        ..lidarflow_sim::OusterConfig::default()
    };
    lidarflow_sim::OusterSimulator::new(scene, trajectory, config)
        .context("Ouster simulator configuration")
}

/// Runs a `ouster` node (its registry entry).
pub(crate) fn start(stage: &mut Stage<'_>) -> anyhow::Result<()> {
    let params = stage.params::<OusterParams>()?;
    run(stage, params)
}
