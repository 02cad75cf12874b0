//! `filter`: crops, downsampling and outlier removal (`lidarflow-filter`) on the input
//! frame, written straight into the loaned output frame.

mod params;
pub use params::*;

use lidarflow_bus::{Frame, FramePublisher};

use crate::{publish_computed, Stage};

/// A `filter` node: its steps and their scratch space.
pub struct Filter {
    steps: Vec<lidarflow_filter::Step>,
    workspace: lidarflow_filter::Workspace,
    publisher: FramePublisher,
}

impl Filter {
    /// A filter running `params.steps`.
    pub fn new(params: &FilterParams, publisher: FramePublisher) -> Self {
        Self {
            steps: params.steps.clone(),
            workspace: lidarflow_filter::Workspace::new(),
            publisher,
        }
    }

    /// Filters one frame into shared memory.
    pub fn handle(&mut self, stage: &mut Stage<'_>, frame: &Frame, received_ns: u64) {
        let (steps, ws) = (&self.steps, &mut self.workspace);
        publish_computed(
            stage,
            &self.publisher,
            frame,
            received_ns,
            |input, out, _| lidarflow_filter::apply(steps, input, out, ws),
        );
    }
}

/// Runs a `filter` node (its registry entry).
pub(crate) fn start(stage: &mut Stage<'_>) -> anyhow::Result<()> {
    let params = stage.params::<FilterParams>()?;
    let mut handler = Filter::new(params, stage.publisher()?);
    crate::consume(stage, |stage, frame, received_ns| {
        handler.handle(stage, frame, received_ns)
    })
}
