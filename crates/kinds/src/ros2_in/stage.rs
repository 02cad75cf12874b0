//! The stage of `ros2_in`'s folder (its node at work): built with the `zenoh` feature.

use super::params::*;

use std::time::Duration;

use anyhow::anyhow;
use lidarflow_node::{BoxError, Context, Frames, Produced, Source, WAKE_CHECK};
use lidarflow_profile::clock::monotonic_ns;
use lidarflow_ros2msg::rmw_zenoh::{
    Attachment, Durability, NodeIdentity, Qos, Reliability, POINT_CLOUD2,
};
use zenoh::handlers::{RingChannel, RingChannelHandler};
use zenoh::sample::Sample;
use zenoh::Wait;

use crate::bridge::{open_session, receive};
use crate::ros2::declare_token;
use crate::Stage;

/// Clouds queued between Zenoh's receive thread and the node; older ones are dropped
/// (and counted through the sequence gap) when the graph falls behind.
const RECEIVE_QUEUE: usize = 4;

/// The history depth the subscription advertises (rclcpp's customary `QoS(10)`).
const HISTORY_DEPTH: u32 = 10;

/// A `ros2_in` source: its session is opened at the first call, once its consumers are
/// connected.
pub struct Ros2In<'g> {
    params: &'g Ros2InParams,
    link: Option<Subscription>,
}

/// The open session, subscription, tokens and the publisher last heard from.
struct Subscription {
    _session: zenoh::Session,
    subscriber: zenoh::pubsub::Subscriber<RingChannelHandler<Sample>>,
    _tokens: [zenoh::liveliness::LivelinessToken; 2],
    key: String,
    /// The last publisher's GID and sequence number.
    last: Option<([u8; 16], i64)>,
    failed_receives: u32,
}

impl<'g> Ros2In<'g> {
    /// The source of a node with `params`.
    pub fn new(params: &'g Ros2InParams) -> Self {
        Self { params, link: None }
    }
}

impl Subscription {
    fn open(ctx: &Context, params: &Ros2InParams) -> anyhow::Result<Self> {
        let session = open_session(&params.endpoint)?;
        let topic = params.topic.trim_start_matches('/');
        let key = format!("{}/{topic}/{}/*", params.domain_id, POINT_CLOUD2.dds_name);
        let subscriber = session
            .declare_subscriber(key.clone())
            .with(RingChannel::new(RECEIVE_QUEUE))
            .wait()
            .map_err(|e| anyhow!("cannot subscribe to `{key}`: {e}"))?;
        let identity = NodeIdentity {
            domain_id: params.domain_id,
            zid: session.zid().to_string(),
            node_id: 0,
            namespace: params.namespace.clone(),
            name: params.node_name.clone(),
        };
        let qos = Qos {
            reliability: Reliability::Reliable,
            durability: Durability::Volatile,
            depth: HISTORY_DEPTH,
        };
        let ty = params.distro.message_type(POINT_CLOUD2);
        let tokens = [
            declare_token(&session, &identity.node_token())?,
            declare_token(
                &session,
                &identity.subscription_token(1, &params.topic, &ty, &qos),
            )?,
        ];
        tracing::info!(
            "[{}] ROS 2 node {} subscribed to {} ({}; connect {:?}, listen {:?})",
            ctx.name(),
            params.node_name,
            params.topic,
            POINT_CLOUD2.name,
            params.endpoint.connect,
            params.endpoint.listen
        );
        Ok(Self {
            _session: session,
            subscriber,
            _tokens: tokens,
            key,
            last: None,
            failed_receives: 0,
        })
    }

    /// Counts the clouds a publisher sent that never arrived, from its attachment.
    fn count_gap(&mut self, ctx: &mut Context, sample: &Sample) {
        let Some(attachment) = sample.attachment() else {
            return;
        };
        let Ok(a) = Attachment::decode(&attachment.to_bytes()) else {
            return;
        };
        if let Some((gid, last)) = self.last {
            // i128: the numbers are the sender's to claim.
            let gap = i128::from(a.sequence_number) - i128::from(last) - 1;
            if gid == a.source_gid && gap > 0 {
                ctx.recorder.dropped(u64::try_from(gap).unwrap_or(u64::MAX));
            }
        }
        self.last = Some((a.source_gid, a.sequence_number));
    }

    /// Publishes one cloud as a frame.
    fn handle(&mut self, ctx: &mut Context, frames: &mut Frames<'_>, sample: &Sample) {
        let received_ns = monotonic_ns();
        self.count_gap(ctx, sample);
        let bytes = sample.payload().to_bytes();
        crate::sources::send_cloud(ctx, frames, &bytes, received_ns, &self.key);
    }
}

impl Source for Ros2In<'_> {
    /// Publishes the next cloud (waiting up to the next stats, at most the SDK's
    /// wake-up check).
    fn produce(
        &mut self,
        ctx: &mut Context,
        frames: &mut Frames<'_>,
    ) -> Result<Produced, BoxError> {
        let link = match &mut self.link {
            Some(link) => link,
            None => self.link.insert(Subscription::open(ctx, self.params)?),
        };
        let nap = ctx
            .until_tick(monotonic_ns())
            .min(Duration::from_millis(50))
            .clamp(Duration::from_millis(1), WAKE_CHECK);
        if let Some(sample) = receive(&link.subscriber, nap, &mut link.failed_receives, &link.key)?
        {
            link.handle(ctx, frames, &sample);
        }
        Ok(Produced::Continue)
    }
}

/// Runs a `ros2_in` node (its registry entry).
pub(crate) fn start(stage: &mut Stage<'_>) -> anyhow::Result<()> {
    let source = Ros2In::new(stage.params::<Ros2InParams>()?);
    Ok(lidarflow_node::run_source(stage.as_mut(), source)?)
}
