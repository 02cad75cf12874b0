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
//!
//! The writing happens on a thread of its own, behind the frame loop ([`writer`]): a
//! frame is done once its points are copied out of shared memory, and a stop writes
//! every frame handed over before the node exits.

mod params;
mod writer;
pub use params::*;
pub use writer::WRITE_BEHIND_FRAMES;

use std::fs::{File, OpenOptions};
use std::io::{Read as _, Seek as _, SeekFrom};
use std::path::Path;

use anyhow::Context;
use lidarflow_bus::{BoxSubscriber, Frame};
use lidarflow_cloud::{ClusterBox, FrameHeader};
use lidarflow_node::{BoxError, Context as NodeContext, Sink};

use crate::Stage;
use writer::{Files, Writer, TEMP_SUFFIX};

/// A recording sink: picks the frames and box lines to write, and hands them to its
/// writer thread.
pub struct Record {
    every: u64,
    seen: u64,
    /// The clusterer's boxes, for a cluster input.
    boxes: Option<BoxSubscriber>,
    writer: Writer,
}

impl Record {
    /// Creates the folder (and its parents), for a cluster input the box subscription
    /// and `boxes.jsonl`, and starts the writer thread.
    pub fn new(stage: &Stage<'_>, params: &RecordParams) -> anyhow::Result<Self> {
        prepare_folder(&params.dir)?;
        let input = stage
            .node
            .input()
            .map(|id| (id, &stage.graph.nodes[usize::from(id)]));
        let (boxes, box_file) = match input {
            Some((id, node)) if node.kind.params().max_boxes().is_some() => {
                let spec = lidarflow_node::spec::boxes(stage.graph, id);
                let path = params.dir.join("boxes.jsonl");
                let file = open_line_log(&path, &stage.node.name)?;
                let subscriber = BoxSubscriber::create(&stage.bus, &spec, stage.node.buffer)?;
                (Some(subscriber), Some(file))
            }
            _ => (None, None),
        };
        Self::open(params, boxes, box_file)
    }

    /// A recorder of frames without boxes (an input that is not a clusterer): what
    /// [`Record::new`] builds for one, without a graph (tests, an embedding program).
    pub fn without_boxes(params: &RecordParams) -> anyhow::Result<Self> {
        prepare_folder(&params.dir)?;
        Self::open(params, None, None)
    }

    fn open(
        params: &RecordParams,
        boxes: Option<BoxSubscriber>,
        box_file: Option<File>,
    ) -> anyhow::Result<Self> {
        let dir_handle = match params.fsync {
            RecordFsync::Never => None,
            _ => Some(File::open(&params.dir).with_context(|| {
                format!("cannot open the record folder {}", params.dir.display())
            })?),
        };
        let files = Files::new(
            params.dir.clone(),
            params.format,
            params.fsync,
            box_file,
            dir_handle,
        );
        Ok(Self {
            every: params.every,
            seen: 0,
            boxes,
            writer: Writer::start(files)?,
        })
    }
}

impl Record {
    /// Times the frame loop found every write-behind job in flight and waited for the
    /// disk.
    pub fn disk_waits(&self) -> u64 {
        self.writer.disk_waits
    }
}

impl Sink for Record {
    /// Hands the writer the frame (every `every`-th) and its boxes' line. A box line or
    /// a sync that fails is a partial failure: the frame itself was handled.
    fn consume(&mut self, ctx: &mut NodeContext, frame: &Frame) -> Result<(), BoxError> {
        let header = frame.header();
        self.seen += 1;
        let sampled = (self.seen - 1).is_multiple_of(self.every);
        let mut job = self.writer.job(ctx)?;
        let boxes = self
            .boxes
            .as_mut()
            .map(|subscriber| take_boxes(subscriber, header, &mut job.boxes));
        job.set(header, sampled.then(|| frame.points()), boxes);
        self.writer.send(ctx, job)
    }

    /// Writes what the writer still holds.
    fn finish(&mut self, ctx: &mut NodeContext) {
        self.writer.finish(ctx);
    }
}

/// Creates the record folder (and its parents) and removes what a killed recorder left
/// half-written there.
fn prepare_folder(dir: &Path) -> anyhow::Result<()> {
    std::fs::create_dir_all(dir)
        .with_context(|| format!("cannot create the record folder {}", dir.display()))?;
    remove_partial_frames(dir);
    Ok(())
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

/// The clusterer's boxes of frame `header.sequence` into `boxes` (none when they never
/// arrived: false).
fn take_boxes(
    subscriber: &mut BoxSubscriber,
    header: &FrameHeader,
    boxes: &mut Vec<ClusterBox>,
) -> bool {
    boxes.clear();
    // The clusterer sends a frame's boxes before its points: drain up to this frame.
    while let Ok(Some(received)) = subscriber.receive() {
        if received.frame.header().sequence == header.sequence {
            boxes.extend_from_slice(received.frame.points());
            return true;
        }
    }
    false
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
    use std::io::Write as _;

    #[test]
    fn a_frame_appears_whole_under_its_name_and_leftovers_are_removed() {
        let dir =
            std::env::temp_dir().join(format!("lidarflow-record-unit-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).unwrap();
        let (temp, path) = (dir.join(".frame_1.pcd.tmp"), dir.join("frame_1.pcd"));
        writer::write_whole(&temp, &path, b"0123456789", true).unwrap();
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
