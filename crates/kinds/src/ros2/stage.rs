//! The stage of `ros2`'s folder (its node at work): built with the `zenoh` feature.

use super::params::*;

use anyhow::anyhow;
use lidarflow_bus::{Frame, PoseSubscriber};
use lidarflow_node::{BoxError, Context, Sink};
use lidarflow_profile::clock::realtime_ns;
use lidarflow_ros2msg::rmw_zenoh::{
    gid_of, topic_key_expr, Attachment, Durability, MessageType, NodeIdentity, Qos, Reliability,
    POINT_CLOUD2, POSE_STAMPED, TF_MESSAGE,
};
use lidarflow_ros2msg::{
    encode_point_cloud, encode_pose_stamped, encode_tf_message, TransformStamped,
};
use zenoh::qos::CongestionControl;
use zenoh::Wait;
use zenoh_ext::{AdvancedPublisherBuilderExt, CacheConfig, MissDetectionConfig};

use crate::bridge::{open_session, ZenohMode};
use crate::Stage;

/// The history depth the publishers advertise: rclcpp's customary `QoS(10)`; with
/// volatile durability nothing is kept for late subscribers either way.
const HISTORY_DEPTH: u32 = 10;

/// tf2's transforms topic.
pub const TF_TOPIC: &str = "/tf";

/// The history depth of `/tf`: tf2's `DynamicBroadcasterQoS` (reliable, volatile, 100).
const TF_DEPTH: u32 = 100;

/// tf2's static transforms topic.
pub const TF_STATIC_TOPIC: &str = "/tf_static";

/// rmw_zenoh's heartbeat period for a reliable transient-local publisher (its
/// `SAMPLE_MISS_DETECTION_HEARTBEAT_PERIOD`): subscribers learn of a message they missed
/// and fetch it from the cache.
const HEARTBEAT: std::time::Duration = std::time::Duration::from_millis(500);

/// Declares the liveliness token `key` (what makes an entity visible to `ros2 node list`
/// and `ros2 topic list`).
pub(crate) fn declare_token(
    session: &zenoh::Session,
    key: &str,
) -> anyhow::Result<zenoh::liveliness::LivelinessToken> {
    session
        .liveliness()
        .declare_token(key.to_string())
        .wait()
        .map_err(|e| anyhow!("cannot declare the liveliness token `{key}`: {e}"))
}

/// The attachment of message number `sequence_number` of the publisher `gid`, now.
fn attachment(sequence_number: i64, gid: [u8; 16]) -> Vec<u8> {
    Attachment {
        sequence_number,
        source_timestamp_ns: i64::try_from(realtime_ns()).unwrap_or(i64::MAX),
        source_gid: gid,
    }
    .encode()
    .to_vec()
}

/// The sensors' mounts on `/tf_static`, sent once: its publisher (with the cache late
/// subscribers query) and token live as long as the node.
struct StaticTransforms {
    _publisher: zenoh_ext::AdvancedPublisher<'static>,
    _token: zenoh::liveliness::LivelinessToken,
}

impl StaticTransforms {
    /// Declares the transient-local publisher and sends `mounts` (sensor frame, mount)
    /// under `robot_frame_id`, stamped now.
    fn send(
        session: &zenoh::Session,
        identity: &NodeIdentity,
        distro: Distro,
        entity_id: u32,
        robot_frame_id: &str,
        mounts: &[(String, lidarflow_cloud::Mount)],
    ) -> anyhow::Result<Self> {
        let tf_message = distro.message_type(TF_MESSAGE);
        let key = topic_key_expr(identity.domain_id, TF_STATIC_TOPIC, &tf_message);
        let qos = Qos {
            reliability: Reliability::Reliable,
            durability: Durability::TransientLocal,
            depth: 1,
        };
        let token_key = identity.publisher_token(entity_id, TF_STATIC_TOPIC, &tf_message, &qos);
        // As rmw_zenoh declares a reliable transient-local publisher: a cache of `depth`
        // messages, detectable by late subscribers, with sporadic heartbeats.
        let publisher = session
            .declare_publisher(key.clone())
            .congestion_control(CongestionControl::Drop)
            .cache(CacheConfig::default().max_samples(qos.depth as usize))
            .sample_miss_detection(MissDetectionConfig::default().sporadic_heartbeat(HEARTBEAT))
            .publisher_detection()
            .wait()
            .map_err(|e| anyhow!("cannot publish on `{key}`: {e}"))?;
        let token = declare_token(session, &token_key)?;
        let stamp_ns = realtime_ns();
        let transforms: Vec<TransformStamped<'_>> = mounts
            .iter()
            .map(|(sensor, mount)| TransformStamped {
                stamp_ns,
                frame_id: robot_frame_id,
                child_frame_id: sensor,
                translation_m: mount.translation_m.map(f64::from),
                rotation_xyzw: mount.quaternion_xyzw(),
            })
            .collect();
        let mut message = Vec::new();
        encode_tf_message(&transforms, &mut message);
        publisher
            .put(message)
            .attachment(attachment(1, gid_of(&token_key)))
            .wait()
            .map_err(|e| anyhow!("cannot send the mounts on {TF_STATIC_TOPIC}: {e}"))?;
        Ok(Self {
            _publisher: publisher,
            _token: token,
        })
    }
}

/// One ROS 2 publisher: its Zenoh publisher, token and attachment state.
struct RosPublisher {
    publisher: zenoh::pubsub::Publisher<'static>,
    _token: zenoh::liveliness::LivelinessToken,
    gid: [u8; 16],
    /// Messages sent; rmw_zenoh's sequence numbers start at 1.
    sent: i64,
    last_len: usize,
}

impl RosPublisher {
    /// A reliable, volatile publisher of `ty` on `topic` advertising a history of
    /// `depth` (what subscribers match QoS on; nothing is kept).
    fn declare(
        session: &zenoh::Session,
        identity: &NodeIdentity,
        distro: Distro,
        entity_id: u32,
        topic: &str,
        ty: MessageType,
        depth: u32,
    ) -> anyhow::Result<Self> {
        let ty = &distro.message_type(ty);
        let key = topic_key_expr(identity.domain_id, topic, ty);
        let qos = Qos {
            reliability: Reliability::Reliable,
            durability: Durability::Volatile,
            depth,
        };
        let token_key = identity.publisher_token(entity_id, topic, ty, &qos);
        // rmw_zenoh publishes reliable keep-last topics with congestion control Drop.
        let publisher = session
            .declare_publisher(key.clone())
            .congestion_control(CongestionControl::Drop)
            .wait()
            .map_err(|e| anyhow!("cannot publish on `{key}`: {e}"))?;
        let token = declare_token(session, &token_key)?;
        Ok(Self {
            publisher,
            _token: token,
            gid: gid_of(&token_key),
            sent: 0,
            last_len: 0,
        })
    }

    /// Sends one message that `encode` writes into a fresh buffer.
    fn send(&mut self, encode: impl FnOnce(&mut Vec<u8>)) -> zenoh::Result<()> {
        let mut message = Vec::with_capacity(self.last_len);
        encode(&mut message);
        self.last_len = message.len();
        self.sent += 1;
        self.publisher
            .put(message)
            .attachment(attachment(self.sent, self.gid))
            .wait()
    }
}

/// A mapper input's poses and their two publishers.
struct Poses {
    /// The mapper's pose topic.
    subscriber: PoseSubscriber,
    /// `PoseStamped` on `pose_topic`.
    stamped: RosPublisher,
    /// `TFMessage` on `/tf`.
    tf: RosPublisher,
}

/// A `ros2` sink.
pub struct Ros2 {
    _session: zenoh::Session,
    _node_token: zenoh::liveliness::LivelinessToken,
    points: RosPublisher,
    /// The mapper's poses: as `PoseStamped`, and as the transform map -> the points'
    /// frame on `/tf`.
    poses: Option<Poses>,
    _mounts: Option<StaticTransforms>,
    frame_id: String,
    robot_frame_id: String,
    map_frame_id: String,
    /// The clouds' point layout (an Ouster one with its rows).
    layout: Layout,
}

impl Ros2 {
    /// Opens the session, declares the node and its publishers (poses too when the
    /// input is a mapper).
    pub fn new(stage: &Stage<'_>, params: &Ros2Params) -> anyhow::Result<Self> {
        let remote = params
            .endpoint
            .connect
            .iter()
            .find(|l| names_another_computer(l));
        if let (ZenohMode::Peer, Some(router)) = (params.endpoint.mode, remote) {
            tracing::warn!(
                "[{}] `mode = \"peer\"` with a router on another computer ({router}): \
                 rmw_zenoh's maintainers advise client mode there (the router tells a peer \
                 its subscribers' localhost addresses, which it cannot reach, and whether it \
                 then forwards the peer's data depends on its version and config); remove \
                 `mode` (a client of a remote router is the default) or set \
                 `mode = \"client\"`",
                stage.node.name
            );
        }
        let session = open_session(&params.endpoint)?;
        let identity = NodeIdentity {
            domain_id: params.domain_id,
            zid: session.zid().to_string(),
            node_id: 0,
            namespace: params.namespace.clone(),
            name: params.node_name.clone(),
        };
        let node_key = identity.node_token();
        let node_token = declare_token(&session, &node_key)?;
        let distro = params.distro;
        let points = RosPublisher::declare(
            &session,
            &identity,
            distro,
            1,
            &params.topic,
            POINT_CLOUD2,
            HISTORY_DEPTH,
        )?;
        let mapper_input = stage.node.input().filter(|&id| {
            stage
                .graph
                .nodes
                .get(usize::from(id))
                .is_some_and(|n| n.kind.params().publishes_poses())
        });
        let poses = match mapper_input {
            Some(id) => {
                let spec = lidarflow_node::spec::poses(stage.graph, id);
                let subscriber = PoseSubscriber::create(&stage.bus, &spec, spec.buffer)?;
                let stamped = RosPublisher::declare(
                    &session,
                    &identity,
                    distro,
                    2,
                    &params.pose_topic,
                    POSE_STAMPED,
                    HISTORY_DEPTH,
                )?;
                let tf = RosPublisher::declare(
                    &session, &identity, distro, 4, TF_TOPIC, TF_MESSAGE, TF_DEPTH,
                )?;
                Some(Poses {
                    subscriber,
                    stamped,
                    tf,
                })
            }
            None => None,
        };
        let mounts = crate::sources::mounts_upstream(stage.graph, stage.node.id);
        let static_transforms = if mounts.is_empty() {
            None
        } else {
            Some(StaticTransforms::send(
                &session,
                &identity,
                distro,
                3,
                &params.robot_frame_id,
                &mounts,
            )?)
        };
        let layout = match params.layout {
            Layout::Ouster { .. } => Layout::Ouster {
                rows: ouster_rows_upstream(stage)?,
            },
            layout => layout,
        };
        tracing::info!(
            "[{}] ROS 2 {} node {}{}{} (domain {}): {} as {} ({} layout){}{}",
            stage.node.name,
            distro.name(),
            params.namespace,
            if params.namespace.ends_with('/') {
                ""
            } else {
                "/"
            },
            params.node_name,
            params.domain_id,
            params.topic,
            POINT_CLOUD2.name,
            layout.name(),
            if poses.is_some() {
                format!(
                    ", {} as {} and on {TF_TOPIC} (`{}` -> the points' frame)",
                    params.pose_topic, POSE_STAMPED.name, params.map_frame_id
                )
            } else {
                String::new()
            },
            if mounts.is_empty() {
                String::new()
            } else {
                format!(
                    ", {} sensor mount(s) under `{}` on {TF_STATIC_TOPIC} (transient local)",
                    mounts.len(),
                    params.robot_frame_id
                )
            }
        );
        Ok(Self {
            _session: session,
            _node_token: node_token,
            points,
            poses,
            _mounts: static_transforms,
            frame_id: params.frame_id.clone(),
            robot_frame_id: params.robot_frame_id.clone(),
            map_frame_id: params.map_frame_id.clone(),
            layout,
        })
    }
}

/// The rows (beams) of the Ouster sensors the node's clouds come from, all the same: the
/// `ouster` layout counts `ring` from the top beam as ouster-ros does (lidarflow counts
/// from the bottom one), which takes the sensor's rows.
fn ouster_rows_upstream(stage: &Stage<'_>) -> anyhow::Result<u16> {
    let mut rows: Vec<(String, u16)> = Vec::new();
    for node in crate::sources::upstream(stage.graph, stage.node.id) {
        if let Some(p) = node.kind.get::<crate::ouster::OusterParams>() {
            let n = p
                .info
                .as_ref()
                .map_or(crate::ouster::SIM_CHANNELS as u16, |info| {
                    info.pixels_per_column
                });
            rows.push((node.name.clone(), n));
        } else if crate::sources::of(&node.kind).is_some() {
            rows.push((node.name.clone(), 0));
        }
    }
    match &rows[..] {
        [(_, n), rest @ ..] if *n > 0 && rest.iter().all(|(_, m)| m == n) => Ok(*n),
        _ => {
            let found: Vec<String> = rows
                .iter()
                .map(|(name, n)| match n {
                    0 => format!("{name} (not an ouster node)"),
                    n => format!("{name} ({n} rows)"),
                })
                .collect();
            Err(anyhow!(
                "`layout = \"ouster\"` writes ouster-ros's `ring` (the row, 0 = the top beam), \
                 which needs the clouds to come from ouster sensors of one row count; \
                 upstream: {}; use `layout = \"lidarflow\"` or another layout",
                if found.is_empty() {
                    "no sensor".to_string()
                } else {
                    found.join(", ")
                }
            ))
        }
    }
}

impl Sink for Ros2 {
    /// Publishes one frame (stamped with its first point's sensor time), then the poses
    /// the mapper sent since the last frame; a pose not sent is a partial failure.
    fn consume(&mut self, ctx: &mut Context, frame: &Frame) -> Result<(), BoxError> {
        let header = frame.header();
        let frame_id = if header.in_robot_frame() {
            &self.robot_frame_id
        } else {
            &self.frame_id
        };
        let (points, layout) = (frame.points(), self.layout);
        self.points
            .send(|out| encode_point_cloud(header.first_point_ns, frame_id, layout, points, out))?;
        if let Some(poses) = &mut self.poses {
            // The mapper sends a frame's pose before its points: drain what has come.
            // Its poses are of the frame its points are in (the robot's when mounted).
            let map_frame_id = self.map_frame_id.as_str();
            while let Ok(Some(received)) = poses.subscriber.receive() {
                let child_frame_id = if received.frame.header().in_robot_frame() {
                    self.robot_frame_id.as_str()
                } else {
                    self.frame_id.as_str()
                };
                for pose in received.frame.points() {
                    let sent = poses.stamped.send(|out| {
                        encode_pose_stamped(
                            pose.stamp_ns,
                            map_frame_id,
                            pose.position_m,
                            pose.orientation_xyzw,
                            out,
                        )
                    });
                    if let Err(e) = sent {
                        ctx.partial_failure(&format_args!("pose: {e}"));
                    }
                    let transform = TransformStamped {
                        stamp_ns: pose.stamp_ns,
                        frame_id: map_frame_id,
                        child_frame_id,
                        translation_m: pose.position_m,
                        rotation_xyzw: pose.orientation_xyzw,
                    };
                    let sent = poses
                        .tf
                        .send(|out| encode_tf_message(std::slice::from_ref(&transform), out));
                    if let Err(e) = sent {
                        ctx.partial_failure(&format_args!("{TF_TOPIC}: {e}"));
                    }
                }
            }
        }
        Ok(())
    }
}

/// Runs a `ros2` node (its registry entry).
pub(crate) fn start(stage: &mut Stage<'_>) -> anyhow::Result<()> {
    let params = stage.params::<Ros2Params>()?;
    let ros2 = Ros2::new(stage, params)?;
    Ok(lidarflow_node::run_sink(stage.as_mut(), ros2)?)
}
