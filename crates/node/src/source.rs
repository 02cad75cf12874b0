//! A [`Source`]: a stage that makes frames on its own clock, written into [`Frames`],
//! and [`run_source`], its loop.
//!
//! A source is handed the frames it publishes, not one output per call: a sensor driver
//! decodes a packet at a time, and one packet can close a revolution and start the next,
//! so it sends a frame in the middle of a call and goes on writing into the next one.
//! A frame's shared-memory sample is loaned when the stage first writes to it (an idle
//! source loans nothing: iceoryx2 allocates a little per loan; a Python source's is
//! loaned at its first call, to hand it the places).

use lidarflow_bus::{FrameError, FramePublisher, FrameWriter};
use lidarflow_cloud::{FrameHeader, Point, PointSink};
use lidarflow_profile::clock::monotonic_ns;

use crate::{BoxError, Context};

/// What [`Source::produce`] did.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Produced {
    /// The frame being filled is complete: the SDK sends it ([`Frames::send`], timed
    /// from now).
    Frame,
    /// Nothing more to send now (frames sent with [`Frames::send`] are already out):
    /// the SDK sends stats and calls again; the frame being filled stays as it is, so a
    /// frame can be filled over several calls.
    Continue,
    /// The source has ended (a file played to its end); the frame being filled is
    /// dropped unsent.
    End,
}

/// A stage that makes frames on its own clock (a driver, a file player, a simulator).
pub trait Source {
    /// Waits for (at most about [`crate::WAKE_CHECK`], so stops stay prompt) or makes
    /// the next frame, written into `frames`. A frame that could not be made is counted
    /// with [`Context::frame_failed`]; an `Err` means the source cannot go on (its socket
    /// or capture broke): the node exits with an error, and the launcher restarts it as
    /// its `restart` policy says.
    fn produce(&mut self, ctx: &mut Context, frames: &mut Frames<'_>)
        -> Result<Produced, BoxError>;

    /// Called once when the source stops (it ended, failed or was asked to stop): log
    /// its totals here.
    fn finish(&mut self, _ctx: &mut Context) {}
}

/// The frames a source publishes: the one being filled (its sample loaned at the first
/// write) and its header, and [`Self::send`] to publish it and start the next.
pub struct Frames<'p> {
    publisher: &'p FramePublisher,
    writer: Option<FrameWriter<'p>>,
    header: FrameHeader,
    /// The loan of the frame being filled failed: it is not retried before the next
    /// frame, so a frame lost for want of a sample is counted once.
    loan_failed: bool,
    /// That failure, until the SDK (or [`Self::send`]) reports it on the context.
    failure: Option<FrameError>,
    /// The stage counted the frame in itself ([`Self::received`]).
    counted_in: bool,
    /// The stage counts every frame in itself (a [`crate::Join`] counts each input
    /// frame as it arrives): a sent frame is never counted in again.
    stage_counts_in: bool,
    sent: u64,
}

impl<'p> Frames<'p> {
    /// The frames of `publisher`, numbered from 0.
    pub fn new(publisher: &'p FramePublisher) -> Self {
        Self {
            publisher,
            writer: None,
            header: FrameHeader::default(),
            loan_failed: false,
            failure: None,
            counted_in: false,
            stage_counts_in: false,
            sent: 0,
        }
    }

    /// These frames, for a stage that counts its input frames in itself (a join).
    pub(crate) fn counted_in_by_stage(mut self) -> Self {
        self.stage_counts_in = true;
        self
    }

    /// These frames, the next numbered `sequence` (a harness that makes a `Frames` per
    /// step keeps the numbering going).
    pub(crate) fn numbered_from(mut self, sequence: u64) -> Self {
        self.header.sequence = sequence;
        self
    }

    /// The frame being filled's sample, loaned now if it has none; `None` when the
    /// topic has no free sample (the frame is lost: counted once, when reported).
    fn writer(&mut self) -> Option<&mut FrameWriter<'p>> {
        if self.writer.is_none() && !self.loan_failed {
            match self.publisher.loan_frame() {
                Ok(writer) => self.writer = Some(writer),
                Err(e) => {
                    self.loan_failed = true;
                    self.failure = Some(e);
                }
            }
        }
        self.writer.as_mut()
    }

    /// Appends a point to the frame being filled; false when it is full (the topic's
    /// `max_points`) or has no sample.
    // Inlined into the drivers (another crate): a call per point was 16 % of a
    // replaying VLP-16 source's CPU (perf). The frame's first point loans, out of line.
    #[inline]
    pub fn push(&mut self, point: Point) -> bool {
        match &mut self.writer {
            Some(writer) => writer.push(point),
            None => self.push_first(point),
        }
    }

    /// [`Self::push`] of a frame's first point: loans the sample first.
    #[cold]
    fn push_first(&mut self, point: Point) -> bool {
        self.writer().is_some_and(|w| w.push(point))
    }

    /// Points written into the frame being filled.
    pub fn len(&self) -> usize {
        self.writer.as_ref().map_or(0, FrameWriter::len)
    }

    /// True before the frame's first point.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// Every place of the frame's sample after the written points, to write in bulk
    /// (empty when it has no sample); then [`Self::commit`] how many were written. The
    /// places hold an earlier frame's points (the loan does not clear them): write
    /// whole points.
    pub fn spare_mut(&mut self) -> &mut [Point] {
        match self.writer() {
            Some(writer) => writer.spare_mut(),
            None => &mut [],
        }
    }

    /// Marks `n` more places (written through [`Self::spare_mut`]) as points.
    pub fn commit(&mut self, n: usize) {
        if let Some(writer) = self.writer.as_mut() {
            writer.commit(n);
        }
    }

    /// The header of the frame being filled. Its `sequence` starts as the one after
    /// the last frame's (a stage may number frames itself: a driver's revolution count);
    /// set the point times. `source_complete_ns`, when left 0, is set at send.
    pub fn header_mut(&mut self) -> &mut FrameHeader {
        &mut self.header
    }

    /// Most points a frame holds (the topic's `max_points`).
    pub fn max_points(&self) -> usize {
        self.publisher.max_points()
    }

    /// Frames published so far.
    pub fn sent(&self) -> u64 {
        self.sent
    }

    /// Counts the frame being filled in as one that came off a link after waiting
    /// `queue_ns` there (`bridge_in`), so the table shows that wait as its queueing;
    /// otherwise [`Self::send`] counts it in. Set the header's `sequence` first.
    pub fn received(&mut self, ctx: &mut Context, queue_ns: u64) {
        ctx.recorder.frame_received(self.header.sequence, queue_ns);
        self.counted_in = true;
    }

    /// Publishes the frame being filled (an empty one too) and starts the next.
    /// `received_ns` (monotonic) is when the data that completed it arrived: the node's
    /// processing time is measured from there. A frame that got no sample is counted as
    /// failed instead. True when it was published.
    pub fn send(&mut self, ctx: &mut Context, received_ns: u64) -> bool {
        self.writer();
        self.report(ctx);
        let writer = self.writer.take();
        let header = self.next_header(ctx, writer.is_some());
        match writer {
            Some(writer) => self.record(ctx, writer.send(&header, received_ns), received_ns),
            None => false,
        }
    }

    /// Publishes `points`, copied once into a sample of their size, as the frame being
    /// filled (whatever was written into it is dropped), and starts the next: for a
    /// stage whose points are already in a buffer of its own (a file decoder), so no
    /// sample of the topic's whole `max_points` is loaned and initialised per frame.
    pub fn send_slice(&mut self, ctx: &mut Context, points: &[Point], received_ns: u64) -> bool {
        self.writer = None;
        self.failure = None;
        let mut header = self.next_header(ctx, true);
        header.point_count = points.len() as u32;
        let result = self.publisher.publish_slice(&header, received_ns, points);
        self.record(ctx, result, received_ns)
    }

    /// Drops the frame being filled unsent (a message that broke off halfway): the
    /// next frame starts empty, with the same `sequence`, and gets a new loan. A failed
    /// loan of the dropped frame is still counted; a frame counted in with
    /// [`Self::received`] should be counted failed ([`Context::frame_failed`]) too.
    pub fn discard(&mut self) {
        self.writer = None;
        self.loan_failed = false;
        self.counted_in = false;
        self.header = FrameHeader {
            sequence: self.header.sequence,
            ..FrameHeader::default()
        };
    }

    /// Counts a failed loan of the frame being filled (once per frame).
    pub(crate) fn report(&mut self, ctx: &mut Context) {
        if let Some(e) = self.failure.take() {
            ctx.frame_failed(&e);
        }
    }

    /// Takes the finished frame's header, completed (`source_complete_ns` if unset)
    /// and, when it goes out, counted in; starts the next frame's.
    fn next_header(&mut self, ctx: &mut Context, goes_out: bool) -> FrameHeader {
        self.loan_failed = false;
        let next = FrameHeader {
            sequence: self.header.sequence + 1,
            ..FrameHeader::default()
        };
        let mut header = std::mem::replace(&mut self.header, next);
        if header.source_complete_ns == 0 {
            header.source_complete_ns = monotonic_ns();
        }
        if !std::mem::take(&mut self.counted_in) && goes_out && !self.stage_counts_in {
            ctx.recorder.frame_in(header.sequence);
        }
        header
    }

    /// Records a send's outcome on the context.
    fn record(
        &mut self,
        ctx: &mut Context,
        result: Result<FrameHeader, FrameError>,
        received_ns: u64,
    ) -> bool {
        match result {
            Ok(sent) => {
                self.sent += 1;
                let done = sent
                    .last_stamp()
                    .map_or_else(monotonic_ns, |s| s.published_ns);
                ctx.frame_done(received_ns, done, sent.source_complete_ns);
                true
            }
            Err(e) => {
                ctx.frame_failed(&e);
                false
            }
        }
    }
}

/// A driver decoding into `Frames` writes its points in place, into the loaned sample.
impl PointSink for Frames<'_> {
    fn push(&mut self, point: Point) -> bool {
        Frames::push(self, point)
    }

    fn spare(&mut self) -> &mut [Point] {
        self.spare_mut()
    }

    fn commit(&mut self, n: usize) {
        Frames::commit(self, n);
    }
}

/// Runs a source node on `ctx` until it ends, fails or a stop request, then
/// [`Source::finish`].
pub fn run_source<S: Source>(ctx: &mut Context, mut stage: S) -> Result<(), crate::Error> {
    let publisher = ctx.publisher()?;
    drive(ctx, &publisher, &mut stage, usize::MAX)
        .map(|_| ())
        .map_err(crate::Error::Stage)
}

/// The source loop (also the test harness's): up to `calls` calls of
/// [`Source::produce`] on one [`Frames`], each completed frame sent, until the source
/// ends, fails or a stop request; then [`Source::finish`]. Returns what the last call
/// said.
pub(crate) fn drive<S: Source>(
    ctx: &mut Context,
    publisher: &FramePublisher,
    stage: &mut S,
    calls: usize,
) -> Result<Produced, BoxError> {
    let mut frames = Frames::new(publisher);
    let mut last = Ok(Produced::Continue);
    for _ in 0..calls {
        if ctx.stopping() {
            break;
        }
        ctx.tick(monotonic_ns());
        last = stage.produce(ctx, &mut frames);
        frames.report(ctx);
        match last {
            Ok(Produced::Frame) => {
                frames.send(ctx, monotonic_ns());
            }
            Ok(Produced::Continue) => {}
            Ok(Produced::End) | Err(_) => break,
        }
    }
    stage.finish(ctx);
    last
}
