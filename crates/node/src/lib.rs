//! The lidarflow node SDK: write a stage of your own (source, transform or sink) that
//! runs in a graph like the built-in ones.
//!
//! A node is one process of a graph. This crate is everything that process needs: its
//! [`NodeSpec`] (its topics, budgets and buffer), its [`Context`] (the iceoryx2 node,
//! the output publisher behind the `ready` handshake, the stats the launcher shows,
//! rate-limited logs, stop requests that are never lost), and the consumer loop
//! ([`consume`]) that hands each input frame to the stage in place, in shared memory
//! ([`run_join`] for a stage that reads several inputs, a [`Join`]).
//! The built-in node kinds of the `lidarflow` binary run on it, and so can a program
//! of your own.

mod consume;
mod context;
pub mod contract;
mod failure;
mod join;
mod source;
pub mod spec;
mod stage;
pub mod stop;
pub mod testing;

pub use consume::consume;
pub use context::{die_with_launcher, Context, LIVE_START_WAIT, STATS_INTERVAL_NS, WAKE_CHECK};
pub use failure::{Fatal, FrameFailure};
pub use join::{run_join, Join};
pub use lidarflow_bus::{Frame, FramePublisher, FrameWriter, OpenError};
pub use lidarflow_cloud::{label, FrameHeader, Point};
/// The clocks every lidarflow process stamps with (`CLOCK_MONOTONIC` for ages and
/// latencies, shared by all processes; `CLOCK_REALTIME` for point times).
pub use lidarflow_graph::read::Check;
pub use lidarflow_profile::clock;
pub use source::{run_source, Frames, Produced, Source};
pub use spec::{NodeSpec, SpecError, PARENT_PID_ENV, PREFIX_ENV, REPLAY_START_ENV, SPEC_ENV};
pub use stage::{
    run, run_sink, run_transform, AsSink, AsSource, AsTransform, BoxError, Build, ConfigError,
    Output, Sink, Stage, Transform, EXIT_CONFIG,
};
/// The logging a stage's messages go through (`node::tracing::warn!(...)`): the SDK
/// routes it as the launcher does (`LIDARFLOW_LOG`, `LIDARFLOW_LOG_FORMAT=json`).
pub use tracing;

/// Why a node could not run.
#[derive(Debug, thiserror::Error)]
pub enum Error {
    /// A topic, port or the iceoryx2 node could not be set up.
    #[error(transparent)]
    Open(#[from] OpenError),
    /// Waiting on or reading a topic failed for good.
    #[error(transparent)]
    Frame(#[from] lidarflow_bus::FrameError),
    /// The node's spec is missing or unreadable.
    #[error(transparent)]
    Spec(#[from] SpecError),
    /// The stage cannot go on (a source's socket or capture broke, a [`Fatal`] error):
    /// its own error.
    #[error(transparent)]
    Stage(BoxError),
    /// A consumer's spec names no input (the graph validator refuses such a graph).
    #[error("a consumer without input (the graph validator should have refused it)")]
    NoInput,
}

impl Error {
    /// True when the stage refused its configuration: a [`ConfigError`] from a source's
    /// `produce`, or one a transform or sink made [`Fatal`], for what only the data
    /// shows (a bag topic of another type). The node then exits with [`EXIT_CONFIG`], so the
    /// launcher stops the graph instead of restarting a node that would fail again.
    pub fn is_config(&self) -> bool {
        match self {
            Error::Stage(e) => failure::is_config(e.as_ref()),
            _ => false,
        }
    }
}

/// Routes a node's log lines: `LIDARFLOW_LOG` filters them (`warn`, `info`,
/// `lidarflow=debug`; default `info`), `LIDARFLOW_LOG_FORMAT=json` writes one JSON
/// object per line (time, level, message) for journald or a log shipper. Text lines are
/// the bare messages (`[lidar] ...`, `lidarflow: ...`): a terminal or journald adds the
/// time. The launcher's children inherit both settings.
pub fn init_logging() {
    lidarflow_bus::init_logging();
    let filter = tracing_subscriber::EnvFilter::try_from_env("LIDARFLOW_LOG")
        .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new("info"));
    let builder = tracing_subscriber::fmt()
        .with_env_filter(filter)
        .with_writer(std::io::stderr);
    let json = std::env::var("LIDARFLOW_LOG_FORMAT").is_ok_and(|f| f.eq_ignore_ascii_case("json"));
    let installed = if json {
        builder
            .json()
            .with_current_span(false)
            .with_span_list(false)
            .try_init()
    } else {
        builder
            .without_time()
            .with_level(false)
            .with_target(false)
            .with_ansi(false)
            .try_init()
    };
    if let Err(e) = installed {
        eprintln!("lidarflow: logging is not set up ({e}); log lines are lost");
    }
}
