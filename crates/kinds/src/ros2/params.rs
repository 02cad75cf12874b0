//! `kind = "ros2"`: the ROS 2 domain, topics and frame ids its PointCloud2 and poses use.

use std::ops::Range;
use std::sync::Arc;

use lidarflow_graph::read::{Checker, DataKind, Entries, KindDef, KindParams, NodeTable, Value};
use toml::de::DeValue;

use crate::bridge::{describe_endpoint, ZenohEndpoint};
use crate::read::Reader;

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
    /// The poses' `header.frame_id`.
    pub map_frame_id: String,
    /// The ROS node name the topics appear under.
    pub node_name: String,
    /// The ROS namespace of that node (`/` for none).
    pub namespace: String,
}

/// Every key a `ros2` node may have besides the common ones.
pub const ROS2_KEYS: &[&str] = &[
    "mode",
    "connect",
    "listen",
    "domain_id",
    "topic",
    "pose_topic",
    "frame_id",
    "map_frame_id",
    "node_name",
    "namespace",
];

impl Reader<'_, '_> {
    /// A `ros2` node's parameters.
    pub(crate) fn ros2(
        &mut self,
        entries: &mut Entries<'_, '_>,
        name: &str,
        name_span: Range<usize>,
    ) -> Ros2Params {
        let at = format!("in node `{name}`");
        let endpoint = self.endpoint(entries, &at, name_span.start, &[DEFAULT_ROS2_CONNECT], &[]);
        let mut params = Ros2Params {
            endpoint,
            domain_id: DEFAULT_DOMAIN_ID,
            topic: DEFAULT_ROS2_TOPIC.to_string(),
            pose_topic: DEFAULT_ROS2_POSE_TOPIC.to_string(),
            frame_id: DEFAULT_FRAME_ID.to_string(),
            map_frame_id: DEFAULT_MAP_FRAME_ID.to_string(),
            node_name: name.replace('-', "_"),
            namespace: "/".to_string(),
        };
        if let Some((_, v)) = entries.take("domain_id") {
            let what = format!("`domain_id` {at}");
            if let Some(d) = self.integer(v, &what, 0..=i128::from(MAX_DOMAIN_ID), "") {
                params.domain_id = u32::try_from(d).unwrap_or(DEFAULT_DOMAIN_ID);
            }
        }
        for key in ["topic", "pose_topic", "namespace"] {
            let Some((_, v)) = entries.take(key) else {
                continue;
            };
            let Some(text) = self.ros_name(v, &format!("`{key}` {at}"), key == "namespace") else {
                continue;
            };
            match key {
                "topic" => params.topic = text,
                "pose_topic" => params.pose_topic = text,
                _ => params.namespace = text,
            }
        }
        for key in ["frame_id", "map_frame_id", "node_name"] {
            let Some((_, v)) = entries.take(key) else {
                continue;
            };
            let what = format!("`{key}` {at}");
            let Some(text) = self.token_string(v, &what, key == "node_name") else {
                continue;
            };
            match key {
                "frame_id" => params.frame_id = text,
                "map_frame_id" => params.map_frame_id = text,
                _ => params.node_name = text,
            }
        }
        params
    }

    /// A ROS name: absolute (`/a/b`), letters, digits, `_` and `/`, no `//`, not ending
    /// in `/` (a namespace may be just `/`).
    pub(crate) fn ros_name(
        &mut self,
        value: &Value<'_>,
        what: &str,
        namespace: bool,
    ) -> Option<String> {
        let text = match value.get_ref() {
            DeValue::String(s) => s.to_string(),
            _ => String::new(),
        };
        let valid = text.starts_with('/')
            && (namespace && text == "/"
                || !text.ends_with('/')
                    && !text.contains("//")
                    && text
                        .split('/')
                        .skip(1)
                        .all(|part| part.chars().next().is_some_and(|c| !c.is_ascii_digit())))
            && text
                .chars()
                .all(|c| c.is_ascii_alphanumeric() || c == '_' || c == '/');
        if !valid {
            let found = self.found(value);
            self.error(
                value.span().start,
                format!(
                    "{what} must be an absolute ROS name like \"/lidar/points\" (letters, \
                     digits and `_` between single `/`, no part starting with a digit), found {found}"
                ),
            );
            return None;
        }
        Some(text)
    }
}

/// `key = value` pairs of a `ros2` node, for `lidarflow check`.
fn describe(p: &Ros2Params) -> Vec<(&'static str, String)> {
    let mut out = describe_endpoint(&p.endpoint);
    out.extend([
        ("domain_id", p.domain_id.to_string()),
        ("topic", p.topic.clone()),
        ("pose_topic", p.pose_topic.clone()),
        ("frame_id", p.frame_id.clone()),
        ("map_frame_id", p.map_frame_id.clone()),
        ("node_name", p.node_name.clone()),
        ("namespace", p.namespace.clone()),
    ]);
    out
}

/// The `ros2` kind, for the registry.
pub const KIND: KindDef = KindDef {
    name: "ros2",
    keys: || ROS2_KEYS.to_vec(),
    read,
};

fn read(c: &mut Checker<'_>, t: &mut NodeTable<'_, '_, '_>) -> Option<Arc<dyn KindParams>> {
    Some(Arc::new(Reader(c).ros2(
        t.entries,
        t.name,
        t.name_span.clone(),
    )))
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
