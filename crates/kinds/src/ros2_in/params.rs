//! `kind = "ros2_in"`: the ROS 2 topic, domain and node a PointCloud2 subscription uses.

use lidarflow_graph::read::{fields, Check, DataKind, Kind, KindDef, KindParams};
use serde::Deserialize;

use crate::bridge::{describe_endpoint, EndpointTable, ZenohEndpoint};
use crate::ros2::{distro, domain_id, ros_endpoint, ros_name, token, Distro};

/// Default `max_points`: an OS1-128 at 2048 columns, single return (6 MB a sample).
pub const DEFAULT_ROS2_IN_MAX_POINTS: usize = 128 * 2048;

/// The most points `max_points` may ask for (as a `bridge_in`'s).
pub const MAX_ROS2_IN_POINTS: i128 = 4 * 1024 * 1024;

/// Parameters of a `ros2_in` source.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Ros2InParams {
    /// Where the Zenoh session connects and listens.
    pub endpoint: ZenohEndpoint,
    /// The ROS domain.
    pub domain_id: u32,
    /// The PointCloud2 topic (absolute ROS name).
    pub topic: String,
    /// The ROS node name the subscription appears under.
    pub node_name: String,
    /// The ROS namespace of that node (`/` for none).
    pub namespace: String,
    /// The ROS 2 distribution whose type names the subscription's token uses (clouds of
    /// any distribution are received).
    pub distro: Distro,
    /// The most points a cloud may have (sizes the frames of the chain).
    pub max_points: usize,
}

/// The keys of a `ros2_in` node's table besides the endpoint's.
#[derive(Debug, Default, Deserialize)]
#[serde(default, deny_unknown_fields)]
struct Ros2InTable {
    /// [`Ros2InParams::domain_id`].
    domain_id: Option<i64>,
    /// [`Ros2InParams::topic`].
    topic: Option<String>,
    /// [`Ros2InParams::node_name`].
    node_name: Option<String>,
    /// [`Ros2InParams::namespace`].
    namespace: Option<String>,
    /// [`Ros2InParams::distro`].
    distro: Option<String>,
    /// [`Ros2InParams::max_points`].
    max_points: Option<i64>,
}

/// The `ros2_in` kind, for the registry.
pub const KIND: KindDef = KindDef::of::<Ros2InParams>();

impl Kind for Ros2InParams {
    const NAME: &'static str = "ros2_in";
    fn keys() -> Vec<&'static str> {
        let mut keys = fields::<EndpointTable>();
        keys.extend(fields::<Ros2InTable>());
        keys
    }
    /// `None` when `topic` is missing or a value is wrong (reported).
    fn read(t: &mut Check<'_, '_, '_, '_>) -> Option<Self> {
        let endpoint = ros_endpoint(t);
        let p: Ros2InTable = t.read()?;
        let name = t.name;
        if !t.has("topic") {
            t.missing(format!(
                "node `{name}` (kind ros2_in) has no `topic`; add the PointCloud2 topic to \
                 read, e.g. `topic = \"/velodyne_points\"`"
            ));
        }
        let topic = ros_name(t, "topic", p.topic, false);
        let domain_id = domain_id(t, p.domain_id);
        let namespace = ros_name(t, "namespace", p.namespace, true);
        let node_name = token(t, "node_name", p.node_name, true);
        let distro = distro(t, p.distro.as_deref());
        let max_points = crate::read::max_points(
            t,
            p.max_points,
            DEFAULT_ROS2_IN_MAX_POINTS,
            MAX_ROS2_IN_POINTS,
        );
        Some(Ros2InParams {
            endpoint,
            domain_id,
            topic: topic?,
            node_name: node_name.unwrap_or_else(|| t.name.replace('-', "_")),
            namespace: namespace.unwrap_or_else(|| "/".to_string()),
            distro: distro?,
            max_points: max_points?,
        })
    }
}

impl KindParams for Ros2InParams {
    fn consumes(&self) -> Option<DataKind> {
        None
    }
    fn produces(&self) -> Option<DataKind> {
        Some(DataKind::Points)
    }
    fn frame_capacity(&self) -> Option<usize> {
        Some(self.max_points)
    }
    fn describe(&self) -> Vec<(&'static str, String)> {
        let mut out = describe_endpoint(&self.endpoint);
        out.extend([
            ("domain_id", self.domain_id.to_string()),
            ("topic", self.topic.clone()),
            ("node_name", self.node_name.clone()),
            ("namespace", self.namespace.clone()),
            ("distro", self.distro.name().to_string()),
            ("max_points", self.max_points.to_string()),
        ]);
        out
    }
}
