//! The launcher's status file: its graph's nodes, pids, restarts and rates, written once
//! a second to `<runtime dir>/<graph>.json` (temp file + rename, so readers never see
//! half a file) and removed when it stops; `run` writes it, `list` reads it.

use std::path::{Path, PathBuf};

use lidarflow_bus::{create_private_dir, runtime_dir};
use lidarflow_graph::Graph;
use lidarflow_profile::clock::realtime_ns;
use lidarflow_profile::StageTotals;
use serde_json::{json, Value};

/// The launcher's iceoryx2 node name, and its own row in the report's resource samples.
pub const LAUNCHER: &str = "launcher";

/// One node's line in a status file.
pub struct NodeStatus<'a> {
    /// Its process while it runs.
    pub pid: Option<u32>,
    /// `running`, `starting`, `restarting`, `finished` or `failed`.
    pub state: &'static str,
    /// Its totals so far.
    pub totals: &'a StageTotals,
}

/// The launcher's status file of `graph` (loaded from `graph_file`).
pub struct StatusFile {
    path: PathBuf,
    temp: PathBuf,
    started_unix_ns: u64,
}

impl StatusFile {
    /// Claims `<runtime dir>/<graph>.json`; `None` (with a warning) if the folder
    /// cannot be made: introspection is a convenience, the graph runs regardless.
    pub fn create(graph: &Graph) -> Option<Self> {
        let dir = runtime_dir();
        if let Err(e) = create_private_dir(&dir) {
            tracing::warn!(
                "lidarflow: cannot create {} ({e}); `lidarflow list` will not show `{}`",
                dir.display(),
                graph.name
            );
            return None;
        }
        Some(Self {
            path: dir.join(format!("{}.json", graph.name)),
            temp: dir.join(format!(".{}.json.tmp", graph.name)),
            started_unix_ns: realtime_ns(),
        })
    }

    /// Rewrites the file with the nodes' current state.
    pub fn write(&self, graph: &Graph, graph_file: &Path, nodes: &[NodeStatus<'_>]) {
        let status = json!({
            "graph": graph.name,
            "graph_file": graph_file.display().to_string(),
            "launcher_pid": std::process::id(),
            "started_unix_ns": self.started_unix_ns,
            "updated_unix_ns": realtime_ns(),
            "nodes": graph.nodes.iter().zip(nodes).map(|(node, s)| json!({
                "name": node.name,
                "kind": node.kind.name(),
                "input": node.input().map(|i| graph.nodes[usize::from(i)].name.clone()),
                "inputs": node.inputs.iter().map(|&i| graph.nodes[usize::from(i)].name.clone()).collect::<Vec<_>>(),
                "pid": s.pid,
                "state": s.state,
                "restarts": s.totals.restarts,
                "hangs": s.totals.hangs,
                "frames_out": s.totals.counters.frames_out,
                "dropped": s.totals.counters.dropped,
                "rate_hz": s.totals.rate_hz,
                "topic": node.kind.produces().map(|_| lidarflow_node::spec::points(graph, node.id).points_service()),
            })).collect::<Vec<_>>(),
        });
        let written = std::fs::write(&self.temp, status.to_string())
            .and_then(|()| std::fs::rename(&self.temp, &self.path));
        if let Err(e) = written {
            tracing::warn!("lidarflow: cannot write {}: {e}", self.path.display());
        }
    }

    /// Removes the file (the graph stopped).
    pub fn remove(&self) {
        let _ = std::fs::remove_file(&self.path);
        let _ = std::fs::remove_file(&self.temp);
    }
}

/// The status files of running graphs, with whether each launcher is alive.
pub fn read_statuses() -> Vec<(Value, bool)> {
    let Ok(entries) = std::fs::read_dir(runtime_dir()) else {
        return Vec::new();
    };
    let mut statuses: Vec<(Value, bool)> = entries
        .filter_map(|e| e.ok())
        .filter(|e| {
            let name = e.file_name();
            let name = name.to_string_lossy();
            name.ends_with(".json") && !name.starts_with('.')
        })
        .filter_map(|e| {
            let text = std::fs::read_to_string(e.path()).ok()?;
            let status: Value = serde_json::from_str(&text).ok()?;
            let alive = status["launcher_pid"]
                .as_u64()
                .is_some_and(|pid| Path::new(&format!("/proc/{pid}")).exists());
            Some((status, alive))
        })
        .collect();
    statuses.sort_by(|a, b| a.0["graph"].as_str().cmp(&b.0["graph"].as_str()));
    statuses
}

/// The launcher of running graph `graph` from its status file: its pid and graph file.
pub fn launcher_of(graph: &str) -> Option<(u64, String)> {
    read_statuses()
        .into_iter()
        .find(|(s, alive)| *alive && s["graph"] == graph)
        .map(|(s, _)| {
            (
                s["launcher_pid"].as_u64().unwrap_or(0),
                s["graph_file"].as_str().unwrap_or("?").to_string(),
            )
        })
}
