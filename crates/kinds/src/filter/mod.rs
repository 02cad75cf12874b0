//! `filter`: crops, downsampling and outlier removal (`lidarflow-filter`) on the input
//! frame, written straight into the loaned output frame.

mod params;
pub use params::*;

use lidarflow_node::{BoxError, Context, Frame, Output, Transform};

use crate::Stage;

/// A `filter` node: its steps and their scratch space.
pub struct Filter {
    steps: Vec<lidarflow_filter::Step>,
    workspace: lidarflow_filter::Workspace,
}

impl Filter {
    /// A filter running `params.steps`.
    pub fn new(params: &FilterParams) -> Self {
        Self {
            steps: params.steps.clone(),
            workspace: lidarflow_filter::Workspace::new(),
        }
    }
}

impl Transform for Filter {
    /// Filters one frame straight into the loaned output.
    fn process(
        &mut self,
        _ctx: &mut Context,
        input: &Frame,
        output: &mut Output<'_>,
    ) -> Result<(), BoxError> {
        let n = lidarflow_filter::apply(
            &self.steps,
            input.points(),
            output.spare_mut(),
            &mut self.workspace,
        )?;
        output.commit(n);
        Ok(())
    }
}

/// Runs a `filter` node (its registry entry).
pub(crate) fn start(stage: &mut Stage<'_>) -> anyhow::Result<()> {
    let filter = Filter::new(stage.params::<FilterParams>()?);
    Ok(lidarflow_node::run_transform(stage.as_mut(), filter)?)
}
