//! The live UDP input: one socket sized and filtered for a sensor's packet stream.

use std::io::ErrorKind;
use std::net::{Ipv4Addr, SocketAddr, SocketAddrV4, UdpSocket};
use std::time::Duration;

use anyhow::Context;
use socket2::{Domain, Protocol, Socket, Type};

/// How long one receive waits before the caller checks for SIGTERM and sends stats.
pub const RECV_TIMEOUT: Duration = Duration::from_millis(100);

/// The start-up warning for a UDP source without `sensor_address`: it takes datagrams
/// from any sender on `bind`. `example` is an address to suggest (a sensor's default).
pub fn any_sender_warning(bind: SocketAddrV4, example: &str) -> String {
    format!(
        "no sensor_address set: accepting packets from any sender on {bind}; \
         set sensor_address = \"{example}\" to drop others"
    )
}

/// A bound UDP socket for one sensor.
pub struct UdpInput {
    socket: UdpSocket,
    sensor: Option<Ipv4Addr>,
    /// Datagrams from addresses other than the configured sensor, dropped.
    pub from_others: u64,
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
    /// A datagram from someone else, counted and dropped.
    Foreign,
}

impl UdpInput {
    /// Binds `bind` with a receive buffer of `recv_buffer_bytes`, joins `multicast` if
    /// set, and keeps only datagrams from `sensor` if set. Returns a warning when the
    /// kernel granted a smaller buffer than asked (raise `net.core.rmem_max`).
    pub fn open(
        bind: SocketAddrV4,
        recv_buffer_bytes: usize,
        multicast: Option<Ipv4Addr>,
        sensor: Option<Ipv4Addr>,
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
        Ok((
            Self {
                socket: socket.into(),
                sensor,
                from_others: 0,
            },
            warning,
        ))
    }

    /// Waits up to [`RECV_TIMEOUT`] for one datagram into `buf`.
    pub fn recv(&mut self, buf: &mut [u8]) -> anyhow::Result<Datagram> {
        match self.socket.recv_from(buf) {
            Ok((len, from)) => {
                let from = match from {
                    SocketAddr::V4(from) => Some(from),
                    SocketAddr::V6(_) => None,
                };
                match from {
                    Some(from) if self.sensor.is_none_or(|sensor| *from.ip() == sensor) => {
                        Ok(Datagram::Packet { len, from })
                    }
                    _ => {
                        self.from_others += 1;
                        Ok(Datagram::Foreign)
                    }
                }
            }
            Err(e)
                if matches!(
                    e.kind(),
                    ErrorKind::WouldBlock | ErrorKind::TimedOut | ErrorKind::Interrupted
                ) =>
            {
                Ok(Datagram::Timeout)
            }
            Err(e) => Err(e).context("UDP receive failed"),
        }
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

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]
    use super::*;

    #[test]
    fn packets_from_the_sensor_pass_and_others_are_counted() {
        let (mut input, _) = UdpInput::open(
            SocketAddrV4::new(Ipv4Addr::LOCALHOST, 0),
            1 << 16,
            None,
            Some(Ipv4Addr::new(127, 0, 0, 1)),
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
        )
        .unwrap();
        sender
            .send_to(&[1u8; 10], strict.local_addr().unwrap())
            .unwrap();
        assert!(matches!(strict.recv(&mut buf).unwrap(), Datagram::Foreign));
        assert_eq!(strict.from_others, 1);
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
        )
        .unwrap();
        assert!(warning.unwrap().contains("rmem_max"));
    }
}
