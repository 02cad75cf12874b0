//! `kind = "record"`: the folder, the file format, every n-th frame, and when to sync.

use std::path::PathBuf;

use lidarflow_graph::read::{fields, Check, DataKind, Kind, KindDef, KindParams, TOML_INT_MAX};
use serde::Deserialize;

use crate::read::IntegerOrWord;

/// Default `every`: record every frame; a recording is meant to be complete.
pub const DEFAULT_EVERY: u64 = 1;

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
    /// `boxes.jsonl` line: a frame the recorder finished survives a power loss. The
    /// frame loop then waits for each frame's write (it writes behind otherwise: up to
    /// [`super::WRITE_BEHIND_FRAMES`] frames, which a `kill -9` of the recorder loses).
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

/// A `record` node's table as the file writes it.
#[derive(Debug, Deserialize)]
#[serde(default, deny_unknown_fields)]
struct RecordTable {
    dir: Option<String>,
    every: u64,
    format: Option<String>,
    fsync: Option<IntegerOrWord>,
}

impl Default for RecordTable {
    fn default() -> Self {
        RecordTable {
            dir: None,
            every: DEFAULT_EVERY,
            format: None,
            fsync: None,
        }
    }
}

/// The `record` kind, for the registry.
pub const KIND: KindDef = KindDef::of::<RecordParams>();

impl Kind for RecordParams {
    const NAME: &'static str = "record";
    fn keys() -> Vec<&'static str> {
        fields::<RecordTable>()
    }
    fn read(t: &mut Check<'_, '_, '_, '_>) -> Option<Self> {
        let r: RecordTable = t.read()?;
        let folder = "a non-empty string (a folder)";
        let dir = match r.dir.as_deref() {
            Some(dir) => t.file_path("dir", dir, folder),
            None if t.has("dir") => {
                t.expect("dir", folder, false);
                None
            }
            None => {
                let name = t.name;
                t.missing(format!(
                    "node `{name}` (kind record) has no `dir`; add `dir = \"...\"`, the folder \
                     to write frames into"
                ));
                None
            }
        };
        t.integer("every", r.every, 1..=TOML_INT_MAX, "");
        let format = crate::read::format(t, "format", r.format.as_deref());
        let max = MAX_RECORD_FSYNC_FRAMES;
        let expect = format!("\"never\", \"frame\" or a number of frames from 1 to {max}");
        let fsync = match &r.fsync {
            None => {
                t.expect("fsync", &expect, true);
                None
            }
            Some(IntegerOrWord::Word(w)) if w == "never" => Some(RecordFsync::Never),
            Some(IntegerOrWord::Word(w)) if w == "frame" => Some(RecordFsync::Frame),
            Some(IntegerOrWord::Integer(n)) if (1..=i64::from(max)).contains(n) => {
                u32::try_from(*n).ok().map(RecordFsync::EveryFrames)
            }
            Some(_) => {
                t.expect("fsync", &expect, false);
                None
            }
        };
        Some(RecordParams {
            dir: dir.unwrap_or_default(),
            every: r.every,
            format: format.unwrap_or(DEFAULT_RECORD_FORMAT),
            fsync: fsync.unwrap_or(DEFAULT_RECORD_FSYNC),
        })
    }
}

impl KindParams for RecordParams {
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

/// `key = value` pairs for `lidarflow check`.
fn describe(p: &RecordParams) -> Vec<(&'static str, String)> {
    vec![
        ("dir", p.dir.display().to_string()),
        ("every", p.every.to_string()),
        ("format", p.format.name().to_string()),
        (
            "fsync",
            match p.fsync {
                RecordFsync::Never => "never".to_string(),
                RecordFsync::Frame => "frame".to_string(),
                RecordFsync::EveryFrames(n) => n.to_string(),
            },
        ),
    ]
}
