//! `ouster`: decode an Ouster sensor's lidar packets, live, replayed or simulated, into
//! point frames written into shared memory.

mod params;
pub use params::*;

use anyhow::Context as _;
use lidarflow_bus::ImuPublisher;
use lidarflow_cloud::{frame_flags, FrameHeader};
use lidarflow_node::{Context, Frames, Produced};
use lidarflow_ouster::{
    decode_imu, imu_in_sensor_frame, Decoder, DecoderConfig, DropReason, FrameInfo, FrameSink,
    PacketOutcome, SensorInfo,
};
use lidarflow_pcap::Pacer;
use lidarflow_profile::clock::{monotonic_ns, realtime_ns};

use crate::sources::{
    due_ahead, next_udp, open_udp, pacer_speed, sleep_until, BagInput, BagPackets, FrameDone, Next,
    PcapInput, Sensor, SensorRun, ShmSink, SimScene, SimSource, Source, DATAGRAM_BYTES,
};
use crate::udp::{any_sender_warning, UdpInput};
use crate::Stage;

/// UDP port Ouster sensors send lidar packets to, unless the metadata names another.
pub const LIDAR_PORT: u16 = OUSTER_LIDAR_PORT;
/// UDP port Ouster sensors send IMU packets to, unless the metadata names another.
pub const IMU_PORT: u16 = OUSTER_IMU_PORT;

/// An `ouster` source ([`Sensor`]: opened at its first call, a packet per call).
pub(crate) type Ouster<'g> = Sensor<'g, Running>;

/// An opened `ouster` source.
pub(crate) struct Running {
    info: SensorInfo,
    decoder: Decoder,
    input: Input,
    lidar_port: u16,
    imu_port: u16,
    buf: Vec<u8>,
    imu_port_packets: u64,
    /// The `imu` side topic: each IMU packet's sample, in the points' frame.
    imu: ImuPublisher,
    /// IMU packets that did not decode (wrong length, not finite).
    bad_imu_packets: u64,
    /// IMU samples published: the next one's `sequence`.
    imu_samples: u64,
    /// The node's mount, which the IMU samples are turned by too.
    mount: Option<lidarflow_cloud::Mount>,
    reported_rejects: u64,
    reported_lost: u64,
    /// The input reached its end (its metadata check was made there).
    ended: bool,
    /// When the last lidar packet of a replay is due (see the velodyne kind's).
    last_due_ns: Option<u64>,
}

impl SensorRun for Running {
    type Params = OusterParams;

    fn frame_limit(params: &OusterParams) -> Option<u64> {
        params.frames
    }

    fn open(ctx: &Context, params: &OusterParams) -> anyhow::Result<Self> {
        let input = Input::open(&params.source, params.info.as_deref())?;
        if let Source::Udp(udp) = &params.source {
            if udp.sensor_address.is_none() {
                // Ouster sensors take their address from DHCP or link-local: no default to name.
                let warning = any_sender_warning(udp.bind, "<the sensor's IPv4 address>");
                tracing::warn!("[{}] {warning}", ctx.name());
            }
        }
        let info = match (&params.info, &input) {
            (Some(info), _) => SensorInfo::clone(info),
            (None, Input::Sim(sim)) => SensorInfo::from_json(&sim.simulator.metadata_json())
                .context("the simulator's metadata")?,
            (None, _) => anyhow::bail!("node `{}` has no metadata", ctx.name()),
        };
        let config = DecoderConfig {
            mount: params.mount,
            ..DecoderConfig::default()
        };
        let decoder =
            Decoder::new(&info, config).context("the decoder refused the sensor metadata")?;
        let (lidar_port, imu_port) = ports(&info);
        let imu_spec = lidarflow_node::spec::imu(&ctx.spec.topic);
        let imu = ImuPublisher::create(&ctx.bus, &imu_spec, u32::from(ctx.spec.id))?;
        Ok(Self {
            imu,
            bad_imu_packets: 0,
            imu_samples: 0,
            mount: params.mount,
            info,
            decoder,
            input,
            lidar_port,
            imu_port,
            buf: vec![0u8; DATAGRAM_BYTES],
            imu_port_packets: 0,
            reported_rejects: 0,
            reported_lost: 0,
            ended: false,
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
        // `None`: the capture ended; what the decoder holds is flushed into the frames.
        let packet = match self.input.next(&mut self.buf, ctx)? {
            Next::Packet {
                port, len, due_ns, ..
            } if port == self.imu_port && port != self.lidar_port => {
                // A replay's IMU sample goes out when it is due, not read ahead.
                if due_ns.is_some_and(|due| !sleep_until(ctx, due)) {
                    return Ok(Produced::Continue);
                }
                self.imu_port_packets += 1;
                self.publish_imu(ctx, len);
                return Ok(Produced::Continue);
            }
            Next::Packet {
                len,
                host_time_ns,
                due_ns,
                ..
            } => Some((len, host_time_ns, due_ns)),
            Next::Idle => return Ok(Produced::Continue),
            Next::End => None,
        };
        // The end of a replay flushes its last frame when the last packet is due, not
        // when the read-ahead reached the end.
        let due_ns = match packet {
            Some((_, _, due)) => {
                self.last_due_ns = due;
                due
            }
            None => self.last_due_ns,
        };
        let mut sink = ShmSink::new(
            ctx,
            frames,
            frame_limit,
            monotonic_ns(),
            self.mount.is_some(),
        )
        .paced(due_ns);
        let Some((len, host_time_ns, _)) = packet else {
            self.decoder.flush(&mut sink);
            self.ended = true;
            self.check_metadata_fits()?;
            return Ok(Produced::End);
        };
        let outcome = self
            .decoder
            .push_packet(&self.buf[..len], host_time_ns, &mut sink);
        // The decoder explains each kind of mismatch once; say it before the
        // (rate-limited) per-packet lines, which would otherwise hold it back.
        if let Some(warning) = self.decoder.take_warning() {
            tracing::warn!("[{}] {warning}", ctx.name());
        }
        if matches!(outcome, PacketOutcome::Auxiliary) {
            // An IMU packet sent to the lidar port (a replay of a whole capture to one
            // port): the decoder counted it; publish it as from the IMU port.
            self.publish_imu(ctx, len);
        }
        if let PacketOutcome::Rejected(reason) = outcome {
            ctx.log_limited(&format_args!(
                "packet refused ({} so far): {reason}",
                self.decoder.counters().rejected.total()
            ));
        }
        if let PacketOutcome::Dropped(reason) = outcome {
            let why = match reason {
                DropReason::LateFrame => "its frame was already sent (late)",
                DropReason::Duplicate => "its place in the frame was already filled (duplicate)",
            };
            ctx.log_limited(&format_args!(
                "packet dropped: {why} ({} late, {} duplicate so far)",
                self.decoder.counters().late_packets,
                self.decoder.counters().duplicate_packets
            ));
        }
        // Refused, late and duplicate packets all arrived and were not used: the table's
        // "bad packets" note counts them (the closing line says which was which).
        let c = self.decoder.counters();
        let unused = c.rejected.total() + c.late_packets + c.duplicate_packets;
        ctx.recorder.bad_packets(unused - self.reported_rejects);
        self.reported_rejects = unused;
        ctx.recorder
            .lost_packets(c.missing_packets - self.reported_lost);
        self.reported_lost = c.missing_packets;
        Ok(Produced::Continue)
    }

    /// Logs the decoder's totals, and (a live input stopped before its end) the
    /// metadata mismatch the end of a capture reports as the node's error.
    fn finish(&self, ctx: &mut Context) {
        report(
            ctx,
            &self.decoder,
            self.imu_port_packets,
            self.input.foreign_packets(),
        );
        if !self.ended {
            if let Err(e) = self.check_metadata_fits() {
                tracing::error!("[{}] {e}", ctx.name());
            }
        }
    }
}

impl Running {
    /// Decodes the IMU packet of `len` bytes in the buffer and publishes its sample on
    /// the `imu` topic, turned into the sensor frame (`imu_to_sensor_transform`) and, with
    /// a `mount`, into the robot frame, as the points are; one that does not decode is
    /// counted and logged (rate-limited).
    fn publish_imu(&mut self, ctx: &mut Context, len: usize) {
        let sample = match decode_imu(&self.buf[..len]) {
            Ok(sample) => sample,
            Err(e) => {
                self.bad_imu_packets += 1;
                ctx.recorder.bad_packets(1);
                ctx.log_limited(&format_args!(
                    "IMU packet refused ({} so far): {e}",
                    self.bad_imu_packets
                ));
                return;
            }
        };
        let mut sample = imu_in_sensor_frame(&sample, &self.info.imu_to_sensor_transform);
        if let Some(mount) = &self.mount {
            sample.accel_mps2 = mount.rotate(sample.accel_mps2);
            sample.gyro_radps = mount.rotate(sample.gyro_radps);
        }
        let header = FrameHeader {
            sequence: self.imu_samples,
            first_point_ns: sample.stamp_ns,
            last_point_ns: sample.gyro_stamp_ns,
            source_complete_ns: monotonic_ns(),
            flags: if self.mount.is_some() {
                frame_flags::ROBOT_FRAME
            } else {
                0
            },
            ..FrameHeader::default()
        };
        match self.imu.publish_slice(&header, monotonic_ns(), &[sample]) {
            Ok(_) => self.imu_samples += 1,
            Err(e) => ctx.partial_failure(&format_args!("IMU sample not published: {e}")),
        }
    }

    /// At the end of the input: an error when no packet fitted the metadata.
    fn check_metadata_fits(&self) -> anyhow::Result<()> {
        let c = self.decoder.counters();
        if c.lidar_packets == 0 && c.rejected.total() > 0 {
            anyhow::bail!(
                "none of the {} packets fit the metadata ({}): is it this sensor's? \
                 (get it from the sensor: {})",
                c.rejected.total(),
                describe_info(&self.info),
                METADATA_HOWTO
            );
        }
        Ok(())
    }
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
fn report(ctx: &Context, decoder: &Decoder, imu_port_packets: u64, foreign: u64) {
    let c = decoder.counters();
    let r = &c.rejected;
    tracing::info!(
        "[{}] {} lidar packets, {} IMU packets, {} refused ({} wrong length, {} wrong packet type, \
         {} CRC mismatch of {} checked, {} serial mismatch, {} measurement id out of range), \
         {} from other addresses, {} late, {} duplicate, {} lost packets, {} missing columns; \
         {} frames ({} partial), {} points ({} over max_points, {} no-return pixels)",
        ctx.name(),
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
    /// The lidar socket and the port it listens on, and the IMU port's socket (when the
    /// sensor sends IMU packets to a port of their own, as it does by default: 7503).
    Udp {
        lidar: UdpInput,
        lidar_port: u16,
        imu: Option<(UdpInput, u16)>,
        /// IMU packets taken in a row since the last lidar receive.
        imu_run: u32,
    },
    Pcap(Box<PcapInput>),
    Bag(Box<BagInput>),
    Sim(Box<SimInput>),
}

/// Receive buffer asked for the IMU port's socket: 48-byte packets at 100 Hz, so a few
/// seconds of them even where the kernel charges a kilobyte or two per datagram (the
/// kernel caps it at `net.core.rmem_max`; the node says so).
const IMU_RECV_BUFFER_BYTES: usize = 1 << 20;

/// Most IMU packets taken in a row before the lidar socket is read again: more than
/// arrive at 100 Hz while a silent lidar socket waits its 100 ms, so the IMU queue
/// drains, and a flood on the IMU port cannot keep the points from being read.
const IMU_RUN_MAX: u32 = 32;

/// The IMU port's socket beside a live lidar socket on `udp`'s address, or `None` when
/// the IMU comes to the lidar port or the port cannot be had (said in a warning: the
/// points still come).
fn open_imu_socket(udp: &crate::sources::UdpSource, imu_port: u16) -> Option<(UdpInput, u16)> {
    if imu_port == udp.bind.port() {
        return None;
    }
    let bind = std::net::SocketAddrV4::new(*udp.bind.ip(), imu_port);
    let opened = UdpInput::open(
        bind,
        IMU_RECV_BUFFER_BYTES,
        udp.multicast_group,
        udp.sensor_address,
        None,
    )
    .and_then(|(input, warning)| {
        if let Some(warning) = warning {
            tracing::warn!("lidarflow: the IMU port {bind}: {warning}");
        }
        input.nonblocking()
    });
    match opened {
        Ok(input) => Some((input, imu_port)),
        Err(e) => {
            tracing::warn!(
                "lidarflow: no IMU samples from udp://{bind}: {e:#}; the points still come \
                 (free the port, or send the IMU to the lidar port)"
            );
            None
        }
    }
}

impl Input {
    fn open(source: &Source, info: Option<&SensorInfo>) -> anyhow::Result<Self> {
        Ok(match source {
            Source::Udp(udp) => {
                let imu_port = info.map_or(IMU_PORT, |info| ports(info).1);
                Input::Udp {
                    lidar: open_udp(udp)?,
                    lidar_port: udp.bind.port(),
                    imu: open_imu_socket(udp, imu_port),
                    imu_run: 0,
                }
            }
            Source::Pcap(pcap) => {
                let (lidar, imu) = info.map_or((LIDAR_PORT, IMU_PORT), ports);
                Input::Pcap(Box::new(PcapInput::open(pcap, &[lidar, imu])?))
            }
            Source::Bag(bag) => {
                let lidar = info.map_or(LIDAR_PORT, |info| ports(info).0);
                Input::Bag(Box::new(BagInput::open(
                    bag,
                    BagPackets::OusterPacket,
                    lidar,
                )?))
            }
            Source::Sim(sim) => Input::Sim(Box::new(SimInput::open(sim)?)),
        })
    }

    fn next(&mut self, buf: &mut [u8], ctx: &mut Context) -> anyhow::Result<Next> {
        match self {
            Input::Udp {
                lidar,
                lidar_port,
                imu,
                imu_run,
            } => {
                // The IMU's queue first, without waiting: checked between lidar packets
                // (hundreds a second), or after a lidar receive's timeout when they stop;
                // at most IMU_RUN_MAX in a row. A broken IMU socket is dropped, not the
                // points.
                if let Some((socket, imu_port)) = imu.as_mut().filter(|_| *imu_run < IMU_RUN_MAX) {
                    match next_udp(socket, *imu_port, buf, ctx) {
                        Ok(next @ Next::Packet { .. }) => {
                            *imu_run += 1;
                            return Ok(next);
                        }
                        Ok(_) => {}
                        Err(e) => {
                            tracing::warn!(
                                "[{}] the IMU port stopped working ({e:#}); the points still come",
                                ctx.name()
                            );
                            *imu = None;
                        }
                    }
                }
                *imu_run = 0;
                next_udp(lidar, *lidar_port, buf, ctx)
            }
            Input::Pcap(pcap) => pcap.next(buf, ctx),
            Input::Bag(bag) => bag.next(buf, ctx),
            Input::Sim(sim) => sim.next(buf, ctx),
        }
    }

    fn foreign_packets(&self) -> u64 {
        match self {
            Input::Udp { lidar, imu, .. } => {
                lidar.from_others + imu.as_ref().map_or(0, |(imu, _)| imu.from_others)
            }
            _ => 0,
        }
    }

    /// Live input: counts and reports what the kernel dropped for a full buffer.
    fn count_kernel_drops(&mut self, ctx: &mut Context, now_ns: u64) {
        if let Input::Udp { lidar, imu, .. } = self {
            crate::udp::count_kernel_drops(lidar, ctx, now_ns);
            if let Some((imu, _)) = imu {
                crate::udp::count_kernel_drops(imu, ctx, now_ns);
            }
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
    /// The next IMU packet's index (100 Hz, on the lidar columns' clock).
    imu_index: u64,
    /// The capture time of the last lidar packet sent: IMU packets up to it go first.
    last_capture_ns: Option<u64>,
    /// When that packet is due (a replay reads ahead): its IMU packets go out then.
    last_due_ns: Option<u64>,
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
            imu_index: 0,
            last_capture_ns: None,
            last_due_ns: None,
        })
    }

    fn next(&mut self, buf: &mut [u8], ctx: &mut Context) -> anyhow::Result<Next> {
        // The IMU's packets (every 10 ms) between lidar packets (every 1.6 ms): each goes
        // out right after the first lidar packet later than it, so at most one lidar
        // packet period (1.6 ms) late; its stamps carry its own time.
        let imu_ns = self.simulator.imu_time_ns(self.imu_index);
        if self.last_capture_ns.is_some_and(|last| imu_ns <= last) {
            self.imu_index += 1;
            let mut packet = [0u8; lidarflow_sim::OUSTER_IMU_PACKET_BYTES];
            self.simulator.imu_packet(imu_ns, &mut packet);
            let len = packet.len().min(buf.len());
            buf[..len].copy_from_slice(&packet[..len]);
            return Ok(Next::Packet {
                len,
                host_time_ns: imu_ns,
                port: IMU_PORT,
                due_ns: self.last_due_ns,
            });
        }
        let stamp = self
            .simulator
            .next_packet(&mut self.packet, &mut self.truth)
            .context("the simulator's packet buffer")?;
        if self.end_epoch_ns.is_some_and(|end| stamp.capture_ns > end) {
            return Ok(Next::End);
        }
        let len = self.packet.len().min(buf.len());
        buf[..len].copy_from_slice(&self.packet[..len]);
        self.last_capture_ns = Some(stamp.capture_ns);
        let Ok(due_ns) = due_ahead(ctx, &mut self.pacer, self.start_ns, stamp.capture_ns) else {
            return Ok(Next::Idle);
        };
        self.last_due_ns = due_ns;
        Ok(Next::Packet {
            len,
            host_time_ns: stamp.capture_ns,
            port: LIDAR_PORT,
            due_ns,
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
    let ouster = Ouster::new(stage.params::<OusterParams>()?);
    Ok(lidarflow_node::run_source(stage.as_mut(), ouster)?)
}
