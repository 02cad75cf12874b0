//! `kind = "mcap"`: the file it records into, its compression and chunks.

use std::path::{Path, PathBuf};
use std::sync::Arc;

use lidarflow_graph::read::{Checker, DataKind, Entries, KindDef, KindParams, NodeTable};

use crate::foxglove::ViewerOutput;
use crate::read::Reader;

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

/// `mcap` keys, in the spelling of graph files.
pub const MCAP_KEYS: &[&str] = &[
    "path",
    "compression",
    "chunk_size_bytes",
    "frame_id",
    "trajectory_poses",
];

impl Reader<'_, '_> {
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
}

/// `key = value` pairs of an `mcap` node for `lidarflow check`.
fn describe(p: &McapParams) -> Vec<(&'static str, String)> {
    vec![
        ("path", p.path.display().to_string()),
        ("compression", p.compression.as_str().to_string()),
        ("chunk_size_bytes", p.chunk_size_bytes.to_string()),
        ("frame_id", p.output.frame_id.clone()),
        ("trajectory_poses", p.output.trajectory_poses.to_string()),
    ]
}

/// The `mcap` kind, for the registry.
pub const KIND: KindDef = KindDef {
    name: "mcap",
    keys: || MCAP_KEYS.to_vec(),
    read,
};

fn read(c: &mut Checker<'_>, t: &mut NodeTable<'_, '_, '_>) -> Option<Arc<dyn KindParams>> {
    Some(Arc::new(Reader(c).mcap(
        t.entries,
        t.name,
        t.name_span.start,
        t.base_dir,
    )))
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
