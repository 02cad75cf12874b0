//! `cluster`: obstacle clusters (`lidarflow-cluster`): cluster ids written into the
//! loaned output frame, a box per cluster on a side topic.

mod params;
pub use params::*;

use lidarflow_bus::{BoxPublisher, Frame, FramePublisher};
use lidarflow_cloud::ClusterBox;

use crate::Stage;

/// A `cluster` node: points with cluster ids on its points topic, boxes on its box
/// topic (sent first, so a consumer of both finds a frame's boxes when its points come).
pub struct Cluster {
    method: lidarflow_cluster::Method,
    fit: lidarflow_cluster::BoxFit,
    workspace: lidarflow_cluster::Workspace,
    boxes: Vec<ClusterBox>,
    count: usize,
    publisher: FramePublisher,
    box_publisher: BoxPublisher,
}

impl Cluster {
    /// A clusterer with room for `params.max_clusters` boxes per frame.
    pub fn new(
        stage: &Stage<'_>,
        params: &ClusterParams,
        publisher: FramePublisher,
    ) -> anyhow::Result<Self> {
        let spec = lidarflow_node::spec::boxes(stage.graph, stage.node.id);
        let box_publisher = BoxPublisher::create(&stage.bus, &spec, u32::from(stage.node.id))?;
        Ok(Self {
            method: params.method,
            fit: params.box_fit,
            workspace: lidarflow_cluster::Workspace::new(),
            boxes: vec![ClusterBox::default(); params.max_clusters],
            count: 0,
            publisher,
            box_publisher,
        })
    }

    /// Clusters one frame, publishes its boxes, then its points.
    pub fn handle(&mut self, stage: &mut Stage<'_>, frame: &Frame, received_ns: u64) {
        let mut writer = match self.publisher.loan_frame() {
            Ok(writer) => writer,
            Err(e) => {
                stage.frame_failed(&e);
                return;
            }
        };
        let (method, fit, ws, boxes) =
            (&self.method, self.fit, &mut self.workspace, &mut self.boxes);
        let mut result = None;
        let filled = writer.fill(|out| {
            let r = lidarflow_cluster::cluster(method, fit, frame.points(), out, boxes, ws)?;
            result = Some(r);
            Ok::<_, lidarflow_cluster::ClusterError>(frame.points().len())
        });
        if let Err(e) = filled {
            stage.frame_failed(&format_args!("frame {}: {e}", frame.header().sequence));
            return;
        }
        self.count = result.map_or(0, |r| r.clusters);
        if let Some(r) = result.filter(|r| r.truncated_clusters > 0) {
            stage.log_limited(&format_args!(
                "frame {}: {} more clusters than max_clusters ({}); the smallest were dropped",
                frame.header().sequence,
                r.truncated_clusters,
                self.boxes.len()
            ));
        }
        if let Err(e) =
            self.box_publisher
                .publish_slice(frame.header(), received_ns, &self.boxes[..self.count])
        {
            stage.frame_failed(&format_args!("boxes: {e}"));
        }
        match writer.send(frame.header(), received_ns) {
            Ok(sent) => {
                let done = sent.last_stamp().map_or(received_ns, |s| s.published_ns);
                stage.frame_done(received_ns, done, sent.source_complete_ns);
            }
            Err(e) => stage.frame_failed(&e),
        }
    }
}

/// Runs a `cluster` node (its registry entry).
pub(crate) fn start(stage: &mut Stage<'_>) -> anyhow::Result<()> {
    let params = stage.params::<ClusterParams>()?;
    let publisher = stage.publisher()?;
    let mut handler = Cluster::new(stage, params, publisher)?;
    crate::consume(stage, |stage, frame, received_ns| {
        handler.handle(stage, frame, received_ns)
    })
}
