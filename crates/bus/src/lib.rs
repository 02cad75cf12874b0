//! iceoryx2 topics for lidarflow: zero-copy point frames, wake-up events, node stats.
//!
//! Each node's output is one publish-subscribe service of `[Point]` slices with a
//! [`FrameHeader`](lidarflow_cloud::FrameHeader) user header, plus an event service of
//! the same name whose notification wakes subscribers. A publisher loans a sample in
//! shared memory, the stage writes its points straight into it, and subscribers read
//! them in place: point data is never copied or serialized between processes. A loan
//! does not clear the sample first (iceoryx2's safe loan would write every one of the
//! topic's `max_points` places before the stage writes its own): `loan.rs`, this crate's
//! one `unsafe`, says why that is sound.
//!
//! Every service is sized explicitly by a [`TopicSpec`] computed from the graph (all
//! processes compute the same one, so `open_or_create` always agrees), and
//! [`TopicSpec::shared_memory_bytes`] says what that costs.
//!
//! Overflow policy: a subscriber's buffer holds `buffer` frames; when it is full the
//! oldest frame is overwritten (iceoryx2's safe overflow), so a slow consumer never
//! blocks its producer. The consumer sees the gap in sequence numbers and counts it.
//! Batch replays (`speed = "max"`) are lossless instead: the publisher retries until
//! delivered, and it sends its first frame only after each consumer has said, through
//! the [`ReadyListener`] / [`ReadyNotifier`] handshake, that it is connected (iceoryx2
//! 0.10 can lose frames sent before a subscriber first looked at a new publisher).
//!
//! Waiting: a node with one input blocks on that input's event listener
//! ([`FrameSubscriber::wait`]); there is no polling. iceoryx2's `WaitSet` (which the
//! launcher uses to multiplex) allocates two small vectors per wake-up in 0.10, and a
//! node must not allocate per frame, so a node waits with its own select(2) on the
//! listeners' descriptors, set up once, which is what the `WaitSet` does underneath
//! without its per-wake-up vectors: one input's ([`FrameSubscriber::wait`], 3 system
//! calls per wake-up where the listener's own `timed_wait` makes 7), or all of a merge
//! node's inputs at once ([`AnyInput`]).

mod domain;
mod frames;
mod loan;
mod ready;
mod stats;
mod topic;
mod wait;

pub use domain::{
    create_private_dir, graphs, live_nodes, remove_dead_nodes, runtime_dir, CleanupReport, Domain,
    LiveNode, SHM_DIR,
};
pub use frames::{
    BoxPublisher, BoxSubscriber, Frame, FrameError, FramePublisher, FrameSubscriber, FrameWriter,
    ImuPublisher, ImuSubscriber, Item, ItemFrame, ItemPublisher, ItemReceived, ItemSubscriber,
    ItemWriter, PosePublisher, PoseSubscriber, Received,
};
pub use iceoryx2::prelude::ipc::Service;
pub use ready::{ReadyListener, ReadyNotifier};
pub use stats::{StatsPublisher, StatsSample, StatsSubscriber};
pub use topic::{
    TopicSpec, MAX_BORROWED, MAX_NODE_IDS, MONITOR_SLOTS, STATS_BUFFER, STATS_MAX_BYTES,
};
pub use wait::{with_any_input, AnyInput};

use iceoryx2::prelude::{NodeBuilder, NodeName, SignalHandlingMode};

/// The iceoryx2 node every lidarflow port of a process hangs from.
pub type Node = iceoryx2::node::Node<Service>;

/// Why a topic, port or node could not be set up. Setup happens once per process; the
/// reason is iceoryx2's own, in words.
#[derive(Debug, thiserror::Error)]
pub enum OpenError {
    /// The iceoryx2 node could not be created.
    #[error("cannot create shared-memory node `{name}`: {reason}")]
    Node {
        /// Node name asked for.
        name: String,
        /// iceoryx2's reason.
        reason: String,
    },
    /// The graph's private folder for iceoryx2 could not be made or used.
    #[error("cannot use {dir} for the graph's shared-memory state: {reason}")]
    Domain {
        /// The graph's folder.
        dir: std::path::PathBuf,
        /// Why.
        reason: String,
    },
    /// A service could not be opened or created.
    #[error("cannot open topic `{service}`: {reason}{}", service_hint(reason))]
    Service {
        /// Service name.
        service: String,
        /// iceoryx2's reason.
        reason: String,
    },
    /// A publisher, subscriber, notifier or listener could not be created.
    #[error("cannot create {port} on `{service}`: {reason}")]
    Port {
        /// Which port.
        port: &'static str,
        /// Service name.
        service: String,
        /// iceoryx2's reason.
        reason: String,
    },
}

/// What to do about a service that would not open, when iceoryx2's reason says.
fn service_hint(reason: &str) -> &'static str {
    if reason.contains("Incompatible") || reason.contains("DoesNotSupport") {
        " (the graph file changed while a node of the old version still runs? stop it first)"
    } else if reason.contains("HangsInCreation") {
        " (a process died while creating it; `lidarflow run` removes such leftovers when it starts)"
    } else {
        ""
    }
}

/// Creates the iceoryx2 node named `lidarflow/{graph}/{node}`, in the graph's own
/// [`Domain`].
///
/// `handle_signals`: let iceoryx2 catch SIGINT and SIGTERM so a wait returns instead
/// of the process dying mid-write (nodes and the launcher want this; tests that run
/// many nodes in one process do not).
pub fn open_node(graph: &str, node: &str, handle_signals: bool) -> Result<Node, OpenError> {
    let name = format!("lidarflow/{graph}/{node}");
    let fail = |reason: String| OpenError::Node {
        name: name.clone(),
        reason,
    };
    let domain = Domain::of(graph)?;
    let node_name = NodeName::new(&name).map_err(|e| fail(format!("{e:?}")))?;
    let mode = if handle_signals {
        SignalHandlingMode::HandleTerminationRequests
    } else {
        SignalHandlingMode::Disabled
    };
    NodeBuilder::new()
        .name(&node_name)
        .signal_handling_mode(mode)
        .config(domain.config())
        .create::<Service>()
        .map_err(|e| fail(format!("{e:?}")))
        .inspect(|_| domain.tighten())
}

/// Sets iceoryx2's log level from `IOX2_LOG_LEVEL`, or to errors only: its warnings
/// (such as "no config file was loaded", normal for lidarflow) would bury the node logs.
pub fn init_logging() {
    iceoryx2::prelude::set_log_level_from_env_or(iceoryx2::prelude::LogLevel::Error);
}

/// True when SIGINT or SIGTERM reached a node created with `handle_signals`.
pub fn termination_requested(node: &Node) -> bool {
    node.wait(std::time::Duration::ZERO).is_err()
}
