//! The built-in node kinds of lidarflow: one folder per kind, each its parameters, their check and description, and its stage on the node SDK.
//!
//! Each kind's folder holds its parameters (`params.rs`: the serde struct of its table,
//! its checks with line-and-column problems through `lidarflow_graph::read::Check`, its
//! `lidarflow check` description, and its `KIND` for the graph) and its stage, which runs on `lidarflow-node`'s [`Context`]. [`BUILTINS`] is
//! the registry: the graph reads a file with [`kinds`] ([`parse`], [`load`]) and
//! `lidarflow node` runs a node with [`run`]. A new kind is a folder and one line there.
//!
//! `bridge/` holds both ends of a bridge (`bridge_out`, `bridge_in`): one Zenoh session
//! setup, one endpoint syntax (which `ros2` opens too) and one wire format; `sources/`
//! and `udp.rs` are the packet inputs the two sensor kinds (`velodyne`, `ouster`) share;
//! `read.rs` the value readers several kinds' tables share.

pub mod bag;
pub mod bridge;
pub mod cluster;
pub mod exec;
pub mod file;
pub mod filter;
pub mod foxglove;
pub mod ground;
pub mod mapper;
pub mod mcap;
pub mod merge;
pub mod ouster;
pub mod passthrough;
mod read;
pub mod record;
pub mod ros2;
pub mod ros2_in;
pub mod sources;
pub mod synthetic;
pub mod udp;
pub mod velodyne;

use std::ops::{Deref, DerefMut};

use std::path::Path;
use std::sync::LazyLock;

use anyhow::anyhow;
use lidarflow_graph::{Diagnostics, Graph, KindDef, KindParams, LoadError, Node};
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

    /// This node's parameters, as its kind's type `T`.
    pub fn params<T: KindParams>(&self) -> anyhow::Result<&'g T> {
        self.node.kind.get::<T>().ok_or_else(|| {
            anyhow!(
                "node `{}` (kind {}) has no {} parameters",
                self.node.name,
                self.node.kind.name(),
                std::any::type_name::<T>()
            )
        })
    }

    /// The name of the node this one reads (its own name for a source): what a sink
    /// names its topics after.
    pub fn input_name(&self) -> &'g str {
        let name = self
            .node
            .input()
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

/// A built-in kind: how the graph file reads its table, and how its node runs.
#[derive(Clone, Copy)]
pub struct Builtin {
    /// Its name, keys and table reader, for the graph.
    pub def: KindDef,
    /// Runs its node until it ends or a signal stops it.
    pub run: fn(&mut Stage<'_>) -> anyhow::Result<()>,
}

/// Every built-in kind. A new kind is its folder (`params.rs` with its `KIND`, and
/// its stage) and one line here.
pub static BUILTINS: &[Builtin] = &[
    Builtin {
        def: synthetic::KIND,
        run: synthetic::start,
    },
    Builtin {
        def: passthrough::KIND,
        run: passthrough::start,
    },
    Builtin {
        def: record::KIND,
        run: record::start,
    },
    Builtin {
        def: velodyne::KIND,
        run: velodyne::start,
    },
    Builtin {
        def: ouster::KIND,
        run: ouster::start,
    },
    Builtin {
        def: filter::KIND,
        run: filter::start,
    },
    Builtin {
        def: ground::KIND,
        run: ground::start,
    },
    Builtin {
        def: cluster::KIND,
        run: cluster::start,
    },
    Builtin {
        def: mapper::KIND,
        run: mapper::start,
    },
    Builtin {
        def: file::KIND,
        run: file::start,
    },
    Builtin {
        def: bag::KIND,
        run: bag::start,
    },
    Builtin {
        def: foxglove::KIND,
        run: foxglove::start,
    },
    Builtin {
        def: mcap::KIND,
        run: mcap::start,
    },
    Builtin {
        def: ros2::KIND,
        run: ros2::start,
    },
    Builtin {
        def: ros2_in::KIND,
        run: ros2_in::start,
    },
    Builtin {
        def: bridge::BRIDGE_OUT,
        run: bridge::start_out,
    },
    Builtin {
        def: bridge::BRIDGE_IN,
        run: bridge::start_in,
    },
    Builtin {
        def: merge::KIND,
        run: merge::start,
    },
    Builtin {
        def: exec::KIND,
        run: exec::start,
    },
];

static DEFS: LazyLock<Vec<KindDef>> = LazyLock::new(|| BUILTINS.iter().map(|b| b.def).collect());

/// The built-in kinds as the graph reads them (for [`lidarflow_graph::parse_with`]).
pub fn kinds() -> &'static [KindDef] {
    &DEFS
}

/// Parses and validates a graph file's text whose nodes are built-in kinds (see
/// [`lidarflow_graph::parse_with`]).
pub fn parse(text: &str, origin: &Path) -> Result<Graph, Diagnostics> {
    lidarflow_graph::parse_with(text, origin, kinds())
}

/// Reads the graph file at `path` and validates it (see [`parse`]).
pub fn load(path: &Path) -> Result<Graph, LoadError> {
    lidarflow_graph::load_with(path, kinds())
}

/// Runs the node's kind until it ends or a signal stops it.
pub fn run(stage: &mut Stage<'_>) -> anyhow::Result<()> {
    let name = stage.node.kind.name();
    let builtin = BUILTINS
        .iter()
        .find(|b| b.def.name == name)
        .ok_or_else(|| anyhow!("`{name}` is not a built-in kind"))?;
    (builtin.run)(stage)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_reference_lists_every_kind() {
        let reference = include_str!("../../../graphs/README.md");
        let row = reference
            .lines()
            .find(|l| l.starts_with("| `kind` |"))
            .unwrap_or_default();
        for builtin in BUILTINS {
            let kind = builtin.def.name;
            assert!(
                row.contains(&format!("`{kind}`")),
                "graphs/README.md's kind row lacks `{kind}`"
            );
        }
    }

    #[test]
    fn every_kind_is_registered_once() {
        let mut names: Vec<&str> = BUILTINS.iter().map(|b| b.def.name).collect();
        names.sort_unstable();
        let before = names.len();
        names.dedup();
        assert_eq!(names.len(), before, "a kind registered twice");
        assert_eq!(kinds().len(), BUILTINS.len());
    }
}
