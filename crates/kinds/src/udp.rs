//! The live UDP input: one socket sized and filtered for a sensor's packet stream.
//!
//! Datagrams come in with `recvmmsg` (nix's safe wrapper), up to [`RECV_BATCH`] per
//! system call into slots allocated once: a burst the kernel queued while the node
//! decoded or published comes out in one call instead of one call each. Each is then
//! handed out alone, as before.

use std::io::Read;
use std::net::{Ipv4Addr, SocketAddr, SocketAddrV4, UdpSocket};
use std::os::fd::AsRawFd;
use std::time::Duration;

use anyhow::Context;
use nix::errno::Errno;
use nix::sys::socket::{recvmmsg, MsgFlags, MultiHeaders, SockaddrStorage};
use socket2::{Domain, Protocol, Socket, Type};
use std::io::IoSliceMut;

/// How long one receive waits before the caller checks for SIGTERM and sends stats.
pub const RECV_TIMEOUT: Duration = Duration::from_millis(100);

/// The most datagrams one `recvmmsg` takes.
pub const RECV_BATCH: usize = 16;

/// Bytes of one receive slot: the largest UDP payload.
const SLOT_BYTES: usize = 65_536;

/// Datagrams received in one `recvmmsg`, handed out one by one.
struct Batch {
    headers: MultiHeaders<SockaddrStorage>,
    /// [`RECV_BATCH`] slots of [`SLOT_BYTES`].
    slots: Vec<u8>,
    /// Per received datagram: its length and sender.
    received: [(usize, Option<SocketAddr>); RECV_BATCH],
    count: usize,
    next: usize,
}

impl Batch {
    fn new() -> Self {
        Batch {
            headers: MultiHeaders::preallocate(RECV_BATCH, None),
            slots: vec![0; RECV_BATCH * SLOT_BYTES],
            received: [(0, None); RECV_BATCH],
            count: 0,
            next: 0,
        }
    }

    /// Receives up to [`RECV_BATCH`] datagrams, waiting (the socket's timeout) for the
    /// first only; `Ok(false)` when none came.
    fn fill(&mut self, socket: &UdpSocket) -> std::io::Result<bool> {
        let Batch {
            headers,
            slots,
            received,
            count,
            next,
        } = self;
        let mut chunks = slots.chunks_exact_mut(SLOT_BYTES);
        let mut iovs: [[IoSliceMut<'_>; 1]; RECV_BATCH] =
            std::array::from_fn(|_| [IoSliceMut::new(chunks.next().unwrap_or_default())]);
        let flags = MsgFlags::MSG_WAITFORONE;
        match recvmmsg(socket.as_raw_fd(), headers, iovs.iter_mut(), flags, None) {
            Ok(results) => {
                let mut n = 0;
                for (slot, message) in received.iter_mut().zip(results) {
                    let from = message.address.and_then(|a| sender(&a));
                    *slot = (message.bytes, from);
                    n += 1;
                }
                (*count, *next) = (n, 0);
                Ok(n > 0)
            }
            Err(Errno::EAGAIN | Errno::EINTR | Errno::ETIMEDOUT) => Ok(false),
            Err(e) => Err(std::io::Error::from(e)),
        }
    }
}

/// A received datagram's IPv4 sender.
fn sender(address: &SockaddrStorage) -> Option<SocketAddr> {
    let v4 = address.as_sockaddr_in()?;
    Some(SocketAddr::V4(SocketAddrV4::new(v4.ip(), v4.port())))
}

/// The start-up warning for a UDP source without `sensor_address`: it takes datagrams
/// from any sender on `bind`. `example` is an address to suggest (a sensor's default).
pub fn any_sender_warning(bind: SocketAddrV4, example: &str) -> String {
    format!(
        "no sensor_address set: accepting packets from any sender on {bind}; \
         set sensor_address = \"{example}\" to drop others"
    )
}

/// How often the kernel's drop count of the socket is read: it is for the once-a-second
/// stats, and reading `/proc/net/udp` costs tens of microseconds.
const KERNEL_DROPS_PERIOD_NS: u64 = 1_000_000_000;

/// A bound UDP socket for one sensor.
pub struct UdpInput {
    socket: UdpSocket,
    sensor: Option<Ipv4Addr>,
    /// The sensor's source port, when `sensor_address` names one.
    sensor_port: Option<u16>,
    /// Datagrams from addresses other than the configured sensor, dropped.
    pub from_others: u64,
    /// The socket's inode, to find its line in `/proc/net/udp`.
    inode: Option<u64>,
    /// The kernel's drop count already returned by [`UdpInput::new_kernel_drops`].
    kernel_drops_seen: u64,
    /// When the drop count was last read, monotonic ns.
    kernel_drops_read_ns: Option<u64>,
    /// `/proc/net/udp`'s text, reused so the reads do not allocate.
    proc_text: String,
    /// The datagrams of the last `recvmmsg` not handed out yet.
    batch: Box<Batch>,
}

/// Counts a datagram `udp` refused for coming from `from`, not the configured
/// `sensor_address`, in the table's bad packets and a (rate-limited) log line.
pub fn refused_sender(udp: &UdpInput, from: SocketAddr, ctx: &mut lidarflow_node::Context) {
    ctx.recorder.bad_packets(1);
    ctx.log_limited(&format_args!(
        "packet from {from} refused: not the `sensor_address` ({} so far)",
        udp.from_others
    ));
}

/// What a receive found.
pub enum Datagram {
    /// A datagram of `len` bytes (at the start of the buffer) from the sensor.
    Packet {
        /// Its length, bytes.
        len: usize,
        /// Who sent it.
        from: SocketAddrV4,
    },
    /// Nothing arrived within [`RECV_TIMEOUT`].
    Timeout,
    /// A datagram from someone else (`from`), counted and dropped.
    Foreign {
        /// Its sender.
        from: SocketAddr,
    },
}

impl UdpInput {
    /// Binds `bind` with a receive buffer of `recv_buffer_bytes`, joins `multicast` if
    /// set, and keeps only datagrams from `sensor` (and its source port `sensor_port`)
    /// if set. Returns a warning when the
    /// kernel granted a smaller buffer than asked (raise `net.core.rmem_max`).
    pub fn open(
        bind: SocketAddrV4,
        recv_buffer_bytes: usize,
        multicast: Option<Ipv4Addr>,
        sensor: Option<Ipv4Addr>,
        sensor_port: Option<u16>,
    ) -> anyhow::Result<(Self, Option<String>)> {
        let socket = Socket::new(Domain::IPV4, Type::DGRAM, Some(Protocol::UDP))
            .context("cannot create a UDP socket")?;
        socket
            .set_reuse_address(true)
            .context("cannot set SO_REUSEADDR")?;
        socket
            .set_recv_buffer_size(recv_buffer_bytes)
            .context("cannot set the receive buffer size")?;
        // Linux reports twice the usable size it granted (it counts its bookkeeping).
        let granted = socket.recv_buffer_size().unwrap_or(0) / 2;
        let warning = (granted < recv_buffer_bytes).then(|| {
            format!(
                "the kernel granted a {granted}-byte UDP receive buffer instead of {recv_buffer_bytes}; \
                 packets may be lost under load (raise it: sysctl -w net.core.rmem_max={})",
                recv_buffer_bytes
            )
        });
        socket.bind(&SocketAddr::V4(bind).into()).with_context(|| {
            format!("cannot listen on udp://{bind} (is another program using the port?)")
        })?;
        if let Some(group) = multicast {
            socket
                .join_multicast_v4(&group, bind.ip())
                .with_context(|| format!("cannot join the multicast group {group}"))?;
        }
        socket
            .set_read_timeout(Some(RECV_TIMEOUT))
            .context("cannot set the receive timeout")?;
        let socket: UdpSocket = socket.into();
        let inode = socket_inode(&socket);
        Ok((
            Self {
                socket,
                sensor,
                sensor_port,
                from_others: 0,
                inode,
                kernel_drops_seen: 0,
                kernel_drops_read_ns: None,
                proc_text: String::with_capacity(64 << 10),
                batch: Box::new(Batch::new()),
            },
            warning,
        ))
    }

    /// Datagrams the kernel dropped for this socket since the last call because its
    /// receive buffer was full (the node fell behind); reads `/proc/net/udp` at most
    /// once a second, so call it as often as convenient. 0 where it cannot be read.
    pub fn new_kernel_drops(&mut self, now_ns: u64) -> u64 {
        if self
            .kernel_drops_read_ns
            .is_some_and(|at| now_ns.saturating_sub(at) < KERNEL_DROPS_PERIOD_NS)
        {
            return 0;
        }
        self.kernel_drops_read_ns = Some(now_ns);
        let Some(total) = self.kernel_drops() else {
            return 0;
        };
        let new = total.saturating_sub(self.kernel_drops_seen);
        self.kernel_drops_seen = total;
        new
    }

    /// The kernel's total drop count of this socket, from `/proc/net/udp`.
    fn kernel_drops(&mut self) -> Option<u64> {
        let inode = self.inode?;
        self.proc_text.clear();
        std::fs::File::open("/proc/net/udp")
            .ok()?
            .read_to_string(&mut self.proc_text)
            .ok()?;
        drops_of_inode(&self.proc_text, inode)
    }

    /// Waits up to [`RECV_TIMEOUT`] for one datagram into `buf` (the next of the last
    /// batch, or of a new one).
    pub fn recv(&mut self, buf: &mut [u8]) -> anyhow::Result<Datagram> {
        let batch = &mut self.batch;
        if batch.next == batch.count {
            match batch.fill(&self.socket) {
                Ok(true) => {}
                Ok(false) => return Ok(Datagram::Timeout),
                Err(e) => return Err(e).context("UDP receive failed"),
            }
        }
        let index = batch.next;
        batch.next += 1;
        let (received, sender) = batch.received[index];
        let len = received.min(buf.len()).min(SLOT_BYTES);
        buf[..len].copy_from_slice(&batch.slots[index * SLOT_BYTES..][..len]);
        match sender {
            Some(SocketAddr::V4(from))
                if self.sensor.is_none_or(|sensor| *from.ip() == sensor)
                    && self.sensor_port.is_none_or(|port| from.port() == port) =>
            {
                Ok(Datagram::Packet { len, from })
            }
            _ => {
                self.from_others += 1;
                Ok(Datagram::Foreign {
                    from: sender
                        .unwrap_or(SocketAddr::V4(SocketAddrV4::new(Ipv4Addr::UNSPECIFIED, 0))),
                })
            }
        }
    }

    /// This input, its receives returning [`Datagram::Timeout`] at once when nothing is
    /// queued instead of waiting [`RECV_TIMEOUT`]: a side stream checked between the
    /// main stream's packets (an Ouster's IMU port).
    pub fn nonblocking(self) -> anyhow::Result<Self> {
        self.socket
            .set_nonblocking(true)
            .context("cannot make the UDP socket non-blocking")?;
        Ok(self)
    }

    /// The socket, for `poll` over several inputs.
    pub fn socket(&self) -> &UdpSocket {
        &self.socket
    }

    /// The local address the socket is bound to.
    #[cfg(test)]
    pub fn local_addr(&self) -> Option<SocketAddr> {
        self.socket.local_addr().ok()
    }
}

/// Adds the datagrams the kernel dropped since the last look to the node's stats, and
/// says so (rate-limited): the node or the machine could not keep up with the sensor.
pub fn count_kernel_drops(udp: &mut UdpInput, ctx: &mut lidarflow_node::Context, now_ns: u64) {
    let dropped = udp.new_kernel_drops(now_ns);
    if dropped > 0 {
        ctx.recorder.kernel_drops(dropped);
        ctx.log_limited(&format_args!(
            "the kernel dropped {dropped} datagrams: the socket's receive buffer was full \
             (the node fell behind; a bigger recv_buffer_bytes and net.core.rmem_max give it more slack)"
        ));
    }
}

/// The inode of `socket`, from its `/proc/self/fd` link (`socket:[12345]`).
fn socket_inode(socket: &UdpSocket) -> Option<u64> {
    let link = std::fs::read_link(format!("/proc/self/fd/{}", socket.as_raw_fd())).ok()?;
    link.to_str()?
        .strip_prefix("socket:[")?
        .strip_suffix(']')?
        .parse()
        .ok()
}

/// The `drops` column of the `/proc/net/udp` line whose inode column is `inode`.
fn drops_of_inode(text: &str, inode: u64) -> Option<u64> {
    // Columns: sl local rem st tx:rx tr:when retrnsmt uid timeout inode ref pointer drops.
    text.lines().skip(1).find_map(|line| {
        let mut columns = line.split_ascii_whitespace();
        let line_inode: u64 = columns.nth(9)?.parse().ok()?;
        if line_inode != inode {
            return None;
        }
        columns.nth(2)?.parse().ok()
    })
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]
    use super::*;

    #[test]
    fn a_nonblocking_input_returns_at_once_when_nothing_is_queued() {
        let (input, _) = UdpInput::open(
            SocketAddrV4::new(Ipv4Addr::LOCALHOST, 0),
            1 << 16,
            None,
            None,
            None,
        )
        .unwrap();
        let mut input = input.nonblocking().unwrap();
        let mut buf = [0u8; 2048];
        // The quickest of three empty receives (one may lose the CPU): far below the
        // timeout a blocking one waits.
        let quickest = (0..3)
            .map(|_| {
                let started = std::time::Instant::now();
                assert!(matches!(input.recv(&mut buf).unwrap(), Datagram::Timeout));
                started.elapsed()
            })
            .min()
            .unwrap();
        assert!(quickest < RECV_TIMEOUT / 2, "{quickest:?}");
        let sender = UdpSocket::bind("127.0.0.1:0").unwrap();
        sender
            .send_to(&[5u8; 48], input.local_addr().unwrap())
            .unwrap();
        let deadline = std::time::Instant::now() + Duration::from_secs(2);
        loop {
            match input.recv(&mut buf).unwrap() {
                Datagram::Packet { len, .. } => {
                    assert_eq!(len, 48);
                    break;
                }
                _ => assert!(
                    std::time::Instant::now() < deadline,
                    "the datagram never came"
                ),
            }
        }
    }

    #[test]
    fn packets_from_the_sensor_pass_and_others_are_counted() {
        let (mut input, _) = UdpInput::open(
            SocketAddrV4::new(Ipv4Addr::LOCALHOST, 0),
            1 << 16,
            None,
            Some(Ipv4Addr::new(127, 0, 0, 1)),
            None,
        )
        .unwrap();
        let to = input.local_addr().unwrap();
        let sender = UdpSocket::bind("127.0.0.1:0").unwrap();
        sender.send_to(&[7u8; 100], to).unwrap();
        let mut buf = [0u8; 2048];
        assert!(matches!(
            input.recv(&mut buf).unwrap(),
            Datagram::Packet { len: 100, from } if SocketAddr::V4(from) == sender.local_addr().unwrap()
        ));
        assert_eq!(buf[99], 7);
        assert!(matches!(input.recv(&mut buf).unwrap(), Datagram::Timeout));

        let (mut strict, _) = UdpInput::open(
            SocketAddrV4::new(Ipv4Addr::LOCALHOST, 0),
            1 << 16,
            None,
            Some(Ipv4Addr::new(192, 0, 2, 1)),
            None,
        )
        .unwrap();
        sender
            .send_to(&[1u8; 10], strict.local_addr().unwrap())
            .unwrap();
        assert!(matches!(
            strict.recv(&mut buf).unwrap(),
            Datagram::Foreign { .. }
        ));
        assert_eq!(strict.from_others, 1);

        // `sensor_address = "IP:PORT"`: the right host from another port is refused.
        let other = UdpSocket::bind("127.0.0.1:0").unwrap();
        let port = sender.local_addr().unwrap().port();
        let (mut by_port, _) = UdpInput::open(
            SocketAddrV4::new(Ipv4Addr::LOCALHOST, 0),
            1 << 16,
            None,
            Some(Ipv4Addr::LOCALHOST),
            Some(port),
        )
        .unwrap();
        let to = by_port.local_addr().unwrap();
        other.send_to(&[2u8; 10], to).unwrap();
        sender.send_to(&[3u8; 20], to).unwrap();
        assert!(matches!(
            by_port.recv(&mut buf).unwrap(),
            Datagram::Foreign { from } if from == other.local_addr().unwrap()
        ));
        assert!(matches!(
            by_port.recv(&mut buf).unwrap(),
            Datagram::Packet { len: 20, .. }
        ));
        assert_eq!(by_port.from_others, 1);
    }

    #[test]
    fn the_any_sender_warning_names_the_socket_and_the_fix() {
        let text = any_sender_warning(
            SocketAddrV4::new(Ipv4Addr::UNSPECIFIED, 2368),
            "192.168.1.201",
        );
        assert_eq!(
            text,
            "no sensor_address set: accepting packets from any sender on 0.0.0.0:2368; \
             set sensor_address = \"192.168.1.201\" to drop others"
        );
    }

    #[test]
    fn a_clamped_receive_buffer_is_reported() {
        // Far above any default net.core.rmem_max.
        let (_, warning) = UdpInput::open(
            SocketAddrV4::new(Ipv4Addr::LOCALHOST, 0),
            1 << 30,
            None,
            None,
            None,
        )
        .unwrap();
        assert!(warning.unwrap().contains("rmem_max"));
    }

    #[test]
    fn datagrams_the_kernel_drops_for_a_full_buffer_are_counted() {
        // The smallest buffer the kernel grants holds a few datagrams; send many more
        // than that without reading.
        let (mut input, _) = UdpInput::open(
            SocketAddrV4::new(Ipv4Addr::LOCALHOST, 0),
            4096,
            None,
            None,
            None,
        )
        .unwrap();
        assert_eq!(input.new_kernel_drops(0), 0);
        let to = input.local_addr().unwrap();
        let sender = UdpSocket::bind("127.0.0.1:0").unwrap();
        for _ in 0..200 {
            sender.send_to(&[0u8; 1400], to).unwrap();
        }
        // Within the period since the last read: not read again.
        assert_eq!(input.new_kernel_drops(1), 0);
        let dropped = input.new_kernel_drops(KERNEL_DROPS_PERIOD_NS);
        let mut buf = [0u8; 2048];
        let mut received = 0u64;
        while let Datagram::Packet { .. } = input.recv(&mut buf).unwrap() {
            received += 1;
        }
        assert!(dropped > 0, "nothing dropped, {received} received");
        assert_eq!(received + dropped, 200);
        assert_eq!(input.new_kernel_drops(2 * KERNEL_DROPS_PERIOD_NS), 0);
    }

    #[test]
    fn the_drops_column_is_found_by_inode() {
        let text = "   sl  local_address rem_address   st tx_queue rx_queue tr tm->when retrnsmt   uid  timeout inode ref pointer drops\n\
            1: 00000000:0940 00000000:0000 07 00000000:00000000 00:00000000 00000000     0        0 111 2 0000000000000000 5\n\
            2: 0100007F:1D4E 00000000:0000 07 00000000:00030000 00:00000000 00000000     0        0 222 2 0000000000000000 17\n";
        assert_eq!(drops_of_inode(text, 222), Some(17));
        assert_eq!(drops_of_inode(text, 111), Some(5));
        assert_eq!(drops_of_inode(text, 333), None);
    }
}
