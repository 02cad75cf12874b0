//! `ground`: ground segmentation (`lidarflow-segment`), each point labelled in the
//! loaned output frame and the plane put in its header.

mod params;
pub use params::*;

use lidarflow_bus::{Frame, FramePublisher};

use crate::{publish_computed, Stage};

/// A `ground` node.
pub struct Ground {
    method: lidarflow_segment::Method,
    workspace: lidarflow_segment::Workspace,
    publisher: FramePublisher,
}

impl Ground {
    /// A ground segmenter running `params.method`.
    pub fn new(params: &GroundParams, publisher: FramePublisher) -> Self {
        Self {
            method: params.method,
            workspace: lidarflow_segment::Workspace::new(),
            publisher,
        }
    }

    /// Labels one frame's points and puts the ground plane into its header.
    pub fn handle(&mut self, stage: &mut Stage<'_>, frame: &Frame, received_ns: u64) {
        let (method, ws) = (&self.method, &mut self.workspace);
        publish_computed(
            stage,
            &self.publisher,
            frame,
            received_ns,
            |input, out, header| {
                let model = lidarflow_segment::segment(method, input, out, ws)?;
                header.ground_plane = model.plane;
                Ok::<_, lidarflow_segment::SegmentError>(input.len())
            },
        );
    }
}

/// Runs a `ground` node (its registry entry).
pub(crate) fn start(stage: &mut Stage<'_>) -> anyhow::Result<()> {
    let params = stage.params::<GroundParams>()?;
    let mut handler = Ground::new(params, stage.publisher()?);
    crate::consume(stage, |stage, frame, received_ns| {
        handler.handle(stage, frame, received_ns)
    })
}
