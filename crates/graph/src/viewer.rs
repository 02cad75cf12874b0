//! The viewer sinks: `foxglove` (a live Foxglove WebSocket server) and `mcap` (an MCAP
//! recording Foxglove opens).

use std::net::SocketAddr;
use std::path::{Path, PathBuf};

use toml::de::DeValue;

use crate::validate::{Checker, Entries, TOML_INT_MAX};

/// Default `listen`: this machine only, on the port Foxglove's "Open connection" dialog
/// suggests. Not `0.0.0.0`: the protocol has no authentication, so any host that can
/// reach the port could watch the robot's sensor; opening it to the network is a choice
/// the graph file should state (or use an SSH tunnel).
pub const DEFAULT_LISTEN: &str = "127.0.0.1:8765";

/// Default `frame_id`: the sensor frame points and boxes are in.
pub const DEFAULT_FRAME_ID: &str = "sensor";

/// Default `trajectory_poses`: 1000 poses are 100 s at 10 Hz, about 75 kB per
/// trajectory message (a tenth of a VLP-16 frame's points).
pub const DEFAULT_TRAJECTORY_POSES: usize = 1000;

/// Default `chunk_size_bytes`: 4 MiB holds about six VLP-16 frames; large enough for
/// zstd to find the repetition across frames, small enough that Foxglove seeking
/// decompresses little it does not show, and a killed recorder loses at most that much.
pub const DEFAULT_CHUNK_SIZE_BYTES: u64 = 4 * 1024 * 1024;

/// Smallest `chunk_size_bytes`: below 64 KiB a chunk holds less than one frame and its
/// index records outweigh it.
pub const MIN_CHUNK_SIZE_BYTES: u64 = 64 * 1024;

/// Largest `chunk_size_bytes`: 1 GiB, beyond it the chunk held in memory is the problem.
pub const MAX_CHUNK_SIZE_BYTES: u64 = 1024 * 1024 * 1024;

/// Largest `trajectory_poses`: a million poses (over a day at 10 Hz) is 75 MB per
/// message, already more than a viewer wants per frame.
pub const MAX_TRAJECTORY_POSES: i128 = 1_000_000;

/// What the viewer sinks send: frame ids and the trajectory's length.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct ViewerOutput {
    /// The frame id of points and boxes (the sensor frame); poses are in `map`.
    pub frame_id: String,
    /// The most recent poses a trajectory message holds.
    pub trajectory_poses: usize,
}

impl Default for ViewerOutput {
    fn default() -> Self {
        Self {
            frame_id: DEFAULT_FRAME_ID.to_string(),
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

/// Chunk compression of an MCAP file.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum McapCompression {
    /// zstd (Foxglove's and the `mcap` CLI's default).
    Zstd,
    /// LZ4: faster, larger.
    Lz4,
    /// None.
    None,
}

impl McapCompression {
    /// The spelling in a graph file.
    pub fn as_str(self) -> &'static str {
        match self {
            McapCompression::Zstd => "zstd",
            McapCompression::Lz4 => "lz4",
            McapCompression::None => "none",
        }
    }
}

/// Parameters of an `mcap` sink: records its input into an MCAP file.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct McapParams {
    /// The file, resolved against the graph file's folder; ends in `.mcap`.
    pub path: PathBuf,
    /// Chunk compression.
    pub compression: McapCompression,
    /// Uncompressed bytes per chunk.
    pub chunk_size_bytes: u64,
    /// Frame ids and trajectory length.
    pub output: ViewerOutput,
}

/// `foxglove` keys, in the spelling of graph files.
pub(crate) const FOXGLOVE_KEYS: &[&str] = &["listen", "frame_id", "trajectory_poses"];

/// `mcap` keys, in the spelling of graph files.
pub(crate) const MCAP_KEYS: &[&str] = &[
    "path",
    "compression",
    "chunk_size_bytes",
    "frame_id",
    "trajectory_poses",
];

impl Checker<'_> {
    /// A `foxglove` node's parameters.
    pub(crate) fn foxglove(&mut self, entries: &mut Entries<'_, '_>, at: &str) -> FoxgloveParams {
        let mut listen: SocketAddr = DEFAULT_LISTEN
            .parse()
            .unwrap_or(SocketAddr::from(([127, 0, 0, 1], 8765)));
        if let Some((_, v)) = entries.take("listen") {
            match v.get_ref() {
                DeValue::String(s) => match s.parse::<SocketAddr>() {
                    Ok(addr) => listen = addr,
                    Err(_) => self.error(
                        v.span().start,
                        format!(
                            "`listen` {at} must be an IP address and port such as \
                             \"{DEFAULT_LISTEN}\" (or \"0.0.0.0:8765\" for every interface), \
                             found \"{s}\""
                        ),
                    ),
                },
                _ => self.expected(v, &format!("`listen` {at}"), "a string \"ADDRESS:PORT\""),
            }
        }
        let output = self.viewer_output(entries, at);
        FoxgloveParams { listen, output }
    }

    /// An `mcap` node's parameters.
    pub(crate) fn mcap(
        &mut self,
        entries: &mut Entries<'_, '_>,
        name: &str,
        name_start: usize,
        base_dir: &Path,
    ) -> McapParams {
        let at = format!("in node `{name}`");
        let mut params = McapParams {
            path: PathBuf::new(),
            compression: McapCompression::Zstd,
            chunk_size_bytes: DEFAULT_CHUNK_SIZE_BYTES,
            output: ViewerOutput::default(),
        };
        match entries.take("path") {
            None => self.error(
                name_start,
                format!(
                    "node `{name}` (kind mcap) has no `path`; add `path = \"...\"`, the \
                     .mcap file to write"
                ),
            ),
            Some((_, v)) => {
                if let Some(path) = self.path(v, &format!("`path` {at}"), base_dir) {
                    let is_mcap = path
                        .extension()
                        .and_then(|e| e.to_str())
                        .is_some_and(|e| e.eq_ignore_ascii_case("mcap"));
                    if is_mcap {
                        params.path = path;
                    } else {
                        self.error(
                            v.span().start,
                            format!(
                                "`path` {at} `{}` must end in .mcap (Foxglove opens files by \
                                 their extension)",
                                path.display()
                            ),
                        );
                    }
                }
            }
        }
        params.compression = match self
            .choice(
                entries,
                "compression",
                &at,
                &["zstd", "lz4", "none"],
                "zstd",
            )
            .as_str()
        {
            "lz4" => McapCompression::Lz4,
            "none" => McapCompression::None,
            _ => McapCompression::Zstd,
        };
        if let Some((_, v)) = entries.take("chunk_size_bytes") {
            let range = i128::from(MIN_CHUNK_SIZE_BYTES)..=i128::from(MAX_CHUNK_SIZE_BYTES);
            let what = format!("`chunk_size_bytes` {at}");
            if let Some(n) = self.integer(v, &what, range, "bytes") {
                params.chunk_size_bytes = u64::try_from(n).unwrap_or(DEFAULT_CHUNK_SIZE_BYTES);
            }
        }
        params.output = self.viewer_output(entries, &at);
        params
    }

    /// `frame_id` and `trajectory_poses`, shared by both viewer sinks.
    fn viewer_output(&mut self, entries: &mut Entries<'_, '_>, at: &str) -> ViewerOutput {
        let mut output = ViewerOutput::default();
        if let Some((_, v)) = entries.take("frame_id") {
            let valid = |s: &str| {
                !s.is_empty()
                    && s != crate::viewer::MAP_FRAME
                    && s.chars()
                        .all(|c| c.is_ascii_alphanumeric() || matches!(c, '_' | '-' | '/' | '.'))
            };
            match v.get_ref() {
                DeValue::String(s) if valid(s) => output.frame_id = s.to_string(),
                _ => self.expected(
                    v,
                    &format!("`frame_id` {at}"),
                    "a frame name of letters, digits, `_`, `-`, `.` or `/` (not \"map\", the \
                     poses' frame)",
                ),
            }
        }
        if let Some((_, v)) = entries.take("trajectory_poses") {
            let what = format!("`trajectory_poses` {at}");
            if let Some(n) = self.integer(
                v,
                &what,
                1..=MAX_TRAJECTORY_POSES.min(TOML_INT_MAX),
                "poses",
            ) {
                output.trajectory_poses = usize::try_from(n).unwrap_or(DEFAULT_TRAJECTORY_POSES);
            }
        }
        output
    }
}

/// The frame the mapper's poses are in; a sensor `frame_id` may not take its name.
pub(crate) const MAP_FRAME: &str = "map";

/// `key = value` pairs of a `foxglove` node for `lidarflow check`.
pub(crate) fn describe_foxglove(p: &FoxgloveParams) -> Vec<(&'static str, String)> {
    vec![
        ("listen", p.listen.to_string()),
        ("frame_id", p.output.frame_id.clone()),
        ("trajectory_poses", p.output.trajectory_poses.to_string()),
    ]
}

/// `key = value` pairs of an `mcap` node for `lidarflow check`.
pub(crate) fn describe_mcap(p: &McapParams) -> Vec<(&'static str, String)> {
    vec![
        ("path", p.path.display().to_string()),
        ("compression", p.compression.as_str().to_string()),
        ("chunk_size_bytes", p.chunk_size_bytes.to_string()),
        ("frame_id", p.output.frame_id.clone()),
        ("trajectory_poses", p.output.trajectory_poses.to_string()),
    ]
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]
    use crate::{parse, NodeKind};
    use std::path::Path;

    const SOURCE: &str = "name = \"g\"\n[nodes.lidar]\nkind = \"synthetic\"\n";

    fn node(kind_and_keys: &str) -> Result<NodeKind, String> {
        let text = format!("{SOURCE}[nodes.v]\ninput = \"lidar\"\n{kind_and_keys}\n");
        parse(&text, Path::new("dir/g.toml"))
            .map(|g| g.node("v").unwrap().kind.clone())
            .map_err(|e| e.to_string())
    }

    #[test]
    fn a_foxglove_node_listens_on_this_machine_unless_told_otherwise() {
        let NodeKind::Foxglove(p) = node("kind = \"foxglove\"").unwrap() else {
            panic!("not a foxglove node");
        };
        assert_eq!(p.listen.to_string(), super::DEFAULT_LISTEN);
        assert_eq!(p.output.frame_id, "sensor");
        assert_eq!(p.output.trajectory_poses, super::DEFAULT_TRAJECTORY_POSES);
        let NodeKind::Foxglove(p) = node(
            "kind = \"foxglove\"\nlisten = \"0.0.0.0:9000\"\nframe_id = \"velodyne\"\n\
             trajectory_poses = 5",
        )
        .unwrap() else {
            panic!("not a foxglove node");
        };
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
        let NodeKind::Mcap(p) = node("kind = \"mcap\"\npath = \"out/a.mcap\"").unwrap() else {
            panic!("not an mcap node");
        };
        assert_eq!(p.path, Path::new("dir/out/a.mcap"), "beside the graph file");
        assert_eq!(p.compression, super::McapCompression::Zstd);
        assert_eq!(p.chunk_size_bytes, super::DEFAULT_CHUNK_SIZE_BYTES);
        let NodeKind::Mcap(p) = node(
            "kind = \"mcap\"\npath = \"a.MCAP\"\ncompression = \"lz4\"\nchunk_size_bytes = 65536",
        )
        .unwrap() else {
            panic!("not an mcap node");
        };
        assert_eq!(
            (p.compression, p.chunk_size_bytes),
            (super::McapCompression::Lz4, 65536)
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
