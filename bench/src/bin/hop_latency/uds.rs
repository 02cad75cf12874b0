//! The copying baseline: the same bytes over a Unix domain stream socket.
//!
//! A frame on the wire is a 32-byte header (payload length, sequence, the publisher's
//! monotonic stamps before and after it wrote the payload into its send buffer, all
//! u64 little endian) followed by the points, 24 bytes each, little endian, field by
//! field in `Point`'s order.

use std::io::{ErrorKind, Read, Write};
use std::os::linux::net::SocketAddrExt;
use std::os::unix::net::{SocketAddr, UnixListener, UnixStream};
use std::time::Instant;

use anyhow::{bail, Context, Result};
use lidarflow_cloud::Point;
use lidarflow_profile::clock::monotonic_ns;

use crate::child::{say_ready, IDLE_TIMEOUT};
use crate::ice::stamp_sequence;
use crate::record::{ChildReport, Recorder};
use crate::{Mode, Pacer, SubscribeArgs, POINT_BYTES};

/// Bytes of the frame header on the wire.
const HEADER_BYTES: usize = 32;

/// Offset of `time_offset_ns` inside an encoded point.
const TIME_OFFSET_AT: usize = 16;

/// Spins between two looks at the clock for the idle timeout in poll mode.
const SPINS_PER_CLOCK_CHECK: u32 = 4096;

/// The socket's address: Linux's abstract namespace, so no file is left behind.
fn address(name: &str) -> Result<SocketAddr> {
    SocketAddr::from_abstract_name(name.as_bytes())
        .with_context(|| format!("bad abstract socket name {name}"))
}

/// Binds the parent's listening socket before the child is started.
pub fn bind(name: &str) -> Result<UnixListener> {
    UnixListener::bind_addr(&address(name)?).with_context(|| format!("cannot bind @{name}"))
}

fn encode(points: &[Point]) -> Vec<u8> {
    let mut out = Vec::with_capacity(points.len() * POINT_BYTES);
    for p in points {
        out.extend_from_slice(&p.x.to_le_bytes());
        out.extend_from_slice(&p.y.to_le_bytes());
        out.extend_from_slice(&p.z.to_le_bytes());
        out.extend_from_slice(&p.intensity.to_le_bytes());
        out.push(p.ring);
        out.push(p.return_index);
        out.extend_from_slice(&p.time_offset_ns.to_le_bytes());
        out.extend_from_slice(&p.cluster.to_le_bytes());
        out.push(p.label);
        out.push(p.sensor);
    }
    out
}

fn time_offset_of(payload: &[u8], point: usize) -> Option<u32> {
    let at = point * POINT_BYTES + TIME_OFFSET_AT;
    let bytes: [u8; 4] = payload.get(at..at + 4)?.try_into().ok()?;
    Some(u32::from_le_bytes(bytes))
}

/// The parent's side: one accepted connection, the prepared payload, and the send
/// buffer the payload is written into for every frame.
pub struct Publisher {
    stream: UnixStream,
    points: Vec<Point>,
    /// The encoded points, stamped with each frame's sequence.
    source: Vec<u8>,
    /// Header and payload of the frame being sent: one `write_all` per frame.
    send: Vec<u8>,
}

impl Publisher {
    /// Accepts the child's connection (it connected before saying ready).
    pub fn accept(listener: &UnixListener, points: &[Point]) -> Result<Self> {
        let (stream, _) = listener.accept().context("accepting the subscriber")?;
        let source = encode(points);
        // Touched once here so the first frames do not pay the page faults.
        let send = vec![0x5Au8; HEADER_BYTES + source.len()];
        Ok(Self {
            stream,
            points: points.to_vec(),
            source,
            send,
        })
    }

    fn stamp(&mut self, sequence: u64) {
        stamp_sequence(&mut self.points, sequence);
        let last = self.points.len().saturating_sub(1);
        for index in [0, last] {
            let at = index * POINT_BYTES + TIME_OFFSET_AT;
            let stamp = self.points[index].time_offset_ns.to_le_bytes();
            self.source[at..at + 4].copy_from_slice(&stamp);
        }
    }

    /// Sends `total` frames, paced. The latency clock starts right before the payload
    /// is copied into the send buffer (the one write of the payload, as iceoryx2's copy
    /// into the loaned sample); a second stamp follows the copy; then one `write_all`
    /// hands header and payload to the kernel (blocking whenever the socket buffer is
    /// full until the child has read enough).
    pub fn run(&mut self, total: u64, pacer: &mut Pacer<'_>) -> Result<()> {
        for sequence in 0..total {
            pacer.wait_for_next()?;
            self.stamp(sequence);
            let start_ns = monotonic_ns();
            self.send[HEADER_BYTES..].copy_from_slice(&self.source);
            let written_ns = monotonic_ns();
            let header = &mut self.send[..HEADER_BYTES];
            header[0..8].copy_from_slice(&(self.source.len() as u64).to_le_bytes());
            header[8..16].copy_from_slice(&sequence.to_le_bytes());
            header[16..24].copy_from_slice(&start_ns.to_le_bytes());
            header[24..32].copy_from_slice(&written_ns.to_le_bytes());
            self.stream
                .write_all(&self.send)
                .with_context(|| format!("writing frame {sequence}"))?;
        }
        Ok(())
    }
}

/// What one attempt to fill a buffer ended with.
enum Fill {
    Full,
    /// The peer closed the connection before the first byte.
    Closed,
    /// Nonblocking: nothing arrived for [`IDLE_TIMEOUT`].
    Idle,
}

/// Reads exactly `buffer.len()` bytes. With `spin` (a nonblocking stream) it spins on
/// `WouldBlock`; a blocking stream reports `WouldBlock` when its read timeout passed.
fn fill(
    stream: &mut UnixStream,
    buffer: &mut [u8],
    spin: bool,
    last_frame: Instant,
) -> Result<Fill> {
    let mut filled = 0;
    let mut spins = 0u32;
    while filled < buffer.len() {
        match stream.read(&mut buffer[filled..]) {
            Ok(0) if filled == 0 => return Ok(Fill::Closed),
            Ok(0) => bail!("the publisher closed the socket mid-frame"),
            Ok(n) => filled += n,
            Err(e) if e.kind() == ErrorKind::Interrupted => {}
            Err(e) if spin && e.kind() == ErrorKind::WouldBlock => {
                std::hint::spin_loop();
                spins += 1;
                if spins >= SPINS_PER_CLOCK_CHECK {
                    spins = 0;
                    if filled == 0 && last_frame.elapsed() > IDLE_TIMEOUT {
                        return Ok(Fill::Idle);
                    }
                }
            }
            Err(e)
                if filled == 0
                    && matches!(e.kind(), ErrorKind::WouldBlock | ErrorKind::TimedOut) =>
            {
                return Ok(Fill::Idle)
            }
            Err(e) => return Err(e).context("reading the socket"),
        }
    }
    Ok(Fill::Full)
}

fn u64_at(header: &[u8; HEADER_BYTES], at: usize) -> u64 {
    let mut bytes = [0u8; 8];
    bytes.copy_from_slice(&header[at..at + 8]);
    u64::from_le_bytes(bytes)
}

/// The child's side: connects, says ready, reads frames into one preallocated buffer.
pub fn subscribe(args: &SubscribeArgs, mut recorder: Recorder) -> Result<ChildReport> {
    let mut stream = UnixStream::connect_addr(&address(&args.endpoint)?)
        .with_context(|| format!("cannot connect to @{}", args.endpoint))?;
    let spin = args.mode == Mode::Poll;
    let wait = match args.mode {
        Mode::Poll => {
            stream.set_nonblocking(true)?;
            "busy loop on a nonblocking read()"
        }
        _ => {
            stream.set_read_timeout(Some(IDLE_TIMEOUT))?;
            "blocking read()"
        }
    };
    let bytes = args.points * POINT_BYTES;
    // Touched once here so the first frames do not pay the page faults.
    let mut payload = vec![0xA5u8; bytes];
    let mut header = [0u8; HEADER_BYTES];
    let mut last_frame = Instant::now();
    say_ready()?;
    loop {
        match fill(&mut stream, &mut header, spin, last_frame)? {
            Fill::Full => {}
            Fill::Closed | Fill::Idle => break,
        }
        let len = u64_at(&header, 0) as usize;
        if len != bytes {
            bail!("frame of {len} bytes, expected {bytes}");
        }
        if !matches!(
            fill(&mut stream, &mut payload, spin, last_frame)?,
            Fill::Full
        ) {
            bail!("the payload stopped arriving mid-frame");
        }
        let now_ns = monotonic_ns();
        last_frame = Instant::now();
        let sequence = u64_at(&header, 8);
        let stamp = Some(sequence as u32);
        let ok = time_offset_of(&payload, 0) == stamp
            && time_offset_of(&payload, args.points - 1) == stamp;
        recorder.record(
            sequence,
            u64_at(&header, 16),
            u64_at(&header, 24),
            now_ns,
            ok,
        );
        if recorder.is_last(sequence) {
            break;
        }
    }
    Ok(recorder.finish(wait))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn encoded_points_are_24_bytes_with_the_time_offset_at_16() {
        let mut points = crate::ice::prepared_points(3);
        stamp_sequence(&mut points, 77);
        let bytes = encode(&points);
        assert_eq!(bytes.len(), 3 * POINT_BYTES);
        assert_eq!(time_offset_of(&bytes, 0), Some(77));
        assert_eq!(time_offset_of(&bytes, 1), Some(1));
        assert_eq!(time_offset_of(&bytes, 2), Some(77));
        assert_eq!(time_offset_of(&bytes, 3), None);
    }
}
