//! The built-in node kinds of lidarflow: one folder per kind, each its stage on the node SDK.
//!
//! Each stage runs on `lidarflow-node`'s [`Context`]; the registry, [`run`], picks one by
//! the graph's kind.
//!
//! A new kind adds its folder here and its arm in [`run`] (its parameters still live in
//! the graph crate, `crates/graph/src/`, with their checks and `lidarflow check`'s
//! description). `bridge/` holds both ends of a bridge (`bridge_out`, `bridge_in`): one
//! Zenoh session setup and one wire format; `sources.rs` and `udp.rs` are the packet
//! inputs the two sensor kinds (`velodyne`, `ouster`) share.

mod bridge;
mod cluster;
mod file;
mod filter;
mod foxglove;
mod ground;
mod mapper;
mod mcap;
pub mod ouster;
mod passthrough;
mod record;
mod ros2;
mod sources;
mod synthetic;
pub mod udp;
pub mod velodyne;

use std::ops::{Deref, DerefMut};

use lidarflow_bus::{Frame, FramePublisher};
use lidarflow_cloud::{FrameHeader, Point};
use lidarflow_graph::{Graph, Node, NodeKind};
use lidarflow_node::Context;

/// A built-in node at work: the SDK's [`Context`] plus the whole graph, which the
/// built-in kinds read their parameters (and their neighbours') from.
pub struct Stage<'g> {
    /// The validated graph.
    pub graph: &'g Graph,
    /// This node.
    pub node: &'g Node,
    ctx: Context,
}

impl<'g> Stage<'g> {
    /// Node `node` of `graph`, on its opened context.
    pub fn new(graph: &'g Graph, node: &'g Node, ctx: Context) -> Self {
        Self { graph, node, ctx }
    }

    /// The name of the node this one reads (its own name for a source): what a sink
    /// names its topics after.
    pub fn input_name(&self) -> &'g str {
        let name = self
            .node
            .input
            .map(|id| &self.graph.nodes[usize::from(id)].name);
        name.unwrap_or(&self.node.name).as_str()
    }
}

impl Deref for Stage<'_> {
    type Target = Context;
    fn deref(&self) -> &Context {
        &self.ctx
    }
}

impl DerefMut for Stage<'_> {
    fn deref_mut(&mut self) -> &mut Context {
        &mut self.ctx
    }
}

impl AsMut<Context> for Stage<'_> {
    fn as_mut(&mut self) -> &mut Context {
        &mut self.ctx
    }
}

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
            let mut handler = filter::Filter::new(params, stage.publisher()?);
            consume(stage, |stage, frame, received_ns| {
                handler.handle(stage, frame, received_ns)
            })
        }
        NodeKind::Ground(params) => {
            let mut handler = ground::Ground::new(params, stage.publisher()?);
            consume(stage, |stage, frame, received_ns| {
                handler.handle(stage, frame, received_ns)
            })
        }
        NodeKind::Cluster(params) => {
            let publisher = stage.publisher()?;
            let mut handler = cluster::Cluster::new(stage, params, publisher)?;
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
        // `lidarflow node` replaces the process with the program before this.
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

/// Loans an output frame, lets `compute` write it from the input's points, and sends
/// it with `header` (the input's, possibly amended by `compute`).
pub(crate) fn publish_computed<E: std::fmt::Display>(
    stage: &mut Stage<'_>,
    publisher: &FramePublisher,
    frame: &Frame,
    received_ns: u64,
    compute: impl FnOnce(&[Point], &mut [Point], &mut FrameHeader) -> Result<usize, E>,
) -> Option<FrameHeader> {
    let mut writer = match publisher.loan_frame() {
        Ok(writer) => writer,
        Err(e) => {
            stage.frame_failed(&e);
            return None;
        }
    };
    let mut header = *frame.header();
    if let Err(e) = writer.fill(|out| compute(frame.points(), out, &mut header)) {
        stage.frame_failed(&format_args!("frame {}: {e}", header.sequence));
        return None;
    }
    match writer.send(&header, received_ns) {
        Ok(sent) => {
            let done = sent.last_stamp().map_or(received_ns, |s| s.published_ns);
            stage.frame_done(received_ns, done, sent.source_complete_ns);
            Some(sent)
        }
        Err(e) => {
            stage.frame_failed(&e);
            None
        }
    }
}
