//! `velodyne`: decode a Velodyne sensor's packets, live, replayed or simulated, into
//! point frames written straight into shared memory.

mod params;
pub use params::*;

use std::path::Path;

use anyhow::Context as _;
use lidarflow_node::{Context, Frames, Produced};
use lidarflow_pcap::Pacer;
use lidarflow_profile::clock::{monotonic_ns, realtime_ns};
use lidarflow_velodyne::{
    Calibration, Decoder, DecoderConfig, FrameInfo, FrameSink, PacketOutcome,
};

pub use crate::sources::open_capture;
use crate::sources::{
    due_ahead, next_udp, open_udp, pacer_speed, BagInput, BagPackets, FrameDone, Next, PcapInput,
    Sensor, SensorRun, ShmSink, SimSource, Source, DATAGRAM_BYTES,
};
use crate::udp::{any_sender_warning, UdpInput};
use crate::Stage;

/// UDP port Velodyne sensors send data packets to.
pub const DATA_PORT: u16 = 2368;
/// The address Velodyne sensors ship with, suggested when `sensor_address` is missing.
const FACTORY_SENSOR_ADDRESS: &str = "192.168.1.201";
/// UDP port Velodyne sensors send position (GPS/PPS) packets to.
pub const POSITION_PORT: u16 = 8308;

/// A `velodyne` source ([`Sensor`]: opened at its first call, a packet per call).
pub(crate) type Velodyne<'g> = Sensor<'g, Running>;

/// An opened `velodyne` source.
pub(crate) struct Running {
    decoder: Decoder,
    input: Input,
    buf: Vec<u8>,
    seen_rejects: u64,
    reported_lost: u64,
    /// The node has a `mount`: its points are in the robot frame.
    robot_frame: bool,
    /// When the last packet of a replay is due: the frame the end of the capture
    /// flushes goes out then, not when the read-ahead reached the end.
    last_due_ns: Option<u64>,
}

impl SensorRun for Running {
    type Params = VelodyneParams;

    fn frame_limit(params: &VelodyneParams) -> Option<u64> {
        params.frames
    }

    fn open(ctx: &Context, params: &VelodyneParams) -> anyhow::Result<Self> {
        let decoder = Decoder::new(decoder_config(params)?)
            .context("the decoder refused its configuration")?;
        let input = Input::open(&params.source, params)?;
        if let Source::Udp(udp) = &params.source {
            if udp.sensor_address.is_none() {
                let warning = any_sender_warning(udp.bind, FACTORY_SENSOR_ADDRESS);
                tracing::warn!("[{}] {warning}", ctx.name());
            }
        }
        Ok(Self {
            decoder,
            input,
            buf: vec![0u8; DATAGRAM_BYTES],
            seen_rejects: 0,
            reported_lost: 0,
            robot_frame: params.mount.is_some(),
            last_due_ns: None,
        })
    }

    /// Decodes the next packet, sending each frame it completes.
    fn step(
        &mut self,
        ctx: &mut Context,
        frames: &mut Frames<'_>,
        frame_limit: Option<u64>,
    ) -> anyhow::Result<Produced> {
        self.input.count_kernel_drops(ctx, monotonic_ns());
        let (len, host_time_ns, due_ns) = match self.input.next(&mut self.buf, ctx)? {
            Next::Packet {
                len,
                host_time_ns,
                due_ns,
                ..
            } => (len, host_time_ns, due_ns),
            Next::Idle => return Ok(Produced::Continue),
            Next::End => {
                let mut sink =
                    ShmSink::new(ctx, frames, frame_limit, monotonic_ns(), self.robot_frame)
                        .paced(self.last_due_ns);
                self.decoder.flush(&mut sink);
                return Ok(Produced::End);
            }
        };
        self.last_due_ns = due_ns;
        let mut sink =
            ShmSink::new(ctx, frames, frame_limit, monotonic_ns(), self.robot_frame).paced(due_ns);
        match self
            .decoder
            .push_packet(&self.buf[..len], host_time_ns, &mut sink)
        {
            PacketOutcome::Points { .. } | PacketOutcome::Auxiliary => {}
            PacketOutcome::Rejected(reason) => {
                ctx.recorder.bad_packets(1);
                self.seen_rejects += 1;
                ctx.log_limited(&format_args!(
                    "packet refused ({} so far): {reason}",
                    self.seen_rejects
                ));
            }
        }
        if let Some(warning) = self.decoder.take_warning() {
            tracing::warn!("[{}] {warning}", ctx.name());
        }
        let lost = self.decoder.counters().lost_packets;
        ctx.recorder.lost_packets(lost - self.reported_lost);
        self.reported_lost = lost;
        Ok(Produced::Continue)
    }

    fn finish(&self, ctx: &mut Context) {
        report(ctx, &self.decoder, self.input.foreign_packets());
    }
}

/// The decoder settings a node's parameters ask for, with the calibration file read.
fn decoder_config(params: &VelodyneParams) -> anyhow::Result<DecoderConfig> {
    let mut config = DecoderConfig::new(params.model);
    config.return_mode = params.return_mode;
    config.cut_azimuth_deg = params.cut_angle_deg;
    config.fov_deg = params.fov_deg;
    config.min_range_m = params.min_range_m;
    config.max_range_m = params.max_range_m;
    config.mount = params.mount;
    if let Some(path) = &params.calibration {
        config.calibration = Some(read_calibration(path)?);
    }
    Ok(config)
}

/// Reads a VeloView XML or ROS YAML calibration, by its content.
pub fn read_calibration(path: &Path) -> anyhow::Result<Calibration> {
    let text = std::fs::read_to_string(path)
        .with_context(|| format!("cannot read the calibration file {}", path.display()))?;
    let parsed = if text.trim_start().starts_with('<') {
        Calibration::from_veloview_xml(&text)
    } else {
        Calibration::from_ros_yaml(&text)
    };
    parsed.with_context(|| format!("calibration file {}", path.display()))
}

/// Prints the decoder's totals when the node stops (they explain every lost point).
fn report(ctx: &Context, decoder: &Decoder, foreign: u64) {
    let c = decoder.counters();
    tracing::info!(
        "[{}] {} data packets, {} position packets, {} refused, {} from other addresses, {} lost; \
         {} frames ({} partial), {} points ({} over max_points, {} outside the field of view, \
         {} out of range)",
        ctx.name(),
        c.data_packets,
        c.position_packets,
        c.rejected.total(),
        foreign,
        c.lost_packets,
        c.frames,
        c.partial_frames,
        c.points,
        c.overflow_points,
        c.out_of_fov_points,
        c.out_of_range_points,
    );
}

/// Points go through the shared `PointSink` of `ShmSink` (the decoder writes single
/// returns a column at a time into the loaned sample's room, others one at a time); a
/// finished frame is sent.
impl FrameSink for ShmSink<'_, '_> {
    fn finish(&mut self, frame: &FrameInfo) {
        let done = FrameDone {
            sequence: frame.index,
            first_point_ns: frame.first_point_ns,
            last_point_ns: frame.last_point_ns,
            partial: frame.partial,
            overflow_points: frame.overflow_points as u64,
        };
        self.send(
            &done,
            "set `max_points` higher (or `rpm` / `return_mode` to what the sensor is set to)",
        );
    }
}

/// Where packets come from.
enum Input {
    Udp(UdpInput),
    Pcap(Box<PcapInput>),
    Bag(Box<BagInput>),
    Sim(Box<SimInput>),
}

impl Input {
    fn open(source: &Source, params: &VelodyneParams) -> anyhow::Result<Self> {
        Ok(match source {
            Source::Udp(udp) => Input::Udp(open_udp(udp)?),
            Source::Pcap(pcap) => Input::Pcap(Box::new(PcapInput::open(
                pcap,
                &[DATA_PORT, POSITION_PORT],
            )?)),
            Source::Bag(bag) => Input::Bag(Box::new(BagInput::open(
                bag,
                BagPackets::VelodyneScan,
                DATA_PORT,
            )?)),
            Source::Sim(sim) => Input::Sim(Box::new(SimInput::open(sim, params)?)),
        })
    }

    fn next(&mut self, buf: &mut [u8], ctx: &mut Context) -> anyhow::Result<Next> {
        match self {
            Input::Udp(udp) => next_udp(udp, DATA_PORT, buf, ctx),
            Input::Pcap(pcap) => pcap.next(buf, ctx),
            Input::Bag(bag) => bag.next(buf, ctx),
            Input::Sim(sim) => sim.next(buf, ctx),
        }
    }

    fn foreign_packets(&self) -> u64 {
        match self {
            Input::Udp(udp) => udp.from_others,
            _ => 0,
        }
    }

    /// Live input: counts and reports what the kernel dropped for a full buffer.
    fn count_kernel_drops(&mut self, ctx: &mut Context, now_ns: u64) {
        if let Input::Udp(udp) = self {
            crate::udp::count_kernel_drops(udp, ctx, now_ns);
        }
    }
}

/// The simulator, driving through its scene and encoding genuine VLP-16 packets.
struct SimInput {
    simulator: lidarflow_sim::PacketSimulator,
    truth: [lidarflow_sim::GroundTruth; lidarflow_sim::RETURNS_PER_PACKET],
    packet: [u8; lidarflow_sim::DATA_PACKET_BYTES],
    pacer: Pacer,
    start_ns: u64,
    end_epoch_ns: Option<u64>,
}

impl SimInput {
    fn open(sim: &SimSource, params: &VelodyneParams) -> anyhow::Result<Self> {
        anyhow::ensure!(
            params.model == lidarflow_velodyne::Model::Vlp16,
            "sim:// simulates a VLP-16; set `model = \"VLP-16\"`"
        );
        let simulator = lidarflow_sim::vlp16_simulator(
            sim.scene,
            sim.seed,
            params.rpm,
            realtime_ns(),
            lidarflow_sim::StreetStart::default(),
        )
        .context("simulator configuration")?;
        let start_epoch_ns = simulator.config().start_epoch_ns;
        Ok(Self {
            simulator,
            truth: [lidarflow_sim::GroundTruth::default(); lidarflow_sim::RETURNS_PER_PACKET],
            packet: [0; lidarflow_sim::DATA_PACKET_BYTES],
            pacer: Pacer::new(pacer_speed(sim.speed)?),
            start_ns: monotonic_ns(),
            end_epoch_ns: sim
                .seconds
                .map(|s| start_epoch_ns.saturating_add(lidarflow_graph::seconds_to_ns(s))),
        })
    }

    fn next(&mut self, buf: &mut [u8], ctx: &mut Context) -> anyhow::Result<Next> {
        let stamp = self
            .simulator
            .next_packet(&mut self.packet, &mut self.truth);
        if self.end_epoch_ns.is_some_and(|end| stamp.capture_ns > end) {
            return Ok(Next::End);
        }
        let len = self.packet.len();
        buf[..len].copy_from_slice(&self.packet);
        let Ok(due_ns) = due_ahead(ctx, &mut self.pacer, self.start_ns, stamp.capture_ns) else {
            return Ok(Next::Idle);
        };
        Ok(Next::Packet {
            len,
            host_time_ns: stamp.capture_ns,
            port: DATA_PORT,
            due_ns,
        })
    }
}

/// Runs a `velodyne` node (its registry entry).
pub(crate) fn start(stage: &mut Stage<'_>) -> anyhow::Result<()> {
    let velodyne = Velodyne::new(stage.params::<VelodyneParams>()?);
    Ok(lidarflow_node::run_source(stage.as_mut(), velodyne)?)
}
