//! `kind = "ros2"`: the ROS 2 domain, topics and frame ids its PointCloud2 and poses use.

use lidarflow_graph::read::{fields, Check, DataKind, Kind, KindDef, KindParams};
pub use lidarflow_ros2msg::rmw_zenoh::Distro;
pub use lidarflow_ros2msg::Layout;
use serde::Deserialize;

use crate::bridge::{describe_endpoint, endpoint, EndpointTable, ZenohEndpoint, ZenohMode};

/// Default `connect` of a `ros2` node: the Zenoh router a ROS 2 system with rmw_zenoh
/// runs on each computer (`ros2 run rmw_zenoh_cpp rmw_zenohd`), where rmw_zenoh's own
/// nodes connect by default.
pub const DEFAULT_ROS2_CONNECT: &str = "tcp/localhost:7447";

/// Default `domain_id`: ROS 2's default domain.
pub const DEFAULT_DOMAIN_ID: u32 = 0;

/// The largest `domain_id` ROS 2 allows (DDS's port arithmetic; rmw_zenoh keeps the
/// same range).
pub const MAX_DOMAIN_ID: u32 = 232;

/// Default `topic` of a `ros2` node.
pub const DEFAULT_ROS2_TOPIC: &str = "/lidarflow/points";

/// Default `pose_topic` of a `ros2` node.
pub const DEFAULT_ROS2_POSE_TOPIC: &str = "/lidarflow/pose";

/// Default `frame_id`: the sensor's frame, as ROS drivers call theirs (`velodyne`,
/// `os_sensor`) only per driver; `lidar` is neutral.
pub const DEFAULT_FRAME_ID: &str = "lidar";

/// Default `robot_frame_id`: REP 105's name for the robot's body frame, which points
/// of mounted sensors (`mount = {...}`) are in.
pub const DEFAULT_ROBOT_FRAME_ID: &str = "base_link";

/// Default `map_frame_id`: REP-105's name for the fixed world frame.
pub const DEFAULT_MAP_FRAME_ID: &str = "map";

/// Parameters of a `ros2` sink.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Ros2Params {
    /// Where the Zenoh session connects and listens.
    pub endpoint: ZenohEndpoint,
    /// The ROS domain.
    pub domain_id: u32,
    /// The PointCloud2 topic (absolute ROS name).
    pub topic: String,
    /// The PoseStamped topic when the input is a mapper.
    pub pose_topic: String,
    /// The clouds' `header.frame_id`.
    pub frame_id: String,
    /// The clouds' `header.frame_id` when their points are in the robot frame (their
    /// sensors' `mount`s).
    pub robot_frame_id: String,
    /// The poses' `header.frame_id`.
    pub map_frame_id: String,
    /// The ROS node name the topics appear under.
    pub node_name: String,
    /// The ROS namespace of that node (`/` for none).
    pub namespace: String,
    /// The PointCloud2 point layout (an Ouster one's rows are read from the graph when
    /// the node starts).
    pub layout: Layout,
    /// The ROS 2 distribution the subscribers run.
    pub distro: Distro,
}

/// The keys of a `ros2` node's table besides the endpoint's.
#[derive(Debug, Default, Deserialize)]
#[serde(default, deny_unknown_fields)]
struct Ros2Table {
    /// [`Ros2Params::domain_id`].
    domain_id: Option<i64>,
    /// [`Ros2Params::topic`].
    topic: Option<String>,
    /// [`Ros2Params::pose_topic`].
    pose_topic: Option<String>,
    /// [`Ros2Params::frame_id`].
    frame_id: Option<String>,
    /// [`Ros2Params::robot_frame_id`].
    robot_frame_id: Option<String>,
    /// [`Ros2Params::map_frame_id`].
    map_frame_id: Option<String>,
    /// [`Ros2Params::node_name`].
    node_name: Option<String>,
    /// [`Ros2Params::namespace`].
    namespace: Option<String>,
    /// [`Ros2Params::layout`].
    layout: Option<String>,
    /// [`Ros2Params::distro`].
    distro: Option<String>,
}

/// The `ros2` kind, for the registry.
pub const KIND: KindDef = KindDef::of::<Ros2Params>();

impl Kind for Ros2Params {
    const NAME: &'static str = "ros2";
    fn keys() -> Vec<&'static str> {
        let mut keys = fields::<EndpointTable>();
        keys.extend(fields::<Ros2Table>());
        keys
    }
    fn read(t: &mut Check<'_, '_, '_, '_>) -> Option<Self> {
        let endpoint = ros_endpoint(t);
        let p: Ros2Table = t.read()?;
        let domain_id = domain_id(t, p.domain_id);
        let topic = ros_name(t, "topic", p.topic, false);
        let pose_topic = ros_name(t, "pose_topic", p.pose_topic, false);
        let namespace = ros_name(t, "namespace", p.namespace, true);
        let frame_id = token(t, "frame_id", p.frame_id, false);
        let map_frame_id = token(t, "map_frame_id", p.map_frame_id, false);
        let robot_frame_id = token(t, "robot_frame_id", p.robot_frame_id, false);
        let node_name = token(t, "node_name", p.node_name, true);
        let layout = t
            .choice("layout", p.layout.as_deref(), &Layout::NAMES)
            .then(|| {
                p.layout
                    .as_deref()
                    .map_or(Some(Layout::default()), Layout::from_name)
            })
            .flatten();
        let distro = distro(t, p.distro.as_deref());
        Some(Ros2Params {
            endpoint,
            domain_id,
            topic: topic.unwrap_or_else(|| DEFAULT_ROS2_TOPIC.to_string()),
            pose_topic: pose_topic.unwrap_or_else(|| DEFAULT_ROS2_POSE_TOPIC.to_string()),
            frame_id: frame_id.unwrap_or_else(|| DEFAULT_FRAME_ID.to_string()),
            robot_frame_id: robot_frame_id.unwrap_or_else(|| DEFAULT_ROBOT_FRAME_ID.to_string()),
            map_frame_id: map_frame_id.unwrap_or_else(|| DEFAULT_MAP_FRAME_ID.to_string()),
            node_name: node_name.unwrap_or_else(|| t.name.replace('-', "_")),
            namespace: namespace.unwrap_or_else(|| "/".to_string()),
            layout: layout?,
            distro: distro?,
        })
    }
}

/// The Zenoh endpoint of a node that speaks to ROS 2: the local router by default, and
/// a client of a router on another computer unless `mode` says otherwise, as rmw_zenoh
/// advises (its router gossips subscribers' localhost addresses, which a peer on
/// another computer cannot reach).
pub(crate) fn ros_endpoint(t: &mut Check<'_, '_, '_, '_>) -> ZenohEndpoint {
    let mut endpoint = endpoint(t, &[DEFAULT_ROS2_CONNECT], &[]);
    if !t.has("mode") && endpoint.connect.iter().any(|l| names_another_computer(l)) {
        endpoint.mode = ZenohMode::Client;
    }
    endpoint
}

/// `domain_id`: 0 to [`MAX_DOMAIN_ID`] (not written or wrong, reported: the default).
pub(crate) fn domain_id(t: &mut Check<'_, '_, '_, '_>, value: Option<i64>) -> u32 {
    let range = 0..=i128::from(MAX_DOMAIN_ID);
    t.integer("domain_id", value, range, "")
        .then_some(value)
        .flatten()
        .and_then(|d| u32::try_from(d).ok())
        .unwrap_or(DEFAULT_DOMAIN_ID)
}

/// `distro` (not written: Jazzy); `None` when it names none (reported).
pub(crate) fn distro(t: &mut Check<'_, '_, '_, '_>, value: Option<&str>) -> Option<Distro> {
    t.choice("distro", value, &Distro::NAMES)
        .then(|| value.map_or(Some(Distro::default()), Distro::from_name))
        .flatten()
}

/// True when the locator `tcp/HOST:PORT` names a host that is not this computer's
/// loopback: not `localhost`, not a loopback (or unspecified) address. This computer's
/// own LAN address or hostname counts as another computer: a client then, which works
/// too, through the router.
pub fn names_another_computer(locator: &str) -> bool {
    let address = locator.split_once('/').map_or(locator, |(_, a)| a);
    let host = address
        .rsplit_once(':')
        .map_or(address, |(host, _)| host)
        .trim_start_matches('[')
        .trim_end_matches(']');
    let local_ip = host
        .parse::<std::net::IpAddr>()
        .is_ok_and(|ip| ip.to_canonical().is_loopback() || ip.is_unspecified());
    !(host.eq_ignore_ascii_case("localhost") || local_ip)
}

/// A ROS name at `path`: absolute (`/a/b`), letters, digits, `_` and `/`, no `//`, not
/// ending in `/` (a namespace may be just `/`); `None` when not written or wrong
/// (reported).
pub(crate) fn ros_name(
    t: &mut Check<'_, '_, '_, '_>,
    path: &str,
    value: Option<String>,
    namespace: bool,
) -> Option<String> {
    let valid = |text: &str| {
        text.starts_with('/')
            && (namespace && text == "/"
                || !text.ends_with('/')
                    && !text.contains("//")
                    && text
                        .split('/')
                        .skip(1)
                        .all(|part| part.chars().next().is_some_and(|c| !c.is_ascii_digit())))
            && text
                .chars()
                .all(|c| c.is_ascii_alphanumeric() || c == '_' || c == '/')
    };
    let expect = "an absolute ROS name like \"/lidar/points\" (letters, digits and `_` between \
                  single `/`, no part starting with a digit)";
    let ok = value.as_deref().is_none_or(valid);
    t.expect(path, expect, ok).then_some(value).flatten()
}

/// A frame id or ROS node name at `path`: letters, digits and `_` (a frame id also `/`,
/// a node name not starting with a digit); `None` when not written or wrong (reported).
pub(crate) fn token(
    t: &mut Check<'_, '_, '_, '_>,
    path: &str,
    value: Option<String>,
    node_name: bool,
) -> Option<String> {
    let valid = |text: &str| {
        !text.is_empty()
            && text.len() <= 255
            && text
                .chars()
                .all(|c| c.is_ascii_alphanumeric() || c == '_' || (!node_name && c == '/'))
            && !(node_name && text.starts_with(|c: char| c.is_ascii_digit()))
    };
    let allowed = if node_name {
        "letters, digits and `_`, not starting with a digit"
    } else {
        "letters, digits, `_` and `/`"
    };
    let expect = format!("a non-empty string of {allowed}");
    let ok = value.as_deref().is_none_or(valid);
    t.expect(path, &expect, ok).then_some(value).flatten()
}

/// `key = value` pairs of a `ros2` node, for `lidarflow check`.
fn describe(p: &Ros2Params) -> Vec<(&'static str, String)> {
    let mut out = describe_endpoint(&p.endpoint);
    out.extend([
        ("domain_id", p.domain_id.to_string()),
        ("topic", p.topic.clone()),
        ("pose_topic", p.pose_topic.clone()),
        ("frame_id", p.frame_id.clone()),
        ("robot_frame_id", p.robot_frame_id.clone()),
        ("map_frame_id", p.map_frame_id.clone()),
        ("node_name", p.node_name.clone()),
        ("namespace", p.namespace.clone()),
        ("layout", p.layout.name().to_string()),
        ("distro", p.distro.name().to_string()),
    ]);
    out
}

impl KindParams for Ros2Params {
    fn consumes(&self) -> Option<DataKind> {
        Some(DataKind::Points)
    }
    fn produces(&self) -> Option<DataKind> {
        None
    }
    fn describe(&self) -> Vec<(&'static str, String)> {
        describe(self)
    }
}

#[cfg(test)]
mod tests {
    use super::names_another_computer;

    #[test]
    fn loopback_locators_are_this_computer() {
        for local in [
            "tcp/localhost:7447",
            "tcp/LOCALHOST:7447",
            "tcp/127.0.0.1:7447",
            "tcp/127.8.9.1:7447",
            "tcp/[::1]:7447",
            "tcp/[::ffff:127.0.0.1]:7447",
            "tcp/0.0.0.0:7447",
        ] {
            assert!(!names_another_computer(local), "{local}");
        }
        for remote in [
            "tcp/192.168.1.10:7447",
            "tcp/robot.local:7447",
            "tcp/[fe80::1]:7447",
            "tcp/10.0.0.1:7447",
        ] {
            assert!(names_another_computer(remote), "{remote}");
        }
    }
}
