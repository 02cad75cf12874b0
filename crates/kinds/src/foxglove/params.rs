//! `kind = "foxglove"`: where the Foxglove WebSocket server listens, and what the
//! viewer sinks (`foxglove`, `mcap`) share: frame ids and the trajectory's length.

use std::net::SocketAddr;

use lidarflow_graph::read::{fields, Check, DataKind, Kind, KindDef, KindParams, TOML_INT_MAX};
use serde::Deserialize;

/// Default `listen`: this machine only, on the port Foxglove's "Open connection" dialog
/// suggests. Not `0.0.0.0`: the protocol has no authentication, so any host that can
/// reach the port could watch the robot's sensor; opening it to the network is a choice
/// the graph file should state (or use an SSH tunnel).
pub const DEFAULT_LISTEN: &str = "127.0.0.1:8765";

/// Default `frame_id`: the sensor frame points and boxes are in.
pub const DEFAULT_FRAME_ID: &str = "sensor";

/// Default `robot_frame_id`: REP 105's name for the robot's body frame, which points
/// of mounted sensors (`mount = {...}`) are in.
pub const DEFAULT_ROBOT_FRAME_ID: &str = "base_link";

/// Default `trajectory_poses`: 1000 poses are 100 s at 10 Hz, about 75 kB per
/// trajectory message (a tenth of a VLP-16 frame's points).
pub const DEFAULT_TRAJECTORY_POSES: usize = 1000;

/// Largest `trajectory_poses`: a million poses (over a day at 10 Hz) is 75 MB per
/// message, already more than a viewer wants per frame.
pub const MAX_TRAJECTORY_POSES: i128 = 1_000_000;

/// What the viewer sinks send: frame ids and the trajectory's length.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct ViewerOutput {
    /// The frame id of points and boxes (the sensor frame); poses are in `map`.
    pub frame_id: String,
    /// The frame id of points and boxes in the robot frame (their sensors' mounts), and
    /// the parent of the mounts' transforms.
    pub robot_frame_id: String,
    /// The most recent poses a trajectory message holds.
    pub trajectory_poses: usize,
}

impl Default for ViewerOutput {
    fn default() -> Self {
        Self {
            frame_id: DEFAULT_FRAME_ID.to_string(),
            robot_frame_id: DEFAULT_ROBOT_FRAME_ID.to_string(),
            trajectory_poses: DEFAULT_TRAJECTORY_POSES,
        }
    }
}

/// Parameters of a `foxglove` sink: a Foxglove WebSocket server.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct FoxgloveParams {
    /// The address the server listens on.
    pub listen: SocketAddr,
    /// Frame ids and trajectory length.
    pub output: ViewerOutput,
}

/// The keys of a `foxglove` node's table besides the viewer's.
#[derive(Debug, Default, Deserialize)]
#[serde(default, deny_unknown_fields)]
struct FoxgloveTable {
    /// [`FoxgloveParams::listen`], `"ADDRESS:PORT"`.
    listen: Option<String>,
}

/// `frame_id` and `trajectory_poses` as a viewer sink's table (`foxglove`, `mcap`)
/// writes them.
#[derive(Debug, Default, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub(crate) struct ViewerTable {
    /// [`ViewerOutput::frame_id`].
    frame_id: Option<String>,
    /// [`ViewerOutput::robot_frame_id`].
    robot_frame_id: Option<String>,
    /// [`ViewerOutput::trajectory_poses`].
    trajectory_poses: Option<i64>,
}

/// The `foxglove` kind, for the registry.
pub const KIND: KindDef = KindDef::of::<FoxgloveParams>();

impl Kind for FoxgloveParams {
    const NAME: &'static str = "foxglove";
    fn keys() -> Vec<&'static str> {
        let mut keys = fields::<FoxgloveTable>();
        keys.extend(fields::<ViewerTable>());
        keys
    }
    fn read(t: &mut Check<'_, '_, '_, '_>) -> Option<Self> {
        let p: FoxgloveTable = t.read()?;
        let mut listen: SocketAddr = DEFAULT_LISTEN
            .parse()
            .unwrap_or(SocketAddr::from(([127, 0, 0, 1], 8765)));
        // Claims a value that is not a string.
        t.expect("listen", "a string \"ADDRESS:PORT\"", true);
        if let Some(s) = p.listen {
            match s.parse::<SocketAddr>() {
                Ok(addr) => listen = addr,
                Err(_) => {
                    let at = t.at();
                    t.error_at(
                        "listen",
                        format!(
                            "`listen` {at} must be an IP address and port such as \
                             \"{DEFAULT_LISTEN}\" (or \"0.0.0.0:8765\" for every interface), \
                             found \"{s}\""
                        ),
                    );
                }
            }
        }
        let output = viewer_output(t);
        Some(FoxgloveParams { listen, output })
    }
}

/// Reads and checks `frame_id` and `trajectory_poses`, shared by both viewer sinks; the
/// defaults stand for those not written or wrong (reported).
pub(crate) fn viewer_output(t: &mut Check<'_, '_, '_, '_>) -> ViewerOutput {
    let p: ViewerTable = t.read().unwrap_or_default();
    let mut output = ViewerOutput::default();
    let valid = |s: &str| {
        !s.is_empty()
            && s != MAP_FRAME
            && s.chars()
                .all(|c| c.is_ascii_alphanumeric() || matches!(c, '_' | '-' | '/' | '.'))
    };
    let expect = "a frame name of letters, digits, `_`, `-`, `.` or `/` (not \"map\", the \
                  poses' frame)";
    if t.expect("frame_id", expect, p.frame_id.as_deref().is_none_or(valid)) {
        if let Some(frame_id) = p.frame_id {
            output.frame_id = frame_id;
        }
    }
    let robot_ok = p.robot_frame_id.as_deref().is_none_or(valid);
    if t.expect("robot_frame_id", expect, robot_ok) {
        if let Some(frame_id) = p.robot_frame_id {
            output.robot_frame_id = frame_id;
        }
    }
    let range = 1..=MAX_TRAJECTORY_POSES.min(TOML_INT_MAX);
    if t.integer("trajectory_poses", p.trajectory_poses, range, "poses") {
        if let Some(n) = p.trajectory_poses.and_then(|n| usize::try_from(n).ok()) {
            output.trajectory_poses = n;
        }
    }
    output
}

/// The frame the mapper's poses are in; a sensor `frame_id` may not take its name.
pub const MAP_FRAME: &str = "map";

/// `key = value` pairs of a `foxglove` node for `lidarflow check`.
fn describe(p: &FoxgloveParams) -> Vec<(&'static str, String)> {
    vec![
        ("listen", p.listen.to_string()),
        ("frame_id", p.output.frame_id.clone()),
        ("robot_frame_id", p.output.robot_frame_id.clone()),
        ("trajectory_poses", p.output.trajectory_poses.to_string()),
    ]
}

impl KindParams for FoxgloveParams {
    fn consumes(&self) -> Option<DataKind> {
        Some(DataKind::Points)
    }
    fn produces(&self) -> Option<DataKind> {
        None
    }
    fn describe(&self) -> Vec<(&'static str, String)> {
        describe(self)
    }
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]
    use crate::mcap::{McapCompression, McapParams, DEFAULT_CHUNK_SIZE_BYTES};
    use crate::parse;
    use lidarflow_graph::NodeKind;
    use std::path::Path;

    use super::FoxgloveParams;

    const SOURCE: &str = "name = \"g\"\n[nodes.lidar]\nkind = \"synthetic\"\n";

    fn node(kind_and_keys: &str) -> Result<NodeKind, String> {
        let text = format!("{SOURCE}[nodes.v]\ninput = \"lidar\"\n{kind_and_keys}\n");
        parse(&text, Path::new("dir/g.toml"))
            .map(|g| g.node("v").unwrap().kind.clone())
            .map_err(|e| e.to_string())
    }

    #[test]
    fn a_foxglove_node_listens_on_this_machine_unless_told_otherwise() {
        let kind = node("kind = \"foxglove\"").unwrap();
        let p = kind.get::<FoxgloveParams>().unwrap();
        assert_eq!(p.listen.to_string(), super::DEFAULT_LISTEN);
        assert_eq!(p.output.frame_id, "sensor");
        assert_eq!(p.output.trajectory_poses, super::DEFAULT_TRAJECTORY_POSES);
        let kind = node(
            "kind = \"foxglove\"\nlisten = \"0.0.0.0:9000\"\nframe_id = \"velodyne\"\n\
             trajectory_poses = 5",
        )
        .unwrap();
        let p = kind.get::<FoxgloveParams>().unwrap();
        assert_eq!(p.listen.to_string(), "0.0.0.0:9000");
        assert_eq!(
            (p.output.frame_id.as_str(), p.output.trajectory_poses),
            ("velodyne", 5)
        );
    }

    #[test]
    fn bad_viewer_keys_are_refused_each_with_its_place() {
        let e = node(
            "kind = \"foxglove\"\nlisten = \"localhost\"\nframe_id = \"map\"\n\
             trajectory_poses = 0\nport = 1",
        )
        .unwrap_err();
        for needle in [
            "7:10: `listen` in node `v` must be an IP address and port",
            "8:12: `frame_id` in node `v` must be a frame name",
            "9:20: `trajectory_poses`",
            "10:1: unknown key `port`",
        ] {
            assert!(e.contains(needle), "{needle} in\n{e}");
        }
    }

    #[test]
    fn an_mcap_node_needs_an_mcap_path_and_takes_compression_and_chunks() {
        let kind = node("kind = \"mcap\"\npath = \"out/a.mcap\"").unwrap();
        let p = kind.get::<McapParams>().unwrap();
        assert_eq!(p.path, Path::new("dir/out/a.mcap"), "beside the graph file");
        assert_eq!(p.compression, McapCompression::Zstd);
        assert_eq!(p.chunk_size_bytes, DEFAULT_CHUNK_SIZE_BYTES);
        let kind = node(
            "kind = \"mcap\"\npath = \"a.MCAP\"\ncompression = \"lz4\"\nchunk_size_bytes = 65536",
        )
        .unwrap();
        let p = kind.get::<McapParams>().unwrap();
        assert_eq!(
            (p.compression, p.chunk_size_bytes),
            (McapCompression::Lz4, 65536)
        );

        assert!(node("kind = \"mcap\"")
            .unwrap_err()
            .contains("has no `path`"));
        let e = node(
            "kind = \"mcap\"\npath = \"a.bag\"\ncompression = \"gzip\"\nchunk_size_bytes = 10",
        )
        .unwrap_err();
        for needle in [
            "must end in .mcap",
            "unknown `compression` `gzip`",
            "`chunk_size_bytes`",
        ] {
            assert!(e.contains(needle), "{needle} in\n{e}");
        }
    }

    #[test]
    fn viewer_sinks_publish_nothing() {
        let text = format!(
            "{SOURCE}[nodes.v]\nkind = \"foxglove\"\ninput = \"lidar\"\n\
             [nodes.after]\nkind = \"passthrough\"\ninput = \"v\"\n"
        );
        assert!(parse(&text, Path::new("g.toml")).is_err());
    }
}
