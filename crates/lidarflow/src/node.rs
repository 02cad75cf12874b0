//! `lidarflow node`: one node of a graph in this process.
//!
//! The node opens its ports, then runs its kind (`lidarflow-kinds`) on the node SDK
//! (`lidarflow-node`): a source produces frames on its own clock; a consumer sleeps on
//! its input's event, drains every queued frame on each wake-up, and hands each to its
//! kind. Either way the SDK's [`Context`] records the frame's processing time and age,
//! counts budget misses, and sends the launcher its stats once a second.

use std::path::Path;
use std::process::ExitCode;

use anyhow::{bail, Context as _};
use lidarflow_graph::{Graph, Node};
use lidarflow_kinds::exec::ExecParams;
use lidarflow_node::{Context, NodeSpec, PARENT_PID_ENV};
use lidarflow_profile::clock::monotonic_ns;

use crate::ConfigError;
use lidarflow_kinds::Stage;

/// Runs node `name` of the graph at `path` until its source ends or a signal stops it.
pub fn run_node(path: &Path, name: &str) -> anyhow::Result<ExitCode> {
    let graph = crate::load_graph(path)?;
    let Some(node) = graph.node(name) else {
        let names: Vec<_> = graph.nodes.iter().map(|n| n.name.as_str()).collect();
        bail!(ConfigError(format!(
            "{} has no node `{name}`; its nodes are: {}",
            path.display(),
            names.join(", ")
        )));
    };
    lidarflow_node::die_with_launcher().map_err(anyhow::Error::msg)?;
    if let Some(exec) = node.kind.get::<ExecParams>() {
        return Err(exec_program(&graph, node, exec));
    }
    let ctx = Context::open(NodeSpec::of(&graph, node.id))?;
    let mut stage = Stage::new(&graph, node, ctx);
    let result = lidarflow_kinds::run(&mut stage).with_context(|| format!("node `{name}`"));
    if result.is_ok()
        && !stage.stopping()
        && node.is_source()
        && std::env::var_os(PARENT_PID_ENV).is_some()
    {
        stage.linger();
    }
    // The last partial interval, so the launcher's summary counts every frame.
    stage.send_stats(monotonic_ns());
    result.map(|()| ExitCode::SUCCESS)
}

/// Replaces this process with an `exec` node's program, its spec in the environment;
/// returns only when that fails. The pid, the process group, the parent-death signal
/// and the launcher's pid stay the same, so the launcher supervises the program as the
/// node it started (and SIGINT/SIGTERM, blocked here, are unblocked for it by `exec`).
fn exec_program(graph: &Graph, node: &Node, exec: &ExecParams) -> anyhow::Error {
    use std::os::unix::process::CommandExt;
    let spec = NodeSpec::of(graph, node.id);
    let program = &exec.command[0];
    let error = std::process::Command::new(program)
        .args(&exec.command[1..])
        .env(lidarflow_node::SPEC_ENV, spec.to_json())
        .exec();
    anyhow::anyhow!("node `{}`: cannot run `{program}`: {error}", node.name)
}
