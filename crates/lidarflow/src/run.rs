//! `lidarflow run`: the launcher. One child process per node, supervised.
//!
//! Children run in their own process group (a terminal's Ctrl-C reaches only the
//! launcher, which then stops them in order), carry a parent-death signal (they never
//! outlive the launcher, even after `kill -9` of it), and are restarted per their
//! `restart` policy with exponential backoff. Stats arrive from every node once a
//! second over iceoryx2 and feed the live table, the final summary and `--report`.
//!
//! `--prefix` starts nodes under another program, as ROS 2 launch's `prefix` does:
//! `qemu-aarch64` (an ARM build on an x86 computer), `valgrind`, `gdb -ex run --args`,
//! `perf record -g --`. A prefix that forks (`perf`, `strace -f`) becomes the node's
//! parent; the node then ties its life to that process (see
//! `lidarflow_node::die_with_launcher`).

use std::io::{IsTerminal, Write};
use std::os::unix::process::CommandExt;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, ExitCode, ExitStatus, Stdio};
use std::time::Duration;

use anyhow::Context;
use lidarflow_bus::{open_node, Domain, StatsSubscriber};
use lidarflow_graph::{Graph, RestartPolicy};
use lidarflow_profile::clock::monotonic_ns;
use lidarflow_profile::resources::{ResourceLog, Trend};
use lidarflow_profile::{render_table, stats_flags, Report, StageTotals};
use nix::sys::signal::{kill, Signal};
use nix::unistd::Pid;

use crate::status::{NodeStatus, StatusFile, LAUNCHER};
use lidarflow_node::{PARENT_PID_ENV, PREFIX_ENV, REPLAY_START_ENV};

/// First restart delay after a node dies (100 ms): quick enough that a one-off crash
/// costs about one frame at 10 Hz.
pub const RESTART_BACKOFF_MIN: Duration = Duration::from_millis(100);

/// Longest restart delay (5 s): a crash-looping node is retried without burning a core.
pub const RESTART_BACKOFF_MAX: Duration = Duration::from_secs(5);

/// A node that ran this long before dying starts again from the shortest delay.
pub const HEALTHY_RUN: Duration = Duration::from_secs(10);

/// Consecutive quick failures after which a node is reported as crash-looping.
pub const CRASH_LOOP_AFTER: u32 = 3;

/// How long children get to stop after SIGTERM before SIGKILL (the whole stop must
/// take under 2 s).
pub const STOP_GRACE: Duration = Duration::from_millis(1500);

/// After every source has finished, stop once no stage has made progress for this long.
pub const DRAIN_QUIET: Duration = Duration::from_millis(700);

/// After every source has finished, the longest the launcher waits for consumers to
/// account for the frames their inputs published (a stuck node); then it stops anyway
/// and says how many frames were not accounted for.
pub const DRAIN_GIVE_UP: Duration = Duration::from_secs(10);

/// In a batch replay, a consumer silent for this long (over one stats interval) may be
/// what its producer is blocked on: the producer is not called hung while it is.
const CONSUMER_SILENT: Duration = Duration::from_millis(1500);

/// Until a node has finished its first frame, the silence it may keep (at least its
/// own hang timeout): loading a map, a first global localisation, or a batch source's
/// wait for its consumers to connect legitimately take seconds without stats.
const STARTUP_HANG_TIMEOUT: Duration = Duration::from_secs(30);

/// How often the launcher checks its children and reads stats.
const POLL: Duration = Duration::from_millis(50);

/// The longest `--duration`, seconds (a year): beyond it a run is "forever" anyway,
/// and 1e308 used to panic converting to a `Duration`.
pub const MAX_DURATION_S: f64 = 365.0 * 86_400.0;

/// Arguments of `lidarflow run`.
#[derive(clap::Args)]
pub struct RunArgs {
    /// The graph file (TOML).
    pub graph: PathBuf,
    /// Write the final summary as JSON to this file.
    #[arg(long, value_name = "FILE.json")]
    pub report: Option<PathBuf>,
    /// Stop after this many seconds (default: run until Ctrl-C, or until finite sources end).
    #[arg(long, value_name = "SECONDS")]
    pub duration: Option<f64>,
    /// Do not print the live table (the final summary is still printed).
    #[arg(long)]
    pub quiet: bool,
    /// Seconds between samples of each process's memory and file descriptors and of
    /// the graph's shared memory (the report's `resources` section).
    #[arg(long, value_name = "SECONDS", default_value_t = crate::resources::DEFAULT_SAMPLE_EVERY_S)]
    pub sample_every: f64,
    #[command(flatten)]
    pub prefix: PrefixArgs,
    #[command(flatten)]
    pub wake: crate::wake_latency::WakeLatencyArgs,
}

/// `--prefix` and `--prefix-nodes`: a program each node (or some) starts under.
#[derive(clap::Args, Debug, Default, Clone)]
pub struct PrefixArgs {
    /// Start each node under this command, its words split at spaces (like ROS 2
    /// launch's `prefix`): "qemu-aarch64 -L /usr/aarch64-linux-gnu", "valgrind",
    /// "perf record -g -o perf.data --".
    #[arg(long, value_name = "COMMAND")]
    pub prefix: Option<String>,
    /// Only these nodes start under --prefix (comma-separated; default: every node).
    #[arg(
        long,
        value_name = "NODE,...",
        value_delimiter = ',',
        requires = "prefix"
    )]
    pub prefix_nodes: Vec<String>,
}

impl PrefixArgs {
    /// The prefix's words for node `name`; empty when it starts as it is.
    fn words_for(&self, name: &str) -> Vec<String> {
        let Some(prefix) = &self.prefix else {
            return Vec::new();
        };
        if !self.prefix_nodes.is_empty() && !self.prefix_nodes.iter().any(|n| n == name) {
            return Vec::new();
        }
        prefix.split_whitespace().map(str::to_string).collect()
    }

    /// A readable error for an empty prefix or a node `--prefix-nodes` names that the
    /// graph lacks.
    fn check(&self, graph: &Graph) -> Result<(), crate::ConfigError> {
        if self.prefix.as_deref().is_some_and(|p| p.trim().is_empty()) {
            return Err(crate::ConfigError(
                "--prefix is empty: give the command nodes start under, e.g. \
                 --prefix \"qemu-aarch64\""
                    .to_string(),
            ));
        }
        for name in &self.prefix_nodes {
            if graph.node(name).is_none() {
                let names: Vec<_> = graph.nodes.iter().map(|n| n.name.as_str()).collect();
                return Err(crate::ConfigError(format!(
                    "--prefix-nodes: graph `{}` has no node `{name}`; its nodes are: {}",
                    graph.name,
                    names.join(", ")
                )));
            }
        }
        Ok(())
    }
}

/// One supervised node.
struct Supervised {
    name: String,
    restart: RestartPolicy,
    is_source: bool,
    process: Option<Child>,
    started_ns: u64,
    /// When to (re)start the node; `None` while it runs or once it is finished.
    start_at_ns: Option<u64>,
    quick_failures: u32,
    /// The node ended and will not be restarted; `Some(true)` if it ended in failure.
    finished: Option<bool>,
    /// The node's `hang_timeout_ms`, nanoseconds.
    hang_timeout_ns: u64,
    /// When the current process last sent stats (or was started), launcher clock.
    heard_ns: u64,
    /// Since when the node has received frames but finished none, and how many.
    stalled: Option<Stalled>,
    /// The launcher killed the current process because it hung.
    killed_as_hung: bool,
    /// The current process has finished (or failed) at least one frame.
    started_work: bool,
    /// Frames the current process has received and not yet finished (its stats so far).
    in_hand: u64,
    /// The node exited with status 2: it refused its configuration (its table in the
    /// graph file), which no restart can fix.
    refused_config: bool,
    /// The command the node starts under (`--prefix`); empty for none.
    prefix: Vec<String>,
}

impl Supervised {
    /// Node `node`, due to start at `start_ns`.
    fn new(node: &lidarflow_graph::Node, start_ns: u64) -> Self {
        Self {
            name: node.name.clone(),
            restart: node.restart,
            is_source: node.is_source(),
            process: None,
            started_ns: 0,
            start_at_ns: Some(start_ns),
            quick_failures: 0,
            finished: None,
            hang_timeout_ns: node.hang_timeout.as_nanos() as u64,
            heard_ns: start_ns,
            stalled: None,
            killed_as_hung: false,
            started_work: false,
            in_hand: 0,
            refused_config: false,
            prefix: Vec::new(),
        }
    }
}

/// A node receiving frames and finishing none (neither published nor failed).
#[derive(Debug, Clone, Copy)]
struct Stalled {
    /// Start of the first stats interval without a finished frame, node clock
    /// (`CLOCK_MONOTONIC`, shared by every process).
    since_ns: u64,
    /// Frames received since then.
    frames_in: u64,
}

/// Why the launcher stopped.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum StopReason {
    /// SIGINT or SIGTERM.
    Signal,
    /// `--duration` reached.
    Duration,
    /// Every source ended and its frames passed the graph.
    SourcesFinished,
    /// Every node ended and none is to be restarted.
    NothingRunning,
    /// A node refused its configuration (exit status 2).
    ConfigRefused,
}

impl StopReason {
    /// The reason in words, for the final line.
    pub fn describe(self) -> &'static str {
        match self {
            StopReason::Signal => "signal",
            StopReason::Duration => "--duration reached",
            StopReason::SourcesFinished => "all sources finished",
            StopReason::NothingRunning => "no node left running",
            StopReason::ConfigRefused => "a node refused its configuration",
        }
    }
}

/// What a launch ended with.
pub struct Outcome {
    /// The graph that ran.
    pub graph: Graph,
    /// Per node, everything its stats said.
    pub totals: Vec<StageTotals>,
    /// The summary.
    pub report: Report,
    /// Why it stopped.
    pub reason: StopReason,
    /// Nodes that failed and were not restarted.
    pub failed: Vec<String>,
    /// Nodes whose work was lost although they are not `failed`, each with why: one
    /// crash-looping when the graph stopped, one that failed every frame it got.
    pub lost: Vec<(String, String)>,
}

/// Runs the graph until a signal, `--duration`, or the end of its finite sources.
pub fn run(args: &RunArgs) -> anyhow::Result<ExitCode> {
    let live = !args.quiet;
    let tty = std::io::stdout().is_terminal();
    let mut show = |graph: &Graph, totals: &[StageTotals], elapsed_ns: u64| {
        if live {
            print_table(graph, totals, elapsed_ns, tty);
        }
    };
    if let Some(d) = args.duration {
        if !(d.is_finite() && d > 0.0 && d <= MAX_DURATION_S) {
            return Err(crate::ConfigError(format!(
                "--duration {d}: expected seconds above 0, at most {MAX_DURATION_S} (a year)"
            ))
            .into());
        }
    }
    if !(args.sample_every.is_finite() && args.sample_every >= 0.1) {
        return Err(crate::ConfigError(format!(
            "--sample-every {}: expected at least 0.1 seconds",
            args.sample_every
        ))
        .into());
    }
    // Held until the run ends (the nodes wake on CPUs it keeps out of deep idle).
    let _wake = args.wake.hold()?;
    let outcome = launch(
        &args.graph,
        args.duration,
        0,
        args.sample_every,
        &args.prefix,
        &mut show,
    )?;
    let report = &outcome.report;
    println!(
        "lidarflow: `{}` stopped ({}) after {:.1} s",
        outcome.graph.name,
        outcome.reason.describe(),
        report.duration_s
    );
    print!("{}", render_table(report));
    // A verdict needs a few samples; short runs say nothing.
    if let Some(resources) = &report.resources {
        if resources.samples.len() >= Trend::MIN_SAMPLES {
            println!("resources: {}", resources.verdict);
        }
    }
    if let Some(path) = &args.report {
        write_report(path, report)?;
    }
    if outcome.reason == StopReason::ConfigRefused {
        return Ok(ExitCode::from(crate::EXIT_CONFIG));
    }
    for (node, why) in &outcome.lost {
        tracing::error!("lidarflow: node `{node}` {why}");
    }
    if !outcome.failed.is_empty() {
        tracing::error!(
            "lidarflow: node(s) failed and were not restarted: {}",
            outcome.failed.join(", ")
        );
    }
    if outcome.failed.is_empty() && outcome.lost.is_empty() {
        Ok(ExitCode::SUCCESS)
    } else {
        Ok(ExitCode::FAILURE)
    }
}

/// Starts every node of the graph at `graph_path` and supervises them until a signal,
/// `duration_s`, or the end of the finite sources. `keep_records` per-frame records are
/// kept per node (0: none); every `sample_every_s` the processes' memory, descriptors
/// and shared memory are sampled; nodes start under `prefix`'s command. `each_second`
/// sees the totals once a second.
pub fn launch(
    graph_path: &Path,
    duration_s: Option<f64>,
    keep_records: usize,
    sample_every_s: f64,
    prefix: &PrefixArgs,
    each_second: &mut dyn FnMut(&Graph, &[StageTotals], u64),
) -> anyhow::Result<Outcome> {
    let graph = crate::load_graph(graph_path)?;
    prefix.check(&graph)?;
    crate::check::shared_memory_fits(&graph)?;
    let domain = Domain::of(&graph.name)?;
    let _lock = claim(&domain, &graph)?;
    clear_leftovers(&domain);
    let bus = open_node(&graph.name, LAUNCHER, true)?;
    let mut stats = Vec::with_capacity(graph.nodes.len());
    let mut totals = Vec::with_capacity(graph.nodes.len());
    for node in &graph.nodes {
        stats.push(StatsSubscriber::create(
            &bus,
            &lidarflow_node::spec::points(&graph, node.id),
        )?);
        let mut total = StageTotals::new(
            &node.name,
            node.kind.name(),
            node.budget.map(|d| d.as_secs_f64() * 1e3),
            graph.is_leaf(node.id),
        );
        total.keep_records(keep_records);
        total.end_to_end_budget_ms = graph
            .end_to_end_budget_of(node.id)
            .map(|d| d.as_secs_f64() * 1e3);
        totals.push(total);
    }
    let exe = std::env::current_exe().context("cannot find the lidarflow executable")?;
    let graph_path = std::fs::canonicalize(graph_path).unwrap_or_else(|_| graph_path.to_path_buf());
    let start_ns = monotonic_ns();
    let mut children: Vec<Supervised> = graph
        .nodes
        .iter()
        .map(|n| Supervised {
            prefix: prefix.words_for(&n.name),
            ..Supervised::new(n, start_ns)
        })
        .collect();

    let status_file = StatusFile::create(&graph);
    let deadline_ns =
        duration_s.map(|s| start_ns.saturating_add((s.clamp(0.0, MAX_DURATION_S) * 1e9) as u64));
    let mut next_table_ns = start_ns + 1_000_000_000;
    let sample_every_ns = (sample_every_s * 1e9) as u64;
    let mut next_sample_ns = start_ns + sample_every_ns;
    let mut resources = ResourceLog::new(
        graph
            .nodes
            .iter()
            .map(|n| n.name.clone())
            .chain(std::iter::once(LAUNCHER.to_string()))
            .collect(),
        sample_every_s,
    );
    let mut last_progress = (0u64, monotonic_ns());
    let reason = loop {
        let now = monotonic_ns();
        if lidarflow_node::stop::requested() {
            break StopReason::Signal;
        }
        if deadline_ns.is_some_and(|d| now >= d) {
            break StopReason::Duration;
        }
        // Consumers first (reverse topological order), so they are listening when the
        // sources publish their first frames.
        for child in children.iter_mut().rev() {
            supervise(child, &graph, &exe, &graph_path, &mut totals, now)?;
        }
        drain_stats(&stats, &mut totals, &mut children, now);
        find_hung(&graph, &mut children, &mut totals, now);
        if children.iter().any(|c| c.refused_config) {
            break StopReason::ConfigRefused;
        }
        if children.iter().all(|c| c.finished.is_some()) {
            break StopReason::NothingRunning;
        }
        let sources_done = children.iter().zip(&totals).all(|(c, t)| {
            !c.is_source
                || c.finished.is_some()
                || t.counters.flags & stats_flags::SOURCE_ENDED != 0
        });
        let progress: u64 = totals.iter().map(|t| t.counters.frames_out).sum();
        if progress != last_progress.0 {
            last_progress = (progress, now);
        }
        let quiet_ns = now - last_progress.1;
        if sources_done && quiet_ns >= DRAIN_QUIET.as_nanos() as u64 {
            // Stats arrive once a second per node: quiet alone can be a consumer whose
            // last frames are not in its stats yet (a one-frame capture raced this).
            let missing = unaccounted(&graph, &children, &totals);
            if missing == 0 {
                break StopReason::SourcesFinished;
            }
            if quiet_ns >= DRAIN_GIVE_UP.as_nanos() as u64 {
                tracing::warn!(
                    "lidarflow: stopping with {missing} frame(s) not accounted for by the \
                     consumers after {} s without progress",
                    DRAIN_GIVE_UP.as_secs()
                );
                break StopReason::SourcesFinished;
            }
        }
        if now >= next_table_ns {
            if let Some(file) = &status_file {
                file.write(&graph, &graph_path, &node_statuses(&children, &totals));
            }
            each_second(&graph, &totals, now - start_ns);
            next_table_ns += 1_000_000_000;
        }
        if now >= next_sample_ns {
            let pids: Vec<Option<u32>> = children
                .iter()
                .map(|c| c.process.as_ref().map(Child::id))
                .chain(std::iter::once(Some(std::process::id())))
                .collect();
            resources.push(crate::resources::sample(
                (now - start_ns) as f64 / 1e9,
                &pids,
            ));
            // After a stall of the launcher, sample on from now rather than catch up.
            next_sample_ns = (next_sample_ns + sample_every_ns).max(now + sample_every_ns / 2);
        }
        // Sleeps, returning at once on SIGINT/SIGTERM (checked at the top).
        lidarflow_node::stop::wait(POLL);
    };

    stop_all(&mut children);
    if let Some(file) = &status_file {
        file.remove();
    }
    drain_stats(&stats, &mut totals, &mut children, monotonic_ns());
    drop(stats);
    drop(bus);
    let cleaned = domain.remove_dead_nodes();
    for failure in &cleaned.failed {
        tracing::warn!("lidarflow: could not remove a dead node's shared memory: {failure}");
    }
    // Nobody of this graph left (no `lidarflow node` joined by hand): whatever is
    // still there is debris, and the graph's folder is left empty.
    if domain.live_nodes().is_empty() {
        domain.remove_all();
        domain.remove_folder();
    }
    let mut report = build_report(&graph, &totals, monotonic_ns() - start_ns);
    report.resources = Some(resources.report());
    let failed = children
        .iter()
        .filter(|c| c.finished == Some(true))
        .map(|c| c.name.clone())
        .collect();
    let lost = lost_work(&graph, &children, &totals);
    Ok(Outcome {
        graph,
        totals,
        report,
        reason,
        failed,
        lost,
    })
}

/// Holds the graph's launcher lock for the whole run: a second launcher of a graph of
/// the same name (whose nodes would share topics with this one's) is refused.
fn claim(domain: &Domain, graph: &Graph) -> anyhow::Result<std::fs::File> {
    let path = domain.launcher_lock();
    let file = std::fs::OpenOptions::new()
        .create(true)
        .truncate(false)
        .write(true)
        .open(&path)
        .with_context(|| format!("cannot open {}", path.display()))?;
    match file.try_lock() {
        Ok(()) => {
            // Who holds it, for the message a second launcher prints.
            let mut file = file;
            let _ = file.set_len(0);
            let _ = writeln!(file, "{}", std::process::id());
            Ok(file)
        }
        Err(std::fs::TryLockError::WouldBlock) => {
            let pid = std::fs::read_to_string(&path).unwrap_or_default();
            let who = crate::status::launcher_of(&graph.name)
                .map_or(format!(" (launcher pid {})", pid.trim()), |(pid, file)| {
                    format!(" (launcher pid {pid}, {file})")
                });
            Err(crate::ConfigError(format!(
                "a graph named `{}` is already running on this machine{who}: stop it, or give \
                 this graph another `name` (nodes of two graphs with one name would share topics)",
                graph.name
            ))
            .into())
        }
        Err(std::fs::TryLockError::Error(e)) => {
            Err(e).with_context(|| format!("cannot lock {}", path.display()))
        }
    }
}

/// Before the first node starts: what an earlier run of this graph left behind goes
/// (all of it when none of the graph's nodes is alive; else the dead nodes' share and
/// any half-created service), so a killed run can never break the next one.
fn clear_leftovers(domain: &Domain) {
    let removed = if domain.live_nodes().is_empty() {
        domain.remove_all()
    } else {
        domain.remove_dead_nodes().removed + domain.remove_half_created()
    };
    if removed > 0 {
        tracing::info!(
            "lidarflow: removed {removed} shared-memory file(s) or dead node(s) an earlier run of `{}` left behind",
            domain.graph()
        );
    }
}

/// The nodes whose frames were lost for good (see [`Outcome::lost`]): a run that
/// recorded nothing must not look like a clean one.
fn lost_work(
    graph: &Graph,
    children: &[Supervised],
    totals: &[StageTotals],
) -> Vec<(String, String)> {
    let mut lost = Vec::new();
    for ((node, child), total) in graph.nodes.iter().zip(children).zip(totals) {
        let counters = &total.counters;
        if child.finished.is_none() && child.quick_failures >= CRASH_LOOP_AFTER {
            let sent: u64 = node
                .inputs
                .iter()
                .map(|&i| totals[usize::from(i)].counters.frames_out)
                .sum();
            lost.push((
                node.name.clone(),
                format!(
                    "was crash-looping when the graph stopped ({} restarts, {} of the {sent} \
                     frames sent to it handled): see its errors above",
                    total.restarts, counters.frames_out
                ),
            ));
        } else if counters.frames_out == 0 && counters.errors > 0 {
            lost.push((
                node.name.clone(),
                format!(
                    "failed every frame it got ({} errors, 0 frames done): see its errors above",
                    counters.errors
                ),
            ));
        }
    }
    lost
}

/// Each node's line of the status file `lidarflow list` reads.
fn node_statuses<'a>(children: &[Supervised], totals: &'a [StageTotals]) -> Vec<NodeStatus<'a>> {
    children
        .iter()
        .zip(totals)
        .map(|(child, totals)| NodeStatus {
            pid: child.process.as_ref().map(Child::id),
            state: match (&child.process, child.finished) {
                (Some(_), _) => "running",
                (None, Some(true)) => "failed",
                (None, Some(false)) => "finished",
                (None, None) if totals.restarts > 0 => "restarting",
                (None, None) => "starting",
            },
            totals,
        })
        .collect()
}

/// Starts a node that is due, or handles the exit of one that has ended.
fn supervise(
    child: &mut Supervised,
    graph: &Graph,
    exe: &Path,
    graph_path: &Path,
    totals: &mut [StageTotals],
    now: u64,
) -> anyhow::Result<()> {
    if let Some(process) = &mut child.process {
        let Some(status) = process.try_wait().context("cannot poll a node process")? else {
            return Ok(());
        };
        child.process = None;
        on_exit(child, graph, status, now);
        return Ok(());
    }
    if child.start_at_ns.is_some_and(|at| now >= at) {
        let restarting = child.started_ns != 0;
        // Every node's first start is due at the launcher's start: the replays of a
        // graph with several sources begin together, a lead after it.
        let several_sources = graph.nodes.iter().filter(|n| n.is_source()).count() > 1;
        let replay_start_ns = child
            .start_at_ns
            .filter(|_| several_sources && !restarting)
            .map(|at| at + lidarflow_graph::duration_ns(REPLAY_LEAD));
        match spawn(exe, graph_path, &child.name, &child.prefix, replay_start_ns) {
            Ok(process) => {
                child.process = Some(process);
                child.started_ns = now;
                child.start_at_ns = None;
                // Not hung until a timeout after its start (it sends stats after 1 s).
                child.heard_ns = now;
                child.stalled = None;
                child.killed_as_hung = false;
                child.started_work = false;
                child.in_hand = 0;
                if restarting {
                    if let Some(t) = totals.iter_mut().find(|t| t.name == child.name) {
                        t.restarts += 1;
                    }
                }
            }
            Err(e) => {
                let under = match child.prefix.first() {
                    Some(program) => format!(" under --prefix `{program}`"),
                    None => String::new(),
                };
                tracing::error!(
                    "lidarflow: cannot start node `{}`{under}: {e:#}",
                    child.name
                );
                child.finished = Some(true);
                child.start_at_ns = None;
            }
        }
    }
    Ok(())
}

/// Decides, per the node's restart policy, whether and when an ended node starts again.
fn on_exit(child: &mut Supervised, graph: &Graph, status: ExitStatus, now: u64) {
    let ok = status.success();
    if !ok {
        let why = if child.killed_as_hung {
            " (it hung)"
        } else {
            ""
        };
        tracing::warn!("lidarflow: node `{}` {}{why}", child.name, describe(status));
        // Its shared memory is stale now; free it so the restarted node (and its peers'
        // ports) can take the places again, with any service it died creating.
        if let Ok(domain) = Domain::of(&graph.name) {
            domain.remove_dead_nodes();
            domain.remove_half_created();
            let leaked = domain.remove_unmapped_data_segments();
            if leaked > 0 {
                tracing::warn!(
                    "lidarflow: removed {leaked} shared-memory segment(s) no process of `{}` \
                     used (a topic whose creation failed)",
                    graph.name
                );
            }
        }
    }
    if status.code() == Some(i32::from(crate::EXIT_CONFIG)) {
        tracing::error!(
            "lidarflow: node `{}` refused its configuration (exit status {}; its message is \
             above): fix its table in the graph file; restarting cannot help",
            child.name,
            crate::EXIT_CONFIG
        );
        child.refused_config = true;
        child.finished = Some(true);
        return;
    }
    let restart = match child.restart {
        RestartPolicy::Always => true,
        RestartPolicy::OnFailure => !ok,
        RestartPolicy::Never => false,
    };
    if !restart {
        child.finished = Some(!ok);
        return;
    }
    let ran = Duration::from_nanos(now.saturating_sub(child.started_ns));
    child.quick_failures = if ran >= HEALTHY_RUN {
        1
    } else {
        child.quick_failures + 1
    };
    let delay = backoff(child.quick_failures);
    if child.quick_failures >= CRASH_LOOP_AFTER {
        tracing::error!(
            "lidarflow: node `{}` is crash-looping ({} quick exits in a row); next start in {:.1} s",
            child.name,
            child.quick_failures,
            delay.as_secs_f64()
        );
    }
    child.start_at_ns = Some(now + delay.as_nanos() as u64);
}

/// The delay before the n-th consecutive restart: 100 ms doubling up to 5 s.
pub fn backoff(consecutive: u32) -> Duration {
    let factor = 1u32 << consecutive.saturating_sub(1).min(16);
    (RESTART_BACKOFF_MIN * factor).min(RESTART_BACKOFF_MAX)
}

/// A child's exit in words.
fn describe(status: ExitStatus) -> String {
    use std::os::unix::process::ExitStatusExt;
    match (status.code(), status.signal()) {
        (Some(code), _) => format!("exited with status {code}"),
        (None, Some(sig)) => format!(
            "was killed by signal {sig} ({})",
            Signal::try_from(sig).map_or("unknown", |s| s.as_str())
        ),
        _ => "ended".to_string(),
    }
}

/// How long after the launcher starts the replays of a graph with several sources
/// begin: every source process is up by then (tens of ms each, seconds on a loaded
/// 2-core machine are rare), so the captures of one drive replay side by side.
const REPLAY_LEAD: Duration = Duration::from_secs(1);

/// Starts `lidarflow node GRAPH --name NAME` (after the `prefix` command's words, if
/// any) in its own process group; `replay_start_ns` is when the graph's replays start,
/// for a graph with several sources.
fn spawn(
    exe: &Path,
    graph_path: &Path,
    name: &str,
    prefix: &[String],
    replay_start_ns: Option<u64>,
) -> std::io::Result<Child> {
    let mut command = match prefix.split_first() {
        Some((program, args)) => {
            let mut c = Command::new(program);
            c.args(args).arg(exe).env(PREFIX_ENV, prefix.join(" "));
            c
        }
        None => Command::new(exe),
    };
    if let Some(start) = replay_start_ns {
        command.env(REPLAY_START_ENV, start.to_string());
    }
    command
        .arg("node")
        .arg(graph_path)
        .arg("--name")
        .arg(name)
        .env(PARENT_PID_ENV, std::process::id().to_string())
        .stdin(Stdio::null())
        .process_group(0)
        .spawn()
}

/// SIGTERM to every running child, then SIGKILL to those still running after the grace.
/// A child started under a prefix gets it in its whole process group, so a prefix that
/// forks (and does not pass signals on) does not keep the node from stopping.
fn stop_all(children: &mut [Supervised]) {
    for child in children.iter() {
        if let Some(p) = &child.process {
            let pid = p.id() as i32;
            let target = if child.prefix.is_empty() { pid } else { -pid };
            let _ = kill(Pid::from_raw(target), Signal::SIGTERM);
        }
    }
    let until = monotonic_ns() + STOP_GRACE.as_nanos() as u64;
    while monotonic_ns() < until {
        let mut running = false;
        for child in children.iter_mut() {
            if let Some(p) = &mut child.process {
                match p.try_wait() {
                    Ok(Some(_)) | Err(_) => child.process = None,
                    Ok(None) => running = true,
                }
            }
        }
        if !running {
            return;
        }
        std::thread::sleep(Duration::from_millis(10));
    }
    for child in children.iter_mut() {
        if let Some(mut p) = child.process.take() {
            tracing::warn!(
                "lidarflow: node `{}` did not stop in time; killing it",
                child.name
            );
            let _ = p.kill();
            let _ = p.wait();
        }
    }
}

/// Frames published by some node that its running consumers have not yet reported as
/// received or dropped.
fn unaccounted(graph: &Graph, children: &[Supervised], totals: &[StageTotals]) -> u64 {
    graph
        .nodes
        .iter()
        .filter(|n| children[usize::from(n.id)].finished.is_none())
        .filter(|n| !n.is_source())
        .map(|n| {
            // A merge reads every input's frames: its backlog is theirs together.
            let sent: u64 = n
                .inputs
                .iter()
                .map(|&i| totals[usize::from(i)].counters.frames_out)
                .sum();
            let own = &totals[usize::from(n.id)].counters;
            sent.saturating_sub(own.frames_in + own.dropped)
        })
        .sum()
}

/// Merges every queued stats interval into the totals, and notes for the hang check
/// that the sending process is alive and whether it finished frames.
fn drain_stats(
    stats: &[StatsSubscriber],
    totals: &mut [StageTotals],
    children: &mut [Supervised],
    now: u64,
) {
    for ((sub, total), child) in stats.iter().zip(totals.iter_mut()).zip(children) {
        while let Ok(Some(sample)) = sub.receive() {
            let header = sample.header();
            if let Err(e) = total.merge(header, sample.payload()) {
                tracing::warn!("lidarflow: {e}");
            }
            // An interval of an earlier (killed) process says nothing about this one.
            if child.process.as_ref().map(Child::id) == Some(header.pid) {
                child.heard_ns = now;
                note_progress(
                    child,
                    header.frames_in,
                    header.frames_out + header.errors,
                    header.since_ns,
                );
            }
        }
    }
}

/// Tracks "frames in, none finished" across stats intervals.
fn note_progress(child: &mut Supervised, frames_in: u64, finished: u64, since_ns: u64) {
    child.started_work |= finished > 0;
    child.in_hand = (child.in_hand + frames_in).saturating_sub(finished);
    child.stalled = if finished > 0 || frames_in == 0 {
        // Progress, or nothing to do: idle, or (batch replay) blocked on a consumer,
        // which is that consumer's hang if anyone's.
        None
    } else {
        let mut stalled = child.stalled.unwrap_or(Stalled {
            since_ns,
            frames_in: 0,
        });
        stalled.frames_in += frames_in;
        Some(stalled)
    };
}

/// Why a running node counts as hung at `now`, if it does.
fn hang_reason(graph: &Graph, children: &[Supervised], index: usize, now: u64) -> Option<String> {
    let child = &children[index];
    child.process.as_ref()?;
    let timeout_ns = child.hang_timeout_ns;
    let silence_ns = if child.started_work {
        timeout_ns
    } else {
        timeout_ns.max(STARTUP_HANG_TIMEOUT.as_nanos() as u64)
    };
    let silent_ns = now.saturating_sub(child.heard_ns);
    if silent_ns > silence_ns {
        // A batch producer waits inside its send for a consumer with no room; while a
        // consumer is itself silent (or down), or talking but holding a frame it has not
        // finished (a mapper's localisation sends stats as it works), the wait is the
        // consumer's doing.
        let waits_on_consumer = graph.is_batch()
            && graph.consumers(graph.nodes[index].id).any(|c| {
                let c = &children[usize::from(c.id)];
                c.process.is_none()
                    || now.saturating_sub(c.heard_ns) >= CONSUMER_SILENT.as_nanos() as u64
                    || c.in_hand > 0
            });
        if !waits_on_consumer {
            return Some(format!("no stats for {:.1} s", silent_ns as f64 / 1e9));
        }
    }
    let stalled = child.stalled?;
    let stalled_ns = now.saturating_sub(stalled.since_ns);
    (stalled_ns > timeout_ns).then(|| {
        format!(
            "{} frames in, none out in {:.1} s",
            stalled.frames_in,
            stalled_ns as f64 / 1e9
        )
    })
}

/// SIGKILLs every running node that hung (see [`hang_reason`]); the next supervision
/// round sees it die and restarts it per its policy.
fn find_hung(graph: &Graph, children: &mut [Supervised], totals: &mut [StageTotals], now: u64) {
    for index in 0..children.len() {
        if children[index].killed_as_hung {
            continue;
        }
        let Some(reason) = hang_reason(graph, children, index, now) else {
            continue;
        };
        let child = &mut children[index];
        let then = match child.restart {
            RestartPolicy::Never => "killing it (restart = \"never\": it stays stopped)",
            RestartPolicy::Always | RestartPolicy::OnFailure => "killing and restarting it",
        };
        tracing::error!(
            "lidarflow: node `{}` is hung ({reason}); {then}",
            child.name
        );
        if let Some(process) = &mut child.process {
            // SIGKILL ends a stopped (SIGSTOP) process too.
            if let Err(e) = process.kill() {
                tracing::error!("lidarflow: cannot kill node `{}`: {e}", child.name);
            }
        }
        child.killed_as_hung = true;
        totals[index].hangs += 1;
    }
}

/// The summary of a run so far.
pub fn build_report(graph: &Graph, totals: &[StageTotals], elapsed_ns: u64) -> Report {
    Report {
        graph: graph.name.clone(),
        version: env!("CARGO_PKG_VERSION").to_string(),
        duration_s: elapsed_ns as f64 / 1e9,
        end_to_end_budget_ms: graph.end_to_end_budget.map(|d| d.as_secs_f64() * 1e3),
        stages: totals.iter().map(StageTotals::report).collect(),
        resources: None,
    }
}

fn print_table(graph: &Graph, totals: &[StageTotals], elapsed_ns: u64, tty: bool) {
    let report = build_report(graph, totals, elapsed_ns);
    if tty {
        // Clear the screen and redraw in place.
        print!("\x1b[2J\x1b[H");
    }
    println!(
        "lidarflow run {}: {:.0} s (Ctrl-C to stop)",
        graph.name, report.duration_s
    );
    print!("{}", render_table(&report));
    if !tty {
        println!();
    }
}

/// Writes the summary as pretty JSON.
pub fn write_report(path: &Path, report: &Report) -> anyhow::Result<()> {
    let json = serde_json::to_string_pretty(report).context("cannot encode the report")?;
    std::fs::write(path, json)
        .with_context(|| format!("cannot write the report to {}", path.display()))
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]
    use super::*;

    const S: u64 = 1_000_000_000;

    /// A running node `slow` (a real child process, so it counts as running) of a
    /// live graph, last heard at `heard_ns`.
    fn running(graph: &Graph, heard_ns: u64) -> Vec<Supervised> {
        graph
            .nodes
            .iter()
            .map(|n| Supervised {
                process: Some(Command::new("sleep").arg("30").spawn().unwrap()),
                start_at_ns: None,
                started_work: true,
                ..Supervised::new(n, heard_ns)
            })
            .collect()
    }

    /// Ends the `sleep` processes of [`running`].
    fn reap(children: &mut [Supervised]) {
        for child in children {
            let _ = child.process.as_mut().unwrap().kill();
            let _ = child.process.as_mut().unwrap().wait();
        }
    }

    #[test]
    fn a_stage_taking_frames_and_finishing_none_is_hung_after_its_timeout() {
        let graph = lidarflow_kinds::parse(
            "name = \"h\"\nhang_timeout_ms = 2000\n\
             [nodes.lidar]\nkind = \"synthetic\"\n\
             [nodes.slow]\nkind = \"passthrough\"\ninput = \"lidar\"\n",
            Path::new("h.toml"),
        )
        .unwrap();
        let mut children = running(&graph, 0);
        // Stats keep coming once a second (no silence), each with frames in, none out.
        for second in 0..=3 {
            let now = second * S;
            children[1].heard_ns = now;
            note_progress(&mut children[1], 10, 0, now);
            let reason = hang_reason(&graph, &children, 1, now + S / 2);
            if second < 2 {
                assert_eq!(reason, None, "at {second} s");
            } else {
                assert_eq!(
                    reason.as_deref(),
                    Some(
                        format!("{} frames in, none out in {second}.5 s", 10 * (second + 1))
                            .as_str()
                    )
                );
            }
        }
        // One finished frame is progress again; an idle stage (nothing in) is not hung.
        note_progress(&mut children[1], 3, 1, 4 * S);
        assert_eq!(hang_reason(&graph, &children, 1, 4 * S), None);
        note_progress(&mut children[1], 0, 0, 5 * S);
        children[1].heard_ns = 9 * S;
        assert_eq!(hang_reason(&graph, &children, 1, 9 * S), None);
        // Silence beyond the timeout is the other rule.
        assert_eq!(
            hang_reason(&graph, &children, 1, 11_500_000_000).as_deref(),
            Some("no stats for 2.5 s")
        );
        reap(&mut children);
    }

    #[test]
    fn a_sink_that_failed_every_frame_or_was_crash_looping_lost_its_work() {
        let graph = lidarflow_kinds::parse(
            "name = \"l\"\n[nodes.lidar]\nkind = \"synthetic\"\n\
             [nodes.a]\nkind = \"passthrough\"\ninput = \"lidar\"\n\
             [nodes.b]\nkind = \"passthrough\"\ninput = \"lidar\"\n\
             [nodes.c]\nkind = \"passthrough\"\ninput = \"lidar\"\n",
            Path::new("l.toml"),
        )
        .unwrap();
        let mut children: Vec<Supervised> =
            graph.nodes.iter().map(|n| Supervised::new(n, 0)).collect();
        let mut totals: Vec<StageTotals> = graph
            .nodes
            .iter()
            .map(|n| StageTotals::new(&n.name, n.kind.name(), None, false))
            .collect();
        totals[0].counters.frames_out = 50;
        // a: every frame failed; b: crash-looping at the stop; c: some frames failed.
        totals[1].counters.errors = 50;
        children[2].quick_failures = CRASH_LOOP_AFTER;
        totals[2].restarts = 4;
        totals[3].counters.errors = 3;
        totals[3].counters.frames_out = 47;
        let lost = lost_work(&graph, &children, &totals);
        let names: Vec<&str> = lost.iter().map(|(n, _)| n.as_str()).collect();
        assert_eq!(names, ["a", "b"]);
        assert!(lost[0].1.contains("failed every frame it got (50 errors"));
        assert!(lost[1]
            .1
            .contains("crash-looping when the graph stopped (4 restarts, 0 of the 50"));
        // A node that ended (finished, not restarting) is reported as failed, not here.
        children[2].finished = Some(true);
        assert_eq!(lost_work(&graph, &children, &totals).len(), 1);
    }

    /// README: "a node that ran 10 s counts as healthy again" (restarts from 100 ms).
    #[test]
    fn a_node_that_ran_10_s_restarts_from_the_shortest_delay_again() {
        use std::os::unix::process::ExitStatusExt;
        let graph = lidarflow_kinds::parse(
            "name = \"b\"\n[nodes.lidar]\nkind = \"synthetic\"\n",
            Path::new("b.toml"),
        )
        .unwrap();
        let mut child = Supervised::new(&graph.nodes[0], 0);
        let crash = ExitStatus::from_raw(9); // killed by SIGKILL
        let mut now = 0;
        for delay_ms in [100, 200, 400, 800] {
            child.started_ns = now;
            now += S; // 1 s: a quick failure
            on_exit(&mut child, &graph, crash, now);
            assert_eq!(child.start_at_ns, Some(now + delay_ms * 1_000_000));
        }
        // Just under 10 s is still quick; 10 s is healthy and starts over at 100 ms.
        child.started_ns = now;
        now += HEALTHY_RUN.as_nanos() as u64 - 1;
        on_exit(&mut child, &graph, crash, now);
        assert_eq!(child.start_at_ns, Some(now + 1_600_000_000));
        child.started_ns = now;
        now += HEALTHY_RUN.as_nanos() as u64;
        on_exit(&mut child, &graph, crash, now);
        assert_eq!(child.start_at_ns, Some(now + 100_000_000));
        assert_eq!(child.quick_failures, 1);
    }

    /// README: 30 s of silence are allowed until a node has finished its first frame
    /// (map loading, a first localisation), then its own hang timeout applies.
    #[test]
    fn a_node_gets_30_s_before_its_first_frame_then_its_own_timeout() {
        let graph = lidarflow_kinds::parse(
            "name = \"g\"\nhang_timeout_ms = 2000\n[nodes.lidar]\nkind = \"synthetic\"\n",
            Path::new("g.toml"),
        )
        .unwrap();
        let mut children = running(&graph, 0);
        children[0].started_work = false;
        let grace = STARTUP_HANG_TIMEOUT.as_nanos() as u64;
        assert_eq!(hang_reason(&graph, &children, 0, grace), None);
        assert_eq!(
            hang_reason(&graph, &children, 0, grace + S).as_deref(),
            Some("no stats for 31.0 s")
        );
        children[0].started_work = true;
        assert_eq!(
            hang_reason(&graph, &children, 0, 2 * S + S / 2).as_deref(),
            Some("no stats for 2.5 s")
        );
        reap(&mut children);
    }

    /// README: "in a batch replay a producer blocked by a silent consumer is not
    /// blamed" (it waits inside its send for room the consumer does not make).
    #[test]
    fn a_batch_producer_blocked_by_a_silent_consumer_is_not_hung() {
        let text = |speed: &str| {
            format!(
                "name = \"p\"\nhang_timeout_ms = 2000\n\
                 [nodes.lidar]\nkind = \"velodyne\"\nmodel = \"VLP-16\"\n\
                 source = \"sim://street\"\nspeed = {speed}\n\
                 [nodes.slow]\nkind = \"passthrough\"\ninput = \"lidar\"\n"
            )
        };
        for (speed, producer_blamed) in [("\"max\"", false), ("1", true)] {
            let graph = lidarflow_kinds::parse(&text(speed), Path::new("p.toml")).unwrap();
            assert_eq!(graph.is_batch(), !producer_blamed);
            let mut children = running(&graph, 0);
            // Both silent for 3 s: the consumer is hung; the batch producer only waits.
            let now = 3 * S;
            assert!(hang_reason(&graph, &children, 1, now).is_some());
            assert_eq!(
                hang_reason(&graph, &children, 0, now).is_some(),
                producer_blamed,
                "speed {speed}"
            );
            // A consumer that is talking but has not finished its first frame (a long
            // first localisation) still explains the wait; one that works normally
            // leaves a silent batch producer to blame.
            children[1].heard_ns = now;
            note_progress(&mut children[1], 1, 0, 0);
            assert_eq!(
                hang_reason(&graph, &children, 0, now).is_some(),
                producer_blamed,
                "speed {speed}: consumer holding a frame"
            );
            note_progress(&mut children[1], 0, 1, 0);
            assert!(hang_reason(&graph, &children, 0, now).is_some());
            reap(&mut children);
        }
    }

    #[test]
    fn backoff_doubles_from_100_ms_and_caps_at_5_s() {
        assert_eq!(backoff(1), Duration::from_millis(100));
        assert_eq!(backoff(2), Duration::from_millis(200));
        assert_eq!(backoff(4), Duration::from_millis(800));
        assert_eq!(backoff(7), Duration::from_secs(5));
        assert_eq!(backoff(100), Duration::from_secs(5));
    }
}
