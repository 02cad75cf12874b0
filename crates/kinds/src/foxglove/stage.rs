//! The stage of `foxglove`'s folder (its node at work): built with the `viewer` feature.

use super::params::*;

use std::net::{SocketAddr, TcpListener, TcpStream};
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::{Arc, Mutex, MutexGuard};
use std::time::Duration;

use anyhow::Context;
use bytes::BytesMut;
use lidarflow_bus::{BoxSubscriber, Frame, PoseSubscriber};
use lidarflow_cloud::{ClusterBox, FramePose};
use lidarflow_foxglove::ws::{self, ClientMessage, StatusLevel};
use lidarflow_foxglove::{
    boxes_topic, points_topic, trajectory_topic, BoxEncoder, MessageKind, MountEncoder,
    PointCloudEncoder, PoseEncoder, MOUNTS_TOPIC, TRANSFORMS_TOPIC,
};
use lidarflow_graph::{NodeId, NodeKind};
use lidarflow_node::{BoxError, Context as NodeContext, Sink};
use lidarflow_profile::clock::monotonic_ns;
use tungstenite::handshake::server::{ErrorResponse, Request, Response};
use tungstenite::{Message, WebSocket};

use crate::Stage;

/// Channel indices (and ids: id = index + 1, since 0 reads as "unset" in some clients).
const POINTS: usize = 0;
const BOXES: usize = 1;
const TRANSFORMS: usize = 2;
const TRAJECTORY: usize = 3;
const MOUNTS: usize = 4;
/// Channels a server may advertise.
const CHANNELS: usize = 5;

/// Clients served at once. Each costs a thread and up to one frame per channel in
/// flight; a robot has a few people watching, not dozens, and a bound keeps a
/// misbehaving script from exhausting the node.
const MAX_CLIENTS: usize = 8;

/// How long a client's thread waits for the client to say something before it looks at
/// its outbox again: the most a frame waits before it is written (10 ms, a tenth of a
/// 10 Hz frame period).
const CLIENT_POLL: Duration = Duration::from_millis(10);

/// A write that makes no progress for this long ends the connection: the client is gone
/// or stalled (its frames meanwhile were dropped, not queued).
const WRITE_TIMEOUT: Duration = Duration::from_secs(5);

/// The boxes and poses upstream of a viewer sink: the nearest cluster node and mapper
/// on its input chain (the input itself included).
pub struct Upstream {
    /// The cluster node's name and its box subscription.
    pub boxes: Option<(String, BoxSubscriber)>,
    /// The mapper's name and its pose subscription.
    pub poses: Option<(String, PoseSubscriber)>,
    /// The mounted sensors upstream (every input's chain): node name and mount.
    pub mounts: Vec<(String, lidarflow_cloud::Mount)>,
}

impl Upstream {
    /// Subscribes to the box and pose topics of the nearest cluster node and mapper
    /// upstream of this node.
    pub fn open(stage: &Stage<'_>) -> anyhow::Result<Self> {
        let graph = stage.graph;
        let nearest = |want: fn(&NodeKind) -> bool| -> Option<NodeId> {
            let mut at = stage.node.input();
            while let Some(id) = at {
                let node = &graph.nodes[usize::from(id)];
                if want(&node.kind) {
                    return Some(id);
                }
                at = node.input();
            }
            None
        };
        let boxes = match nearest(|k| k.params().max_boxes().is_some()) {
            Some(id) => {
                let spec = lidarflow_node::spec::boxes(graph, id);
                let buffer = stage.node.buffer.min(spec.buffer);
                Some((
                    graph.nodes[usize::from(id)].name.clone(),
                    BoxSubscriber::create(&stage.bus, &spec, buffer)?,
                ))
            }
            None => None,
        };
        let poses = match nearest(|k| k.params().publishes_poses()) {
            Some(id) => {
                let spec = lidarflow_node::spec::poses(graph, id);
                Some((
                    graph.nodes[usize::from(id)].name.clone(),
                    PoseSubscriber::create(&stage.bus, &spec, spec.buffer)?,
                ))
            }
            None => None,
        };
        let mounts = crate::sources::mounts_upstream(graph, stage.node.id);
        Ok(Self {
            boxes,
            poses,
            mounts,
        })
    }

    /// Hands `each` the boxes of frame `sequence`, if they arrived (the clusterer sends
    /// a frame's boxes before its points: older box frames are skipped on the way).
    pub fn boxes_of(&mut self, sequence: u64, each: impl FnOnce(&[ClusterBox])) {
        let Some((_, subscriber)) = &mut self.boxes else {
            return;
        };
        while let Ok(Some(received)) = subscriber.receive() {
            let got = received.frame.header().sequence;
            if got == sequence {
                each(received.frame.points());
                return;
            }
            if got > sequence {
                return;
            }
        }
    }

    /// Hands `each` every pose that arrived since the last call, oldest first.
    pub fn new_poses(&mut self, mut each: impl FnMut(&FramePose)) {
        let Some((_, subscriber)) = &mut self.poses else {
            return;
        };
        while let Ok(Some(received)) = subscriber.receive() {
            for pose in received.frame.points() {
                each(pose);
            }
        }
    }
}

/// A frame in an outbox: the encoded message (shared by every client) and its time.
type Outgoing = (Arc<Vec<u8>>, u64);

/// One connected client, shared by its thread and the node.
#[derive(Default)]
struct Client {
    /// The client's subscription id per channel, if it subscribed.
    subscriptions: Mutex<[Option<u32>; CHANNELS]>,
    /// The newest message per channel not yet written to the client.
    outbox: Mutex<[Option<Outgoing>; CHANNELS]>,
    /// Set by its thread when the connection ended.
    closed: AtomicBool,
}

/// What the node and the server's threads share.
struct Shared {
    channels: Vec<ws::Channel>,
    clients: Mutex<Vec<Arc<Client>>>,
    /// Point frames that a client missed because it had not taken the previous one.
    dropped: AtomicU64,
    name: String,
    session_id: String,
}

/// Locks `m`, recovering the data if a thread panicked while holding it (the data is a
/// plain outbox or list that stays consistent).
fn lock<T>(m: &Mutex<T>) -> MutexGuard<'_, T> {
    m.lock().unwrap_or_else(std::sync::PoisonError::into_inner)
}

/// Buffers reused for encoded messages: one is free again once every client has
/// written it (its `Arc` is unique).
#[derive(Default)]
struct Pool(Vec<Arc<Vec<u8>>>);

impl Pool {
    /// A free buffer (cleared by the encoder), allocating only when clients hold them all.
    fn take(&mut self) -> &mut Arc<Vec<u8>> {
        let free = self.0.iter().position(|b| Arc::strong_count(b) == 1);
        let index = free.unwrap_or_else(|| {
            self.0.push(Arc::new(Vec::new()));
            self.0.len() - 1
        });
        &mut self.0[index]
    }
}

/// The sink: encoders, buffer pools and the server's shared state.
pub struct Foxglove {
    shared: Arc<Shared>,
    upstream: Upstream,
    clouds: PointCloudEncoder,
    boxes: BoxEncoder,
    poses: PoseEncoder,
    mounts: MountEncoder,
    pools: [Pool; CHANNELS],
    dropped_reported: u64,
}

impl Foxglove {
    /// Binds the listening socket, starts the accept thread, subscribes upstream.
    pub fn new(stage: &Stage<'_>, params: &FoxgloveParams) -> anyhow::Result<Self> {
        let upstream = Upstream::open(stage)?;
        let input = stage.input_name();
        let mut channels = vec![ws::Channel {
            id: channel_id(POINTS),
            topic: points_topic(input),
            kind: MessageKind::PointCloud,
        }];
        if let Some((name, _)) = &upstream.boxes {
            channels.push(ws::Channel {
                id: channel_id(BOXES),
                topic: boxes_topic(name),
                kind: MessageKind::SceneUpdate,
            });
        }
        if let Some((name, _)) = &upstream.poses {
            channels.push(ws::Channel {
                id: channel_id(TRANSFORMS),
                topic: TRANSFORMS_TOPIC.to_string(),
                kind: MessageKind::FrameTransform,
            });
            channels.push(ws::Channel {
                id: channel_id(TRAJECTORY),
                topic: trajectory_topic(name),
                kind: MessageKind::PosesInFrame,
            });
        }
        if !upstream.mounts.is_empty() {
            channels.push(ws::Channel {
                id: channel_id(MOUNTS),
                topic: MOUNTS_TOPIC.to_string(),
                kind: MessageKind::FrameTransforms,
            });
        }
        let listener = TcpListener::bind(params.listen).with_context(|| {
            format!(
                "cannot listen on {} for Foxglove (another foxglove node, or a Foxglove \
                 bridge, on that port?)",
                params.listen
            )
        })?;
        let bound = listener.local_addr().unwrap_or(params.listen);
        let topics: Vec<&str> = channels.iter().map(|c| c.topic.as_str()).collect();
        tracing::info!(
            "[{}] Foxglove: open connection ws://{bound} ({})",
            stage.node.name,
            topics.join(", ")
        );
        let shared = Arc::new(Shared {
            channels,
            clients: Mutex::new(Vec::with_capacity(MAX_CLIENTS)),
            dropped: AtomicU64::new(0),
            name: format!("lidarflow {} / {}", stage.graph.name, stage.node.name),
            session_id: monotonic_ns().to_string(),
        });
        let accepting = Arc::clone(&shared);
        let node_name = stage.node.name.clone();
        std::thread::Builder::new()
            .name("foxglove-accept".into())
            .spawn(move || accept(&listener, &accepting, &node_name))
            .context("cannot start the Foxglove server's thread")?;
        let output = &params.output;
        let (clouds, boxes, poses, mounts) = viewer_encoders(output, &upstream);
        Ok(Self {
            shared,
            upstream,
            clouds,
            boxes,
            poses,
            mounts,
            pools: Default::default(),
            dropped_reported: 0,
        })
    }

    /// Sends the frame (and its boxes, and new poses) to every subscribed client, and
    /// counts the point frames a client missed since the last frame as dropped.
    fn send_frame(&mut self, ctx: &mut NodeContext, frame: &Frame) {
        let header = frame.header();
        let stamp_ns = header.last_point_ns;
        let wanted = self.wanted();
        if wanted[POINTS] {
            let buffer = self.pools[POINTS].take();
            if let Some(out) = Arc::get_mut(buffer) {
                self.clouds.encode(header, frame.points(), out);
            }
            let buffer = Arc::clone(buffer);
            self.offer(POINTS, buffer, stamp_ns);
        }
        let mut boxes = None;
        if wanted[BOXES] {
            let (encoder, pool) = (&mut self.boxes, &mut self.pools[BOXES]);
            self.upstream.boxes_of(header.sequence, |found| {
                let buffer = pool.take();
                if let Some(out) = Arc::get_mut(buffer) {
                    encoder.encode(stamp_ns, found, out);
                }
                boxes = Some(Arc::clone(buffer));
            });
        } else {
            // Keep the subscription drained so it never holds back a batch replay.
            self.upstream.boxes_of(header.sequence, |_| {});
        }
        if let Some(buffer) = boxes {
            self.offer(BOXES, buffer, stamp_ns);
        }
        let mut transform = None;
        let (encoder, pool) = (&mut self.poses, &mut self.pools[TRANSFORMS]);
        self.upstream.new_poses(|pose| {
            // The trajectory takes every pose; the outbox only the newest transform.
            let buffer = pool.take();
            if let Some(out) = Arc::get_mut(buffer) {
                encoder.encode_transform(pose, out);
            }
            transform = Some((Arc::clone(buffer), pose.stamp_ns));
        });
        if let Some((buffer, pose_ns)) = transform {
            if wanted[TRANSFORMS] {
                self.offer(TRANSFORMS, buffer, pose_ns);
            }
            if wanted[TRAJECTORY] {
                let buffer = self.pools[TRAJECTORY].take();
                if let Some(out) = Arc::get_mut(buffer) {
                    self.poses.encode_trajectory(out);
                }
                let buffer = Arc::clone(buffer);
                self.offer(TRAJECTORY, buffer, pose_ns);
            }
        }
        if wanted[MOUNTS] && !self.mounts.is_empty() {
            // Sent with every frame, so a client that connects later has them too.
            let buffer = self.pools[MOUNTS].take();
            if let Some(out) = Arc::get_mut(buffer) {
                self.mounts.encode(stamp_ns, out);
            }
            let buffer = Arc::clone(buffer);
            self.offer(MOUNTS, buffer, stamp_ns);
        }
        let dropped = self.shared.dropped.load(Ordering::Relaxed);
        ctx.recorder
            .dropped(dropped.saturating_sub(self.dropped_reported));
        self.dropped_reported = dropped;
    }

    /// Which channels some client is subscribed to (closed clients are forgotten here).
    fn wanted(&self) -> [bool; CHANNELS] {
        let mut wanted = [false; CHANNELS];
        let mut clients = lock(&self.shared.clients);
        clients.retain(|c| !c.closed.load(Ordering::Relaxed));
        for client in clients.iter() {
            let subscriptions = lock(&client.subscriptions);
            for (w, s) in wanted.iter_mut().zip(subscriptions.iter()) {
                *w |= s.is_some();
            }
        }
        wanted
    }

    /// Puts `message` in the outbox of every client subscribed to `channel`.
    fn offer(&self, channel: usize, message: Arc<Vec<u8>>, stamp_ns: u64) {
        let clients = lock(&self.shared.clients);
        for client in clients.iter() {
            if lock(&client.subscriptions)[channel].is_none() {
                continue;
            }
            let mut outbox = lock(&client.outbox);
            let replaced = outbox[channel].replace((Arc::clone(&message), stamp_ns));
            if replaced.is_some() && channel == POINTS {
                self.shared.dropped.fetch_add(1, Ordering::Relaxed);
            }
        }
    }
}

impl Sink for Foxglove {
    /// Sends one frame to the clients; a client that cannot keep up loses frames
    /// (counted as dropped), it never fails the frame.
    fn consume(&mut self, ctx: &mut NodeContext, frame: &Frame) -> Result<(), BoxError> {
        self.send_frame(ctx, frame);
        Ok(())
    }
}

/// The encoders of a viewer sink (`foxglove`, `mcap`): clouds in their header's frame
/// (`frame_id`, or `robot_frame_id` for mounted sensors'), boxes and the mapper's poses
/// in the robot frame when a sensor upstream is mounted (else the sensor frame: a graph
/// that mixes mounted and unmounted sensors has no one frame for them), and the mounts,
/// robot -> sensor.
pub(crate) fn viewer_encoders(
    output: &ViewerOutput,
    upstream: &Upstream,
) -> (PointCloudEncoder, BoxEncoder, PoseEncoder, MountEncoder) {
    let frame_id = if upstream.mounts.is_empty() {
        &output.frame_id
    } else {
        &output.robot_frame_id
    };
    (
        PointCloudEncoder::new(&output.frame_id, &output.robot_frame_id),
        BoxEncoder::new(frame_id),
        PoseEncoder::new(frame_id, output.trajectory_poses),
        MountEncoder::new(&output.robot_frame_id, &upstream.mounts),
    )
}

/// The protocol's id of channel `index`.
fn channel_id(index: usize) -> u32 {
    index as u32 + 1
}

/// Accepts connections until the process ends, one named thread per client.
fn accept(listener: &TcpListener, shared: &Arc<Shared>, node: &str) {
    let mut next = 0u64;
    for stream in listener.incoming() {
        let Ok(stream) = stream else { continue };
        let peer = stream
            .peer_addr()
            .unwrap_or(SocketAddr::from(([0, 0, 0, 0], 0)));
        let client = Arc::new(Client::default());
        {
            let mut clients = lock(&shared.clients);
            clients.retain(|c| !c.closed.load(Ordering::Relaxed));
            if clients.len() >= MAX_CLIENTS {
                tracing::info!(
                    "[{node}] Foxglove: refused {peer}: already serving {MAX_CLIENTS} clients"
                );
                continue;
            }
            clients.push(Arc::clone(&client));
        }
        next += 1;
        let shared = Arc::clone(shared);
        let name = node.to_string();
        let spawned = std::thread::Builder::new()
            .name(format!("foxglove-client-{next}"))
            .spawn(move || {
                match serve(stream, &shared, &client) {
                    Ok(()) => tracing::info!("[{name}] Foxglove: {peer} disconnected"),
                    Err(e) => tracing::warn!("[{name}] Foxglove: {peer}: {e}"),
                }
                client.closed.store(true, Ordering::Relaxed);
            });
        if spawned.is_err() {
            tracing::warn!("[{node}] Foxglove: cannot start a thread for {peer}");
        }
    }
}

/// Accepts the handshake only for clients that speak one of [`ws::SUBPROTOCOLS`], and
/// confirms the one preferred.
fn negotiate(request: &Request, mut response: Response) -> Result<Response, ErrorResponse> {
    let offered = request
        .headers()
        .get_all("Sec-WebSocket-Protocol")
        .iter()
        .filter_map(|v| v.to_str().ok())
        .flat_map(|v| v.split(','));
    let Some(chosen) = ws::select_subprotocol(offered) else {
        let mut refusal = ErrorResponse::new(Some(format!(
            "this is a Foxglove WebSocket server; ask for the {} subprotocol",
            ws::SUBPROTOCOLS.join(" or ")
        )));
        *refusal.status_mut() = tungstenite::http::StatusCode::BAD_REQUEST;
        return Err(refusal);
    };
    if let Ok(value) = chosen.parse() {
        response
            .headers_mut()
            .insert("Sec-WebSocket-Protocol", value);
    }
    Ok(response)
}

/// Why a client's connection ended.
#[derive(Debug, thiserror::Error)]
enum ServeError {
    /// The WebSocket handshake failed.
    #[error("handshake failed: {0}")]
    Handshake(String),
    /// Reading or writing the connection failed.
    #[error("{0}")]
    Socket(#[from] tungstenite::Error),
    /// Setting socket options failed.
    #[error("{0}")]
    Io(#[from] std::io::Error),
}

/// Serves one client: handshake, `serverInfo` and `advertise`, then subscriptions in
/// and messages out until the client leaves.
fn serve(stream: TcpStream, shared: &Shared, client: &Client) -> Result<(), ServeError> {
    stream.set_nodelay(true)?;
    let mut socket = tungstenite::accept_hdr(stream, negotiate)
        .map_err(|e| ServeError::Handshake(e.to_string()))?;
    socket.get_ref().set_read_timeout(Some(CLIENT_POLL))?;
    socket.get_ref().set_write_timeout(Some(WRITE_TIMEOUT))?;
    socket.send(Message::text(ws::server_info(
        &shared.name,
        &shared.session_id,
    )))?;
    socket.send(Message::text(ws::advertise(&shared.channels)))?;
    let mut frame = BytesMut::new();
    loop {
        match socket.read() {
            Ok(Message::Text(text)) => handle_text(&mut socket, shared, client, text.as_str())?,
            Ok(Message::Close(_)) => return Ok(()),
            Ok(_) => {}
            Err(tungstenite::Error::Io(e))
                if matches!(
                    e.kind(),
                    std::io::ErrorKind::WouldBlock | std::io::ErrorKind::TimedOut
                ) => {}
            Err(tungstenite::Error::ConnectionClosed | tungstenite::Error::AlreadyClosed) => {
                return Ok(())
            }
            Err(e) => return Err(e.into()),
        }
        let pending = std::mem::take(&mut *lock(&client.outbox));
        let subscriptions = *lock(&client.subscriptions);
        for (channel, outgoing) in pending.into_iter().enumerate() {
            let (Some((message, stamp_ns)), Some(subscription)) =
                (outgoing, subscriptions[channel])
            else {
                continue;
            };
            // Reuses the frame's memory once tungstenite has let go of the last one.
            frame.clear();
            frame.reserve(ws::MESSAGE_DATA_HEADER_LEN + message.len());
            frame.extend_from_slice(&ws::message_data_header(subscription, stamp_ns));
            frame.extend_from_slice(&message);
            drop(message);
            socket.send(Message::Binary(frame.split().freeze()))?;
        }
    }
}

/// Applies a client's subscribe or unsubscribe; answers anything else with a status.
fn handle_text(
    socket: &mut WebSocket<TcpStream>,
    shared: &Shared,
    client: &Client,
    text: &str,
) -> Result<(), ServeError> {
    let reply = match ws::parse_client_message(text) {
        Ok(ClientMessage::Subscribe(pairs)) => {
            let mut subscriptions = lock(&client.subscriptions);
            let mut unknown = Vec::new();
            for (subscription, channel_id) in pairs {
                let known = shared.channels.iter().any(|c| c.id == channel_id);
                match usize::try_from(channel_id)
                    .ok()
                    .and_then(|id| id.checked_sub(1))
                {
                    Some(index) if known && index < CHANNELS => {
                        subscriptions[index] = Some(subscription);
                    }
                    _ => unknown.push(channel_id),
                }
            }
            (!unknown.is_empty()).then(|| {
                ws::status(
                    StatusLevel::Warning,
                    &format!("no channel with id {unknown:?}"),
                )
            })
        }
        Ok(ClientMessage::Unsubscribe(ids)) => {
            let mut subscriptions = lock(&client.subscriptions);
            for s in subscriptions.iter_mut() {
                if s.is_some_and(|s| ids.contains(&s)) {
                    *s = None;
                }
            }
            drop(subscriptions);
            // Frames already queued for those channels are no longer wanted.
            let mut outbox = lock(&client.outbox);
            let subscriptions = *lock(&client.subscriptions);
            for (slot, s) in outbox.iter_mut().zip(subscriptions) {
                if s.is_none() {
                    *slot = None;
                }
            }
            None
        }
        Ok(ClientMessage::Unsupported(op)) => Some(ws::status(
            StatusLevel::Warning,
            &format!("`{op}` is not supported: this server only publishes"),
        )),
        Err(e) => Some(ws::status(StatusLevel::Error, &e.to_string())),
    };
    if let Some(reply) = reply {
        socket.send(Message::text(reply))?;
    }
    Ok(())
}

/// Runs a `foxglove` node (its registry entry).
pub(crate) fn start(stage: &mut Stage<'_>) -> anyhow::Result<()> {
    let params = stage.params::<FoxgloveParams>()?;
    let foxglove = Foxglove::new(stage, params)?;
    Ok(lidarflow_node::run_sink(stage.as_mut(), foxglove)?)
}
