//! Node kinds: one module per kind, one `match` arm here. A new kind adds its
//! parameter struct to the graph crate, a module here, and an arm below.

mod bridge;
mod file;
mod foxglove;
mod mapper;
mod mcap;
pub mod ouster;
mod passthrough;
mod record;
mod ros2;
mod sources;
mod stages;
mod synthetic;
pub mod velodyne;

use lidarflow_bus::{Frame, FramePublisher};
use lidarflow_graph::NodeKind;

use crate::node::Stage;

/// Runs the node's kind until it ends or a signal stops it.
pub fn run(stage: &mut Stage<'_>) -> anyhow::Result<()> {
    match &stage.node.kind {
        NodeKind::Synthetic(params) => synthetic::run(stage, params),
        NodeKind::File(params) => file::run(stage, params),
        NodeKind::Passthrough(params) => {
            let publisher = stage.publisher()?;
            let mut handler = passthrough::Passthrough::new(params, publisher);
            consume(stage, |stage, frame, received_ns| {
                handler.handle(stage, frame, received_ns)
            })
        }
        NodeKind::Velodyne(params) => velodyne::run(stage, params),
        NodeKind::Ouster(params) => ouster::run(stage, params),
        NodeKind::Filter(params) => {
            let mut handler = stages::Filter::new(params, stage.publisher()?);
            consume(stage, |stage, frame, received_ns| {
                handler.handle(stage, frame, received_ns)
            })
        }
        NodeKind::Ground(params) => {
            let mut handler = stages::Ground::new(params, stage.publisher()?);
            consume(stage, |stage, frame, received_ns| {
                handler.handle(stage, frame, received_ns)
            })
        }
        NodeKind::Cluster(params) => {
            let publisher = stage.publisher()?;
            let mut handler = stages::Cluster::new(stage, params, publisher)?;
            consume(stage, |stage, frame, received_ns| {
                handler.handle(stage, frame, received_ns)
            })
        }
        NodeKind::Mapper(params) => {
            let publisher = stage.publisher()?;
            let mut handler = mapper::Mapper::new(stage, params, publisher)?;
            consume(stage, |stage, frame, received_ns| {
                handler.handle(stage, frame, received_ns)
            })?;
            handler.save_map(stage);
            Ok(())
        }
        NodeKind::Foxglove(params) => {
            let mut handler = foxglove::Foxglove::new(stage, params)?;
            consume(stage, |stage, frame, received_ns| {
                handler.handle(stage, frame, received_ns)
            })
        }
        NodeKind::Mcap(params) => {
            let mut handler = mcap::Mcap::new(stage, params)?;
            let consumed = consume(stage, |stage, frame, received_ns| {
                handler.handle(stage, frame, received_ns)
            });
            // Whatever ended the loop, what was recorded becomes a whole file.
            handler.finish(stage);
            consumed
        }
        NodeKind::Record(params) => {
            let mut handler = record::Record::new(stage, params)?;
            consume(stage, |stage, frame, received_ns| {
                handler.handle(stage, frame, received_ns)
            })
        }
        NodeKind::Ros2(params) => {
            let mut handler = ros2::Ros2::new(stage, params)?;
            consume(stage, |stage, frame, received_ns| {
                handler.handle(stage, frame, received_ns)
            })
        }
        NodeKind::BridgeOut(params) => {
            let mut handler = bridge::BridgeOut::new(stage, params)?;
            consume(stage, |stage, frame, received_ns| {
                handler.handle(stage, frame, received_ns)
            })
        }
        NodeKind::BridgeIn(params) => bridge::run(stage, params),
        // `node::run_node` replaces the process with the program before this.
        NodeKind::Exec(_) => anyhow::bail!("an `exec` node runs its own program"),
    }
}

/// The SDK's consumer loop, for a built-in stage.
fn consume(
    stage: &mut Stage<'_>,
    handle: impl FnMut(&mut Stage<'_>, &Frame, u64),
) -> anyhow::Result<()> {
    Ok(lidarflow_node::consume(stage, handle)?)
}

/// Publishes `frame`'s points unchanged through `publisher`, recording the outcome.
fn forward(stage: &mut Stage<'_>, publisher: &FramePublisher, frame: &Frame, received_ns: u64) {
    match publisher.publish_slice(frame.header(), received_ns, frame.points()) {
        Ok(sent) => {
            let done = sent.last_stamp().map_or(received_ns, |s| s.published_ns);
            stage.frame_done(received_ns, done, sent.source_complete_ns);
        }
        Err(e) => stage.frame_failed(&e),
    }
}
