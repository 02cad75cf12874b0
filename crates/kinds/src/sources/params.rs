//! Where a sensor kind's packets come from (`source` and the keys of its scheme), and
//! the rates and speeds every source shares.

use lidarflow_graph::read::{hint, Check, TOML_INT_MAX};

use crate::read::NumberOrWord;
use lidarflow_cloud::Mount;
use serde::Deserialize;
use std::net::{Ipv4Addr, SocketAddrV4};
use std::path::PathBuf;
use std::str::FromStr;

/// Where a sensor node's packets come from.
#[derive(Debug, Clone, PartialEq)]
pub enum Source {
    /// `udp://ADDR:PORT`: a live sensor.
    Udp(UdpSource),
    /// `pcap://PATH`: a recorded capture, replayed.
    Pcap(PcapSource),
    /// `sim://SCENE`: the built-in simulator, encoding real packets.
    Sim(SimSource),
    /// `bag://PATH`: a ROS 2 bag of the driver's packet messages, replayed.
    Bag(BagSource),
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

/// A ROS 2 bag replay source: the packets inside a topic's messages
/// (`velodyne_msgs/msg/VelodyneScan`, Ouster `PacketMsg`), paced by their stamps.
#[derive(Debug, Clone, PartialEq)]
pub struct BagSource {
    /// The bag (its folder, or its `.db3` / `.mcap` file), resolved against the graph
    /// file's folder.
    pub path: PathBuf,
    /// The topic of packet messages.
    pub topic: String,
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
    /// The topic a `bag://` source reads when `topic` is not written: where the kind's
    /// ROS 2 driver publishes its packets.
    pub(crate) bag_topic: &'static str,
}

const SCHEMES: &[&str] = &["udp", "pcap", "sim", "bag"];

const SCENES: &[&str] = &["street", "room"];

/// The keys of a sensor node that say where its packets come from, as the file writes
/// them (a sensor kind reads this table beside its own).
#[derive(Debug, Default, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub(crate) struct SourceTable {
    source: Option<String>,
    speed: Option<NumberOrWord>,
    #[serde(rename = "loop")]
    looping: Option<bool>,
    seconds: Option<f64>,
    seed: Option<u64>,
    recv_buffer_bytes: Option<u64>,
    multicast_group: Option<String>,
    sensor_address: Option<String>,
    topic: Option<String>,
    mount: Option<MountTable>,
}

/// `mount = { xyz_m = [...], rpy_deg = [...] }` (or `quaternion_xyzw`), as written.
#[derive(Debug, Default, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub(crate) struct MountTable {
    xyz_m: Option<Vec<f64>>,
    rpy_deg: Option<Vec<f64>>,
    quaternion_xyzw: Option<Vec<f64>>,
}

/// Farthest a sensor may sit from the robot's origin on one axis, metres (a typo guard).
const MAX_MOUNT_OFFSET_M: f64 = 100.0;

/// The sensor's `mount` (robot <- sensor, `lidarflow_cloud::Mount`'s conventions):
/// `Some(None)` when it is not written, `None` when it is wrong (reported).
pub(crate) fn mount(t: &mut Check<'_, '_, '_, '_>, s: &SourceTable) -> Option<Option<Mount>> {
    let example =
        "an inline table such as `{ xyz_m = [1.2, 0.0, 1.8], rpy_deg = [0.0, 0.0, 180.0] }`";
    let Some(m) = &s.mount else {
        if t.has("mount") {
            t.expect("mount", example, false);
            return None;
        }
        return Some(None);
    };
    let mut ok = true;
    let mut numbers = |t: &mut Check<'_, '_, '_, '_>,
                       key: &str,
                       values: &Option<Vec<f64>>,
                       n: usize,
                       expect: &str,
                       fits: &dyn Fn(f64) -> bool| {
        let path = format!("mount.{key}");
        let fine = values
            .as_ref()
            .is_none_or(|v| v.len() == n && v.iter().all(|&x| x.is_finite() && fits(x)));
        ok &= t.expect(&path, expect, fine);
        values.clone().filter(|_| fine)
    };
    let xyz = numbers(
        t,
        "xyz_m",
        &m.xyz_m,
        3,
        "3 numbers, the sensor's x, y, z in the robot frame, metres, each within 100 m",
        &|x| x.abs() <= MAX_MOUNT_OFFSET_M,
    );
    let rpy = numbers(
        t,
        "rpy_deg",
        &m.rpy_deg,
        3,
        "3 angles, roll, pitch, yaw in degrees (about the robot's x, then y, then z), each within 360",
        &|a| a.abs() <= 360.0,
    );
    let quaternion = numbers(
        t,
        "quaternion_xyzw",
        &m.quaternion_xyzw,
        4,
        "4 numbers, a rotation quaternion x, y, z, w",
        &|_| true,
    );
    let at = t.at();
    if m.rpy_deg.is_some() && m.quaternion_xyzw.is_some() {
        t.error_at_key(
            "mount.quaternion_xyzw",
            format!("`mount` {at} gives its rotation twice: keep `rpy_deg` or `quaternion_xyzw`"),
        );
        return None;
    }
    if !ok {
        return None;
    }
    let xyz = xyz.map_or([0.0; 3], |v| [v[0], v[1], v[2]]);
    if let Some(q) = quaternion {
        let mount = Mount::from_quaternion_xyzw([q[0], q[1], q[2], q[3]], xyz);
        if mount.is_none() {
            t.error_at(
                "mount.quaternion_xyzw",
                format!("`quaternion_xyzw` of `mount` {at} is zero: it names no rotation"),
            );
        }
        return mount.map(Some);
    }
    let rpy = rpy.map_or([0.0; 3], |v| [v[0], v[1], v[2]]);
    Some(Some(Mount::from_rpy_deg(rpy, xyz)))
}

/// `mount`'s line for `lidarflow check`, when it is set.
pub(crate) fn describe_mount(mount: Option<&Mount>, out: &mut Vec<(&'static str, String)>) {
    let Some(m) = mount else {
        return;
    };
    let r = &m.rotation;
    let t = &m.translation_m;
    out.push((
        "mount",
        format!(
            "robot <- sensor: translation [{}, {}, {}] m, rotation [[{:.4}, {:.4}, {:.4}], [{:.4}, {:.4}, {:.4}], [{:.4}, {:.4}, {:.4}]]",
            t[0], t[1], t[2], r[0][0], r[0][1], r[0][2], r[1][0], r[1][1], r[1][2], r[2][0], r[2][1], r[2][2]
        ),
    ));
}

/// `source` and the keys that belong to its scheme. `port` is the kind's data port: it
/// appears in the messages' examples, and an `ouster` `udp://ADDR` without a port
/// listens on it.
pub(crate) fn source(
    t: &mut Check<'_, '_, '_, '_>,
    s: &SourceTable,
    port: SensorPort,
) -> Option<Source> {
    let example = port.number;
    let at = t.at();
    let name = t.name;
    let url = match s.source.as_deref() {
        Some(url) => url,
        None if t.has("source") => {
            t.expect(
                "source",
                &format!("a string such as \"udp://0.0.0.0:{example}\""),
                false,
            );
            return None;
        }
        None => {
            t.missing(format!(
                "node `{name}` has no `source`; add one of `source = \"udp://0.0.0.0:{example}\"`, \
                 \"pcap://capture.pcap\", \"bag://drive_bag\" or \"sim://street\""
            ));
            return None;
        }
    };
    let Some((scheme, rest)) = url.split_once("://") else {
        t.error_at(
            "source",
            format!(
                "`source` {at} must start with udp://, pcap://, bag:// or sim://, found \"{url}\""
            ),
        );
        return None;
    };
    // Keys of other schemes are errors, so a typo in the scheme is not silently ignored
    // along with them.
    let wrong_scheme = |t: &mut Check<'_, '_, '_, '_>, key: &str, only: &str| {
        if t.has(key) {
            t.refused(key);
            t.error_at_key(
                key,
                format!(
                    "`{key}` {at} applies only to {only} sources, but this source is {scheme}://"
                ),
            );
        }
    };
    match scheme {
        "udp" => {
            wrong_scheme(t, "speed", "pcap://, bag:// and sim://");
            wrong_scheme(t, "loop", "pcap:// and bag://");
            wrong_scheme(t, "topic", "bag://");
            wrong_scheme(t, "seconds", "sim://");
            wrong_scheme(t, "seed", "sim://");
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
            if parsed.is_none() {
                t.error_at(
                    "source",
                    format!(
                        "`source` {at}: \"{rest}\" is not an IPv4 address and port, such as 0.0.0.0:{example}"
                    ),
                );
            }
            let mut udp = UdpSource {
                bind: parsed.unwrap_or(SocketAddrV4::new(Ipv4Addr::UNSPECIFIED, example)),
                recv_buffer_bytes: DEFAULT_RECV_BUFFER_BYTES,
                multicast_group: None,
                sensor_address: None,
                sensor_port: None,
            };
            if t.integer(
                "recv_buffer_bytes",
                s.recv_buffer_bytes,
                65_536..=1 << 31,
                "bytes",
            ) {
                if let Some(bytes) = s.recv_buffer_bytes.and_then(|b| usize::try_from(b).ok()) {
                    udp.recv_buffer_bytes = bytes;
                }
            }
            let what = format!("`multicast_group` {at}");
            udp.multicast_group = ipv4(t, "multicast_group", s.multicast_group.as_deref(), &what);
            if udp.multicast_group.is_some_and(|g| !g.is_multicast()) {
                t.error_at(
                    "multicast_group",
                    format!("`multicast_group` {at} must be a multicast address (224.0.0.0 to 239.255.255.255)"),
                );
            }
            (udp.sensor_address, udp.sensor_port) = sensor_address(t, s.sensor_address.as_deref());
            parsed.map(|_| Source::Udp(udp))
        }
        "pcap" | "sim" | "bag" => {
            if scheme != "bag" {
                wrong_scheme(t, "topic", "bag://");
            }
            wrong_scheme(t, "recv_buffer_bytes", "udp://");
            wrong_scheme(t, "multicast_group", "udp://");
            wrong_scheme(t, "sensor_address", "udp://");
            let speed = match speed(t, "speed", s.speed.as_ref()) {
                None if t.has("speed") => None,
                None => Some(Speed::Factor(1.0)),
                speed => speed,
            };
            if scheme == "pcap" || scheme == "bag" {
                wrong_scheme(t, "seconds", "sim://");
                wrong_scheme(t, "seed", "sim://");
                let looping = t
                    .expect("loop", "true or false", true)
                    .then(|| s.looping.unwrap_or(false));
                if rest.is_empty() {
                    t.error_at(
                        "source",
                        format!("`source` {at} names no file after {scheme}://"),
                    );
                    return None;
                }
                let path = t.base_dir.join(rest);
                if scheme == "pcap" {
                    return Some(Source::Pcap(PcapSource {
                        path,
                        speed: speed?,
                        looping: looping?,
                    }));
                }
                if lidarflow_rosbag::FORMATS.is_empty() {
                    t.error_at(
                        "source",
                        format!(
                            "`source` {at}: this build of lidarflow reads no ROS 2 bags: \
                             rebuild it with the default features (or `--features rosbag`)"
                        ),
                    );
                    return None;
                }
                let topic = match &s.topic {
                    Some(_) => crate::ros2::ros_name(t, "topic", s.topic.clone(), false)?,
                    None => port.bag_topic.to_string(),
                };
                Some(Source::Bag(BagSource {
                    path,
                    topic,
                    speed: speed?,
                    looping: looping?,
                }))
            } else {
                wrong_scheme(t, "loop", "pcap:// and bag://");
                let scene = match rest {
                    "street" => Some(SimScene::Street),
                    "room" => Some(SimScene::Room),
                    other => {
                        let hint = hint(other, SCENES, "the scenes are");
                        t.error_at(
                            "source",
                            format!("unknown simulator scene `{other}` {at}{hint}"),
                        );
                        None
                    }
                };
                let seconds_ok = t.number(
                    "seconds",
                    s.seconds,
                    &format!("a number of seconds above 0 and at most {MAX_SIM_SECONDS} (a year)"),
                    |s| s > 0.0 && s <= MAX_SIM_SECONDS,
                );
                let seed_ok = t.integer("seed", s.seed, 0..=TOML_INT_MAX, "");
                Some(Source::Sim(SimSource {
                    scene: scene?,
                    speed: speed?,
                    seconds: seconds_ok.then_some(s.seconds)?,
                    seed: seed_ok.then(|| s.seed.unwrap_or(0))?,
                }))
            }
        }
        other => {
            let hint = hint(other, SCHEMES, "the schemes are");
            t.error_at(
                "source",
                format!("unknown source scheme `{other}://` {at}{hint}"),
            );
            None
        }
    }
}

/// `sensor_address`: `"IP"` or `"IP:PORT"` (the port the sensor sends from).
fn sensor_address(
    t: &mut Check<'_, '_, '_, '_>,
    value: Option<&str>,
) -> (Option<Ipv4Addr>, Option<u16>) {
    let at = t.at();
    if let Some(addr) = value.and_then(|s| SocketAddrV4::from_str(s).ok()) {
        if addr.port() == 0 {
            t.error_at(
                "sensor_address",
                format!("`sensor_address` {at}: port 0 is no sender's port; write the port the sensor sends from, or none"),
            );
            return (None, None);
        }
        return (Some(*addr.ip()), Some(addr.port()));
    }
    let what = format!("`sensor_address` {at} (or \"IP:PORT\" to check the sender's port too)");
    (ipv4(t, "sensor_address", value, &what), None)
}

/// An IPv4 address at `path` (`None`: not written, or not an address: reported).
fn ipv4(
    t: &mut Check<'_, '_, '_, '_>,
    path: &str,
    value: Option<&str>,
    what: &str,
) -> Option<Ipv4Addr> {
    let parsed = value.and_then(|s| Ipv4Addr::from_str(s).ok());
    let refused = t.refused(path);
    if refused || (value.is_some() && parsed.is_none()) {
        let found = t.found(path);
        t.error_at(
            path,
            format!("{what} must be an IPv4 address such as \"192.168.1.201\", found {found}"),
        );
    }
    parsed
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
        Source::Bag(b) => {
            out.push(("source", format!("bag://{}", b.path.display())));
            out.push(("topic", b.topic.clone()));
            out.push(("speed", speed(&b.speed)));
            out.push(("loop", b.looping.to_string()));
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
            }) | Source::Bag(BagSource {
                speed: Speed::Max,
                ..
            })
        )
    }
}

/// Default receive buffer: 32 MiB holds half a second of an Ouster 2048x128 at twice
/// its rate (8 MiB, the earlier default, held 130 ms, and a busy 2-core computer
/// stalled the decoder longer than that), so a scheduling hiccup of the decoder never
/// overflows the kernel's queue. It is a limit, not memory taken: the kernel queues
/// only what the node has not read yet.
pub const DEFAULT_RECV_BUFFER_BYTES: usize = 32 << 20;
