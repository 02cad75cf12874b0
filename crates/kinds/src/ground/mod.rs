//! `ground`: ground segmentation (`lidarflow-segment`), each point labelled in the
//! loaned output frame and the plane put in its header.

mod params;
pub use params::*;

use lidarflow_node::{BoxError, Context, Frame, Output, Transform};

use crate::Stage;

/// A `ground` node.
pub struct Ground {
    method: lidarflow_segment::Method,
    workspace: lidarflow_segment::Workspace,
}

impl Ground {
    /// A ground segmenter running `params.method`.
    pub fn new(params: &GroundParams) -> Self {
        Self {
            method: params.method,
            workspace: lidarflow_segment::Workspace::new(),
        }
    }
}

impl Transform for Ground {
    /// Labels one frame's points in the loaned output and puts the ground plane into
    /// its header.
    fn process(
        &mut self,
        _ctx: &mut Context,
        input: &Frame,
        output: &mut Output<'_>,
    ) -> Result<(), BoxError> {
        let points = input.points();
        let model = lidarflow_segment::segment(
            &self.method,
            points,
            output.spare_mut(),
            &mut self.workspace,
        )?;
        output.commit(points.len());
        output.header_mut().ground_plane = model.plane;
        Ok(())
    }
}

/// Runs a `ground` node (its registry entry).
pub(crate) fn start(stage: &mut Stage<'_>) -> anyhow::Result<()> {
    let ground = Ground::new(stage.params::<GroundParams>()?);
    Ok(lidarflow_node::run_transform(stage.as_mut(), ground)?)
}
