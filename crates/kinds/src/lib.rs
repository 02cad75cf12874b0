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
//!
//! Cargo features choose the kinds a build runs (all by default): `viewer` (`foxglove`,
//! `mcap`), `zenoh` (`ros2`, `ros2_in`, `bridge_out`, `bridge_in`) and `rosbag` (the
//! storage formats of `bag` and `bag://`). A kind left out keeps its parameters, but
//! its registry entry reports, at `lidarflow check`, the feature that brings it.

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
    #[cfg(feature = "viewer")]
    Builtin {
        def: foxglove::KIND,
        run: foxglove::start,
    },
    #[cfg(not(feature = "viewer"))]
    left_out::<VIEWER>(foxglove::KIND),
    #[cfg(feature = "viewer")]
    Builtin {
        def: mcap::KIND,
        run: mcap::start,
    },
    #[cfg(not(feature = "viewer"))]
    left_out::<VIEWER>(mcap::KIND),
    #[cfg(feature = "zenoh")]
    Builtin {
        def: ros2::KIND,
        run: ros2::start,
    },
    #[cfg(not(feature = "zenoh"))]
    left_out::<ZENOH>(ros2::KIND),
    #[cfg(feature = "zenoh")]
    Builtin {
        def: ros2_in::KIND,
        run: ros2_in::start,
    },
    #[cfg(not(feature = "zenoh"))]
    left_out::<ZENOH>(ros2_in::KIND),
    #[cfg(feature = "zenoh")]
    Builtin {
        def: bridge::BRIDGE_OUT,
        run: bridge::start_out,
    },
    #[cfg(not(feature = "zenoh"))]
    left_out::<ZENOH>(bridge::BRIDGE_OUT),
    #[cfg(feature = "zenoh")]
    Builtin {
        def: bridge::BRIDGE_IN,
        run: bridge::start_in,
    },
    #[cfg(not(feature = "zenoh"))]
    left_out::<ZENOH>(bridge::BRIDGE_IN),
    Builtin {
        def: merge::KIND,
        run: merge::start,
    },
    Builtin {
        def: exec::KIND,
        run: exec::start,
    },
];

/// The cargo features that bring kinds, by index (for [`left_out`]).
const FEATURES: &[&str] = &["viewer", "zenoh"];
#[cfg_attr(feature = "viewer", allow(dead_code))]
const VIEWER: usize = 0;
#[cfg_attr(feature = "zenoh", allow(dead_code))]
const ZENOH: usize = 1;

/// The registry entry of a kind this build leaves out: the graph still knows its name
/// and keys, and reports at its node that feature `FEATURES[F]` brings it.
#[cfg_attr(all(feature = "viewer", feature = "zenoh"), allow(dead_code))]
const fn left_out<const F: usize>(def: KindDef) -> Builtin {
    Builtin {
        def: KindDef {
            name: def.name,
            keys: def.keys,
            read: read_left_out::<F>,
        },
        run: run_left_out::<F>,
    }
}

/// [`KindDef::read`] of a kind left out of this build: one problem at its node.
#[cfg_attr(all(feature = "viewer", feature = "zenoh"), allow(dead_code))]
fn read_left_out<const F: usize>(
    checker: &mut lidarflow_graph::read::Checker<'_>,
    table: &mut lidarflow_graph::NodeTable<'_, '_, '_>,
) -> Option<std::sync::Arc<dyn KindParams>> {
    let keys: Vec<String> = table
        .entries
        .all()
        .map(|(k, _)| k.get_ref().to_string())
        .collect();
    for key in keys {
        table.entries.take(&key);
    }
    checker.error(table.name_span.start, not_built::<F>(table.name));
    None
}

/// Never runs: the graph refuses a node of a kind left out; said again all the same.
#[cfg_attr(all(feature = "viewer", feature = "zenoh"), allow(dead_code))]
fn run_left_out<const F: usize>(stage: &mut Stage<'_>) -> anyhow::Result<()> {
    Err(anyhow!(not_built::<F>(&stage.node.name)))
}

/// Why node `name`'s kind cannot run in this build, and how to get a build that can.
#[cfg_attr(all(feature = "viewer", feature = "zenoh"), allow(dead_code))]
fn not_built<const F: usize>(name: &str) -> String {
    let feature = FEATURES[F];
    format!(
        "node `{name}`'s kind is not in this build of lidarflow: it comes with the \
         `{feature}` feature, which this build leaves out (rebuild with the default \
         features, or add `--features {feature}`)"
    )
}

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
#[allow(clippy::expect_used)]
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
    fn a_kind_left_out_of_the_build_is_refused_at_its_node_naming_its_feature() {
        let defs: Vec<KindDef> = kinds()
            .iter()
            .map(|d| match d.name {
                "ros2" => left_out::<ZENOH>(ros2::KIND).def,
                _ => *d,
            })
            .collect();
        let text = "name = \"g\"\n[nodes.lidar]\nkind = \"synthetic\"\n\
                    [nodes.out]\nkind = \"ros2\"\ninput = \"lidar\"\ntopic = \"/x\"\n";
        let problems = lidarflow_graph::parse_with(text, Path::new("g.toml"), &defs)
            .expect_err("a kind left out must be refused")
            .to_string();
        assert!(
            problems.contains("node `out`'s kind is not in this build")
                && problems.contains("--features zenoh")
                && problems.contains("g.toml:4:"),
            "{problems}"
        );
        // Its own keys are not reported as unknown on top of that.
        assert!(!problems.contains("topic"), "{problems}");
        // The same graph with the kind built reads cleanly.
        assert!(lidarflow_graph::parse_with(text, Path::new("g.toml"), kinds()).is_ok());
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
