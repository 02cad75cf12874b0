//! Removing what nodes that died (kill -9, a crash) left in shared memory.

use iceoryx2::node::NodeView;
use iceoryx2::prelude::{CallbackProgression, Config, NodeState};

use crate::Service;

/// What [`remove_dead_nodes`] did.
#[derive(Debug, Default, Clone, PartialEq, Eq)]
pub struct CleanupReport {
    /// Dead nodes of the graph whose resources were removed.
    pub removed: usize,
    /// Dead nodes whose resources could not be removed (permissions, or another
    /// process was cleaning them at the same time), with iceoryx2's reason.
    pub failed: Vec<String>,
}

/// Removes the stale resources of every dead iceoryx2 node of graph `graph` (nodes
/// named `lidarflow/{graph}/...`); other programs' nodes are left alone.
pub fn remove_dead_nodes(graph: &str) -> CleanupReport {
    let prefix = format!("lidarflow/{graph}/");
    let mut report = CleanupReport::default();
    let listed = iceoryx2::node::Node::<Service>::list(Config::global_config(), |state| {
        if let NodeState::Dead(view) = state {
            let ours = view
                .details()
                .as_ref()
                .is_some_and(|d| d.name().as_str().starts_with(&prefix));
            if ours {
                match view.try_remove_stale_resources() {
                    Ok(()) => report.removed += 1,
                    Err(e) => report.failed.push(format!("{e:?}")),
                }
            }
        }
        CallbackProgression::Continue
    });
    if let Err(e) = listed {
        report.failed.push(format!("cannot list nodes: {e:?}"));
    }
    report
}

/// A live iceoryx2 node of some lidarflow graph on this machine.
#[derive(Debug, Clone, PartialEq, Eq, PartialOrd, Ord)]
pub struct LiveNode {
    /// The graph's name.
    pub graph: String,
    /// The node's name (`launcher` for a launcher, `monitor-...` for tools).
    pub node: String,
    /// The process, if iceoryx2 can tell.
    pub pid: Option<u32>,
}

/// Every live iceoryx2 node named `lidarflow/{graph}/{node}`, sorted: what runs here,
/// whether or not a launcher supervises it (a `lidarflow node` under systemd too).
pub fn live_nodes() -> Vec<LiveNode> {
    let mut nodes = Vec::new();
    let _ = iceoryx2::node::Node::<Service>::list(Config::global_config(), |state| {
        if let NodeState::Alive(view) = state {
            let pid = view
                .id()
                .pid::<Service>()
                .ok()
                .and_then(|p| u32::try_from(p.value()).ok());
            if let Some(details) = view.details() {
                let name = details.name().as_str();
                if let Some((graph, node)) = name
                    .strip_prefix("lidarflow/")
                    .and_then(|rest| rest.split_once('/'))
                {
                    nodes.push(LiveNode {
                        graph: graph.to_string(),
                        node: node.to_string(),
                        pid,
                    });
                }
            }
        }
        CallbackProgression::Continue
    });
    nodes.sort();
    nodes
}
