//! `cluster`: obstacle clusters (`lidarflow-cluster`): cluster ids written into the
//! loaned output frame, a box per cluster on a side topic.

mod params;
pub use params::*;

use lidarflow_bus::BoxPublisher;
use lidarflow_cloud::ClusterBox;
use lidarflow_node::{BoxError, Context, Frame, Output, Transform};

use crate::Stage;

/// A `cluster` node: points with cluster ids on its points topic, boxes on its box
/// topic (sent first, so a consumer of both finds a frame's boxes when its points come).
pub struct Cluster {
    method: lidarflow_cluster::Method,
    fit: lidarflow_cluster::BoxFit,
    workspace: lidarflow_cluster::Workspace,
    boxes: Vec<ClusterBox>,
    count: usize,
    box_publisher: BoxPublisher,
}

impl Cluster {
    /// A clusterer with room for `params.max_clusters` boxes per frame, and its box topic.
    pub fn new(stage: &Stage<'_>, params: &ClusterParams) -> anyhow::Result<Self> {
        let spec = lidarflow_node::spec::boxes(stage.graph, stage.node.id);
        let box_publisher = BoxPublisher::create(&stage.bus, &spec, u32::from(stage.node.id))?;
        Ok(Self {
            method: params.method,
            fit: params.box_fit,
            workspace: lidarflow_cluster::Workspace::new(),
            boxes: vec![ClusterBox::default(); params.max_clusters],
            count: 0,
            box_publisher,
        })
    }
}

impl Transform for Cluster {
    /// Clusters one frame into the loaned output and publishes its boxes (the SDK sends
    /// the points after them).
    fn process(
        &mut self,
        ctx: &mut Context,
        input: &Frame,
        output: &mut Output<'_>,
    ) -> Result<(), BoxError> {
        let points = input.points();
        let r = lidarflow_cluster::cluster(
            &self.method,
            self.fit,
            points,
            output.spare_mut(),
            &mut self.boxes,
            &mut self.workspace,
        )?;
        output.commit(points.len());
        self.count = r.clusters;
        if r.truncated_clusters > 0 {
            ctx.log_limited(&format_args!(
                "frame {}: {} more clusters than max_clusters ({}); the smallest were dropped",
                input.header().sequence,
                r.truncated_clusters,
                self.boxes.len()
            ));
        }
        // A box frame that cannot be sent is a failure of this frame's boxes only: its
        // points still go out.
        if let Err(e) = self.box_publisher.publish_slice(
            input.header(),
            ctx.received_ns(),
            &self.boxes[..self.count],
        ) {
            ctx.frame_failed(&format_args!("boxes: {e}"));
        }
        Ok(())
    }
}

/// Runs a `cluster` node (its registry entry).
pub(crate) fn start(stage: &mut Stage<'_>) -> anyhow::Result<()> {
    let cluster = Cluster::new(stage, stage.params::<ClusterParams>()?)?;
    Ok(lidarflow_node::run_transform(stage.as_mut(), cluster)?)
}
