//! The graph file: TOML schema, validation with line/column errors, and the resolved graph.
//!
//! [`load_with`] reads a graph file and [`parse_with`] turns its text into a [`Graph`]: every node
//! with its kind, its parameters (defaults filled in), its inputs resolved to [`NodeId`]s,
//! and its budgets as [`Duration`]s. A file with problems is refused with [`Diagnostics`]:
//! every problem found, each with its 1-based line and column. The format is documented
//! for users in `graphs/README.md`.

use std::fmt;
use std::path::{Path, PathBuf};
use std::time::Duration;

mod check;
mod diagnostics;
mod display;
mod kind;
mod params;
mod suggest;
mod validate;

pub use diagnostics::{Diagnostic, Diagnostics};
pub use kind::{KindDef, KindParams, NodeKind, NodeTable, ReadParams};
pub use params::{node_params, read_node_params, read_node_params_checked, COMMON_KEYS, EXEC_KEYS};

/// What a kind's reader uses: the checker that collects problems, a table's entries,
/// the value helpers, and the "did you mean" hints.
pub mod read {
    pub use crate::check::{fields, Check, Integer, Kind, Number};
    pub use crate::kind::{KindDef, KindParams, NodeTable, ReadParams};
    pub use crate::suggest::{closest, hint, list};
    pub use crate::validate::{
        name_problem, number_of, Checker, Entries, Key, Value, TOML_INT_MAX,
    };
    pub use crate::DataKind;
}

/// The most nodes a source -> ... -> sink chain may have: a frame's header has room for
/// 16 stage stamps, one per node the frame passes.
pub const MAX_CHAIN_DEPTH: usize = 16;

/// The most nodes a graph may have. Each is a process with its own shared-memory
/// services (frames, wake-up, ready, stats), and the launcher opens every node's stats
/// service: 10 000 nodes grew the launcher to 7.5 GB before it failed. 256 processes
/// are far more than a robot computer's 2-8 cores run usefully, and node ids stay below
/// the consumers' ready event ids' bound (`event_id_max_value`, set to this).
pub const MAX_NODES: usize = 256;

/// The most consumers one node may feed. Each adds a subscriber place, and with it
/// `buffer + 2` preallocated frames, to the producer's shared memory, plus one wake-up
/// per frame; the bus sizes iceoryx2's per-service node limit from the graph (the
/// default of 20 made a 20th consumer fail), and 64 is far beyond a real pipeline's
/// fan-out (fan out further through a passthrough).
pub const MAX_CONSUMERS: usize = 64;

/// The most inputs a node may read (`inputs = [...]`, a merge): each point keeps which
/// input it came from in a `u8`, a select(2) waits on them all, and a robot carries a
/// handful of LiDARs, not dozens.
pub const MAX_INPUTS: usize = 16;

/// Subscriber buffer depth in frames, unless a node sets `buffer`. Four frames absorb the
/// scheduling jitter of a few frames at 10-20 Hz (a consumer that stalls for up to
/// ~200-400 ms catches up without a drop) while keeping the preallocated shared memory per
/// subscriber bounded and small.
pub const DEFAULT_BUFFER: usize = 4;

/// The largest `buffer` a node may ask for. iceoryx2 preallocates every buffered frame for
/// every publisher; 64 frames is 3-6 s at 10-20 Hz, far more than jitter needs, so a
/// larger value is a mistake (or a slow consumer being hidden), not a tuning.
pub const MAX_BUFFER: usize = 64;

/// How long a node may go without sending stats (or, with frames arriving, without
/// finishing one) before the launcher declares it hung, unless the graph or the node sets
/// `hang_timeout_ms`. Ten of the nodes' 1 s stats intervals: a mapper's global
/// localisation of one frame in a large initial map sends no stats for several seconds on
/// a busy 2-core machine (over 3 s in `tests/mapping.rs`), and a stuck stage still costs
/// at most ~100 frames at 10 Hz.
pub const DEFAULT_HANG_TIMEOUT: Duration = Duration::from_secs(10);

/// The shortest `hang_timeout_ms`: above the 1 s stats interval (plus its jitter), or a
/// healthy node would look hung between two intervals.
pub const MIN_HANG_TIMEOUT_MS: f64 = 1500.0;

/// The longest graph or node name: both go into shared-memory service names, whose length
/// is limited.
pub const MAX_NAME_LEN: usize = 32;

/// Reads the graph file at `path` and validates it with the node kinds `kinds` (see
/// [`parse_with`]).
pub fn load_with(path: &Path, kinds: &[KindDef]) -> Result<Graph, LoadError> {
    let bytes = std::fs::read(path).map_err(|source| LoadError::Read {
        path: path.to_path_buf(),
        source,
    })?;
    let text = match String::from_utf8(bytes) {
        Ok(text) => text,
        Err(e) => {
            return Err(LoadError::Invalid(diagnostics::not_utf8(
                e.as_bytes(),
                path,
            )))
        }
    };
    parse_with(&text, path, kinds).map_err(LoadError::Invalid)
}

/// Parses and validates the text of a graph file whose nodes are of the kinds `kinds`
/// (`lidarflow_kinds::parse` passes the built-in ones). `origin` is the file's path: it
/// names the file in messages, and relative paths in the file are resolved against its
/// folder.
pub fn parse_with(text: &str, origin: &Path, kinds: &[KindDef]) -> Result<Graph, Diagnostics> {
    validate::parse_and_validate(text, origin, kinds)
}

/// Why [`load_with`] failed.
#[derive(Debug, thiserror::Error)]
pub enum LoadError {
    /// The file could not be read (missing, unreadable).
    #[error("cannot read graph file `{}`", path.display())]
    Read {
        /// The path that was given to [`load_with`].
        path: PathBuf,
        /// What the operating system said.
        source: std::io::Error,
    },
    /// The file was read but is not a valid graph; displays as the diagnostics.
    #[error(transparent)]
    Invalid(Diagnostics),
}

/// A validated graph: what a graph file means, with every edge resolved.
#[derive(Debug, Clone)]
pub struct Graph {
    /// The graph's name (`[A-Za-z0-9_-]+`); it prefixes shared-memory service names.
    pub name: String,
    /// The budget from a frame's completion at the source to its arrival at every leaf.
    pub end_to_end_budget: Option<Duration>,
    /// How long a node may go without stats, or without finishing a frame while frames
    /// arrive, before the launcher kills and restarts it (`hang_timeout_ms`).
    pub hang_timeout: Duration,
    /// The nodes in topological order (sources first, file order among ready nodes);
    /// `nodes[i].id == i`.
    pub nodes: Vec<Node>,
    /// The graph file's path, as given to [`load_with`] or [`parse_with`].
    pub file: PathBuf,
    /// The folder of the graph file (`.` when the path has no folder); relative paths in
    /// the file are resolved against it.
    pub base_dir: PathBuf,
}

impl Graph {
    /// The node called `name`.
    pub fn node(&self, name: &str) -> Option<&Node> {
        self.nodes.iter().find(|node| node.name == name)
    }

    /// The parameters of the first node (in topological order) whose kind's are a `T`.
    pub fn first<T: KindParams>(&self) -> Option<&T> {
        self.nodes.iter().find_map(|node| node.kind.get::<T>())
    }

    /// The nodes that read the output of node `id`.
    pub fn consumers(&self, id: NodeId) -> impl Iterator<Item = &Node> {
        self.nodes
            .iter()
            .filter(move |node| node.inputs.contains(&id))
    }

    /// True when a source replays as fast as the graph takes it (`speed = "max"`): a
    /// batch job, in which every frame must pass every node, so producers wait for
    /// their consumers instead of overwriting the oldest frame.
    pub fn is_batch(&self) -> bool {
        self.nodes.iter().any(|n| n.kind.params().replays_at_max())
    }

    /// The end-to-end budget checked at leaf `id`: its own, else the graph's; `None`
    /// for a node that is not a leaf.
    pub fn end_to_end_budget_of(&self, id: NodeId) -> Option<Duration> {
        if !self.is_leaf(id) {
            return None;
        }
        self.nodes
            .get(usize::from(id))
            .and_then(|n| n.end_to_end_budget)
            .or(self.end_to_end_budget)
    }

    /// True when no node consumes node `id`'s output.
    pub fn is_leaf(&self, id: NodeId) -> bool {
        self.consumers(id).next().is_none()
    }
}

/// A node's index in [`Graph::nodes`]; it also goes into frame stage stamps.
pub type NodeId = u16;

/// One node of a validated graph.
#[derive(Debug, Clone)]
pub struct Node {
    /// Index in [`Graph::nodes`].
    pub id: NodeId,
    /// The node's name (`[A-Za-z0-9_-]+`, at most [`MAX_NAME_LEN`] characters).
    pub name: String,
    /// What the node does, with its parameters.
    pub kind: NodeKind,
    /// The nodes it reads from, in the order the file names them: none for a source,
    /// one for most consumers, several for a merge (`inputs = [...]`).
    pub inputs: Vec<NodeId>,
    /// The node's own processing-time budget per frame.
    pub budget: Option<Duration>,
    /// Leaves only: the end-to-end budget of the path ending here, overriding the
    /// graph's (an obstacle path and a mapping path have different deadlines).
    pub end_to_end_budget: Option<Duration>,
    /// What the launcher does when the node's process exits.
    pub restart: RestartPolicy,
    /// The node's hang timeout: its own `hang_timeout_ms`, else the graph's.
    pub hang_timeout: Duration,
    /// Subscriber buffer depth in frames (for a source, which subscribes to nothing,
    /// [`DEFAULT_BUFFER`]).
    pub buffer: usize,
    /// The most points a frame on this node's topic can hold (a source's frame size,
    /// carried down the chain); services are sized with it.
    pub max_points: usize,
}

impl Node {
    /// The node it reads from (the first, for a node that reads several); `None` for a
    /// source.
    pub fn input(&self) -> Option<NodeId> {
        self.inputs.first().copied()
    }

    /// True for a source: it reads no other node.
    pub fn is_source(&self) -> bool {
        self.inputs.is_empty()
    }
}

/// What the launcher does when a node's process exits.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum RestartPolicy {
    /// Restart it whenever it exits (`"always"`).
    Always,
    /// Restart it when it exits with an error or a signal (`"on-failure"`, the default).
    OnFailure,
    /// Leave it stopped (`"never"`).
    Never,
}

impl RestartPolicy {
    /// The policy's spelling in a graph file.
    pub fn as_str(self) -> &'static str {
        match self {
            RestartPolicy::Always => "always",
            RestartPolicy::OnFailure => "on-failure",
            RestartPolicy::Never => "never",
        }
    }
}

/// The restart policy of a node that does not set `restart`: a crash is restarted, a node
/// that finished its work (e.g. a synthetic source with `frames`) stays finished.
pub const DEFAULT_RESTART: RestartPolicy = RestartPolicy::OnFailure;

impl fmt::Display for RestartPolicy {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.as_str())
    }
}

/// What a topic carries.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum DataKind {
    /// Point frames (`[Point]` with a `FrameHeader`).
    Points,
}

impl DataKind {
    /// A plain name for messages ("points").
    pub fn as_str(self) -> &'static str {
        match self {
            DataKind::Points => "points",
        }
    }
}

impl fmt::Display for DataKind {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.as_str())
    }
}

/// `seconds` in nanoseconds, saturating: 0 for NaN or negative, `u64::MAX` beyond it.
pub fn seconds_to_ns(seconds: f64) -> u64 {
    // `as` saturates and maps NaN to 0; it never panics.
    (seconds * 1e9).round() as u64
}

/// `ms` milliseconds as a Duration, saturating: zero for NaN or negative, `Duration::MAX`
/// beyond it (never a panic, unlike `Duration::from_secs_f64`).
pub fn ms_to_duration(ms: f64) -> Duration {
    match Duration::try_from_secs_f64(ms / 1e3) {
        Ok(d) => d,
        Err(_) if ms > 0.0 => Duration::MAX,
        Err(_) => Duration::ZERO,
    }
}

/// A Duration in nanoseconds, saturating at `u64::MAX` (584 years).
pub fn duration_ns(duration: Duration) -> u64 {
    u64::try_from(duration.as_nanos()).unwrap_or(u64::MAX)
}

/// The frame period of `rate_hz`, in nanoseconds, saturating (see [`seconds_to_ns`]).
pub fn period_ns(rate_hz: f64) -> u64 {
    seconds_to_ns(1.0 / rate_hz)
}
