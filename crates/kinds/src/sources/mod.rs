//! Packet sources shared by the sensor kinds (`velodyne`, `ouster`): live UDP, a
//! paced pcap replay, and the pacing helpers the simulators use.

mod params;
pub use params::*;

use std::fs::File;
use std::io::BufReader;
use std::path::Path;
use std::time::Duration;

use anyhow::Context;
use lidarflow_pcap::{Filter, Pacer, Reader};
use lidarflow_profile::clock::monotonic_ns;

use lidarflow_bus::{FramePublisher, FrameWriter};
use lidarflow_cloud::{frame_flags, FrameHeader, Point, PointSink};

use crate::udp::{Datagram, UdpInput};
use crate::Stage;
use lidarflow_node::WAKE_CHECK;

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
    stage: &mut Stage<'_>,
) -> anyhow::Result<Next> {
    Ok(match udp.recv(buf)? {
        Datagram::Packet { len, .. } => Next::Packet {
            len,
            host_time_ns: lidarflow_profile::clock::realtime_ns(),
            port,
        },
        Datagram::Timeout => Next::Idle,
        Datagram::Foreign { from } => {
            crate::udp::refused_sender(udp, from, stage);
            Next::Idle
        }
    })
}

/// Waits until the packet captured at `capture_ns` is due on a replay's clock (its
/// `pacer`, started at monotonic `start_ns`); false when the node is stopping.
pub(crate) fn wait_until_due(
    stage: &mut Stage<'_>,
    pacer: &mut Pacer,
    start_ns: u64,
    capture_ns: u64,
) -> bool {
    match pacer.due_after(capture_ns) {
        Some(due) => sleep_until(
            stage,
            start_ns.saturating_add(lidarflow_graph::duration_ns(due)),
        ),
        None => true,
    }
}

/// Sleeps until `due_ns` (monotonic) in naps short enough to notice SIGTERM; false
/// when the node is stopping.
pub(crate) fn sleep_until(stage: &mut Stage<'_>, due_ns: u64) -> bool {
    loop {
        let now = monotonic_ns();
        stage.tick(now);
        if stage.stopping() {
            return false;
        }
        if now >= due_ns {
            return true;
        }
        let nap = Duration::from_nanos(due_ns - now).min(WAKE_CHECK);
        if !stage.nap(nap) {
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
            start_ns: monotonic_ns(),
        })
    }

    /// The next datagram to one of the ports, paced.
    pub(crate) fn next(&mut self, buf: &mut [u8], stage: &mut Stage<'_>) -> anyhow::Result<Next> {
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
        if !wait_until_due(stage, &mut self.pacer, self.start_ns, host_time_ns) {
            return Ok(Next::Idle);
        }
        Ok(Next::Packet {
            len,
            host_time_ns,
            port,
        })
    }
}

/// Opens a capture for reading, with a message that names the file.
pub fn open_capture(path: &Path) -> anyhow::Result<Reader<BufReader<File>>> {
    let file =
        File::open(path).with_context(|| format!("cannot open the capture {}", path.display()))?;
    Reader::new(BufReader::new(file)).with_context(|| format!("capture {}", path.display()))
}

/// Writes a sensor driver's points straight into a loaned shared-memory frame: one
/// [`PointSink`] for every driver, and each sensor kind implements its driver's
/// `FrameSink` (`finish`) on it.
pub(crate) struct ShmSink<'a, 'g> {
    pub stage: &'a mut Stage<'g>,
    pub publisher: &'a FramePublisher,
    pub writer: Option<FrameWriter<'a>>,
    /// When the packet being decoded arrived (monotonic ns).
    pub received_ns: u64,
    /// A loan failed for the current frame (reported once per frame).
    pub loan_failed: bool,
    /// The node's `frames`: stop after sending this many.
    frame_limit: Option<u64>,
    /// Frames sent so far.
    frames_sent: u64,
}

/// What a driver knows of a finished frame, in the terms of a [`FrameHeader`].
pub(crate) struct FrameDone {
    pub sequence: u64,
    pub first_point_ns: u64,
    pub last_point_ns: u64,
    pub partial: bool,
    pub overflow_points: u64,
}

impl<'a, 'g> ShmSink<'a, 'g> {
    /// A sink publishing through `publisher`, up to `frame_limit` frames.
    pub fn new(
        stage: &'a mut Stage<'g>,
        publisher: &'a FramePublisher,
        frame_limit: Option<u64>,
    ) -> Self {
        Self {
            stage,
            publisher,
            writer: None,
            received_ns: 0,
            loan_failed: false,
            frame_limit,
            frames_sent: 0,
        }
    }

    /// True once the node's `frames` have been sent: the source has ended.
    pub fn limit_reached(&self) -> bool {
        self.frame_limit
            .is_some_and(|limit| self.frames_sent >= limit)
    }

    /// Loans the frame being filled if none is; false (said once per frame) when the
    /// topic has no free sample.
    pub fn loan(&mut self) -> bool {
        if self.writer.is_some() {
            return true;
        }
        match self.publisher.loan_frame() {
            Ok(writer) => {
                self.writer = Some(writer);
                true
            }
            Err(e) => {
                if !self.loan_failed {
                    self.stage.frame_failed(&e);
                    self.loan_failed = true;
                }
                false
            }
        }
    }

    /// Sends the frame filled so far; `hint` says which settings size the topic.
    pub fn send(&mut self, frame: &FrameDone, hint: &str) {
        self.loan_failed = false;
        if !self.loan() {
            return;
        }
        let Some(writer) = self.writer.take() else {
            return;
        };
        if self.limit_reached() {
            // Frames the decoder flushes after the limit (the capture's last, partial
            // one) are not sent.
            return;
        }
        self.frames_sent += 1;
        let complete_ns = monotonic_ns();
        let header = FrameHeader {
            sequence: frame.sequence,
            first_point_ns: frame.first_point_ns,
            last_point_ns: frame.last_point_ns,
            source_complete_ns: complete_ns,
            flags: if frame.partial {
                frame_flags::PARTIAL
            } else {
                0
            },
            ..FrameHeader::default()
        };
        self.stage.recorder.frame_in(frame.sequence);
        match writer.send(&header, self.received_ns) {
            Ok(sent) => {
                let done = sent.last_stamp().map_or(complete_ns, |s| s.published_ns);
                self.stage
                    .frame_done(self.received_ns, done, self.received_ns);
            }
            Err(e) => self.stage.frame_failed(&e),
        }
        if frame.overflow_points > 0 {
            self.stage.log_limited(&format_args!(
                "frame {} had {} more points than the topic holds ({}); {hint}",
                frame.sequence,
                frame.overflow_points,
                self.publisher.max_points()
            ));
        }
    }
}

/// The one point path of every sensor kind: points go in place into the loaned sample.
impl PointSink for ShmSink<'_, '_> {
    /// Appends one point; false when the frame is full or no sample could be loaned.
    fn push(&mut self, point: Point) -> bool {
        self.loan() && self.writer.as_mut().is_some_and(|w| w.push(point))
    }

    /// The rest of the loaned sample: a decoder that asks writes its points there.
    fn spare(&mut self) -> &mut [Point] {
        if !self.loan() {
            return &mut [];
        }
        match self.writer.as_mut() {
            Some(writer) => writer.spare_mut(),
            None => &mut [],
        }
    }

    /// The first `n` points written into the last `spare` are part of the frame.
    fn commit(&mut self, n: usize) {
        if let Some(writer) = self.writer.as_mut() {
            writer.commit(n);
        }
    }
}

/// Where a sensor node (`velodyne`, `ouster`) gets its packets; `None` for other kinds.
pub fn of(kind: &lidarflow_graph::NodeKind) -> Option<&Source> {
    let velodyne = kind
        .get::<crate::velodyne::VelodyneParams>()
        .map(|p| &p.source);
    velodyne.or_else(|| kind.get::<crate::ouster::OusterParams>().map(|p| &p.source))
}
