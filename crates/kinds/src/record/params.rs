//! `kind = "record"`: the folder, the file format, every n-th frame, and when to sync.

use std::ops::Range;
use std::path::{Path, PathBuf};
use std::sync::Arc;

use lidarflow_graph::read::{
    Checker, DataKind, Entries, KindDef, KindParams, NodeTable, Value, TOML_INT_MAX,
};
use toml::de::DeValue;

use crate::read::Reader;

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

impl Reader<'_, '_> {
    pub(crate) fn record(
        &mut self,
        entries: &mut Entries<'_, '_>,
        name: &str,
        name_span: Range<usize>,
        base_dir: &Path,
    ) -> RecordParams {
        let at = format!("in node `{name}`");
        let mut params = RecordParams {
            dir: PathBuf::new(),
            every: DEFAULT_EVERY,
            format: DEFAULT_RECORD_FORMAT,
            fsync: DEFAULT_RECORD_FSYNC,
        };
        match entries.take("dir") {
            None => self.error(
                name_span.start,
                format!(
                    "node `{name}` (kind record) has no `dir`; add `dir = \"...\"`, the folder \
                     to write frames into"
                ),
            ),
            Some((_, value)) => match value.get_ref() {
                DeValue::String(dir) if !dir.is_empty() => {
                    let dir = base_dir.join(dir.as_ref());
                    if self.path_fits(value, &format!("`dir` {at}"), &dir) {
                        params.dir = dir;
                    }
                }
                _ => {
                    let found = self.found(value);
                    self.error(
                        value.span().start,
                        format!("`dir` {at} must be a non-empty string (a folder), found {found}"),
                    );
                }
            },
        }
        let every = entries.take("every");
        if let Some(every) =
            every.and_then(|(_, v)| self.integer(v, &format!("`every` {at}"), 1..=TOML_INT_MAX, ""))
        {
            params.every = u64::try_from(every).unwrap_or(params.every);
        }
        if let Some((_, value)) = entries.take("format") {
            if let Some(format) = self.format(value, &at) {
                params.format = format;
            }
        }
        if let Some((_, value)) = entries.take("fsync") {
            if let Some(fsync) = self.record_fsync(value, &at) {
                params.fsync = fsync;
            }
        }
        params
    }

    /// A record sink's `fsync`: `"never"`, `"frame"`, or a number of frames.
    pub(crate) fn record_fsync(&mut self, value: &Value<'_>, at: &str) -> Option<RecordFsync> {
        let max = MAX_RECORD_FSYNC_FRAMES;
        let fsync = match value.get_ref() {
            DeValue::String(s) if s.as_ref() == "never" => Some(RecordFsync::Never),
            DeValue::String(s) if s.as_ref() == "frame" => Some(RecordFsync::Frame),
            DeValue::Integer(i) => i128::from_str_radix(i.as_str(), i.radix())
                .ok()
                .and_then(|n| u32::try_from(n).ok())
                .filter(|n| (1..=max).contains(n))
                .map(RecordFsync::EveryFrames),
            _ => None,
        };
        if fsync.is_none() {
            let found = self.found(value);
            self.error(
                value.span().start,
                format!(
                    "`fsync` {at} must be \"never\", \"frame\" or a number of frames from 1 \
                     to {max}, found {found}"
                ),
            );
        }
        fsync
    }
}

/// The `record` kind, for the registry.
pub const KIND: KindDef = KindDef {
    name: "record",
    keys: || RECORD_KEYS.to_vec(),
    read,
};

fn read(c: &mut Checker<'_>, t: &mut NodeTable<'_, '_, '_>) -> Option<Arc<dyn KindParams>> {
    Some(Arc::new(Reader(c).record(
        t.entries,
        t.name,
        t.name_span.clone(),
        t.base_dir,
    )))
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

/// Every key a `record` node may have besides the common ones.
pub const RECORD_KEYS: &[&str] = &["dir", "every", "format", "fsync"];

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
