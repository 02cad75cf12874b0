//! The stage of `bridge`'s folder (its node at work): built with the `zenoh` feature.

use super::params::*;

use std::io::Read as _;
use std::sync::{Arc, Mutex};
use std::time::Duration;

use anyhow::{anyhow, Context as _};
use lidarflow_bus::Frame;
use lidarflow_cloud::{FrameHeader, Point};
use lidarflow_link::{
    decode_points, encode_frame, one_way_ns, LinkGaps, LinkHeader, Ping, HEADER_BYTES, POINT_BYTES,
};
use lidarflow_profile::clock::{monotonic_ns, realtime_ns};
use zenoh::handlers::{RingChannel, RingChannelHandler};
use zenoh::qos::CongestionControl;
use zenoh::sample::Sample;
use zenoh::Wait;

use crate::Stage;
use lidarflow_node::{BoxError, Context, Frames, Produced, Sink, Source, WAKE_CHECK};

/// Messages `bridge_in` queues between Zenoh's receive thread and the node: as the
/// graph's [`lidarflow_graph::DEFAULT_BUFFER`], the oldest overwritten when full (and
/// counted lost), so a stalled receiver holds at most this many frames.
const RECEIVE_QUEUE: usize = 4;

/// How often `bridge_in` pings the sender: once a second, like the stats.
const PING_INTERVAL_NS: u64 = 1_000_000_000;

/// How long a ping may take before it counts as unanswered.
const PING_TIMEOUT: Duration = Duration::from_secs(1);

/// How often the link's round trip is logged.
const LINK_LOG_INTERVAL_NS: u64 = 10_000_000_000;

/// When the link's round trip is first logged: after a few pings have had their chance.
const FIRST_LINK_LOG_NS: u64 = 3_000_000_000;

/// Points decoded per read from the message (12 kB of stack).
const CHUNK_POINTS: usize = 512;

/// Opens a Zenoh session with `endpoint`'s mode and locators; multicast scouting stays
/// off, so sessions only meet the locators the graph names (two robots on one network do
/// not find each other by accident).
pub(crate) fn open_session(endpoint: &ZenohEndpoint) -> anyhow::Result<zenoh::Session> {
    let mut config = zenoh::Config::default();
    let json = |list: &[String]| serde_json::to_string(list).unwrap_or_else(|_| "[]".into());
    let set = |config: &mut zenoh::Config, key: &str, value: &str| {
        config
            .insert_json5(key, value)
            .map_err(|e| anyhow!("Zenoh configuration `{key} = {value}`: {e}"))
    };
    set(
        &mut config,
        "mode",
        &format!("\"{}\"", endpoint.mode.as_str()),
    )?;
    set(&mut config, "scouting/multicast/enabled", "false")?;
    if !endpoint.connect.is_empty() {
        set(&mut config, "connect/endpoints", &json(&endpoint.connect))?;
    }
    if !endpoint.listen.is_empty() {
        set(&mut config, "listen/endpoints", &json(&endpoint.listen))?;
    }
    zenoh::open(config).wait().map_err(|e| {
        anyhow!(
            "cannot open the Zenoh session (connect {:?}, listen {:?}): {e}",
            endpoint.connect,
            endpoint.listen
        )
    })
}

/// A `bridge_out` sink.
pub struct BridgeOut {
    _session: zenoh::Session,
    publisher: zenoh::pubsub::Publisher<'static>,
    _ping: zenoh::query::Queryable<()>,
    link_sequence: u64,
    /// Bytes of the last message, so the next buffer is allocated at its size at once.
    last_len: usize,
}

impl BridgeOut {
    /// Opens the session, the publisher of the input's key and the ping responder.
    pub fn new(stage: &Stage<'_>, params: &BridgeOutParams) -> anyhow::Result<Self> {
        let input = stage
            .node
            .input()
            .and_then(|id| stage.graph.nodes.get(usize::from(id)))
            .context("bridge_out without an input")?;
        let key = bridge_key_expr(&stage.graph.name, &input.name);
        let session = open_session(&params.endpoint)?;
        // Drop, not block: a slow link loses frames (counted by the receiver) instead of
        // stalling this node and, behind it, its input's buffer.
        let publisher = session
            .declare_publisher(key.clone())
            .congestion_control(CongestionControl::Drop)
            .wait()
            .map_err(|e| anyhow!("cannot publish on `{key}`: {e}"))?;
        let ping_key = format!("{key}/ping");
        let ping = session
            .declare_queryable(ping_key.clone())
            .callback(|query| {
                let now = realtime_ns().to_le_bytes();
                let _ = query.reply(query.key_expr().clone(), now.to_vec()).wait();
            })
            .wait()
            .map_err(|e| anyhow!("cannot answer pings on `{ping_key}`: {e}"))?;
        tracing::info!(
            "[{}] sending `{}` on `{key}` (listen {:?}, connect {:?})",
            stage.node.name,
            input.name,
            params.endpoint.listen,
            params.endpoint.connect
        );
        Ok(Self {
            _session: session,
            publisher,
            _ping: ping,
            link_sequence: 0,
            last_len: 0,
        })
    }
}

impl Sink for BridgeOut {
    /// Sends one frame.
    fn consume(&mut self, _ctx: &mut Context, frame: &Frame) -> Result<(), BoxError> {
        let header = frame.header();
        let age_ns = monotonic_ns().saturating_sub(header.source_complete_ns);
        let link = LinkHeader::of_frame(
            header,
            frame.points().len(),
            self.link_sequence,
            realtime_ns(),
            age_ns,
        );
        let mut message = Vec::with_capacity(self.last_len.max(HEADER_BYTES));
        encode_frame(&link, frame.points(), &mut message);
        self.last_len = message.len();
        self.link_sequence += 1;
        self.publisher.put(message).wait()?;
        Ok(())
    }
}

/// The pings of a `bridge_in`: one a second, each answer timed in Zenoh's callback (not
/// when the node next looks), the best recent estimate kept.
struct Pinger {
    key: String,
    next_ns: u64,
    /// Answers land here from Zenoh's thread.
    answers: Arc<Mutex<Vec<Ping>>>,
    /// The answered ping with the shortest round trip since the last log (the least
    /// asymmetry, so the best clock estimate), and how many were answered.
    best: Option<Ping>,
    answered: u32,
    /// The clock offset in use (from the best ping so far).
    sender_clock_ahead_ns: i64,
    best_round_trip_ns: u64,
    /// Pings answered over the whole run.
    answered_total: u64,
    next_log_ns: u64,
}

impl Pinger {
    /// Sends a ping when one is due, and takes the answers that have come.
    fn poll(&mut self, session: &zenoh::Session, now_ns: u64, node: &str) {
        if let Ok(mut answers) = self.answers.lock() {
            for ping in answers.drain(..) {
                self.answered += 1;
                self.answered_total += 1;
                if self
                    .best
                    .is_none_or(|b| ping.round_trip_ns() < b.round_trip_ns())
                {
                    self.best = Some(ping);
                }
                if ping.round_trip_ns() <= self.best_round_trip_ns {
                    self.best_round_trip_ns = ping.round_trip_ns();
                    self.sender_clock_ahead_ns = ping.sender_clock_ahead_ns();
                }
            }
        }
        if now_ns >= self.next_ns {
            self.next_ns = now_ns + PING_INTERVAL_NS;
            let answers = Arc::clone(&self.answers);
            let sent_realtime_ns = realtime_ns();
            // A ping that cannot go out is retried at the next interval.
            let _ = session
                .get(self.key.as_str())
                .timeout(PING_TIMEOUT)
                .callback(move |reply| {
                    let received_realtime_ns = realtime_ns();
                    let Ok(sample) = reply.result() else {
                        return;
                    };
                    let bytes = sample.payload().to_bytes();
                    let Ok(sender) = <[u8; 8]>::try_from(bytes.as_ref()) else {
                        return;
                    };
                    if let Ok(mut answers) = answers.lock() {
                        answers.push(Ping {
                            sent_realtime_ns,
                            received_realtime_ns,
                            sender_realtime_ns: u64::from_le_bytes(sender),
                        });
                    }
                })
                .wait();
        }
        if now_ns >= self.next_log_ns {
            self.next_log_ns = now_ns + LINK_LOG_INTERVAL_NS;
            match self.best.take() {
                Some(best) => tracing::info!(
                    "[{node}] link: round trip {:.3} ms (best of {} pings), sender clock ahead \
                     by {:+.3} ms",
                    best.round_trip_ns() as f64 / 1e6,
                    self.answered,
                    best.sender_clock_ahead_ns() as f64 / 1e6
                ),
                None => {
                    tracing::info!("[{node}] link: no ping answered yet (is the sender running?)")
                }
            }
            self.answered = 0;
        }
    }

    /// The run's best round trip, for the log when the node stops (a short run may end
    /// before the first periodic line).
    fn log_summary(&self, node: &str) {
        if self.answered_total == 0 {
            tracing::info!("[{node}] link: no ping answered in the whole run");
        } else {
            tracing::info!(
                "[{node}] link: round trip {:.3} ms at best over the run ({} pings answered), \
                 sender clock ahead by {:+.3} ms",
                self.best_round_trip_ns as f64 / 1e6,
                self.answered_total,
                self.sender_clock_ahead_ns as f64 / 1e6
            );
        }
    }
}

/// A `bridge_in` source: its Zenoh session is opened at the first call, once its
/// consumers are connected, so no frame queues up before they can take it.
pub struct BridgeIn<'g> {
    params: &'g BridgeInParams,
    link: Option<Link>,
}

impl<'g> BridgeIn<'g> {
    /// The source of a node with `params`.
    pub fn new(params: &'g BridgeInParams) -> Self {
        Self { params, link: None }
    }
}

/// An opened `bridge_in`: the session, the subscription and what is kept between
/// messages.
struct Link {
    session: zenoh::Session,
    subscriber: zenoh::pubsub::Subscriber<RingChannelHandler<Sample>>,
    key: String,
    pinger: Pinger,
    gaps: LinkGaps,
    chunk: [u8; CHUNK_POINTS * POINT_BYTES],
    failed_receives: u32,
}

impl Link {
    fn open(ctx: &Context, params: &BridgeInParams) -> anyhow::Result<Self> {
        let session = open_session(&params.endpoint)?;
        let key = bridge_key_expr(&params.graph, &params.node);
        let subscriber = session
            .declare_subscriber(key.clone())
            .with(RingChannel::new(RECEIVE_QUEUE))
            .wait()
            .map_err(|e| anyhow!("cannot subscribe to `{key}`: {e}"))?;
        tracing::info!(
            "[{}] receiving `{key}` (connect {:?}, listen {:?}, clock {})",
            ctx.name(),
            params.endpoint.connect,
            params.endpoint.listen,
            params.clock.as_str()
        );
        let now = monotonic_ns();
        let pinger = Pinger {
            key: format!("{key}/ping"),
            next_ns: now,
            answers: Arc::new(Mutex::new(Vec::with_capacity(4))),
            best: None,
            answered: 0,
            sender_clock_ahead_ns: 0,
            best_round_trip_ns: u64::MAX,
            answered_total: 0,
            next_log_ns: now + FIRST_LINK_LOG_NS,
        };
        Ok(Self {
            session,
            subscriber,
            key,
            pinger,
            gaps: LinkGaps::default(),
            chunk: [0u8; CHUNK_POINTS * POINT_BYTES],
            failed_receives: 0,
        })
    }

    /// Republishes one message as a frame of this graph.
    fn handle(
        &mut self,
        ctx: &mut Context,
        frames: &mut Frames<'_>,
        sample: &Sample,
        sender_clock_ahead_ns: i64,
    ) {
        let arrival_realtime_ns = realtime_ns();
        let received_ns = monotonic_ns();
        let payload = sample.payload();
        let mut reader = payload.reader();
        let mut head = [0u8; HEADER_BYTES];
        let link = match reader
            .read_exact(&mut head)
            .map_err(|_| lidarflow_link::LinkError::Short(payload.len()))
            .and_then(|()| LinkHeader::decode(&head))
            .and_then(|h| h.check_length(payload.len()).map(|()| h))
        {
            Ok(link) => link,
            Err(e) => {
                ctx.recorder.bad_packets(1);
                ctx.log_limited(&format_args!("refused a message: {e}"));
                return;
            }
        };
        let gap = self.gaps.observe(link.link_sequence);
        if gap.sender_restarted {
            tracing::info!(
                "[{}] the sender restarted (resumed at frame {})",
                ctx.name(),
                link.sequence
            );
        }
        ctx.recorder.dropped(gap.lost);
        let link_ns = one_way_ns(
            link.published_realtime_ns,
            arrival_realtime_ns,
            sender_clock_ahead_ns,
        );
        frames.header_mut().sequence = link.sequence;
        frames.received(ctx, link_ns);
        let points = link.point_count as usize;
        if points > frames.max_points() {
            ctx.frame_failed(&format_args!(
                "frame {} has {points} points, more than this bridge_in's max_points ({}); \
                 raise max_points",
                link.sequence,
                frames.max_points()
            ));
            frames.discard();
            return;
        }
        let mut left = points;
        while left > 0 {
            let n = left.min(CHUNK_POINTS);
            let bytes = &mut self.chunk[..n * POINT_BYTES];
            if reader.read_exact(bytes).is_err() {
                ctx.frame_failed(&format_args!(
                    "frame {}: message ended early",
                    link.sequence
                ));
                frames.discard();
                return;
            }
            // No sample (none free): nothing is written, and `send` counts the frame.
            let written = decode_points(bytes, frames.spare_mut());
            frames.commit(written);
            left -= n;
        }
        *frames.header_mut() = FrameHeader {
            sequence: link.sequence,
            first_point_ns: link.first_point_ns,
            last_point_ns: link.last_point_ns,
            // The sender's age plus the link, counted back from the arrival: downstream
            // end-to-end ages then span both computers (exactly so with synced clocks).
            source_complete_ns: received_ns
                .saturating_sub(link_ns.saturating_add(link.age_at_publish_ns)),
            flags: link.flags,
            ground_plane: link.ground_plane,
            ..FrameHeader::default()
        };
        frames.send(ctx, received_ns);
    }
}

impl Source for BridgeIn<'_> {
    /// Pings the sender when due and republishes the next message (waiting up to the
    /// next stats or ping, and at most the SDK's wake-up check).
    fn produce(
        &mut self,
        ctx: &mut Context,
        frames: &mut Frames<'_>,
    ) -> Result<Produced, BoxError> {
        let link = match &mut self.link {
            Some(link) => link,
            None => self.link.insert(Link::open(ctx, self.params)?),
        };
        let now = monotonic_ns();
        link.pinger.poll(&link.session, now, ctx.name());
        let nap = ctx
            .until_tick(now)
            .min(Duration::from_millis(50))
            .clamp(Duration::from_millis(1), WAKE_CHECK);
        if let Some(sample) = receive(&link.subscriber, nap, &mut link.failed_receives, &link.key)?
        {
            let ahead = match self.params.clock {
                LinkClock::Synced => 0,
                LinkClock::Estimate => link.pinger.sender_clock_ahead_ns,
            };
            link.handle(ctx, frames, &sample, ahead);
        }
        Ok(Produced::Continue)
    }

    /// Logs the link's best round trip.
    fn finish(&mut self, ctx: &mut Context) {
        if let Some(link) = &self.link {
            link.pinger.log_summary(ctx.name());
        }
    }
}

/// The next message of `subscriber` within `nap` (`None`: none came); more than three
/// failed receives in a row end the node (the subscription to `key` broke).
pub(crate) fn receive(
    subscriber: &zenoh::pubsub::Subscriber<RingChannelHandler<Sample>>,
    nap: Duration,
    failed_receives: &mut u32,
    key: &str,
) -> Result<Option<Sample>, BoxError> {
    match subscriber.recv_timeout(nap) {
        Ok(sample) => {
            *failed_receives = 0;
            Ok(sample)
        }
        Err(e) => {
            *failed_receives += 1;
            if *failed_receives > 3 {
                return Err(anyhow!("the Zenoh subscription to `{key}` broke: {e}").into());
            }
            Ok(None)
        }
    }
}

/// The size check that keeps `Point` and the wire format in step.
const _: () = assert!(std::mem::size_of::<Point>() == POINT_BYTES);

/// Runs a `bridge_out` node (its registry entry).
pub(crate) fn start_out(stage: &mut Stage<'_>) -> anyhow::Result<()> {
    let params = stage.params::<BridgeOutParams>()?;
    let bridge = BridgeOut::new(stage, params)?;
    Ok(lidarflow_node::run_sink(stage.as_mut(), bridge)?)
}

/// Runs a `bridge_in` node (its registry entry).
pub(crate) fn start_in(stage: &mut Stage<'_>) -> anyhow::Result<()> {
    let bridge = BridgeIn::new(stage.params::<BridgeInParams>()?);
    Ok(lidarflow_node::run_source(stage.as_mut(), bridge)?)
}
