//! How a stage reports what went wrong with a frame beyond "this frame failed": a
//! failure worded by the stage itself ([`FrameFailure`]) and a failed part of a frame
//! that was otherwise handled ([`Context::partial_failure`]). Added for the built-in
//! sinks (`record`, `foxglove`, `ros2`), whose log lines and counters stay as they were
//! before they ran on [`crate::Sink`]; kept in this one file.

use std::fmt;

use crate::{BoxError, Context};

/// A frame's failure whose message already names the frame (`cannot encode frame 7 as
/// pcd: ...`): the SDK logs it as it is, where it logs any other error as `frame 7: {e}`.
#[derive(Debug, thiserror::Error)]
#[error("{0}")]
pub struct FrameFailure(String);

impl FrameFailure {
    /// The failure, as the sentence to log.
    pub fn new(message: impl Into<String>) -> Self {
        Self(message.into())
    }
}

/// A stage's error that ends the node, not just the frame (its model file is gone, its
/// device lost, a Python stage raised): the node exits with an error and the launcher
/// restarts it as its `restart` policy says. `Err(Fatal::new(e).into())`; every error of
/// a [`crate::Source`] is fatal.
#[derive(Debug, thiserror::Error)]
#[error(transparent)]
pub struct Fatal(BoxError);

impl Fatal {
    /// The error that ends the node.
    pub fn new(error: impl Into<BoxError>) -> Self {
        Self(error.into())
    }
}

/// True when `error` is a [`crate::ConfigError`], bare or made [`Fatal`].
pub(crate) fn is_config(error: &(dyn std::error::Error + 'static)) -> bool {
    error.is::<crate::ConfigError>()
        || error
            .downcast_ref::<Fatal>()
            .is_some_and(|f| f.0.is::<crate::ConfigError>())
}

impl Context {
    /// Counts and logs (rate-limited, with the failed frames) a part of the frame that
    /// failed (a side file or topic not written) while the stage handled the rest: the
    /// frame still counts as done when the stage returns `Ok`.
    pub fn partial_failure(&mut self, what: &dyn fmt::Display) {
        self.frame_failed(what);
    }
}

/// The log line of a stage's error for frame `sequence` (see [`FrameFailure`]).
pub(crate) struct FailureLine<'e> {
    sequence: u64,
    error: &'e BoxError,
}

impl<'e> FailureLine<'e> {
    pub(crate) fn new(sequence: u64, error: &'e BoxError) -> Self {
        Self { sequence, error }
    }
}

impl fmt::Display for FailureLine<'_> {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        if self.error.is::<FrameFailure>() {
            write!(f, "{}", self.error)
        } else {
            write!(f, "frame {}: {}", self.sequence, self.error)
        }
    }
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]
    use super::*;
    use crate::testing::TransformHarness;
    use crate::{Frame, Output, Point, Transform};

    #[test]
    fn a_frame_failure_is_logged_as_it_is_and_other_errors_name_the_frame() {
        let own: BoxError = FrameFailure::new("cannot encode frame 7 as pcd: full").into();
        assert_eq!(
            FailureLine::new(7, &own).to_string(),
            "cannot encode frame 7 as pcd: full"
        );
        let other: BoxError = "disk full".into();
        assert_eq!(
            FailureLine::new(7, &other).to_string(),
            "frame 7: disk full"
        );
    }

    /// Fails part of frame 0, all of frame 1, and handles frame 2.
    struct Partly;

    impl Transform for Partly {
        fn process(
            &mut self,
            ctx: &mut Context,
            input: &Frame,
            _output: &mut Output<'_>,
        ) -> Result<(), BoxError> {
            match input.header().sequence {
                0 => ctx.partial_failure(&"side file not written"),
                1 => return Err(FrameFailure::new("frame 1 refused").into()),
                _ => {}
            }
            Ok(())
        }
    }

    #[test]
    fn a_partial_failure_counts_an_error_and_the_frame_is_still_done() {
        let mut harness = TransformHarness::new(16).unwrap();
        let mut stage = Partly;
        for _ in 0..3 {
            harness.send(&[Point::default()]).unwrap();
            assert!(harness.step(&mut stage).unwrap());
        }
        let now = crate::clock::monotonic_ns();
        let (stats, _) = harness.context().recorder.take_interval(now).unwrap();
        assert_eq!(stats.errors, 2, "one partial failure, one failed frame");
        assert_eq!(stats.frames_out, 2, "frames 0 and 2 are done");
    }

    /// Fails for good on its second frame.
    struct GivesUp;

    impl Transform for GivesUp {
        fn process(
            &mut self,
            _ctx: &mut Context,
            input: &Frame,
            _output: &mut Output<'_>,
        ) -> Result<(), BoxError> {
            if input.header().sequence == 1 {
                return Err(Fatal::new("the model file is gone").into());
            }
            Ok(())
        }
    }

    #[test]
    fn a_fatal_error_ends_the_node_and_is_not_counted_as_a_frame() {
        let mut harness = TransformHarness::new(16).unwrap();
        let mut stage = GivesUp;
        harness.send(&[Point::default()]).unwrap();
        harness.send(&[Point::default()]).unwrap();
        assert!(harness.step(&mut stage).unwrap());
        let e = harness.step(&mut stage).unwrap_err();
        assert_eq!(e.to_string(), "the model file is gone");
        let now = crate::clock::monotonic_ns();
        let (stats, _) = harness.context().recorder.take_interval(now).unwrap();
        assert_eq!((stats.frames_out, stats.errors), (1, 0));
    }

    #[test]
    fn a_config_error_bare_or_fatal_is_the_graph_files_to_fix_and_nothing_else_is() {
        let config = || crate::ConfigError::new("topic /status holds std_msgs/msg/String");
        let stage = |e: BoxError| crate::Error::Stage(e);
        assert!(stage(config().into()).is_config());
        assert!(stage(Fatal::new(config()).into()).is_config());
        assert!(!stage("the socket broke".into()).is_config());
        assert!(!stage(Fatal::new("the model file is gone").into()).is_config());
        assert!(!crate::Error::NoInput.is_config());
    }
}
