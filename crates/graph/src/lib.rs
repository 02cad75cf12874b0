//! The graph file: TOML schema, validation with line/column errors, and the resolved graph.
//!
//! [`load`] reads a graph file and [`parse`] turns its text into a [`Graph`]: every node
//! with its kind, its parameters (defaults filled in), its input resolved to a [`NodeId`],
//! and its budgets as [`Duration`]s. A file with problems is refused with [`Diagnostics`]:
//! every problem found, each with its 1-based line and column. The format is documented
//! for users in `graphs/README.md`.

use std::fmt;
use std::path::{Path, PathBuf};
use std::time::Duration;

mod diagnostics;
mod display;
mod exec;
mod file_source;
mod mapping;
mod ouster;
mod params;
mod sensor;
mod stages;
mod suggest;
mod validate;
mod viewer;
mod zenoh;

pub use diagnostics::{Diagnostic, Diagnostics};
pub use exec::{ExecParams, EXEC_KEYS, MAX_EXEC_POINTS};
pub use file_source::FileParams;
pub use lidarflow_ouster::SensorInfo as OusterSensorInfo;
pub use lidarflow_velodyne::{Model as VelodyneModel, ReturnMode};
pub use mapping::{
    CloudFormat, MapFile, MapperParams, TrajectoryFile, TrajectoryFormat, DEFAULT_CHECKPOINT_S,
    DEFAULT_GLOBAL_VOXEL_M, DEFAULT_MAP_VOXEL_M, MAX_CHECKPOINT_S,
};
pub use ouster::{
    OusterParams, METADATA_HOWTO, OUSTER_IMU_PORT, OUSTER_LIDAR_PORT, SIM_CHANNELS,
    SIM_COLUMNS_PER_FRAME,
};
pub use params::{node_params, read_node_params, COMMON_KEYS};
pub use sensor::{
    PcapSource, SimScene, SimSource, Source, Speed, UdpSource, VelodyneParams, DEFAULT_MAX_RANGE_M,
    DEFAULT_MIN_RANGE_M, DEFAULT_RECV_BUFFER_BYTES, DEFAULT_RPM, FRAME_SIZE_MARGIN, MAX_RPM,
    MIN_RPM,
};
pub use stages::{ClusterParams, FilterParams, GroundParams, DEFAULT_MAX_CLUSTERS};
pub use viewer::{
    FoxgloveParams, McapCompression, McapParams, ViewerOutput, DEFAULT_CHUNK_SIZE_BYTES,
    DEFAULT_FRAME_ID, DEFAULT_LISTEN, DEFAULT_TRAJECTORY_POSES,
};
pub use zenoh::{
    bridge_key_expr, BridgeInParams, BridgeOutParams, LinkClock, Ros2Params, ZenohEndpoint,
    ZenohMode, DEFAULT_BRIDGE_LISTEN, DEFAULT_DOMAIN_ID, DEFAULT_FRAME_ID as DEFAULT_ROS2_FRAME_ID,
    DEFAULT_MAP_FRAME_ID, DEFAULT_ROS2_CONNECT, DEFAULT_ROS2_POSE_TOPIC, DEFAULT_ROS2_TOPIC,
    MAX_BRIDGE_POINTS, MAX_DOMAIN_ID,
};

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

/// Reads the graph file at `path` and validates it (see [`parse`]).
pub fn load(path: &Path) -> Result<Graph, LoadError> {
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
    parse(&text, path).map_err(LoadError::Invalid)
}

/// Parses and validates the text of a graph file. `origin` is the file's path: it names
/// the file in messages, and relative paths in the file are resolved against its folder.
pub fn parse(text: &str, origin: &Path) -> Result<Graph, Diagnostics> {
    validate::parse_and_validate(text, origin)
}

/// Why [`load`] failed.
#[derive(Debug, thiserror::Error)]
pub enum LoadError {
    /// The file could not be read (missing, unreadable).
    #[error("cannot read graph file `{}`", path.display())]
    Read {
        /// The path that was given to [`load`].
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
    /// The graph file's path, as given to [`load`] or [`parse`].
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

    /// The nodes that read the output of node `id`.
    pub fn consumers(&self, id: NodeId) -> impl Iterator<Item = &Node> {
        self.nodes.iter().filter(move |node| node.input == Some(id))
    }

    /// True when a source replays as fast as the graph takes it (`speed = "max"`): a
    /// batch job, in which every frame must pass every node, so producers wait for
    /// their consumers instead of overwriting the oldest frame.
    pub fn is_batch(&self) -> bool {
        let replays_at_max = |source: &Source| {
            matches!(
                source,
                Source::Pcap(PcapSource {
                    speed: Speed::Max,
                    ..
                }) | Source::Sim(SimSource {
                    speed: Speed::Max,
                    ..
                })
            )
        };
        self.nodes.iter().any(|n| match &n.kind {
            NodeKind::Velodyne(p) => replays_at_max(&p.source),
            NodeKind::Ouster(p) => replays_at_max(&p.source),
            NodeKind::File(p) => p.speed == Speed::Max,
            _ => false,
        })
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
    /// The node it reads from; `None` for a source.
    pub input: Option<NodeId>,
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

/// What a node does, with its parameters.
#[derive(Debug, Clone)]
pub enum NodeKind {
    /// `kind = "synthetic"`: a simulated spinning LiDAR that publishes point frames.
    Synthetic(SyntheticParams),
    /// `kind = "passthrough"`: republishes every frame it reads, after optional busy work.
    Passthrough(PassthroughParams),
    /// `kind = "record"`: writes frames it reads to a folder; publishes nothing.
    Record(RecordParams),
    /// `kind = "file"`: plays point cloud files (a file, a folder, a glob) as frames.
    File(FileParams),
    /// `kind = "velodyne"`: decodes a Velodyne sensor's packets (live, pcap or simulated)
    /// into point frames.
    Velodyne(VelodyneParams),
    /// `kind = "ouster"`: decodes an Ouster OS0/OS1/OS2's lidar packets (live, pcap or
    /// simulated) into point frames, with the sensor's metadata JSON.
    Ouster(OusterParams),
    /// `kind = "filter"`: crops, downsamples and removes outliers, in the file's order.
    Filter(FilterParams),
    /// `kind = "ground"`: labels every point ground or not ground.
    Ground(GroundParams),
    /// `kind = "cluster"`: clusters the not-ground points, writes their cluster ids,
    /// and publishes a box per cluster on a side topic.
    Cluster(ClusterParams),
    /// `kind = "mapper"`: LiDAR odometry against a local map; publishes each frame's
    /// pose on a side topic and the points (dynamic ones labelled) on its own.
    Mapper(MapperParams),
    /// `kind = "foxglove"`: serves its input's points (and the boxes and poses upstream)
    /// to Foxglove over its WebSocket protocol; publishes nothing.
    Foxglove(FoxgloveParams),
    /// `kind = "mcap"`: records its input's points (and the boxes and poses upstream)
    /// into an MCAP file; publishes nothing.
    Mcap(McapParams),
    /// `kind = "ros2"`: publishes frames as `sensor_msgs/msg/PointCloud2` (and a mapper
    /// input's poses as `geometry_msgs/msg/PoseStamped`) where ROS 2 with rmw_zenoh
    /// subscribes; publishes nothing in the graph.
    Ros2(Ros2Params),
    /// `kind = "bridge_out"`: sends its input's frames over Zenoh to another graph's
    /// `bridge_in`, on another computer; publishes nothing in the graph.
    BridgeOut(BridgeOutParams),
    /// `kind = "bridge_in"`: receives another graph's frames from its `bridge_out` and
    /// publishes them in this graph.
    BridgeIn(BridgeInParams),
    /// `kind = "exec"`: a program of the user's own, built on the node SDK
    /// (`lidarflow-node`), supervised like any node; it reads the rest of its table.
    Exec(ExecParams),
}

impl NodeKind {
    /// The kind's spelling in a graph file.
    pub fn name(&self) -> &'static str {
        match self {
            NodeKind::Synthetic(_) => "synthetic",
            NodeKind::Passthrough(_) => "passthrough",
            NodeKind::Record(_) => "record",
            NodeKind::File(_) => "file",
            NodeKind::Velodyne(_) => "velodyne",
            NodeKind::Ouster(_) => "ouster",
            NodeKind::Filter(_) => "filter",
            NodeKind::Ground(_) => "ground",
            NodeKind::Cluster(_) => "cluster",
            NodeKind::Mapper(_) => "mapper",
            NodeKind::Foxglove(_) => "foxglove",
            NodeKind::Mcap(_) => "mcap",
            NodeKind::Ros2(_) => "ros2",
            NodeKind::BridgeOut(_) => "bridge_out",
            NodeKind::BridgeIn(_) => "bridge_in",
            NodeKind::Exec(_) => "exec",
        }
    }

    /// The data the kind reads; `None` for a source.
    pub fn consumes(&self) -> Option<DataKind> {
        match self {
            NodeKind::Synthetic(_)
            | NodeKind::Velodyne(_)
            | NodeKind::Ouster(_)
            | NodeKind::File(_)
            | NodeKind::BridgeIn(_) => None,
            NodeKind::Passthrough(_)
            | NodeKind::Record(_)
            | NodeKind::Ros2(_)
            | NodeKind::BridgeOut(_)
            | NodeKind::Filter(_)
            | NodeKind::Ground(_)
            | NodeKind::Cluster(_)
            | NodeKind::Mapper(_)
            | NodeKind::Foxglove(_)
            | NodeKind::Mcap(_) => Some(DataKind::Points),
            NodeKind::Exec(p) => p.reads.then_some(DataKind::Points),
        }
    }

    /// The data the kind publishes; `None` for a sink.
    pub fn produces(&self) -> Option<DataKind> {
        match self {
            NodeKind::Synthetic(_)
            | NodeKind::File(_)
            | NodeKind::Passthrough(_)
            | NodeKind::Velodyne(_)
            | NodeKind::Ouster(_)
            | NodeKind::Filter(_)
            | NodeKind::Ground(_)
            | NodeKind::Cluster(_)
            | NodeKind::Mapper(_)
            | NodeKind::BridgeIn(_) => Some(DataKind::Points),
            NodeKind::Record(_)
            | NodeKind::Foxglove(_)
            | NodeKind::Mcap(_)
            | NodeKind::Ros2(_)
            | NodeKind::BridgeOut(_) => None,
            NodeKind::Exec(p) => p.publishes,
        }
    }
}

/// Default `rate_hz`: 10 Hz is the usual spin rate of Velodyne and Ouster sensors.
pub const DEFAULT_RATE_HZ: f64 = 10.0;
/// Upper bound of `rate_hz`: real sensors spin at 5-20 Hz; far above that the source is
/// a busy loop, not a sensor.
pub const MAX_RATE_HZ: f64 = 1000.0;
/// Lower bound of a `synthetic` source's `rate_hz`: a revolution takes at most 4 s,
/// since point time offsets are u32 nanoseconds (4.29 s).
pub const MIN_RATE_HZ: f64 = 0.25;
/// Lower bound of a `file` source's `rate_hz`: a frame every 1000 s at the slowest (a
/// slide show); slower is a stalled source, and frame stamps `n / rate_hz` stay far
/// inside u64 nanoseconds.
pub const MIN_FILE_RATE_HZ: f64 = 0.001;
/// Lower bound of a replay's `speed`: a thousandth of the recorded pace; slower is a
/// pause, and `capture time / speed` stays far inside u64 nanoseconds.
pub const MIN_SPEED: f64 = 0.001;
/// Upper bound of a replay's `speed`: a thousand times the recorded pace; faster than
/// that, `"max"` says what is meant.
pub const MAX_SPEED: f64 = 1000.0;
/// Upper bound of a passthrough's `work_ms` and `sleep_ms`: an hour, the longest budget
/// and hang timeout; a longer stage is hung by any measure.
pub const MAX_STAGE_DELAY_MS: f64 = 3_600_000.0;
/// Upper bound of a simulator's `seconds`: a year of simulated capture, beyond any
/// soak test, and far inside the u64 nanosecond clock it is added to.
pub const MAX_SIM_SECONDS: f64 = 365.0 * 24.0 * 3600.0;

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
/// Default `rings`: 16 lasers, like a VLP-16, the most common small LiDAR.
pub const DEFAULT_RINGS: u32 = 16;
/// Upper bound of `rings`: the largest sensors made (Ouster OS-128) have 128 lasers.
pub const MAX_RINGS: u32 = 128;
/// Default `columns`: a VLP-16 at 10 Hz fires about 1800 times per revolution (0.2°).
pub const DEFAULT_COLUMNS: u32 = 1800;
/// Upper bound of `columns`: 8192 firings per revolution, twice any sensor's finest mode
/// (Ouster 2048, Velodyne 3600 at 5 Hz), so 128 rings reach a million points per frame
/// for scaling tests (`bench/profile`) of sensors denser than today's.
pub const MAX_COLUMNS: u32 = 8192;
/// Default `range_noise_m`: 1 cm, about a real sensor's range noise (VLP-16: ±3 cm).
pub const DEFAULT_RANGE_NOISE_M: f32 = 0.01;
/// Default `seed`: a fixed seed, so two runs of the same graph give the same points.
pub const DEFAULT_SEED: u64 = 0;
/// Default `work_ms`: no busy work, so a passthrough only measures the transport.
pub const DEFAULT_WORK_MS: f64 = 0.0;
/// Default `every`: record every frame; a recording is meant to be complete.
pub const DEFAULT_EVERY: u64 = 1;

/// Parameters of a `synthetic` source: a simulated spinning LiDAR.
#[derive(Debug, Clone, PartialEq)]
pub struct SyntheticParams {
    /// Revolutions (frames) per second; 0 < rate_hz <= [`MAX_RATE_HZ`].
    pub rate_hz: f64,
    /// Lasers (rings) per firing; 1..=[`MAX_RINGS`].
    pub rings: u32,
    /// Firings per ring per revolution; 1..=[`MAX_COLUMNS`].
    pub columns: u32,
    /// Stop after this many frames (>= 1); `None` runs forever.
    pub frames: Option<u64>,
    /// Range error of each point, uniform in ±range_noise_m, metres; >= 0.
    pub range_noise_m: f32,
    /// Seed of the noise generator.
    pub seed: u64,
}

impl Default for SyntheticParams {
    fn default() -> Self {
        SyntheticParams {
            rate_hz: DEFAULT_RATE_HZ,
            rings: DEFAULT_RINGS,
            columns: DEFAULT_COLUMNS,
            frames: None,
            range_noise_m: DEFAULT_RANGE_NOISE_M,
            seed: DEFAULT_SEED,
        }
    }
}

/// Parameters of a `passthrough` node.
#[derive(Debug, Clone, PartialEq)]
pub struct PassthroughParams {
    /// Busy-wait this long per frame, milliseconds (>= 0): a stand-in for real work, used
    /// by tests and demos to provoke budget misses.
    pub work_ms: f64,
    /// Then sleep this long per frame, milliseconds (>= 0): a slow stage that leaves the
    /// CPU free, like one waiting on a GPU or a disk.
    pub sleep_ms: f64,
}

impl Default for PassthroughParams {
    fn default() -> Self {
        PassthroughParams {
            work_ms: DEFAULT_WORK_MS,
            sleep_ms: 0.0,
        }
    }
}

/// Parameters of a `record` sink.
#[derive(Debug, Clone, PartialEq)]
pub struct RecordParams {
    /// The folder frames are written to, resolved against the graph file's folder.
    pub dir: PathBuf,
    /// Record every n-th frame (>= 1).
    pub every: u64,
    /// The file format frames are written in ([`DEFAULT_RECORD_FORMAT`] unless set).
    pub format: lidarflow_files::Format,
    /// When what was written is pushed to the disk ([`DEFAULT_RECORD_FSYNC`] unless set).
    pub fsync: RecordFsync,
}

/// When a `record` sink asks the disk to persist what it wrote (`fsync` key). A crash of
/// the recorder loses nothing it wrote either way (the kernel holds it); this is about
/// power loss, which loses whatever the kernel had not yet written back (up to ~30 s).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum RecordFsync {
    /// `"never"`: the kernel writes back when it likes.
    Never,
    /// `"frame"`: each frame file before its rename, the folder after it, and each
    /// `boxes.jsonl` line: a frame the recorder finished survives a power loss.
    Frame,
    /// `N` (an integer >= 1): every N-th frame, the frame files and `boxes.jsonl` lines
    /// written since the last sync, then the folder: a power loss takes back at most the
    /// last N frames (a frame file taken back may be left empty under its final name).
    EveryFrames(u32),
}

/// Default `fsync` of a `record` sink: never. A sync costs a disk round trip per frame
/// (see README, "Reliability"), and a recorder that is killed loses nothing without it;
/// only a power loss does.
pub const DEFAULT_RECORD_FSYNC: RecordFsync = RecordFsync::Never;

/// Largest `fsync = N`: the recorder keeps the frame files it has not synced yet open,
/// so N bounds its file descriptors (1000 is 100 s at 10 Hz).
pub const MAX_RECORD_FSYNC_FRAMES: u32 = 1000;

/// Default `format` of a `record` sink: binary PCD keeps every field of a point, is
/// quick to write, and PCL, Open3D and CloudCompare open it.
pub const DEFAULT_RECORD_FORMAT: lidarflow_files::Format = lidarflow_files::Format::Pcd;
