//! The recorder's writer thread: encodes and writes the frames and box lines the frame
//! loop hands it, in order, so the disk is off the frame's critical path.
//!
//! Why a thread: writing a frame (create, write ~1 MB, rename) took the recorder's p99
//! to 2.6 ms of the shipped replay graph's 11 ms end to end, and it sat inside the
//! frame's latency although nothing downstream waits for it. Now the frame loop copies
//! the points out of shared memory (a `memcpy`, the sample is released at once) into one
//! of [`WRITE_BEHIND_FRAMES`] reused jobs and goes on; this thread encodes and writes.
//! When every job is in flight (the disk is slower than the frames) the loop waits for
//! one, so nothing is dropped and memory stays bounded. With `fsync = "frame"` the loop
//! waits for each frame's write: a frame counted done is then on the disk.

use std::fmt::Write as _;
use std::fs::File;
use std::io::Write as _;
use std::path::{Path, PathBuf};
use std::sync::mpsc;
use std::time::Duration;

use lidarflow_cloud::{ClusterBox, FrameHeader, Point};
use lidarflow_files::{Encoder, Format};
use lidarflow_node::{BoxError, Context, Fatal, FrameFailure};
use lidarflow_profile::clock::monotonic_ns;

use super::RecordFsync;

/// Frames that may be handed to the writer and not yet written: enough to ride out a
/// slow write (a page-cache flush) without holding the frame loop, few enough that a
/// `kill -9` of the recorder loses at most this many frames it had counted.
pub const WRITE_BEHIND_FRAMES: usize = 4;

/// How long the frame loop waits for the writer at a time before it sends its stats
/// (so the launcher sees a recorder held by its disk, not a hung one).
const WAIT_SLICE: Duration = Duration::from_millis(100);

/// Prefix of a frame being written (hidden, so `*.pcd` never matches it).
pub(super) const TEMP_PREFIX: &str = ".";

/// Suffix of a frame being written.
pub(super) const TEMP_SUFFIX: &str = ".tmp";

/// One frame's work for the writer, its buffers reused from job to job.
pub(super) struct Job {
    header: FrameHeader,
    /// The frame's points, copied out of shared memory (empty: not an `every`-th frame).
    points: Vec<Point>,
    write_frame: bool,
    /// The frame's boxes (a cluster input only), for its `boxes.jsonl` line.
    pub(super) boxes: Vec<ClusterBox>,
    /// `Some(received)`: write the frame's box line (`received`: the clusterer's boxes
    /// for it arrived).
    boxes_received: Option<bool>,
}

impl Job {
    fn new() -> Self {
        Self {
            header: FrameHeader::default(),
            points: Vec::new(),
            write_frame: false,
            boxes: Vec::new(),
            boxes_received: None,
        }
    }

    /// Sets the job for `header`: its points to write when `points` is given; its box
    /// line when `boxes_received` is (the boxes filled by the caller into [`Job::boxes`]).
    pub(super) fn set(
        &mut self,
        header: &FrameHeader,
        points: Option<&[Point]>,
        boxes_received: Option<bool>,
    ) {
        self.header = *header;
        self.points.clear();
        self.write_frame = points.is_some();
        if let Some(points) = points {
            self.points.extend_from_slice(points);
        }
        self.boxes_received = boxes_received;
    }
}

/// What the writer did with a [`Job`]: the job back, and what failed.
struct Done {
    job: Job,
    /// The frame file could not be encoded or written: the frame is lost.
    frame_error: Option<String>,
    /// The box line or a sync failed: the frame file itself is whole.
    partial_error: Option<String>,
}

/// What the writer thread owns: the files and the buffers to fill them.
pub(super) struct Files {
    dir: PathBuf,
    format: Format,
    fsync: RecordFsync,
    /// `boxes.jsonl`, unbuffered: each line is one `write`.
    boxes: Option<File>,
    /// A box line being written.
    line: String,
    /// The folder, opened to sync its entries (the renames) when `fsync` asks.
    dir_handle: Option<File>,
    encoder: Encoder,
    encoded: Vec<u8>,
    file_name: String,
    path: PathBuf,
    /// Where a frame is written before it is renamed to `path`.
    temp_path: PathBuf,
    /// Frame files written since the last sync (`fsync = N` only), still open.
    unsynced: Vec<File>,
    /// Frames handled since the last sync (`fsync = N` only).
    frames_since_sync: u32,
}

impl Files {
    /// The writer's files; `boxes` and `dir_handle` as [`super::Record::new`] opened them.
    pub(super) fn new(
        dir: PathBuf,
        format: Format,
        fsync: RecordFsync,
        boxes: Option<File>,
        dir_handle: Option<File>,
    ) -> Self {
        let unsynced = match fsync {
            RecordFsync::EveryFrames(n) => Vec::with_capacity(n as usize),
            _ => Vec::new(),
        };
        let path_capacity = dir.as_os_str().len() + 64;
        Self {
            dir,
            format,
            fsync,
            boxes,
            line: String::with_capacity(4096),
            dir_handle,
            encoder: Encoder::default(),
            encoded: Vec::new(),
            file_name: String::with_capacity(64),
            path: PathBuf::with_capacity(path_capacity),
            temp_path: PathBuf::with_capacity(path_capacity),
            unsynced,
            frames_since_sync: 0,
        }
    }

    /// Does one job: the frame file, the box line, the sync when due.
    fn handle(&mut self, job: Job) -> Done {
        let frame_error = if job.write_frame {
            self.write_frame(&job.header, &job.points).err()
        } else {
            None
        };
        let mut partial_error = None;
        if let (Some(received), Some(out)) = (job.boxes_received, &mut self.boxes) {
            box_line(&job.header, &job.boxes, received, &mut self.line);
            if let Err(e) = out.write_all(self.line.as_bytes()) {
                partial_error = Some(format!("cannot write boxes.jsonl: {e}"));
            }
        }
        if let Err(e) = self.sync_if_due() {
            partial_error = Some(format!(
                "cannot sync the record folder {}: {e}",
                self.dir.display()
            ));
        }
        Done {
            job,
            frame_error,
            partial_error,
        }
    }

    /// Writes the frame to `frame_{sequence:08}_{first_point_ns}.{ext}` (the format's
    /// extension: pcd, ply, xyz, csv, las, laz, bin) through a hidden temporary name.
    fn write_frame(&mut self, header: &FrameHeader, points: &[Point]) -> Result<(), String> {
        if let Err(e) = self
            .encoder
            .encode(self.format, header, points, &mut self.encoded)
        {
            return Err(format!(
                "cannot encode frame {} as {}: {e}",
                header.sequence, self.format
            ));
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
                Err(format!("cannot write {}: {e}", self.path.display()))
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
        if let Some(out) = &self.boxes {
            out.sync_data()?;
        }
        // The renames are entries of the folder: without this a frame file could be
        // whole on the disk and missing from its folder after a power loss.
        match &self.dir_handle {
            Some(dir) => dir.sync_all(),
            None => Ok(()),
        }
    }
}

/// The boxes of frame `header.sequence` as one JSON line into `line` (an empty list
/// when the clusterer's boxes for it never arrived, which the line says).
fn box_line(header: &FrameHeader, boxes: &[ClusterBox], received: bool, line: &mut String) {
    line.clear();
    let _ = write!(
        line,
        "{{\"sequence\":{},\"first_point_ns\":{},\"boxes_received\":{},\"boxes\":[",
        header.sequence, header.first_point_ns, received
    );
    for (i, b) in boxes.iter().enumerate() {
        let _ = write!(
            line,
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
    line.push_str("]}\n");
}

/// Writes `bytes` to `temp` (and syncs it when `sync`), then renames it to `path`
/// (atomic within one folder); returns the file, still open.
pub(super) fn write_whole(
    temp: &Path,
    path: &Path,
    bytes: &[u8],
    sync: bool,
) -> std::io::Result<File> {
    let mut file = File::create(temp)?;
    file.write_all(bytes)?;
    if sync {
        // Before the rename: a name that survives a power loss then names whole data.
        file.sync_data()?;
    }
    std::fs::rename(temp, path)?;
    Ok(file)
}

/// The frame loop's side of the writer thread.
pub(super) struct Writer {
    jobs: Option<mpsc::SyncSender<Job>>,
    done: mpsc::Receiver<Done>,
    thread: Option<std::thread::JoinHandle<()>>,
    /// Jobs not in flight, ready to fill.
    spare: Vec<Job>,
    /// Wait for each job's write before the frame counts as done (`fsync = "frame"`).
    wait_each: bool,
    /// Times the frame loop found every job in flight and waited for the disk.
    pub(super) disk_waits: u64,
}

impl Writer {
    /// Starts the writer thread over `files`.
    pub(super) fn start(files: Files) -> anyhow::Result<Self> {
        let wait_each = files.fsync == RecordFsync::Frame;
        let (jobs, job_rx) = mpsc::sync_channel::<Job>(WRITE_BEHIND_FRAMES);
        let (done_tx, done) = mpsc::sync_channel::<Done>(WRITE_BEHIND_FRAMES);
        let mut files = files;
        let thread = std::thread::Builder::new()
            .name("record-writer".into())
            .spawn(move || {
                for job in job_rx {
                    if done_tx.send(files.handle(job)).is_err() {
                        break;
                    }
                }
            })
            .map_err(|e| anyhow::anyhow!("cannot start the record writer thread: {e}"))?;
        Ok(Self {
            jobs: Some(jobs),
            done,
            thread: Some(thread),
            spare: (0..WRITE_BEHIND_FRAMES).map(|_| Job::new()).collect(),
            wait_each,
            disk_waits: 0,
        })
    }

    /// A job to fill: a spare one, else the next the writer finishes (waiting for the
    /// disk, stats still sent). Reports what finished jobs failed.
    pub(super) fn job(&mut self, ctx: &mut Context) -> Result<Job, Fatal> {
        while let Ok(done) = self.done.try_recv() {
            self.report(ctx, done);
        }
        if let Some(job) = self.spare.pop() {
            return Ok(job);
        }
        self.disk_waits += 1;
        ctx.log_limited(&format_args!(
            "the disk is slower than the frames: {WRITE_BEHIND_FRAMES} frames wait to be written, the recorder waits for them ({} times so far)",
            self.disk_waits
        ));
        self.wait_one(ctx)?;
        self.spare.pop().ok_or_else(gone)
    }

    /// Hands `job` to the writer. With `fsync = "frame"`, waits for it: its frame's
    /// failure ([`FrameFailure`]) is then this frame's. A gone writer thread is
    /// [`Fatal`]: the node stops, its launcher restarts it.
    pub(super) fn send(&mut self, ctx: &mut Context, job: Job) -> Result<(), BoxError> {
        let jobs = self.jobs.as_ref().ok_or_else(gone)?;
        jobs.send(job).map_err(|_| gone())?;
        if !self.wait_each {
            return Ok(());
        }
        let done = self.recv(ctx)?;
        match self.report_partial(ctx, done) {
            Some(e) => Err(FrameFailure::new(e).into()),
            None => Ok(()),
        }
    }

    /// Waits for every job in flight, reports them, and stops the thread (the node's stop:
    /// a SIGTERM loses no frame handed to the writer).
    pub(super) fn finish(&mut self, ctx: &mut Context) {
        self.jobs = None;
        while let Ok(done) = self.done.recv() {
            self.report(ctx, done);
        }
        if let Some(thread) = self.thread.take() {
            if thread.join().is_err() {
                ctx.frame_failed(&"the record writer thread panicked");
            }
        }
    }

    /// Waits for one finished job and reports it.
    fn wait_one(&mut self, ctx: &mut Context) -> Result<(), Fatal> {
        let done = self.recv(ctx)?;
        self.report(ctx, done);
        Ok(())
    }

    /// The next finished job, sending stats while the disk holds it.
    fn recv(&mut self, ctx: &mut Context) -> Result<Done, Fatal> {
        loop {
            match self.done.recv_timeout(WAIT_SLICE) {
                Ok(done) => return Ok(done),
                Err(mpsc::RecvTimeoutError::Timeout) => ctx.tick(monotonic_ns()),
                Err(mpsc::RecvTimeoutError::Disconnected) => return Err(gone()),
            }
        }
    }

    /// Counts a finished job's failures (a lost frame is a failed frame, named) and
    /// keeps its buffers.
    fn report(&mut self, ctx: &mut Context, done: Done) {
        if let Some(e) = self.report_partial(ctx, done) {
            ctx.frame_failed(&e);
        }
    }

    /// Counts a finished job's partial failure, keeps its buffers, and returns its frame
    /// error.
    fn report_partial(&mut self, ctx: &mut Context, done: Done) -> Option<String> {
        if let Some(e) = &done.partial_error {
            ctx.partial_failure(e);
        }
        self.spare.push(done.job);
        done.frame_error
    }
}

fn gone() -> Fatal {
    Fatal::new("the record writer thread stopped")
}
