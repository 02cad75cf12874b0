//! `record`: write received frames as point cloud files (binary PCD unless `format` says
//! otherwise) into a folder, and, when the input is a clusterer, its boxes as JSON lines
//! (`boxes.jsonl`, one line per frame).
//!
//! Each file, whatever its format, is written under a hidden temporary name in the same
//! folder (`.frame_....pcd.tmp`) and renamed when complete, so a recorder killed mid-write never
//! leaves a truncated file that looks whole; a restarted recorder removes such leftovers.
//! Each box line goes to the file in one `write` call, and a restarted recorder appends
//! to `boxes.jsonl`, first cutting back a half line a kill mid-write could have left. With
//! `fsync`, what was written is also pushed to the disk, against power loss.

mod params;
pub use params::*;

use std::fmt::Write as _;
use std::fs::{File, OpenOptions};
use std::io::{Read as _, Seek as _, SeekFrom, Write as _};
use std::path::{Path, PathBuf};

use anyhow::Context;
use lidarflow_bus::{BoxSubscriber, Frame};
use lidarflow_cloud::{ClusterBox, FrameHeader};
use lidarflow_files::{Encoder, Format};
use lidarflow_node::{BoxError, Context as NodeContext, FrameFailure, Sink};

use crate::Stage;

/// A recording sink with buffers reused for every frame.
pub struct Record {
    dir: PathBuf,
    every: u64,
    seen: u64,
    format: Format,
    encoder: Encoder,
    encoded: Vec<u8>,
    file_name: String,
    path: PathBuf,
    /// Where a frame is written before it is renamed to `path`.
    temp_path: PathBuf,
    boxes: Option<BoxLog>,
    fsync: RecordFsync,
    /// The folder, opened to sync its entries (the renames) when `fsync` asks.
    dir_handle: Option<File>,
    /// Frame files written since the last sync (`fsync = N` only), still open.
    unsynced: Vec<File>,
    /// Frames handled since the last sync (`fsync = N` only).
    frames_since_sync: u32,
}

/// Prefix of a frame being written (hidden, so `*.pcd` never matches it).
const TEMP_PREFIX: &str = ".";

/// Suffix of a frame being written.
const TEMP_SUFFIX: &str = ".tmp";

/// The boxes of a cluster input and where they are written.
struct BoxLog {
    subscriber: BoxSubscriber,
    /// Unbuffered: each line is one `write`.
    out: File,
    line: String,
}

impl Record {
    /// Creates the folder (and its parents), the reusable buffers, and for a cluster
    /// input the box subscription and `boxes.jsonl`.
    pub fn new(stage: &Stage<'_>, params: &RecordParams) -> anyhow::Result<Self> {
        std::fs::create_dir_all(&params.dir)
            .with_context(|| format!("cannot create the record folder {}", params.dir.display()))?;
        remove_partial_frames(&params.dir);
        let input = stage
            .node
            .input()
            .map(|id| (id, &stage.graph.nodes[usize::from(id)]));
        let boxes = match input {
            Some((id, node)) if node.kind.params().max_boxes().is_some() => {
                let spec = lidarflow_node::spec::boxes(stage.graph, id);
                let path = params.dir.join("boxes.jsonl");
                let file = open_line_log(&path, &stage.node.name)?;
                Some(BoxLog {
                    subscriber: BoxSubscriber::create(&stage.bus, &spec, stage.node.buffer)?,
                    out: file,
                    line: String::with_capacity(4096),
                })
            }
            _ => None,
        };
        let dir_handle = match params.fsync {
            RecordFsync::Never => None,
            _ => Some(File::open(&params.dir).with_context(|| {
                format!("cannot open the record folder {}", params.dir.display())
            })?),
        };
        let unsynced = match params.fsync {
            RecordFsync::EveryFrames(n) => Vec::with_capacity(n as usize),
            _ => Vec::new(),
        };
        Ok(Self {
            boxes,
            dir: params.dir.clone(),
            every: params.every,
            seen: 0,
            format: params.format,
            encoder: Encoder::default(),
            encoded: Vec::new(),
            file_name: String::with_capacity(64),
            path: PathBuf::with_capacity(params.dir.as_os_str().len() + 64),
            temp_path: PathBuf::with_capacity(params.dir.as_os_str().len() + 64),
            fsync: params.fsync,
            dir_handle,
            unsynced,
            frames_since_sync: 0,
        })
    }

    /// Writes every `every`-th frame to `frame_{sequence:08}_{first_point_ns}.{ext}` (the
    /// format's extension: pcd, ply, xyz, csv, las, laz, bin).
    fn write_frame(&mut self, frame: &Frame) -> Result<(), FrameFailure> {
        let header = frame.header();
        self.seen += 1;
        if !(self.seen - 1).is_multiple_of(self.every) {
            return Ok(());
        }
        if let Err(e) = self
            .encoder
            .encode(self.format, header, frame.points(), &mut self.encoded)
        {
            return Err(FrameFailure::new(format!(
                "cannot encode frame {} as {}: {e}",
                header.sequence, self.format
            )));
        }
        self.file_name.clear();
        let _ = write!(
            self.file_name,
            "frame_{:08}_{}.{}",
            header.sequence,
            header.first_point_ns,
            self.format.extension()
        );
        self.path.clear();
        self.path.push(&self.dir);
        self.path.push(&self.file_name);
        self.temp_path.clear();
        self.temp_path.push(&self.dir);
        self.file_name.insert_str(0, TEMP_PREFIX);
        self.file_name.push_str(TEMP_SUFFIX);
        self.temp_path.push(&self.file_name);
        let sync_file = self.fsync == RecordFsync::Frame;
        match write_whole(&self.temp_path, &self.path, &self.encoded, sync_file) {
            Ok(file) => {
                if matches!(self.fsync, RecordFsync::EveryFrames(_)) {
                    self.unsynced.push(file);
                }
                Ok(())
            }
            Err(e) => {
                let _ = std::fs::remove_file(&self.temp_path);
                Err(FrameFailure::new(format!(
                    "cannot write {}: {e}",
                    self.path.display()
                )))
            }
        }
    }

    /// Pushes what this frame (`"frame"`) or the last N frames (`N`) wrote to the disk.
    fn sync_if_due(&mut self) -> std::io::Result<()> {
        match self.fsync {
            RecordFsync::Never => return Ok(()),
            RecordFsync::Frame => {}
            RecordFsync::EveryFrames(n) => {
                self.frames_since_sync += 1;
                if self.frames_since_sync < n {
                    return Ok(());
                }
                self.frames_since_sync = 0;
                for file in self.unsynced.drain(..) {
                    file.sync_data()?;
                }
            }
        }
        if let Some(log) = &self.boxes {
            log.out.sync_data()?;
        }
        // The renames are entries of the folder: without this a frame file could be
        // whole on the disk and missing from its folder after a power loss.
        match &self.dir_handle {
            Some(dir) => dir.sync_all(),
            None => Ok(()),
        }
    }
}

impl Sink for Record {
    /// Writes the frame (every `every`-th), then its boxes' line; a box line or a sync
    /// that fails is a partial failure: the frame itself was handled.
    fn consume(&mut self, ctx: &mut NodeContext, frame: &Frame) -> Result<(), BoxError> {
        self.write_frame(frame)?;
        if let Some(log) = &mut self.boxes {
            if let Err(e) = log.write(frame.header()) {
                ctx.partial_failure(&format_args!("cannot write boxes.jsonl: {e}"));
            }
        }
        if let Err(e) = self.sync_if_due() {
            ctx.partial_failure(&format_args!(
                "cannot sync the record folder {}: {e}",
                self.dir.display()
            ));
        }
        Ok(())
    }
}

/// Writes `bytes` to `temp` (and syncs it when `sync`), then renames it to `path`
/// (atomic within one folder); returns the file, still open.
fn write_whole(temp: &Path, path: &Path, bytes: &[u8], sync: bool) -> std::io::Result<File> {
    let mut file = File::create(temp)?;
    file.write_all(bytes)?;
    if sync {
        // Before the rename: a name that survives a power loss then names whole data.
        file.sync_data()?;
    }
    std::fs::rename(temp, path)?;
    Ok(file)
}

/// Opens a log of lines at `path` for appending, creating it if needed; when it does not
/// end with a newline (a recorder killed mid-write), first cuts it back to its last
/// complete line, and says so.
fn open_line_log(path: &Path, node: &str) -> anyhow::Result<File> {
    let mut file = OpenOptions::new()
        .read(true)
        .write(true)
        .create(true)
        .truncate(false)
        .open(path)
        .with_context(|| format!("cannot open {}", path.display()))?;
    let (kept, cut) =
        cut_to_last_line(&mut file).with_context(|| format!("cannot read {}", path.display()))?;
    if cut > 0 {
        tracing::warn!(
            "[{node}] {}: cut {cut} bytes of a half-written last line (the recorder was stopped mid-write); appending after its last whole line",
            path.display()
        );
    } else if kept > 0 {
        tracing::info!(
            "[{node}] {}: appending after its {kept} bytes",
            path.display()
        );
    }
    drop(file);
    OpenOptions::new()
        .append(true)
        .open(path)
        .with_context(|| format!("cannot open {} to append", path.display()))
}

/// Bytes read at a time while looking for the last newline from the end.
const TAIL_CHUNK_BYTES: u64 = 64 * 1024;

/// Truncates `file` after its last `\n` (to nothing when it has none); returns the bytes
/// kept and the bytes cut. Reads only the tail, so a long log costs no more than a short one.
pub(crate) fn cut_to_last_line(file: &mut File) -> std::io::Result<(u64, u64)> {
    let len = file.seek(SeekFrom::End(0))?;
    let mut end = len;
    let mut chunk = Vec::new();
    while end > 0 {
        let start = end.saturating_sub(TAIL_CHUNK_BYTES);
        chunk.resize((end - start) as usize, 0);
        file.seek(SeekFrom::Start(start))?;
        file.read_exact(&mut chunk)?;
        if let Some(at) = chunk.iter().rposition(|&b| b == b'\n') {
            let keep = start + at as u64 + 1;
            if keep < len {
                file.set_len(keep)?;
            }
            return Ok((keep, len - keep));
        }
        end = start;
    }
    if len > 0 {
        file.set_len(0)?;
    }
    Ok((0, len))
}

/// Removes frames a killed recorder left half-written in `dir` (best effort).
fn remove_partial_frames(dir: &Path) {
    let Ok(entries) = std::fs::read_dir(dir) else {
        return;
    };
    for entry in entries.filter_map(Result::ok) {
        let name = entry.file_name();
        let name = name.to_string_lossy();
        if name.starts_with(".frame_") && name.ends_with(TEMP_SUFFIX) {
            let _ = std::fs::remove_file(entry.path());
        }
    }
}

impl BoxLog {
    /// Writes the boxes of frame `header.sequence` as one JSON line (an empty list
    /// when the clusterer's boxes for it never arrived, which the line says).
    fn write(&mut self, header: &FrameHeader) -> std::io::Result<()> {
        // The clusterer sends a frame's boxes before its points: drain up to this frame.
        let mut found = None;
        while let Ok(Some(received)) = self.subscriber.receive() {
            let sequence = received.frame.header().sequence;
            if sequence == header.sequence {
                found = Some(received);
                break;
            }
        }
        self.line.clear();
        let _ = write!(
            self.line,
            "{{\"sequence\":{},\"first_point_ns\":{},\"boxes_received\":{},\"boxes\":[",
            header.sequence,
            header.first_point_ns,
            found.is_some()
        );
        let boxes: &[ClusterBox] = found.as_ref().map_or(&[], |r| r.frame.points());
        for (i, b) in boxes.iter().enumerate() {
            let _ = write!(
                self.line,
                "{}{{\"id\":{},\"points\":{},\"centroid\":{:?},\"aabb_min\":{:?},\"aabb_max\":{:?},\"center\":{:?},\"size\":{:?},\"yaw_rad\":{}}}",
                if i == 0 { "" } else { "," },
                b.id,
                b.point_count,
                b.centroid,
                b.aabb_min,
                b.aabb_max,
                b.obb_center,
                b.obb_size,
                b.obb_yaw_rad
            );
        }
        self.line.push_str("]}\n");
        self.out.write_all(self.line.as_bytes())
    }
}

/// Runs a `record` node (its registry entry).
pub(crate) fn start(stage: &mut Stage<'_>) -> anyhow::Result<()> {
    let params = stage.params::<RecordParams>()?;
    let record = Record::new(stage, params)?;
    Ok(lidarflow_node::run_sink(stage.as_mut(), record)?)
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]
    use super::*;

    #[test]
    fn a_frame_appears_whole_under_its_name_and_leftovers_are_removed() {
        let dir =
            std::env::temp_dir().join(format!("lidarflow-record-unit-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).unwrap();
        let (temp, path) = (dir.join(".frame_1.pcd.tmp"), dir.join("frame_1.pcd"));
        write_whole(&temp, &path, b"0123456789", true).unwrap();
        assert_eq!(std::fs::read(&path).unwrap(), b"0123456789");
        assert!(!temp.exists(), "the temporary name is gone");

        std::fs::write(dir.join(".frame_2.pcd.tmp"), b"01").unwrap();
        std::fs::write(dir.join("notes.tmp"), b"kept").unwrap();
        remove_partial_frames(&dir);
        let mut left: Vec<_> = std::fs::read_dir(&dir)
            .unwrap()
            .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
            .collect();
        left.sort();
        assert_eq!(left, ["frame_1.pcd", "notes.tmp"]);
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn a_half_line_is_cut_back_and_whole_lines_are_kept() {
        let dir = std::env::temp_dir().join(format!("lidarflow-record-cut-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("boxes.jsonl");
        let cut = |text: &[u8]| {
            std::fs::write(&path, text).unwrap();
            let mut file = OpenOptions::new()
                .read(true)
                .write(true)
                .open(&path)
                .unwrap();
            let kept_cut = cut_to_last_line(&mut file).unwrap();
            (kept_cut, std::fs::read(&path).unwrap())
        };
        assert_eq!(cut(b""), ((0, 0), b"".to_vec()));
        assert_eq!(cut(b"{\"a\":1}\n"), ((8, 0), b"{\"a\":1}\n".to_vec()));
        assert_eq!(
            cut(b"{\"a\":1}\n{\"a\":"),
            ((8, 5), b"{\"a\":1}\n".to_vec())
        );
        assert_eq!(cut(b"{\"a\":"), ((0, 5), b"".to_vec()));
        // A last line longer than one read chunk, after a whole one.
        let mut long = b"first\n".to_vec();
        long.extend(std::iter::repeat_n(b'x', 3 * TAIL_CHUNK_BYTES as usize));
        assert_eq!(cut(&long), ((6, 3 * TAIL_CHUNK_BYTES), b"first\n".to_vec()));

        // Opening the log appends after the last whole line.
        std::fs::write(&path, b"one\ntw").unwrap();
        let mut log = open_line_log(&path, "test").unwrap();
        log.write_all(b"two\n").unwrap();
        assert_eq!(std::fs::read(&path).unwrap(), b"one\ntwo\n");
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
