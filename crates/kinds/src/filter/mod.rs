//! `filter`: crops, downsampling and outlier removal (`lidarflow-filter`) on the input
//! frame, written straight into the loaned output frame.

use lidarflow_bus::{Frame, FramePublisher};
use lidarflow_graph::FilterParams;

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
