//! Looking at running graphs from outside: `lidarflow list`, `echo` and `hz`.
//!
//! `list` reads the launchers' status files (`crate::status`) and adds the live
//! iceoryx2 nodes of graphs no launcher supervises (a `lidarflow node` under systemd).
//! `echo` and `hz` subscribe to a node's output topic like any consumer: they take a
//! monitor's place on the topic, never a consumer's, and never hold the producer up.

use std::io::Write;
use std::path::Path;
use std::process::ExitCode;
use std::time::{Duration, Instant};

use anyhow::Context;
use lidarflow_bus::{live_nodes, open_node, runtime_dir, termination_requested, FrameSubscriber};
use lidarflow_graph::Graph;
use lidarflow_profile::clock::{monotonic_ns, realtime_ns};
use serde_json::{json, Value};

use crate::status::{read_statuses, LAUNCHER};
use crate::ConfigError;

/// A status file older than this is reported as not updating (its launcher is stuck
/// or was stopped with SIGSTOP); the launcher rewrites it every second.
const STALE_STATUS: Duration = Duration::from_secs(5);

/// `lidarflow list`: running graphs, their nodes, pids, restarts, rates and topics.
pub fn list(json_out: bool) -> anyhow::Result<ExitCode> {
    let statuses = read_statuses();
    let live = live_nodes();
    // A graph with a status file is listed from it, its launcher alive or not (one
    // entry per graph: the nodes of a killed launcher are shown there, not again).
    let supervised: Vec<&str> = statuses
        .iter()
        .filter_map(|(s, _)| s["graph"].as_str())
        .collect();
    // Graphs with live nodes but no launcher: nodes run by hand or by systemd.
    let mut unsupervised: Vec<(&str, Vec<&lidarflow_bus::LiveNode>)> = Vec::new();
    for node in &live {
        if supervised.contains(&node.graph.as_str()) || node.node.starts_with("monitor-") {
            continue;
        }
        match unsupervised.iter_mut().find(|(g, _)| *g == node.graph) {
            Some((_, nodes)) => nodes.push(node),
            None => unsupervised.push((&node.graph, vec![node])),
        }
    }
    if json_out {
        let out = json!({
            "graphs": statuses.iter().map(|(s, alive)| {
                let mut s = s.clone();
                s["launcher_alive"] = json!(alive);
                for node in s["nodes"].as_array_mut().into_iter().flatten() {
                    node["state"] = json!(node_state(node, *alive));
                }
                s
            }).collect::<Vec<_>>(),
            "unsupervised": unsupervised.iter().map(|(graph, nodes)| json!({
                "graph": graph,
                "nodes": nodes.iter().map(|n| json!({"name": n.node, "pid": n.pid})).collect::<Vec<_>>(),
            })).collect::<Vec<_>>(),
        });
        println!("{}", serde_json::to_string_pretty(&out)?);
        return Ok(ExitCode::SUCCESS);
    }
    if statuses.is_empty() && unsupervised.is_empty() {
        println!(
            "no lidarflow graph is running (status files: {})",
            runtime_dir().display()
        );
        return Ok(ExitCode::SUCCESS);
    }
    let now_ns = realtime_ns();
    for (status, alive) in &statuses {
        let updated_ns = status["updated_unix_ns"].as_u64().unwrap_or(0);
        let up_s = now_ns.saturating_sub(status["started_unix_ns"].as_u64().unwrap_or(now_ns))
            / 1_000_000_000;
        let state = if !alive {
            "launcher gone (killed?): its nodes were stopped with it".to_string()
        } else if now_ns.saturating_sub(updated_ns) > STALE_STATUS.as_nanos() as u64 {
            format!(
                "not updating for {} s (launcher stopped?)",
                now_ns.saturating_sub(updated_ns) / 1_000_000_000
            )
        } else {
            format!("up {}", human_duration(up_s))
        };
        println!(
            "graph {}  launcher pid {}  {}  {}",
            status["graph"].as_str().unwrap_or("?"),
            status["launcher_pid"],
            state,
            status["graph_file"].as_str().unwrap_or("?")
        );
        println!(
            "  {:<14} {:<12} {:>8} {:<10} {:>8} {:>6} {:>8} {:>8}  topic",
            "node", "kind", "pid", "state", "restarts", "hangs", "hz", "frames"
        );
        for node in status["nodes"].as_array().into_iter().flatten() {
            let pid = node["pid"].as_u64();
            let state = node_state(node, *alive);
            println!(
                "  {:<14} {:<12} {:>8} {:<10} {:>8} {:>6} {:>8.1} {:>8}  {}",
                node["name"].as_str().unwrap_or("?"),
                node["kind"].as_str().unwrap_or("?"),
                pid.map_or("-".to_string(), |p| p.to_string()),
                state,
                node["restarts"].as_u64().unwrap_or(0),
                node["hangs"].as_u64().unwrap_or(0),
                node["rate_hz"].as_f64().unwrap_or(0.0),
                node["frames_out"].as_u64().unwrap_or(0),
                node["topic"].as_str().unwrap_or("-"),
            );
        }
    }
    for (graph, nodes) in &unsupervised {
        match nodes.iter().find(|n| n.node == LAUNCHER) {
            Some(launcher) => println!(
                "graph {graph}  launcher pid {} (no status file: an older lidarflow, or {} is not writable)",
                launcher.pid.map_or("?".to_string(), |p| p.to_string()),
                runtime_dir().display()
            ),
            None => println!("graph {graph}  (no launcher: nodes run by hand or by a service manager)"),
        }
        for node in nodes.iter().filter(|n| n.node != LAUNCHER) {
            println!(
                "  {:<14} pid {}",
                node.node,
                node.pid.map_or("?".to_string(), |p| p.to_string())
            );
        }
    }
    Ok(ExitCode::SUCCESS)
}

/// A node's state from its launcher's status file; a dead launcher's last word on its
/// nodes is stale, so then the kernel is asked: `orphaned` (still alive) or `gone`.
fn node_state(node: &Value, launcher_alive: bool) -> &str {
    let pid = node["pid"].as_u64();
    match (launcher_alive, pid) {
        (true, _) => node["state"].as_str().unwrap_or("?"),
        (false, Some(pid)) if Path::new(&format!("/proc/{pid}")).exists() => "orphaned",
        (false, _) => "gone",
    }
}

/// "1h02m", "3m05s", "42s".
fn human_duration(s: u64) -> String {
    match s {
        0..60 => format!("{s}s"),
        60..3600 => format!("{}m{:02}s", s / 60, s % 60),
        _ => format!("{}h{:02}m", s / 3600, (s % 3600) / 60),
    }
}

/// The graph that `graph` names: a graph file, or the name of a running graph (whose
/// status file says which file it runs).
fn resolve_graph(graph: &str) -> anyhow::Result<Graph> {
    let path = Path::new(graph);
    if path.is_file() {
        return crate::load_graph(path);
    }
    let running = read_statuses();
    let Some((status, _)) = running
        .iter()
        .find(|(s, alive)| *alive && s["graph"] == graph)
    else {
        let names: Vec<&str> = running
            .iter()
            .filter(|(_, alive)| *alive)
            .filter_map(|(s, _)| s["graph"].as_str())
            .collect();
        return Err(ConfigError(format!(
            "`{graph}` is neither a graph file nor a running graph (running: {})",
            if names.is_empty() {
                "none".to_string()
            } else {
                names.join(", ")
            }
        ))
        .into());
    };
    let file = status["graph_file"].as_str().unwrap_or_default();
    crate::load_graph(Path::new(file))
        .with_context(|| format!("the graph file of running graph `{graph}`"))
}

/// A monitor's subscription to `node`'s output in `graph`.
fn subscribe(
    graph: &Graph,
    node_name: &str,
    tool: &str,
) -> anyhow::Result<(lidarflow_bus::Node, FrameSubscriber)> {
    let node = graph.node(node_name).ok_or_else(|| {
        let names: Vec<&str> = graph.nodes.iter().map(|n| n.name.as_str()).collect();
        ConfigError(format!(
            "graph `{}` has no node `{node_name}` (nodes: {})",
            graph.name,
            names.join(", ")
        ))
    })?;
    if node.kind.produces().is_none() {
        return Err(ConfigError(format!(
            "node `{node_name}` ({}) publishes no frames: pick a node with an output",
            node.kind.name()
        ))
        .into());
    }
    let bus = open_node(
        &graph.name,
        &format!("monitor-{tool}-{}", std::process::id()),
        true,
    )?;
    let spec = lidarflow_node::spec::points(graph, node.id);
    let sub = FrameSubscriber::create(&bus, &spec, spec.buffer).with_context(|| {
        format!("cannot subscribe to `{node_name}` (is the graph running? `lidarflow list`)")
    })?;
    Ok((bus, sub))
}

/// `lidarflow echo GRAPH NODE`: one line per frame until Ctrl-C or `count` frames.
pub fn echo(graph: &str, node: &str, count: Option<u64>) -> anyhow::Result<ExitCode> {
    let graph = resolve_graph(graph)?;
    let (bus, sub) = subscribe(&graph, node, "echo")?;
    eprintln!(
        "lidarflow: echoing `{node}` of `{}` (Ctrl-C to stop)",
        graph.name
    );
    let mut seen = 0u64;
    let mut out = std::io::stdout().lock();
    while count.is_none_or(|c| seen < c) {
        if termination_requested(&bus) {
            break;
        }
        let _ = sub.wait(Duration::from_millis(200));
        while let Some(received) = sub.receive()? {
            let header = received.frame.header();
            let now = monotonic_ns();
            let age_ms = now.saturating_sub(header.source_complete_ns) as f64 / 1e6;
            let span_ms = header.last_point_ns.saturating_sub(header.first_point_ns) as f64 / 1e6;
            writeln!(
                out,
                "seq {:>8}  points {:>7}  age {:>7.2} ms  sweep {:>6.1} ms  stages {}{}{}{}",
                header.sequence,
                header.point_count,
                age_ms,
                span_ms,
                header.stage_count,
                if header.is_partial() { "  PARTIAL" } else { "" },
                if header.is_incomplete() {
                    "  INCOMPLETE"
                } else {
                    ""
                },
                if received.dropped > 0 {
                    format!("  ({} frames missed before this one)", received.dropped)
                } else {
                    String::new()
                }
            )?;
            seen += 1;
            if count.is_some_and(|c| seen >= c) {
                break;
            }
        }
        out.flush()?;
    }
    Ok(ExitCode::SUCCESS)
}

/// `lidarflow hz GRAPH NODE`: the frame rate over a sliding window, once a second.
pub fn hz(
    graph: &str,
    node: &str,
    window: usize,
    seconds: Option<f64>,
) -> anyhow::Result<ExitCode> {
    let graph = resolve_graph(graph)?;
    let (bus, sub) = subscribe(&graph, node, "hz")?;
    eprintln!(
        "lidarflow: rate of `{node}` of `{}` (Ctrl-C to stop)",
        graph.name
    );
    let started = Instant::now();
    let mut arrivals: std::collections::VecDeque<u64> =
        std::collections::VecDeque::with_capacity(window + 1);
    let mut next_print = Instant::now() + Duration::from_secs(1);
    let mut total = 0u64;
    while seconds.is_none_or(|s| started.elapsed().as_secs_f64() < s) {
        if termination_requested(&bus) {
            break;
        }
        let _ = sub.wait(Duration::from_millis(100));
        while sub.receive()?.is_some() {
            arrivals.push_back(monotonic_ns());
            total += 1;
            if arrivals.len() > window {
                arrivals.pop_front();
            }
        }
        if Instant::now() >= next_print {
            next_print += Duration::from_secs(1);
            println!("{}", rate_line(arrivals.make_contiguous(), total));
        }
    }
    Ok(ExitCode::SUCCESS)
}

/// "average rate 10.00 Hz  min 0.098 s  max 0.102 s  std dev 0.0012 s  window 10  frames 42".
fn rate_line(arrivals_ns: &[u64], total: u64) -> String {
    if arrivals_ns.len() < 2 {
        return format!("no frames yet ({total} received)");
    }
    let gaps: Vec<f64> = arrivals_ns
        .windows(2)
        .map(|w| (w[1] - w[0]) as f64 / 1e9)
        .collect();
    let mean = gaps.iter().sum::<f64>() / gaps.len() as f64;
    let var = gaps.iter().map(|g| (g - mean).powi(2)).sum::<f64>() / gaps.len() as f64;
    let min = gaps.iter().copied().fold(f64::INFINITY, f64::min);
    let max = gaps.iter().copied().fold(0.0, f64::max);
    format!(
        "average rate {:.2} Hz  min {min:.3} s  max {max:.3} s  std dev {:.4} s  window {}  frames {total}",
        if mean > 0.0 { 1.0 / mean } else { 0.0 },
        var.sqrt(),
        arrivals_ns.len()
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_rate_line_reads_like_ros2_topic_hz() {
        let arrivals: Vec<u64> = (0..11).map(|i| i * 100_000_000).collect();
        assert_eq!(
            rate_line(&arrivals, 11),
            "average rate 10.00 Hz  min 0.100 s  max 0.100 s  std dev 0.0000 s  window 11  frames 11"
        );
        let uneven = [0, 100_000_000, 300_000_000];
        let line = rate_line(&uneven, 3);
        assert!(
            line.starts_with("average rate 6.67 Hz  min 0.100 s  max 0.200 s  std dev 0.0500 s"),
            "{line}"
        );
        assert_eq!(rate_line(&[5], 1), "no frames yet (1 received)");
    }

    #[test]
    fn durations_are_short_and_readable() {
        assert_eq!(human_duration(42), "42s");
        assert_eq!(human_duration(185), "3m05s");
        assert_eq!(human_duration(3720), "1h02m");
    }
}
