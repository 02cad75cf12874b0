//! Where a sensor kind's packets come from (`source` and the keys of its scheme), and
//! the rates and speeds every source shares.

use lidarflow_graph::read::{hint, Check, Entries, Value, TOML_INT_MAX};

use crate::read::NumberOrWord;
use std::net::{Ipv4Addr, SocketAddrV4};
use std::ops::Range;
use std::path::{Path, PathBuf};
use std::str::FromStr;
use toml::de::DeValue;

use crate::read::Reader;

/// Where a sensor node's packets come from.
#[derive(Debug, Clone, PartialEq)]
pub enum Source {
    /// `udp://ADDR:PORT`: a live sensor.
    Udp(UdpSource),
    /// `pcap://PATH`: a recorded capture, replayed.
    Pcap(PcapSource),
    /// `sim://SCENE`: the built-in simulator, encoding real packets.
    Sim(SimSource),
}

/// A live UDP source.
#[derive(Debug, Clone, PartialEq)]
pub struct UdpSource {
    /// Address and port to listen on (`0.0.0.0:2368` for every interface).
    pub bind: SocketAddrV4,
    /// Kernel receive buffer to ask for, bytes.
    pub recv_buffer_bytes: usize,
    /// Multicast group to join, if the sensor sends to one.
    pub multicast_group: Option<Ipv4Addr>,
    /// Only packets from this address are decoded; the others are counted and dropped.
    pub sensor_address: Option<Ipv4Addr>,
    /// With `sensor_address = "IP:PORT"`: packets must also come from this source port
    /// (a sensor sends from a fixed one; another program on the sensor's host does not).
    pub sensor_port: Option<u16>,
}

/// Replay pace of a recorded or simulated source.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Speed {
    /// This many times the recorded pace (1 = as recorded). Consumers that fall behind
    /// lose their oldest frames, as with a live sensor.
    Factor(f64),
    /// As fast as the graph takes frames: every frame is delivered, the source waits.
    Max,
}

/// A pcap replay source.
#[derive(Debug, Clone, PartialEq)]
pub struct PcapSource {
    /// The capture, resolved against the graph file's folder.
    pub path: PathBuf,
    /// Pace.
    pub speed: Speed,
    /// Start again at the end instead of finishing.
    pub looping: bool,
}

pub use lidarflow_sim::SimScene;

/// A simulated sensor source.
#[derive(Debug, Clone, PartialEq)]
pub struct SimSource {
    /// Scene to drive through.
    pub scene: SimScene,
    /// Pace.
    pub speed: Speed,
    /// Stop after this many simulated seconds; `None` runs forever.
    pub seconds: Option<f64>,
    /// Seed of the scene, the noise and the dropouts.
    pub seed: u64,
}

/// A sensor kind's UDP data port, for `source` parsing.
#[derive(Debug, Clone, Copy)]
pub struct SensorPort {
    /// The port number (Velodyne 2368, Ouster 7502).
    pub(crate) number: u16,
    /// `udp://ADDR` (or `udp://`) without a port means this port.
    pub(crate) optional: bool,
}

const SCHEMES: &[&str] = &["udp", "pcap", "sim"];

const SCENES: &[&str] = &["street", "room"];

impl Reader<'_, '_> {
    /// The optional `frames` key of a sensor node: stop after this many frames.
    pub(crate) fn frame_limit(&mut self, entries: &mut Entries<'_, '_>, at: &str) -> Option<u64> {
        let (_, v) = entries.take("frames")?;
        self.integer(
            v,
            &format!("`frames` {at}"),
            1..=i128::from(i64::MAX),
            "frames",
        )
        .and_then(|f| u64::try_from(f).ok())
    }

    /// `source` and the keys that belong to its scheme. `port` is the kind's data port:
    /// it appears in the messages' examples, and an `ouster` `udp://ADDR` without a port
    /// listens on it.
    pub(crate) fn source(
        &mut self,
        entries: &mut Entries<'_, '_>,
        name: &str,
        name_span: Range<usize>,
        base_dir: &Path,
        port: SensorPort,
    ) -> Option<Source> {
        let example = port.number;
        let at = format!("in node `{name}`");
        let Some((_, value)) = entries.take("source") else {
            self.error(
                name_span.start,
                format!(
                    "node `{name}` has no `source`; add one of `source = \"udp://0.0.0.0:{example}\"`, \
                     \"pcap://capture.pcap\" or \"sim://street\""
                ),
            );
            return None;
        };
        let DeValue::String(url) = value.get_ref() else {
            let found = self.found(value);
            self.error(
                value.span().start,
                format!(
                    "`source` {at} must be a string such as \"udp://0.0.0.0:{example}\", found {found}"
                ),
            );
            return None;
        };
        let Some((scheme, rest)) = url.split_once("://") else {
            self.error(
                value.span().start,
                format!("`source` {at} must start with udp://, pcap:// or sim://, found \"{url}\""),
            );
            return None;
        };
        let speed = entries.take("speed");
        let looping = entries.take("loop");
        let seconds = entries.take("seconds");
        let seed = entries.take("seed");
        let recv_buffer = entries.take("recv_buffer_bytes");
        let multicast = entries.take("multicast_group");
        let sensor = entries.take("sensor_address");
        // Keys of other schemes are errors, so a typo in the scheme is not silently
        // ignored along with them.
        let wrong_scheme = |this: &mut Self,
                            entry: Option<(&toml::Spanned<toml::de::DeString<'_>>, &Value<'_>)>,
                            only: &str| {
            if let Some((key, _)) = entry {
                this.error(
                    key.span().start,
                    format!(
                        "`{}` {at} applies only to {only} sources, but this source is {scheme}://",
                        key.get_ref()
                    ),
                );
            }
        };
        match scheme {
            "udp" => {
                wrong_scheme(self, speed, "pcap:// and sim://");
                wrong_scheme(self, looping, "pcap://");
                wrong_scheme(self, seconds, "sim://");
                wrong_scheme(self, seed, "sim://");
                let parsed = SocketAddrV4::from_str(rest).ok().or_else(|| {
                    if !port.optional {
                        return None;
                    }
                    if rest.is_empty() {
                        return Some(SocketAddrV4::new(Ipv4Addr::UNSPECIFIED, example));
                    }
                    Ipv4Addr::from_str(rest)
                        .ok()
                        .map(|ip| SocketAddrV4::new(ip, example))
                });
                let bind = match parsed {
                    Some(bind) => Some(bind),
                    None => {
                        self.error(
                            value.span().start,
                            format!(
                                "`source` {at}: \"{rest}\" is not an IPv4 address and port, such as 0.0.0.0:{example}"
                            ),
                        );
                        None
                    }
                };
                let mut udp = UdpSource {
                    bind: bind.unwrap_or(SocketAddrV4::new(Ipv4Addr::UNSPECIFIED, example)),
                    recv_buffer_bytes: DEFAULT_RECV_BUFFER_BYTES,
                    multicast_group: None,
                    sensor_address: None,
                    sensor_port: None,
                };
                if let Some((_, v)) = recv_buffer {
                    let bytes = self.integer(
                        v,
                        &format!("`recv_buffer_bytes` {at}"),
                        65_536..=1 << 31,
                        "bytes",
                    );
                    if let Some(bytes) = bytes.and_then(|b| usize::try_from(b).ok()) {
                        udp.recv_buffer_bytes = bytes;
                    }
                }
                if let Some((_, v)) = multicast {
                    udp.multicast_group = self.ipv4(v, &format!("`multicast_group` {at}"));
                    if udp.multicast_group.is_some_and(|g| !g.is_multicast()) {
                        self.error(
                            v.span().start,
                            format!("`multicast_group` {at} must be a multicast address (224.0.0.0 to 239.255.255.255)"),
                        );
                    }
                }
                if let Some((_, v)) = sensor {
                    (udp.sensor_address, udp.sensor_port) = self.sensor_address(v, &at);
                }
                bind.map(|_| Source::Udp(udp))
            }
            "pcap" | "sim" => {
                wrong_scheme(self, recv_buffer, "udp://");
                wrong_scheme(self, multicast, "udp://");
                wrong_scheme(self, sensor, "udp://");
                let speed = match speed {
                    None => Some(Speed::Factor(1.0)),
                    Some((_, v)) => self.speed(v, &at),
                };
                if scheme == "pcap" {
                    wrong_scheme(self, seconds, "sim://");
                    wrong_scheme(self, seed, "sim://");
                    let looping = match looping {
                        None => Some(false),
                        Some((_, v)) => match v.get_ref() {
                            DeValue::Boolean(b) => Some(*b),
                            _ => {
                                let found = self.found(v);
                                self.error(
                                    v.span().start,
                                    format!("`loop` {at} must be true or false, found {found}"),
                                );
                                None
                            }
                        },
                    };
                    if rest.is_empty() {
                        self.error(
                            value.span().start,
                            format!("`source` {at} names no file after pcap://"),
                        );
                        return None;
                    }
                    Some(Source::Pcap(PcapSource {
                        path: base_dir.join(rest),
                        speed: speed?,
                        looping: looping?,
                    }))
                } else {
                    wrong_scheme(self, looping, "pcap://");
                    let scene = match rest {
                        "street" => Some(SimScene::Street),
                        "room" => Some(SimScene::Room),
                        other => {
                            let hint = hint(other, SCENES, "the scenes are");
                            self.error(
                                value.span().start,
                                format!("unknown simulator scene `{other}` {at}{hint}"),
                            );
                            None
                        }
                    };
                    let seconds = match seconds {
                        None => Some(None),
                        Some((_, v)) => self
                            .number(
                                v,
                                &format!("`seconds` {at}"),
                                &format!(
                                    "a number of seconds above 0 and at most {MAX_SIM_SECONDS} \
                                     (a year)"
                                ),
                                |s| s > 0.0 && s <= MAX_SIM_SECONDS,
                            )
                            .map(Some),
                    };
                    let seed = match seed {
                        None => Some(0),
                        Some((_, v)) => self
                            .integer(v, &format!("`seed` {at}"), 0..=TOML_INT_MAX, "")
                            .and_then(|s| u64::try_from(s).ok()),
                    };
                    Some(Source::Sim(SimSource {
                        scene: scene?,
                        speed: speed?,
                        seconds: seconds?,
                        seed: seed?,
                    }))
                }
            }
            other => {
                let hint = hint(other, SCHEMES, "the schemes are");
                self.error(
                    value.span().start,
                    format!("unknown source scheme `{other}://` {at}{hint}"),
                );
                None
            }
        }
    }

    pub(crate) fn speed(&mut self, value: &Value<'_>, at: &str) -> Option<Speed> {
        match value.get_ref() {
            DeValue::String(s) if s.as_ref() == "max" => Some(Speed::Max),
            _ => self
                .number(
                    value,
                    &format!("`speed` {at}"),
                    &format!(
                        "a factor from {MIN_SPEED} to {MAX_SPEED} (1 = recorded pace) or \"max\""
                    ),
                    |f| (MIN_SPEED..=MAX_SPEED).contains(&f),
                )
                .map(Speed::Factor),
        }
    }

    /// `sensor_address`: `"IP"` or `"IP:PORT"` (the port the sensor sends from).
    pub(crate) fn sensor_address(
        &mut self,
        value: &Value<'_>,
        at: &str,
    ) -> (Option<Ipv4Addr>, Option<u16>) {
        if let DeValue::String(s) = value.get_ref() {
            if let Ok(addr) = SocketAddrV4::from_str(s) {
                if addr.port() == 0 {
                    self.error(
                        value.span().start,
                        format!("`sensor_address` {at}: port 0 is no sender's port; write the port the sensor sends from, or none"),
                    );
                    return (None, None);
                }
                return (Some(*addr.ip()), Some(addr.port()));
            }
        }
        let ip = self.ipv4(
            value,
            &format!("`sensor_address` {at} (or \"IP:PORT\" to check the sender's port too)"),
        );
        (ip, None)
    }

    pub(crate) fn ipv4(&mut self, value: &Value<'_>, what: &str) -> Option<Ipv4Addr> {
        let parsed = match value.get_ref() {
            DeValue::String(s) => Ipv4Addr::from_str(s).ok(),
            _ => None,
        };
        if parsed.is_none() {
            let found = self.found(value);
            self.error(
                value.span().start,
                format!("{what} must be an IPv4 address such as \"192.168.1.201\", found {found}"),
            );
        }
        parsed
    }
}

/// A `speed` value (`None`: not written): a factor or `"max"`; `None` also when it is
/// neither (reported).
pub(crate) fn speed(
    t: &mut Check<'_, '_, '_, '_>,
    path: &str,
    value: Option<&NumberOrWord>,
) -> Option<Speed> {
    let expect = format!("a factor from {MIN_SPEED} to {MAX_SPEED} (1 = recorded pace) or \"max\"");
    match value {
        Some(NumberOrWord::Word(w)) if w == "max" => {
            t.expect(path, &expect, true).then_some(Speed::Max)
        }
        Some(NumberOrWord::Number(f)) => t
            .number(path, *f, &expect, |f| (MIN_SPEED..=MAX_SPEED).contains(&f))
            .then_some(Speed::Factor(*f)),
        Some(NumberOrWord::Word(_)) => {
            t.expect(path, &expect, false);
            None
        }
        None => {
            t.expect(path, &expect, true);
            None
        }
    }
}

/// Appends `source` and its scheme's keys to a `lidarflow check` listing.
pub fn describe_source(source: &Source, out: &mut Vec<(&'static str, String)>) {
    let speed = |s: &Speed| match s {
        Speed::Factor(f) => f.to_string(),
        Speed::Max => "max".to_string(),
    };
    match source {
        Source::Udp(u) => {
            out.push(("source", format!("udp://{}", u.bind)));
            out.push(("recv_buffer_bytes", u.recv_buffer_bytes.to_string()));
            if let Some(g) = u.multicast_group {
                out.push(("multicast_group", g.to_string()));
            }
            out.push((
                "sensor_address",
                match (u.sensor_address, u.sensor_port) {
                    (Some(ip), Some(port)) => format!("{ip}:{port}"),
                    (Some(ip), None) => ip.to_string(),
                    (None, _) => "any".to_string(),
                },
            ));
        }
        Source::Pcap(c) => {
            out.push(("source", format!("pcap://{}", c.path.display())));
            out.push(("speed", speed(&c.speed)));
            out.push(("loop", c.looping.to_string()));
        }
        Source::Sim(s) => {
            let scene = match s.scene {
                SimScene::Street => "street",
                SimScene::Room => "room",
            };
            out.push(("source", format!("sim://{scene}")));
            out.push(("speed", speed(&s.speed)));
            out.push((
                "seconds",
                s.seconds
                    .map_or_else(|| "unlimited".to_string(), |v| v.to_string()),
            ));
            out.push(("seed", s.seed.to_string()));
        }
    }
}

/// Default `rate_hz`: 10 Hz is the usual spin rate of Velodyne and Ouster sensors.
pub const DEFAULT_RATE_HZ: f64 = 10.0;

/// Upper bound of `rate_hz`: real sensors spin at 5-20 Hz; far above that the source is
/// a busy loop, not a sensor.
pub const MAX_RATE_HZ: f64 = 1000.0;

/// Lower bound of a `file` source's `rate_hz`: a frame every 1000 s at the slowest (a
/// slide show); slower is a stalled source, and frame stamps `n / rate_hz` stay far
/// inside u64 nanoseconds.
pub const MIN_FILE_RATE_HZ: f64 = 0.001;

/// Lower bound of a replay's `speed`: a thousandth of the recorded pace; slower is a
/// pause, and `capture time / speed` stays far inside u64 nanoseconds.
pub const MIN_SPEED: f64 = 0.001;

/// Upper bound of a replay's `speed`: a thousand times the recorded pace; faster than
/// that, `"max"` says what is meant.
pub const MAX_SPEED: f64 = 1000.0;

/// Upper bound of a simulator's `seconds`: a year of simulated capture, beyond any
/// soak test, and far inside the u64 nanosecond clock it is added to.
pub const MAX_SIM_SECONDS: f64 = 365.0 * 24.0 * 3600.0;

impl Source {
    /// True for a replay or a simulation at `speed = "max"`: a batch job.
    pub fn replays_at_max(&self) -> bool {
        matches!(
            self,
            Source::Pcap(PcapSource {
                speed: Speed::Max,
                ..
            }) | Source::Sim(SimSource {
                speed: Speed::Max,
                ..
            })
        )
    }
}

/// Default receive buffer: 8 MiB holds over a second of a VLP-32C's packets, so a
/// scheduling hiccup of the decoder never overflows the kernel's queue.
pub const DEFAULT_RECV_BUFFER_BYTES: usize = 8 << 20;
