//! `kind = "mcap"`: the file it records into, its compression and chunks.

use std::path::PathBuf;

use lidarflow_graph::read::{fields, hint, Check, DataKind, Kind, KindDef, KindParams};
use serde::Deserialize;

use crate::foxglove::{viewer_output, ViewerOutput, ViewerTable};

/// Default `chunk_size_bytes`: 4 MiB holds about six VLP-16 frames; large enough for
/// zstd to find the repetition across frames, small enough that Foxglove seeking
/// decompresses little it does not show, and a killed recorder loses at most that much.
pub const DEFAULT_CHUNK_SIZE_BYTES: u64 = 4 * 1024 * 1024;

/// Smallest `chunk_size_bytes`: below 64 KiB a chunk holds less than one frame and its
/// index records outweigh it.
pub const MIN_CHUNK_SIZE_BYTES: u64 = 64 * 1024;

/// Largest `chunk_size_bytes`: 1 GiB, beyond it the chunk held in memory is the problem.
pub const MAX_CHUNK_SIZE_BYTES: u64 = 1024 * 1024 * 1024;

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

/// The keys of an `mcap` node's table besides the viewer's.
#[derive(Debug, Default, Deserialize)]
#[serde(default, deny_unknown_fields)]
struct McapTable {
    /// [`McapParams::path`] as written, required.
    path: Option<String>,
    /// One of [`COMPRESSIONS`].
    compression: Option<String>,
    /// [`McapParams::chunk_size_bytes`].
    chunk_size_bytes: Option<i64>,
}

/// `compression`'s words, in the order of [`McapCompression`]'s variants.
const COMPRESSIONS: &[&str] = &["zstd", "lz4", "none"];

/// The `mcap` kind, for the registry.
pub const KIND: KindDef = KindDef::of::<McapParams>();

impl Kind for McapParams {
    const NAME: &'static str = "mcap";
    fn keys() -> Vec<&'static str> {
        let mut keys = fields::<McapTable>();
        keys.extend(fields::<ViewerTable>());
        keys
    }
    fn read(t: &mut Check<'_, '_, '_, '_>) -> Option<Self> {
        let p: McapTable = t.read()?;
        let at = t.at();
        let name = t.name;
        let mut params = McapParams {
            path: PathBuf::new(),
            compression: McapCompression::Zstd,
            chunk_size_bytes: DEFAULT_CHUNK_SIZE_BYTES,
            output: ViewerOutput::default(),
        };
        if !t.has("path") {
            t.missing(format!(
                "node `{name}` (kind mcap) has no `path`; add `path = \"...\"`, the \
                 .mcap file to write"
            ));
        } else if let Some(path) =
            t.file_path("path", p.path.as_deref().unwrap_or(""), "a file path")
        {
            let is_mcap = path
                .extension()
                .and_then(|e| e.to_str())
                .is_some_and(|e| e.eq_ignore_ascii_case("mcap"));
            if is_mcap {
                params.path = path;
            } else {
                t.error_at(
                    "path",
                    format!(
                        "`path` {at} `{}` must end in .mcap (Foxglove opens files by their \
                         extension)",
                        path.display()
                    ),
                );
            }
        }
        let choices = COMPRESSIONS
            .iter()
            .map(|c| format!("\"{c}\""))
            .collect::<Vec<_>>()
            .join(", ");
        // Claims a value that is not a string.
        t.expect("compression", &format!("one of {choices}"), true);
        params.compression = match p.compression.as_deref() {
            None | Some("zstd") => McapCompression::Zstd,
            Some("lz4") => McapCompression::Lz4,
            Some("none") => McapCompression::None,
            Some(s) => {
                let hint = hint(s, COMPRESSIONS, "the choices are");
                t.error_at(
                    "compression",
                    format!("unknown `compression` `{s}` {at}{hint}"),
                );
                McapCompression::Zstd
            }
        };
        let range = i128::from(MIN_CHUNK_SIZE_BYTES)..=i128::from(MAX_CHUNK_SIZE_BYTES);
        if t.integer("chunk_size_bytes", p.chunk_size_bytes, range, "bytes") {
            if let Some(n) = p.chunk_size_bytes.and_then(|n| u64::try_from(n).ok()) {
                params.chunk_size_bytes = n;
            }
        }
        params.output = viewer_output(t);
        Some(params)
    }
}

/// `key = value` pairs of an `mcap` node for `lidarflow check`.
fn describe(p: &McapParams) -> Vec<(&'static str, String)> {
    vec![
        ("path", p.path.display().to_string()),
        ("compression", p.compression.as_str().to_string()),
        ("chunk_size_bytes", p.chunk_size_bytes.to_string()),
        ("frame_id", p.output.frame_id.clone()),
        ("robot_frame_id", p.output.robot_frame_id.clone()),
        ("trajectory_poses", p.output.trajectory_poses.to_string()),
    ]
}

impl KindParams for McapParams {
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
