//! `lidarflow record` and `lidarflow replay`: live UDP to pcap, and pcap back to UDP.

use std::fs::File;
use std::io::{BufWriter, IsTerminal, Write};
use std::net::{Ipv4Addr, SocketAddrV4, UdpSocket};
use std::os::fd::AsFd;
use std::path::PathBuf;
use std::process::ExitCode;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};

use anyhow::{bail, Context};
use lidarflow_pcap::{Filter, Pacer, Speed, Writer};
use lidarflow_profile::clock::realtime_ns;
use nix::poll::{poll, PollFd, PollFlags, PollTimeout};

use crate::ConfigError;
use lidarflow_kinds::udp::{Datagram, UdpInput};
use lidarflow_kinds::velodyne::open_capture;

/// Arguments of `lidarflow record`.
#[derive(clap::Args)]
pub struct RecordArgs {
    /// Where to listen, `udp://ADDR:PORT`; repeat for several ports (e.g. 2368 data and
    /// 8308 position packets).
    #[arg(long, value_name = "udp://ADDR:PORT", required = true)]
    pub listen: Vec<String>,
    /// The capture to write (classic pcap, Ethernet, microseconds).
    #[arg(long, value_name = "FILE.pcap")]
    pub out: PathBuf,
    /// Stop after this long: `30s`, `5m`, `1h`, or plain seconds.
    #[arg(long, value_name = "DURATION", value_parser = parse_duration)]
    pub duration: Option<Duration>,
    /// Keep only packets from this sensor address.
    #[arg(long, value_name = "ADDR")]
    pub sensor: Option<Ipv4Addr>,
    /// Kernel receive buffer per socket, bytes.
    #[arg(long, default_value_t = lidarflow_kinds::sources::DEFAULT_RECV_BUFFER_BYTES)]
    pub recv_buffer_bytes: usize,
}

/// Arguments of `lidarflow replay`.
#[derive(clap::Args)]
pub struct ReplayArgs {
    /// The capture to send.
    pub capture: PathBuf,
    /// Where to send: `udp://HOST` keeps each packet's recorded port, `udp://HOST:PORT`
    /// sends every packet to PORT.
    #[arg(
        long,
        default_value = "udp://127.0.0.1",
        value_name = "udp://HOST[:PORT]"
    )]
    pub to: String,
    /// Pace: a factor of the recorded pace (1 = as recorded) or `max`.
    #[arg(long, default_value = "1")]
    pub speed: Speed,
    /// Send only packets recorded to this UDP port.
    #[arg(long, value_name = "PORT")]
    pub port: Option<u16>,
    /// Start again at the end, until Ctrl-C (or --duration).
    #[arg(long = "loop")]
    pub looping: bool,
    /// Stop after this long (`60s`, `5m`), e.g. for a timed load test with --loop.
    #[arg(long, value_parser = parse_duration, value_name = "TIME")]
    pub duration: Option<Duration>,
    /// Allow a destination outside this machine (127.0.0.0/8). Off by default: a replay
    /// floods the network at sensor rate.
    #[arg(long)]
    pub allow_network: bool,
}

/// Parses `30s`, `5m`, `1h`, `250ms` or plain seconds.
pub fn parse_duration(text: &str) -> Result<Duration, String> {
    let text = text.trim();
    let (number, scale) = if let Some(n) = text.strip_suffix("ms") {
        (n, 1e-3)
    } else if let Some(n) = text.strip_suffix('s') {
        (n, 1.0)
    } else if let Some(n) = text.strip_suffix('m') {
        (n, 60.0)
    } else if let Some(n) = text.strip_suffix('h') {
        (n, 3600.0)
    } else {
        (text, 1.0)
    };
    let value: f64 = number
        .trim()
        .parse()
        .map_err(|_| format!("`{text}` is not a duration such as 30s, 5m or 1h"))?;
    if !(value.is_finite() && value > 0.0) {
        return Err(format!("`{text}` is not a positive duration"));
    }
    Duration::try_from_secs_f64(value * scale).map_err(|e| e.to_string())
}

/// Parses `udp://ADDR:PORT`.
fn udp_address(text: &str) -> anyhow::Result<SocketAddrV4> {
    let rest = text.strip_prefix("udp://").unwrap_or(text);
    rest.parse().map_err(|_| {
        ConfigError(format!(
            "`{text}` is not udp://ADDR:PORT with an IPv4 address"
        ))
        .into()
    })
}

/// A flag raised by SIGINT or SIGTERM.
fn stop_flag() -> anyhow::Result<Arc<AtomicBool>> {
    let flag = Arc::new(AtomicBool::new(false));
    for signal in [signal_hook::consts::SIGINT, signal_hook::consts::SIGTERM] {
        signal_hook::flag::register(signal, Arc::clone(&flag)).context("cannot handle signals")?;
    }
    Ok(flag)
}

/// One status line on stderr, rewritten in place on a terminal.
struct Progress {
    tty: bool,
    next: Instant,
}

impl Progress {
    fn new() -> Self {
        Self {
            tty: std::io::stderr().is_terminal(),
            next: Instant::now() + Duration::from_secs(1),
        }
    }

    fn due(&mut self) -> bool {
        if Instant::now() < self.next {
            return false;
        }
        self.next += Duration::from_secs(1);
        true
    }

    fn show(&self, line: &str) {
        if self.tty {
            eprint!("\r\x1b[2K{line}");
        } else {
            eprintln!("{line}");
        }
    }

    fn done(&self) {
        if self.tty {
            eprintln!();
        }
    }
}

/// Records every datagram arriving on the `--listen` sockets into a pcap file.
pub fn record(args: &RecordArgs) -> anyhow::Result<ExitCode> {
    let mut inputs = Vec::new();
    for listen in &args.listen {
        let bind = udp_address(listen)?;
        let (input, warning) =
            UdpInput::open(bind, args.recv_buffer_bytes, None, args.sensor, None)?;
        if let Some(warning) = warning {
            eprintln!("lidarflow: {warning}");
        }
        inputs.push((bind, input));
    }
    let file =
        File::create(&args.out).with_context(|| format!("cannot create {}", args.out.display()))?;
    let mut writer = Writer::new(BufWriter::new(file)).context("cannot write the pcap header")?;
    let stop = stop_flag()?;
    let started = Instant::now();
    let mut progress = Progress::new();
    let mut buf = vec![0u8; 65_536];
    let (mut packets, mut bytes) = (0u64, 0u64);
    while !stop.load(Ordering::Relaxed) {
        if args.duration.is_some_and(|d| started.elapsed() >= d) {
            break;
        }
        let mut fds: Vec<PollFd> = inputs
            .iter()
            .map(|(_, input)| PollFd::new(input.socket().as_fd(), PollFlags::POLLIN))
            .collect();
        let ready = match poll(&mut fds, PollTimeout::from(100u16)) {
            Ok(ready) => ready,
            Err(nix::errno::Errno::EINTR) => continue,
            Err(e) => return Err(e).context("poll on the UDP sockets failed"),
        };
        let readable: Vec<bool> = fds
            .iter()
            .map(|fd| fd.revents().is_some_and(|r| r.contains(PollFlags::POLLIN)))
            .collect();
        drop(fds);
        if ready > 0 {
            for ((bind, input), readable) in inputs.iter_mut().zip(readable) {
                if !readable {
                    continue;
                }
                if let Datagram::Packet { len, from } = input.recv(&mut buf)? {
                    writer
                        .write_udp(realtime_ns(), from, *bind, &buf[..len])
                        .with_context(|| format!("cannot write to {}", args.out.display()))?;
                    packets += 1;
                    bytes += len as u64;
                }
            }
        }
        if progress.due() {
            let seconds = started.elapsed().as_secs_f64();
            progress.show(&format!(
                "recording: {packets} packets, {:.1} MB, {:.0} packets/s, {seconds:.0} s",
                bytes as f64 / 1e6,
                packets as f64 / seconds
            ));
        }
    }
    progress.done();
    writer
        .flush()
        .with_context(|| format!("cannot write to {}", args.out.display()))?;
    let foreign: u64 = inputs.iter().map(|(_, i)| i.from_others).sum();
    eprintln!(
        "lidarflow: wrote {packets} packets ({:.1} MB) to {} in {:.1} s{}",
        bytes as f64 / 1e6,
        args.out.display(),
        started.elapsed().as_secs_f64(),
        if foreign > 0 {
            format!("; {foreign} packets from other senders were dropped")
        } else {
            String::new()
        }
    );
    Ok(ExitCode::SUCCESS)
}

/// Sends a capture's UDP payloads to `--to` at the recorded pace (or `--speed`).
pub fn replay(args: &ReplayArgs) -> anyhow::Result<ExitCode> {
    let rest = args.to.strip_prefix("udp://").unwrap_or(&args.to);
    let (host, port) = match rest.rsplit_once(':') {
        Some((host, port)) => {
            let port: u16 = port
                .parse()
                .map_err(|_| ConfigError(format!("`{}`: `{port}` is not a UDP port", args.to)))?;
            (host, Some(port))
        }
        None => (rest, None),
    };
    let host: Ipv4Addr = host
        .parse()
        .map_err(|_| ConfigError(format!("`{}` is not udp://IPv4[:PORT]", args.to)))?;
    if !host.is_loopback() && !args.allow_network {
        bail!(ConfigError(format!(
            "{host} is not on this machine; a replay sends at sensor rate, so pass --allow-network to send it there"
        )));
    }
    let socket = UdpSocket::bind((Ipv4Addr::UNSPECIFIED, 0)).context("cannot open a UDP socket")?;
    let total_bytes = std::fs::metadata(&args.capture)
        .with_context(|| format!("cannot read {}", args.capture.display()))?
        .len()
        .max(1);
    let filter = Filter {
        dst_port: args.port,
        src_addr: None,
    };
    let stop = stop_flag()?;
    let mut progress = Progress::new();
    let started = Instant::now();
    let (mut sent, mut bytes) = (0u64, 0u64);
    'replay: loop {
        let mut reader = open_capture(&args.capture)?;
        let mut pacer = Pacer::new(args.speed);
        let pass_start = Instant::now();
        loop {
            if stop.load(Ordering::Relaxed) || args.duration.is_some_and(|d| started.elapsed() >= d)
            {
                break 'replay;
            }
            let packet = match reader.next_udp(&filter) {
                Some(Ok(packet)) => packet,
                Some(Err(e)) => {
                    progress.done();
                    eprintln!("lidarflow: sent {sent} packets before the damage");
                    return Err(e).with_context(|| format!("capture {}", args.capture.display()));
                }
                None => break,
            };
            if let Some(due) = pacer.due_after(packet.timestamp_ns) {
                let wait = due.saturating_sub(pass_start.elapsed());
                if !wait.is_zero() {
                    std::thread::sleep(wait);
                }
            }
            let to = SocketAddrV4::new(host, port.unwrap_or(packet.dst.port()));
            socket
                .send_to(packet.payload, to)
                .with_context(|| format!("cannot send to {to}"))?;
            sent += 1;
            bytes += packet.payload.len() as u64;
            if progress.due() {
                let done = reader.offset_bytes() as f64 / total_bytes as f64;
                let elapsed = pass_start.elapsed().as_secs_f64();
                let left = if done > 0.0 {
                    elapsed / done - elapsed
                } else {
                    0.0
                };
                progress.show(&format!(
                    "replaying: {sent} packets, {:.0}% of the file, {:.0} packets/s, {left:.0} s left",
                    done * 100.0,
                    sent as f64 / started.elapsed().as_secs_f64()
                ));
            }
        }
        if !args.looping {
            break;
        }
    }
    progress.done();
    let _ = std::io::stderr().flush();
    eprintln!(
        "lidarflow: sent {sent} packets ({:.1} MB) in {:.1} s",
        bytes as f64 / 1e6,
        started.elapsed().as_secs_f64()
    );
    Ok(ExitCode::SUCCESS)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn durations_read_like_people_write_them() {
        assert_eq!(parse_duration("30s"), Ok(Duration::from_secs(30)));
        assert_eq!(parse_duration("5m"), Ok(Duration::from_secs(300)));
        assert_eq!(parse_duration("1h"), Ok(Duration::from_secs(3600)));
        assert_eq!(parse_duration("250ms"), Ok(Duration::from_millis(250)));
        assert_eq!(parse_duration("2.5"), Ok(Duration::from_millis(2500)));
        assert!(parse_duration("soon").is_err());
        assert!(parse_duration("-3s").is_err());
        assert!(parse_duration("0").is_err());
    }
}
