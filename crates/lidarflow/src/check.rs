//! `lidarflow check`: validate a graph and show what it resolves to.

use std::path::Path;
use std::process::ExitCode;

use lidarflow_bus::{Domain, SHM_DIR};
use lidarflow_graph::Graph;

use crate::ConfigError;

/// Prints the resolved graph and each topic's shared-memory cost; errors exit 2.
pub fn check(path: &Path) -> anyhow::Result<ExitCode> {
    let graph = crate::load_graph(path)?;
    print!("{graph}");
    println!("shared memory per topic:");
    for node in graph.nodes.iter().filter(|n| n.kind.produces().is_some()) {
        let spec = lidarflow_node::spec::points(&graph, node.id);
        println!(
            "  {:<16} {:>8} points x {} samples = {:.1} MB",
            node.name,
            spec.max_points,
            spec.samples(),
            spec.shared_memory_bytes() as f64 / 1e6
        );
    }
    let need = shared_memory_fits(&graph)?;
    println!(
        "  total {:.1} MB, in /dev/shm/{}* (bookkeeping in {}/)",
        need as f64 / 1e6,
        Domain::prefix_of(&graph.name),
        lidarflow_bus::runtime_dir()
            .join(Domain::prefix_of(&graph.name).trim_end_matches('.'))
            .display()
    );
    println!("ok: {} is valid", path.display());
    Ok(ExitCode::SUCCESS)
}

/// The bytes of shared memory the graph's point topics take, refused (a
/// [`ConfigError`]) when `/dev/shm` is smaller than that: the nodes could not create
/// their topics and would only crash-loop. Less free space than that is a warning
/// (other programs may be holding it).
pub fn shared_memory_fits(graph: &Graph) -> anyhow::Result<u64> {
    let need: u64 = graph
        .nodes
        .iter()
        .filter(|n| n.kind.produces().is_some())
        .map(|n| lidarflow_node::spec::points(graph, n.id).shared_memory_bytes() as u64)
        .sum();
    let Ok(fs) = nix::sys::statvfs::statvfs(SHM_DIR) else {
        return Ok(need);
    };
    let block = fs.fragment_size();
    let total = fs.blocks() * block;
    let free = fs.blocks_available() * block;
    let mb = |b: u64| b as f64 / 1e6;
    if need > total {
        return Err(ConfigError(format!(
            "graph `{}` needs {:.1} MB of shared memory and {SHM_DIR} holds {:.1} MB: lower \
             `max_points` or `buffer`, or enlarge {SHM_DIR} (`mount -o remount,size=2G {SHM_DIR}`)",
            graph.name,
            mb(need),
            mb(total)
        ))
        .into());
    }
    if need > free {
        tracing::warn!(
            "lidarflow: graph `{}` needs {:.1} MB of shared memory and {SHM_DIR} has {:.1} MB free \
             of {:.1} MB: its topics may fail to be created",
            graph.name,
            mb(need),
            mb(free),
            mb(total)
        );
    }
    Ok(need)
}
