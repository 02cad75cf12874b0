//! The SDK's source loop through real shared memory: a source sends frames in the middle
//! of a call (a packet that closes one revolution and starts the next), fills a frame
//! over several calls, drops a frame that broke off, and numbers what it sends.

#![allow(clippy::unwrap_used)]

use lidarflow_node::testing::SourceHarness;
use lidarflow_node::{BoxError, Context, Frames, Point, Produced, Source};

/// Plays a script: each call writes `points` points, then sends (`Send`), keeps the
/// frame open (`Keep`), hands it to the SDK (`Frame`), or throws it away (`Discard`).
#[derive(Clone, Copy)]
enum Step {
    Send(usize),
    Keep(usize),
    Frame(usize),
    Discard(usize),
    /// Sends one frame then starts another in the same call.
    SendThenKeep(usize, usize),
    End,
}

struct Script {
    steps: Vec<Step>,
    next: usize,
    finished: bool,
}

impl Script {
    fn new(steps: &[Step]) -> Self {
        Self {
            steps: steps.to_vec(),
            next: 0,
            finished: false,
        }
    }
}

fn write(frames: &mut Frames<'_>, n: usize) {
    for i in 0..n {
        assert!(
            frames.push(Point::at(i as f32, 0.0, 0.0)),
            "room for the point"
        );
    }
}

impl Source for Script {
    fn produce(
        &mut self,
        ctx: &mut Context,
        frames: &mut Frames<'_>,
    ) -> Result<Produced, BoxError> {
        let step = self.steps.get(self.next).copied().unwrap_or(Step::End);
        self.next += 1;
        Ok(match step {
            Step::Send(n) => {
                write(frames, n);
                frames.send(ctx, lidarflow_node::clock::monotonic_ns());
                Produced::Continue
            }
            Step::Keep(n) => {
                write(frames, n);
                Produced::Continue
            }
            Step::Frame(n) => {
                write(frames, n);
                Produced::Frame
            }
            Step::Discard(n) => {
                write(frames, n);
                frames.discard();
                Produced::Continue
            }
            Step::SendThenKeep(a, b) => {
                write(frames, a);
                frames.send(ctx, lidarflow_node::clock::monotonic_ns());
                write(frames, b);
                Produced::Continue
            }
            Step::End => Produced::End,
        })
    }

    fn finish(&mut self, _ctx: &mut Context) {
        self.finished = true;
    }
}

/// (sequence, points) of every frame the harness's source published.
fn published(harness: &mut SourceHarness) -> Vec<(u64, usize)> {
    let mut out = Vec::new();
    while let Some(frame) = harness.output().unwrap() {
        out.push((frame.header().sequence, frame.points().len()));
    }
    out
}

#[test]
fn a_frame_closed_mid_call_goes_out_and_the_rest_of_the_call_starts_the_next() {
    let mut harness = SourceHarness::new(64).unwrap();
    let mut source = Script::new(&[Step::Keep(2), Step::SendThenKeep(3, 4), Step::Frame(1)]);
    let last = harness.run(&mut source, 10).unwrap();
    assert_eq!(last, Produced::End);
    assert!(source.finished, "finish is called when the source ends");
    assert_eq!(published(&mut harness), vec![(0, 5), (1, 5)]);
    let now = lidarflow_node::clock::monotonic_ns();
    let (stats, _) = harness.context().recorder.take_interval(now).unwrap();
    assert_eq!((stats.frames_in, stats.frames_out, stats.errors), (2, 2, 0));
}

#[test]
fn a_discarded_frame_is_not_sent_and_keeps_its_number() {
    let mut harness = SourceHarness::new(64).unwrap();
    let mut source = Script::new(&[
        Step::Send(1),
        Step::Discard(7),
        Step::Send(2),
        Step::Keep(9),
    ]);
    harness.run(&mut source, 10).unwrap();
    assert_eq!(
        published(&mut harness),
        vec![(0, 1), (1, 2)],
        "the discarded points are gone, the open frame at the end is dropped"
    );
}

#[test]
fn an_empty_frame_is_sent_too() {
    let mut harness = SourceHarness::new(64).unwrap();
    let mut source = Script::new(&[Step::Frame(0), Step::Send(0)]);
    harness.run(&mut source, 10).unwrap();
    assert_eq!(published(&mut harness), vec![(0, 0), (1, 0)]);
}

#[test]
fn a_full_frame_refuses_more_points() {
    let mut harness = SourceHarness::new(3).unwrap();
    struct Overfill;
    impl Source for Overfill {
        fn produce(
            &mut self,
            _: &mut Context,
            frames: &mut Frames<'_>,
        ) -> Result<Produced, BoxError> {
            let taken = (0..5).filter(|_| frames.push(Point::default())).count();
            assert_eq!((taken, frames.len(), frames.spare_mut().len()), (3, 3, 0));
            Ok(Produced::Frame)
        }
    }
    harness.run(&mut Overfill, 1).unwrap();
    assert_eq!(published(&mut harness), vec![(0, 3)]);
}

#[test]
fn an_error_ends_the_source_after_finish() {
    struct Broken(bool);
    impl Source for Broken {
        fn produce(&mut self, _: &mut Context, _: &mut Frames<'_>) -> Result<Produced, BoxError> {
            Err("the capture is cut short at byte 1234".into())
        }
        fn finish(&mut self, _: &mut Context) {
            self.0 = true;
        }
    }
    let mut harness = SourceHarness::new(4).unwrap();
    let mut source = Broken(false);
    let e = harness.run(&mut source, 10).unwrap_err();
    assert_eq!(e.to_string(), "the capture is cut short at byte 1234");
    assert!(source.0, "finish runs before the error ends the node");
}

#[global_allocator]
static GLOBAL: lidarflow_node::testing::CountingAllocator =
    lidarflow_node::testing::CountingAllocator;

/// iceoryx2 0.10 allocates one small block per loan (the `Arc` of its sample, see
/// `crates/bus/tests/alloc.rs`); the SDK's source loop adds nothing per frame.
#[test]
fn the_source_loop_allocates_nothing_but_iceoryx2s_one_block_per_loan() {
    let mut harness = SourceHarness::new(1000).unwrap();
    for frames in [1usize, 10, 50] {
        let steps: Vec<Step> = (0..frames).map(|_| Step::SendThenKeep(300, 200)).collect();
        let mut source = Script::new(&steps);
        let allocations = lidarflow_node::testing::allocations_in(|| {
            harness.run(&mut source, frames).unwrap();
        });
        let mut sent = 0;
        while harness.output().unwrap().is_some() {
            sent += 1;
        }
        assert_eq!(sent, frames.min(8), "the reader holds the last 8");
        if frames > 1 {
            // Each frame sent, and the one left open at the end: a loan each.
            assert_eq!(allocations, frames as u64 + 1, "{frames} frames");
        }
    }
}
