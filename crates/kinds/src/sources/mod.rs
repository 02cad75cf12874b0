//! Packet sources shared by the sensor kinds (`velodyne`, `ouster`): live UDP, a
//! paced pcap or ROS 2 bag replay, and the pacing helpers the simulators use.

mod cloud;
mod params;
pub(crate) use cloud::send_cloud;
pub use params::*;

use std::fs::File;
use std::io::BufReader;
use std::path::Path;
use std::time::Duration;

use anyhow::Context as _;
use lidarflow_pcap::{Filter, Pacer, Reader};
use lidarflow_profile::clock::monotonic_ns;

use lidarflow_cloud::{frame_flags, FrameHeader, Point, PointSink};
use lidarflow_node::{BoxError, Context, Frames, Produced, WAKE_CHECK};

use crate::udp::{Datagram, UdpInput};

/// Room for any UDP datagram a sensor could send, so nothing is ever truncated.
pub(crate) const DATAGRAM_BYTES: usize = 65_536;

/// What the next read from a source gave.
pub(crate) enum Next {
    /// A datagram of `len` bytes at the start of the buffer, at `host_time_ns` (ns
    /// since the epoch: capture time for pcap and sim, receive time for udp).
    /// `port` is the datagram's destination port.
    Packet {
        len: usize,
        host_time_ns: u64,
        port: u16,
        /// A replay's packet: when it is due (monotonic ns), which may still be up to
        /// [`DECODE_AHEAD`] away; `None` for a live packet or `speed = "max"`.
        due_ns: Option<u64>,
    },
    /// Nothing yet (a receive timed out, or a foreign packet was dropped).
    Idle,
    /// The source ended (a pcap without `loop`, a sim with `seconds`).
    End,
}

pub(crate) fn open_udp(udp: &UdpSource) -> anyhow::Result<UdpInput> {
    let (input, warning) = UdpInput::open(
        udp.bind,
        udp.recv_buffer_bytes,
        udp.multicast_group,
        udp.sensor_address,
        udp.sensor_port,
    )?;
    if let Some(warning) = warning {
        tracing::warn!("lidarflow: {warning}");
    }
    Ok(input)
}

/// The next datagram of a live UDP source, stamped with its receive time, as a packet
/// for `port`; one from another sender is counted, logged (rate-limited) and skipped.
pub(crate) fn next_udp(
    udp: &mut UdpInput,
    port: u16,
    buf: &mut [u8],
    ctx: &mut Context,
) -> anyhow::Result<Next> {
    Ok(match udp.recv(buf)? {
        Datagram::Packet { len, .. } => Next::Packet {
            len,
            host_time_ns: lidarflow_profile::clock::realtime_ns(),
            port,
            due_ns: None,
        },
        Datagram::Timeout => Next::Idle,
        Datagram::Foreign { from } => {
            crate::udp::refused_sender(udp, from, ctx);
            Next::Idle
        }
    })
}

/// How far ahead of its recorded time a replayed packet may be read and decoded. The
/// frame it completes still goes out on time: the sink waits until that packet is due
/// ([`ShmSink::paced`]). So a replay naps once or twice per frame, not once per packet
/// (a VLP-16 replay's 75 naps per frame: bench/pacing measured 8.4x less CPU per frame).
pub(crate) const DECODE_AHEAD: Duration = Duration::from_millis(100);

/// The node is stopping (a signal came during a nap).
pub(crate) struct Stopping;

/// When the packet captured at `capture_ns` is due on a replay's clock (its `pacer`,
/// started at monotonic `start_ns`), after napping until it is due if that is more than
/// [`DECODE_AHEAD`] away; `None`: at once (`speed = "max"`).
pub(crate) fn due_ahead(
    ctx: &mut Context,
    pacer: &mut Pacer,
    start_ns: u64,
    capture_ns: u64,
) -> Result<Option<u64>, Stopping> {
    let Some(due) = pacer.due_after(capture_ns) else {
        return Ok(None);
    };
    let due_ns = start_ns.saturating_add(lidarflow_graph::duration_ns(due));
    let horizon_ns = monotonic_ns().saturating_add(lidarflow_graph::duration_ns(DECODE_AHEAD));
    if due_ns > horizon_ns && !sleep_until(ctx, due_ns) {
        return Err(Stopping);
    }
    Ok(Some(due_ns))
}

/// Waits until the packet captured at `capture_ns` is due on a replay's clock (its
/// `pacer`, started at monotonic `start_ns`); false when the node is stopping.
pub(crate) fn wait_until_due(
    ctx: &mut Context,
    pacer: &mut Pacer,
    start_ns: u64,
    capture_ns: u64,
) -> bool {
    match pacer.due_after(capture_ns) {
        Some(due) => sleep_until(
            ctx,
            start_ns.saturating_add(lidarflow_graph::duration_ns(due)),
        ),
        None => true,
    }
}

/// Sleeps until `due_ns` (monotonic) in naps short enough to notice SIGTERM; false
/// when the node is stopping.
pub(crate) fn sleep_until(ctx: &mut Context, due_ns: u64) -> bool {
    loop {
        let now = monotonic_ns();
        ctx.tick(now);
        if ctx.stopping() {
            return false;
        }
        if now >= due_ns {
            return true;
        }
        let nap = Duration::from_nanos(due_ns - now).min(WAKE_CHECK);
        if !ctx.nap(nap) {
            return false;
        }
    }
}

pub(crate) fn pacer_speed(speed: Speed) -> anyhow::Result<lidarflow_pcap::Speed> {
    Ok(match speed {
        Speed::Max => lidarflow_pcap::Speed::MAX,
        Speed::Factor(f) => lidarflow_pcap::Speed::factor(f)?,
    })
}

/// When a replay starts (monotonic): at the graph's shared replay start when `run` set
/// one (several captures of one drive then replay side by side, see
/// `REPLAY_START_ENV`), else now. A source that came up after that start replays late
/// by as much, which is logged.
pub(crate) fn replay_start(path: &Path) -> u64 {
    let now = monotonic_ns();
    match lidarflow_node::spec::replay_start_ns() {
        Some(start) if start >= now => start,
        Some(start) => {
            tracing::warn!(
                "lidarflow: the replay of {} starts {:.2} s after the graph's shared replay \
                 start (the node was slow to come up): it runs that far behind the other \
                 sources",
                path.display(),
                (now - start) as f64 / 1e9
            );
            now
        }
        None => now,
    }
}

/// A capture replayed at its recorded pace (or a multiple, or as fast as possible).
pub(crate) struct PcapInput {
    source: PcapSource,
    /// Destination ports delivered; datagrams to other ports are skipped.
    ports: Vec<u16>,
    reader: Reader<BufReader<File>>,
    pacer: Pacer,
    start_ns: u64,
}

impl PcapInput {
    /// Opens the capture; only datagrams to `ports` are delivered.
    pub(crate) fn open(source: &PcapSource, ports: &[u16]) -> anyhow::Result<Self> {
        Ok(Self {
            source: source.clone(),
            ports: ports.to_vec(),
            reader: open_capture(&source.path)?,
            pacer: Pacer::new(pacer_speed(source.speed)?),
            start_ns: replay_start(&source.path),
        })
    }

    /// The next datagram to one of the ports, paced.
    pub(crate) fn next(&mut self, buf: &mut [u8], ctx: &mut Context) -> anyhow::Result<Next> {
        let filter = Filter::ANY;
        let packet = match self.reader.next_udp(&filter) {
            Some(Ok(packet)) => packet,
            Some(Err(e)) => {
                // Every packet before the damage was delivered; say where it is.
                return Err(e).with_context(|| format!("capture {}", self.source.path.display()));
            }
            None if self.source.looping => {
                self.reader = open_capture(&self.source.path)?;
                self.pacer = Pacer::new(pacer_speed(self.source.speed)?);
                self.start_ns = monotonic_ns();
                return Ok(Next::Idle);
            }
            None => return Ok(Next::End),
        };
        let port = packet.dst.port();
        if !self.ports.contains(&port) {
            return Ok(Next::Idle);
        }
        let len = packet.payload.len().min(buf.len());
        buf[..len].copy_from_slice(&packet.payload[..len]);
        let host_time_ns = packet.timestamp_ns;
        let Ok(due_ns) = due_ahead(ctx, &mut self.pacer, self.start_ns, host_time_ns) else {
            return Ok(Next::Idle);
        };
        Ok(Next::Packet {
            len,
            host_time_ns,
            port,
            due_ns,
        })
    }
}

/// The packet messages a bag's topic must hold for a sensor kind.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum BagPackets {
    /// `velodyne_msgs/msg/VelodyneScan`: a revolution's packets, each with its stamp.
    VelodyneScan,
    /// Ouster `PacketMsg`: one lidar packet, at the message's receive time.
    OusterPacket,
}

impl BagPackets {
    fn type_names(self) -> &'static [&'static str] {
        match self {
            Self::VelodyneScan => &[lidarflow_ros2msg::packets::VELODYNE_SCAN],
            Self::OusterPacket => &lidarflow_ros2msg::packets::OUSTER_PACKET,
        }
    }
}

/// An error when a bag topic's type (known at once for a `.db3`, with the first
/// message for an `.mcap`) is none of `wanted`, with a hint when it holds what another
/// kind reads. The graph's to fix: a `ConfigError` stops the graph (status 2) rather
/// than restarting a node that would fail again.
pub(crate) fn check_topic_type(
    reader: &lidarflow_rosbag::TopicReader,
    topic: &str,
    wanted: &[&str],
) -> Result<(), lidarflow_node::ConfigError> {
    const POINT_CLOUD2: &str = lidarflow_ros2msg::rmw_zenoh::POINT_CLOUD2.name;
    let Some(found) = reader.type_name() else {
        return Ok(());
    };
    if wanted.contains(&found) {
        return Ok(());
    }
    let packets = found.ends_with("VelodyneScan") || found.ends_with("PacketMsg");
    let hint = if found == POINT_CLOUD2 {
        " (clouds, not packets: a `bag` node plays a PointCloud2 topic)"
    } else if packets && wanted.contains(&POINT_CLOUD2) {
        " (packets: a velodyne or ouster node with `source = \"bag://...\"` decodes them)"
    } else {
        ""
    };
    Err(lidarflow_node::ConfigError::new(format!(
        "bag {}: topic {topic} holds {found}, not {}{hint}",
        reader.path().display(),
        wanted.join(" or ")
    )))
}

/// The packets inside a ROS 2 bag's packet messages, in order, each with its time (a
/// VelodyneScan packet's own stamp; an Ouster message's receive time). The storage
/// libraries hand each bag message out as a new buffer: one allocation per message (a
/// VelodyneScan holds a revolution), none per packet.
pub struct BagPacketReader {
    path: std::path::PathBuf,
    topic: String,
    kind: BagPackets,
    reader: lidarflow_rosbag::TopicReader,
    /// The message being delivered, and its packets' (time, start, length) still to go.
    message: Vec<u8>,
    packets: std::collections::VecDeque<(u64, usize, usize)>,
    /// Messages read, for the errors.
    messages: u64,
    /// Packets handed out since the bag was (re)opened.
    packets_out: u64,
    /// Messages that were not `kind`'s (skipped), and why the last one was not.
    unreadable: u64,
    last_unreadable: String,
}

impl BagPacketReader {
    /// Opens `topic` of the bag at `path`, whose messages must be `kind`'s.
    pub fn open(path: &Path, topic: &str, kind: BagPackets) -> anyhow::Result<Self> {
        let reader = BagPacketReader {
            path: path.to_path_buf(),
            topic: topic.to_string(),
            kind,
            reader: lidarflow_rosbag::TopicReader::open(path, topic)?,
            message: Vec::new(),
            packets: std::collections::VecDeque::new(),
            messages: 0,
            packets_out: 0,
            unreadable: 0,
            last_unreadable: String::new(),
        };
        reader.check_type()?;
        Ok(reader)
    }

    /// Messages skipped because they were not readable packet messages, and why the
    /// last one was not.
    pub fn unreadable(&self) -> (u64, &str) {
        (self.unreadable, &self.last_unreadable)
    }

    /// An error when the topic's type is not the packets this kind decodes.
    fn check_type(&self) -> Result<(), lidarflow_node::ConfigError> {
        check_topic_type(&self.reader, &self.topic, self.kind.type_names())
    }

    /// Reads the next message's packets; false at the end of the bag.
    fn refill(&mut self) -> anyhow::Result<bool> {
        let Some(message) = self.reader.next_message()? else {
            return Ok(false);
        };
        if self.messages == 0 {
            self.check_type()?;
        }
        self.messages += 1;
        self.message = message.data;
        self.packets.clear();
        // Each packet as its offset in the message (the decoders borrow from it).
        let base = self.message.as_ptr() as usize;
        let decoded =
            match self.kind {
                BagPackets::VelodyneScan => lidarflow_ros2msg::decode_velodyne_scan(&self.message)
                    .map(|scan| {
                        for p in &scan.packets {
                            let start = p.data.as_ptr() as usize - base;
                            self.packets.push_back((p.stamp_ns, start, p.data.len()));
                        }
                    }),
                BagPackets::OusterPacket => lidarflow_ros2msg::decode_ouster_packet(&self.message)
                    .map(|buf| {
                        let start = buf.as_ptr() as usize - base;
                        self.packets.push_back((message.time_ns, start, buf.len()));
                    }),
            };
        if let Err(e) = decoded {
            // Skipped, counted: the packets around it still decode.
            self.unreadable += 1;
            self.last_unreadable = format!(
                "bag {}: message {} of {} is not a {}: {e}",
                self.reader.path().display(),
                self.messages,
                self.topic,
                self.kind.type_names()[0]
            );
        }
        Ok(true)
    }

    /// The next packet's time, without taking it; `None` at the end of the bag.
    fn peek(&mut self) -> anyhow::Result<Option<u64>> {
        while self.packets.is_empty() {
            if !self.refill()? {
                return Ok(None);
            }
        }
        Ok(self.packets.front().map(|p| p.0))
    }

    /// The next packet and its time; `None` at the end of the bag.
    pub fn next_packet(&mut self) -> anyhow::Result<Option<(u64, &[u8])>> {
        if self.peek()?.is_none() {
            return Ok(None);
        }
        let Some((time_ns, start, len)) = self.packets.pop_front() else {
            return Ok(None);
        };
        self.packets_out += 1;
        Ok(Some((time_ns, &self.message[start..start + len])))
    }

    /// Starts again from the first message.
    fn rewind(&mut self) -> anyhow::Result<()> {
        *self = Self::open(&self.path, &self.topic, self.kind)?;
        Ok(())
    }
}

/// A ROS 2 bag's packets replayed at their recorded pace (or a multiple, or as fast as
/// possible), each delivered as if it came off the wire to `port`.
pub(crate) struct BagInput {
    source: BagSource,
    port: u16,
    packets: BagPacketReader,
    pacer: Pacer,
    start_ns: u64,
    /// Unreadable messages already counted as bad packets.
    unreadable_reported: u64,
}

impl BagInput {
    /// Opens the bag's topic; its packets are delivered as datagrams to `port`.
    pub(crate) fn open(source: &BagSource, kind: BagPackets, port: u16) -> anyhow::Result<Self> {
        Ok(Self {
            source: source.clone(),
            port,
            packets: BagPacketReader::open(&source.path, &source.topic, kind)?,
            pacer: Pacer::new(pacer_speed(source.speed)?),
            start_ns: replay_start(&source.path),
            unreadable_reported: 0,
        })
    }

    /// The next packet, paced.
    pub(crate) fn next(&mut self, buf: &mut [u8], ctx: &mut Context) -> anyhow::Result<Next> {
        let peeked = self.packets.peek()?;
        let (unreadable, why) = self.packets.unreadable();
        if unreadable > self.unreadable_reported {
            ctx.recorder
                .bad_packets(unreadable - self.unreadable_reported);
            ctx.log_limited(&format_args!("skipped {why}"));
            self.unreadable_reported = unreadable;
        }
        let Some(host_time_ns) = peeked else {
            // A pass that gave no packet would loop forever: end.
            if !self.source.looping || self.packets.packets_out == 0 {
                return Ok(Next::End);
            }
            self.packets.rewind()?;
            self.unreadable_reported = 0;
            self.pacer = Pacer::new(pacer_speed(self.source.speed)?);
            self.start_ns = monotonic_ns();
            return Ok(Next::Idle);
        };
        let Ok(due_ns) = due_ahead(ctx, &mut self.pacer, self.start_ns, host_time_ns) else {
            return Ok(Next::Idle);
        };
        let Some((_, packet)) = self.packets.next_packet()? else {
            return Ok(Next::End);
        };
        let len = packet.len().min(buf.len());
        buf[..len].copy_from_slice(&packet[..len]);
        Ok(Next::Packet {
            len,
            host_time_ns,
            port: self.port,
            due_ns,
        })
    }
}

/// The read buffer of a capture: the reader asks for a record header, then its body
/// (two small reads per packet); 1 MiB makes that one system call per ~800 VLP-16
/// packets instead of one per ~6 with the default 8 KiB.
const CAPTURE_READ_BYTES: usize = 1 << 20;

/// Opens a capture for reading, with a message that names the file.
pub fn open_capture(path: &Path) -> anyhow::Result<Reader<BufReader<File>>> {
    let file =
        File::open(path).with_context(|| format!("cannot open the capture {}", path.display()))?;
    Reader::new(BufReader::with_capacity(CAPTURE_READ_BYTES, file))
        .with_context(|| format!("capture {}", path.display()))
}

/// A sensor driver's points, written straight into the SDK's loaned frames: one
/// [`PointSink`] for every driver, and each sensor kind implements its driver's
/// `FrameSink` (`finish`) on it. Lives for one decoder call.
pub(crate) struct ShmSink<'a, 'p> {
    pub ctx: &'a mut Context,
    pub frames: &'a mut Frames<'p>,
    /// When the packet being decoded arrived (monotonic ns).
    received_ns: u64,
    /// A replay's packet read ahead: a frame it completes waits until then to go out.
    due_ns: Option<u64>,
    /// The node's `frames`: stop after sending this many.
    frame_limit: Option<u64>,
    /// The node has a `mount`: its frames are flagged [`frame_flags::ROBOT_FRAME`].
    robot_frame: bool,
}

/// What a driver knows of a finished frame, in the terms of a [`FrameHeader`].
pub(crate) struct FrameDone {
    pub sequence: u64,
    pub first_point_ns: u64,
    pub last_point_ns: u64,
    pub partial: bool,
    pub overflow_points: u64,
}

impl<'a, 'p> ShmSink<'a, 'p> {
    /// A sink for the packet that arrived at `received_ns`, sending up to `frame_limit`
    /// frames in all, in the robot frame when `robot_frame` (the node has a `mount`).
    pub fn new(
        ctx: &'a mut Context,
        frames: &'a mut Frames<'p>,
        frame_limit: Option<u64>,
        received_ns: u64,
        robot_frame: bool,
    ) -> Self {
        Self {
            robot_frame,
            ctx,
            frames,
            received_ns,
            due_ns: None,
            frame_limit,
        }
    }

    /// The sink of a replay's packet due at `due_ns` (monotonic, see [`due_ahead`]): it
    /// counts as received then, and a frame it completes is sent no earlier.
    pub fn paced(mut self, due_ns: Option<u64>) -> Self {
        if let Some(due) = due_ns {
            self.received_ns = due;
            self.due_ns = Some(due);
        }
        self
    }

    /// Sends the frame filled so far; `hint` says which settings size the topic.
    pub fn send(&mut self, frame: &FrameDone, hint: &str) {
        if limit_reached(self.frames, self.frame_limit) {
            // Frames the decoder flushes after the limit (the capture's last, partial
            // one) are not sent.
            self.frames.discard();
            return;
        }
        if let Some(due) = self.due_ns {
            // A stop during the wait still sends the frame: it is complete.
            let _ = sleep_until(self.ctx, due);
        }
        *self.frames.header_mut() = FrameHeader {
            sequence: frame.sequence,
            first_point_ns: frame.first_point_ns,
            last_point_ns: frame.last_point_ns,
            flags: (if frame.partial {
                frame_flags::PARTIAL
            } else {
                0
            }) | (if self.robot_frame {
                frame_flags::ROBOT_FRAME
            } else {
                0
            }),
            ..FrameHeader::default()
        };
        self.frames.send(self.ctx, self.received_ns);
        if frame.overflow_points > 0 {
            self.ctx.log_limited(&format_args!(
                "frame {} had {} more points than the topic holds ({}); {hint}",
                frame.sequence,
                frame.overflow_points,
                self.frames.max_points()
            ));
        }
    }
}

/// A sensor kind's opened input and decoder (`velodyne`, `ouster`), driven by [`Sensor`].
pub(crate) trait SensorRun: Sized {
    /// The kind's parameters.
    type Params;
    /// The node's `frames`.
    fn frame_limit(params: &Self::Params) -> Option<u64>;
    /// Opens the input and the decoder.
    fn open(ctx: &Context, params: &Self::Params) -> anyhow::Result<Self>;
    /// Decodes the next packet, sending each frame it completes.
    fn step(
        &mut self,
        ctx: &mut Context,
        frames: &mut Frames<'_>,
        frame_limit: Option<u64>,
    ) -> anyhow::Result<Produced>;
    /// Logs the decoder's totals when the node stops.
    fn finish(&self, ctx: &mut Context);
}

/// A sensor source: its input and decoder are opened at the first call, once its
/// consumers are connected, so a replay's clock starts then and a live socket holds no
/// packets from before; each call decodes one packet (a frame it completes is sent at
/// once, and the packet's remaining points start the next).
pub(crate) struct Sensor<'g, R: SensorRun> {
    params: &'g R::Params,
    running: Option<R>,
}

impl<'g, R: SensorRun> Sensor<'g, R> {
    /// The source of a node with `params`.
    pub(crate) fn new(params: &'g R::Params) -> Self {
        Self {
            params,
            running: None,
        }
    }
}

impl<R: SensorRun> lidarflow_node::Source for Sensor<'_, R> {
    fn produce(
        &mut self,
        ctx: &mut Context,
        frames: &mut Frames<'_>,
    ) -> Result<Produced, BoxError> {
        let frame_limit = R::frame_limit(self.params);
        if limit_reached(frames, frame_limit) {
            return Ok(Produced::End);
        }
        let running = match &mut self.running {
            Some(running) => running,
            None => self
                .running
                .insert(R::open(ctx, self.params).map_err(stage_error)?),
        };
        running.step(ctx, frames, frame_limit).map_err(stage_error)
    }

    fn finish(&mut self, ctx: &mut Context) {
        if let Some(running) = &self.running {
            running.finish(ctx);
        }
    }
}

/// A source's error as the SDK's: a [`lidarflow_node::ConfigError`] inside stays one,
/// so the node exits 2 and the graph stops (anyhow's own conversion would box it in a
/// wrapper the SDK cannot see through, and the node would be restarted in a loop).
fn stage_error(error: anyhow::Error) -> BoxError {
    match error.downcast::<lidarflow_node::ConfigError>() {
        Ok(config) => Box::new(config),
        Err(other) => other.into(),
    }
}

/// True once a node's `frames` (`frame_limit`) have been sent: the source has ended.
pub(crate) fn limit_reached(frames: &Frames<'_>, frame_limit: Option<u64>) -> bool {
    frame_limit.is_some_and(|limit| frames.sent() >= limit)
}

/// The one point path of every sensor kind: points go in place into the loaned sample.
impl PointSink for ShmSink<'_, '_> {
    /// Appends one point; false when the frame is full or no sample could be loaned.
    fn push(&mut self, point: Point) -> bool {
        self.frames.push(point)
    }

    /// The rest of the loaned sample: a decoder that asks writes its points there.
    fn spare(&mut self) -> &mut [Point] {
        self.frames.spare_mut()
    }

    /// The first `n` points written into the last `spare` are part of the frame.
    fn commit(&mut self, n: usize) {
        self.frames.commit(n);
    }
}

/// Where a sensor node (`velodyne`, `ouster`) gets its packets; `None` for other kinds.
pub fn of(kind: &lidarflow_graph::NodeKind) -> Option<&Source> {
    let velodyne = kind
        .get::<crate::velodyne::VelodyneParams>()
        .map(|p| &p.source);
    velodyne.or_else(|| kind.get::<crate::ouster::OusterParams>().map(|p| &p.source))
}

/// The nodes upstream of node `id` (itself included), each once, in graph order.
pub fn upstream(
    graph: &lidarflow_graph::Graph,
    id: lidarflow_graph::NodeId,
) -> impl Iterator<Item = &lidarflow_graph::Node> {
    let mut seen = vec![false; graph.nodes.len()];
    let mut todo = vec![id];
    while let Some(at) = todo.pop() {
        let Some(node) = graph.nodes.get(usize::from(at)) else {
            continue;
        };
        if std::mem::replace(&mut seen[usize::from(at)], true) {
            continue;
        }
        todo.extend(node.inputs.iter().copied());
    }
    graph.nodes.iter().filter(move |n| seen[usize::from(n.id)])
}

/// The mounted sensors upstream of node `id` (itself included), each once, in graph
/// order: their node names (the frame ids of their own frames) and mounts, for the
/// sinks that publish the robot -> sensor transforms.
pub fn mounts_upstream(
    graph: &lidarflow_graph::Graph,
    id: lidarflow_graph::NodeId,
) -> Vec<(String, lidarflow_cloud::Mount)> {
    upstream(graph, id)
        .filter_map(|n| {
            let mount = n
                .kind
                .get::<crate::velodyne::VelodyneParams>()
                .and_then(|p| p.mount)
                .or_else(|| {
                    n.kind
                        .get::<crate::ouster::OusterParams>()
                        .and_then(|p| p.mount)
                });
            mount.map(|m| (n.name.clone(), m))
        })
        .collect()
}
