//! What a node process needs to know of its graph: its topics, budgets and buffer.
//!
//! A built-in node computes its [`NodeSpec`] from the graph file it loads; a user's
//! program started by the launcher (an `exec` node) receives the launcher's, as JSON in
//! [`SPEC_ENV`], so it never has to understand the rest of the graph.

use std::path::PathBuf;

use lidarflow_bus::TopicSpec;
use lidarflow_graph::{Graph, NodeId, DEFAULT_BUFFER, MAX_BUFFER};
use serde::{Deserialize, Serialize};

/// Environment variable through which the launcher hands an `exec` node its
/// [`NodeSpec`] (JSON).
pub const SPEC_ENV: &str = "LIDARFLOW_NODE_SPEC";

/// Environment variable through which `run` tells a child its launcher's pid, so the
/// child can ask the kernel to stop it when the launcher dies.
pub const PARENT_PID_ENV: &str = "LIDARFLOW_PARENT_PID";

/// Environment variable through which `run` tells a node it started under a prefix
/// (`--prefix`, the command's words): a prefix that forks is the node's parent.
pub const PREFIX_ENV: &str = "LIDARFLOW_NODE_PREFIX";

/// Environment variable through which `run` tells the sources of a graph with several
/// of them when (monotonic ns) their replays start, so captures of one drive (one per
/// sensor) replay side by side instead of as far apart as their processes started.
pub const REPLAY_START_ENV: &str = "LIDARFLOW_REPLAY_START_NS";

/// The replay start `run` set for this process ([`REPLAY_START_ENV`]: a source's first
/// start in a graph with several; a restarted source starts at once, without one).
pub fn replay_start_ns() -> Option<u64> {
    std::env::var(REPLAY_START_ENV).ok()?.parse().ok()
}

// Consumers signal readiness with their node id, which the bus bounds.
const _: () = assert!(lidarflow_graph::MAX_NODES <= lidarflow_bus::MAX_NODE_IDS);

/// One node's place in its graph, as every process of the graph computes it.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct NodeSpec {
    /// The graph file (a node reads its own parameters from it).
    pub graph_file: PathBuf,
    /// The node's index in the graph; it goes into frame stamps and the ready handshake.
    pub id: NodeId,
    /// The node's own topic: its output (when it publishes) and its stats.
    pub topic: TopicSpec,
    /// The topics it reads, in the graph file's order: none for a source, several for
    /// a merge.
    pub inputs: Vec<TopicSpec>,
    /// Its subscriber buffer depth, frames.
    pub buffer: usize,
    /// Its processing-time budget per frame.
    pub budget_ns: Option<u64>,
    /// The end-to-end budget checked here (leaves only).
    pub end_to_end_budget_ns: Option<u64>,
}

impl NodeSpec {
    /// The spec of node `id` of `graph`.
    pub fn of(graph: &Graph, id: NodeId) -> Self {
        let node = &graph.nodes[usize::from(id)];
        let nanos = |d: std::time::Duration| u64::try_from(d.as_nanos()).unwrap_or(u64::MAX);
        Self {
            graph_file: graph.file.clone(),
            id,
            topic: points(graph, id),
            inputs: node
                .inputs
                .iter()
                .map(|&input| points(graph, input))
                .collect(),
            buffer: node.buffer,
            budget_ns: node.budget.map(nanos),
            end_to_end_budget_ns: graph.end_to_end_budget_of(id).map(nanos),
        }
    }

    /// The topic it reads (the first, for a node that reads several); `None` for a
    /// source.
    pub fn input(&self) -> Option<&TopicSpec> {
        self.inputs.first()
    }

    /// The graph's name.
    pub fn graph(&self) -> &str {
        &self.topic.graph
    }

    /// The node's name.
    pub fn name(&self) -> &str {
        &self.topic.node
    }

    /// Reads the spec the launcher put in [`SPEC_ENV`].
    pub fn from_env() -> Result<Self, SpecError> {
        let json = std::env::var(SPEC_ENV).map_err(|_| SpecError::NotLaunched)?;
        serde_json::from_str(&json).map_err(|e| SpecError::Invalid(e.to_string()))
    }

    /// The spec as the JSON [`Self::from_env`] reads.
    pub fn to_json(&self) -> String {
        // A struct of strings, numbers and paths always serialises.
        serde_json::to_string(self).unwrap_or_default()
    }
}

/// Why a node's spec could not be read.
#[derive(Debug, thiserror::Error)]
pub enum SpecError {
    /// The program was started by hand, not by `lidarflow run`.
    #[error(
        "this program is a lidarflow node: start it through its graph (`lidarflow run GRAPH`, \
         with a node `kind = \"exec\"` whose `command` names it), not by hand \
         ({SPEC_ENV} is not set)"
    )]
    NotLaunched,
    /// The variable holds something else than a spec (a different lidarflow version?).
    #[error("{SPEC_ENV} is not a node spec of this lidarflow version: {0}")]
    Invalid(String),
}

/// The spec of node `id`'s points topic (and stats topic), as every process of the graph
/// computes it: consumers counted from the graph, the deepest consumer buffer.
pub fn points(graph: &Graph, id: NodeId) -> TopicSpec {
    let node = &graph.nodes[usize::from(id)];
    let mut consumers = 0;
    let mut buffer = 0;
    for consumer in graph.consumers(id) {
        consumers += 1;
        buffer = buffer.max(consumer.buffer);
    }
    TopicSpec {
        graph: graph.name.clone(),
        node: node.name.clone(),
        max_points: node.max_points,
        consumers,
        buffer: if consumers == 0 {
            DEFAULT_BUFFER
        } else {
            buffer
        },
        lossless: graph.is_batch(),
    }
}

/// The spec of a node's box topic (a `cluster` node's): like its points topic, sized for
/// the kind's most boxes per frame.
pub fn boxes(graph: &Graph, id: NodeId) -> TopicSpec {
    let mut spec = points(graph, id);
    spec.max_points = graph.nodes[usize::from(id)]
        .kind
        .params()
        .max_boxes()
        .unwrap_or(0);
    spec
}

/// The spec of a mapper's pose topic: one pose per frame, for subscribers outside the
/// graph (a robot's planner, a test). Poses are 80 bytes, so the topic keeps
/// [`MAX_BUFFER`] of them per subscriber, and it is never lossless: a listener that
/// stops reading must not stall the mapper.
pub fn poses(graph: &Graph, id: NodeId) -> TopicSpec {
    one_per_message(points(graph, id))
}

/// The spec of an Ouster source's IMU topic (`imu`), from its points topic `points`:
/// one sample per message at the IMU's 100 Hz, [`MAX_BUFFER`] (0.64 s) of them per
/// subscriber, never lossless, like the poses.
pub fn imu(points: &TopicSpec) -> TopicSpec {
    one_per_message(points.clone())
}

/// A side topic of small items, one per message, from its node's points topic.
fn one_per_message(mut spec: TopicSpec) -> TopicSpec {
    spec.max_points = 1;
    spec.buffer = MAX_BUFFER;
    spec.lossless = false;
    spec
}
