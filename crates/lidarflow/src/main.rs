//! The lidarflow binary: check, run and supervise a graph, run one node.
//!
//! `lidarflow run GRAPH` is the launcher: it spawns `lidarflow node GRAPH --name N`
//! for every node, restarts the ones that die, prints the live latency table and
//! cleans up shared memory on the way out. Errors reach the user as one line.

mod capture;
mod check;
mod eval_traj;
mod export;
mod introspect;
mod node;
mod profile;
mod resources;
mod run;
mod simulate;
mod status;
mod wake_latency;

use std::path::PathBuf;
use std::process::ExitCode;

use clap::{Parser, Subcommand};

/// Exit status for a graph file or command line the user must fix.
const EXIT_CONFIG: u8 = 2;

#[derive(Parser)]
#[command(
    name = "lidarflow",
    version,
    about = "Zero-copy LiDAR processing graphs over shared memory"
)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Validate a graph file and print its nodes, edges and resolved parameters.
    Check {
        /// The graph file (TOML).
        graph: PathBuf,
    },
    /// Run a graph: one process per node, supervised, with a live latency table.
    Run(run::RunArgs),
    /// Profile a graph's latency on a capture or the simulator: report.json, report.html,
    /// exit 1 when a budget was missed (a CI gate); or compare two reports.
    Profile(profile::ProfileArgs),
    /// Run one node of a graph in this process (what `run` spawns; also for systemd or a debugger).
    Node {
        /// The graph file (TOML).
        graph: PathBuf,
        /// The node's name in the graph.
        #[arg(long)]
        name: String,
    },
    /// Capture a live sensor's UDP packets to a pcap file.
    Record(capture::RecordArgs),
    /// Send a capture's packets to a UDP port at recorded pace (loopback by default).
    Replay(capture::ReplayArgs),
    /// Decode a capture to one binary PCD file per frame, with a summary.
    Export(export::ExportArgs),
    /// Simulate a VLP-16 or Ouster drive (or a rig of both on one car): pcap captures
    /// plus the ground truth.
    Sim(simulate::SimArgs),
    /// Score a trajectory against its ground truth: ATE (RMSE) and RPE (% over 10 m).
    EvalTraj(eval_traj::EvalTrajArgs),
    /// List the running graphs: their nodes, pids, states, restarts, rates and topics.
    List {
        /// Print JSON instead of the table.
        #[arg(long)]
        json: bool,
    },
    /// Print one line per frame a node publishes: sequence, points, age, sweep.
    Echo {
        /// A running graph's name, or its graph file.
        graph: String,
        /// The node whose output to watch.
        node: String,
        /// Stop after this many frames.
        #[arg(long, value_name = "N")]
        count: Option<u64>,
    },
    /// Print a node's output frame rate once a second (mean, min/max gap, jitter).
    Hz {
        /// A running graph's name, or its graph file.
        graph: String,
        /// The node whose output to measure.
        node: String,
        /// Frames in the sliding window.
        #[arg(long, default_value_t = 50)]
        window: usize,
        /// Stop after this many seconds.
        #[arg(long, value_name = "SECONDS")]
        duration: Option<f64>,
    },
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    // Before any thread exists (see `stop`): these commands stop on SIGINT / SIGTERM
    // read from a descriptor, so no stop request is ever lost.
    if matches!(
        cli.command,
        Command::Run(_) | Command::Profile(_) | Command::Node { .. }
    ) {
        if let Err(e) = lidarflow_node::stop::install() {
            eprintln!("lidarflow: cannot set up signal handling: {e}");
            return ExitCode::FAILURE;
        }
    }
    if matches!(
        cli.command,
        Command::Check { .. } | Command::List { .. } | Command::Echo { .. } | Command::Hz { .. }
    ) {
        // Printers: `lidarflow check g.toml | head` ends quietly when `head` does, as
        // `cat` would, instead of panicking on the closed pipe.
        // SAFETY: before any thread exists; SIG_DFL is a valid disposition.
        #[allow(unsafe_code)]
        let _ = unsafe {
            nix::sys::signal::signal(
                nix::sys::signal::Signal::SIGPIPE,
                nix::sys::signal::SigHandler::SigDfl,
            )
        };
    }
    lidarflow_node::init_logging();
    let result = match cli.command {
        Command::Check { graph } => check::check(&graph),
        Command::Run(args) => run::run(&args),
        Command::Profile(args) => profile::profile(&args),
        Command::Node { graph, name } => node::run_node(&graph, &name),
        Command::Record(args) => capture::record(&args),
        Command::Replay(args) => capture::replay(&args),
        Command::Export(args) => export::export(&args),
        Command::Sim(args) => simulate::simulate(&args),
        Command::EvalTraj(args) => eval_traj::eval_traj(&args),
        Command::List { json } => introspect::list(json),
        Command::Echo { graph, node, count } => introspect::echo(&graph, &node, count),
        Command::Hz {
            graph,
            node,
            window,
            duration,
        } => introspect::hz(&graph, &node, window.max(2), duration),
    };
    match result {
        Ok(code) => code,
        Err(e) => {
            eprintln!("lidarflow: {e:#}");
            // A kind's refusal of its parameters (the SDK's `ConfigError`) is the graph
            // file's to fix too: status 2, so `run` stops instead of restarting it.
            let config = e.downcast_ref::<ConfigError>().is_some()
                || e.downcast_ref::<lidarflow_node::ConfigError>().is_some()
                || e.downcast_ref::<lidarflow_node::Error>()
                    .is_some_and(lidarflow_node::Error::is_config);
            ExitCode::from(if config { EXIT_CONFIG } else { 1 })
        }
    }
}

/// An error the user fixes in the graph file or on the command line (exit status 2).
#[derive(Debug)]
struct ConfigError(String);

impl std::fmt::Display for ConfigError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(&self.0)
    }
}

impl std::error::Error for ConfigError {}

/// Loads a graph file, turning every problem into a [`ConfigError`].
fn load_graph(path: &std::path::Path) -> anyhow::Result<lidarflow_graph::Graph> {
    lidarflow_kinds::load(path).map_err(|e| {
        let mut message = e.to_string();
        let mut source = std::error::Error::source(&e);
        while let Some(cause) = source {
            message.push_str(&format!(": {cause}"));
            source = cause.source();
        }
        ConfigError(message).into()
    })
}
