//! Node kinds as the graph sees them: a name, the keys of its table, a reader of that
//! table, and what the read parameters tell the graph (the data read and published, a
//! source's frame size, the description `lidarflow check` prints).
//!
//! The graph crate defines no kind itself: the built-in kinds are `lidarflow-kinds`, one
//! folder each, and hand their [`KindDef`]s to [`crate::parse_with`]. So the graph file
//! format (edges, budgets, restarts, every problem with its line and column) knows no
//! algorithm or driver, and a new kind is a folder plus one registry line.

use std::any::Any;
use std::fmt;
use std::ops::Range;
use std::path::Path;
use std::sync::Arc;

use crate::validate::{Checker, Entries};
use crate::DataKind;

/// What a kind's parameters tell the graph and the launcher about its node.
pub trait KindParams: Any + fmt::Debug + Send + Sync {
    /// The data the node reads; `None` for a source.
    fn consumes(&self) -> Option<DataKind>;
    /// The data the node publishes; `None` for a sink.
    fn produces(&self) -> Option<DataKind>;
    /// True for a kind that reads several inputs (`inputs = ["a", "b"]`, a merge);
    /// every other consumer reads exactly one (`input = "a"`).
    fn reads_several(&self) -> bool {
        false
    }
    /// A source's most points per frame, which sizes the frames of its whole chain;
    /// `None` carries the input's size (a stage that writes at most what it reads).
    fn frame_capacity(&self) -> Option<usize> {
        None
    }
    /// True for a source replaying as fast as the graph takes it (`speed = "max"`).
    fn replays_at_max(&self) -> bool {
        false
    }
    /// The frames per second the source produces, when it knows (`profile`'s rate).
    fn rate_hz(&self) -> Option<f64> {
        None
    }
    /// The most boxes a frame's box side topic holds, for a node that publishes one.
    fn max_boxes(&self) -> Option<usize> {
        None
    }
    /// True for a node that publishes one pose per frame on a side topic.
    fn publishes_poses(&self) -> bool {
        false
    }
    /// `key = value` pairs of its parameters (defaults filled in), for `lidarflow check`.
    fn describe(&self) -> Vec<(&'static str, String)>;
}

/// A node's table being read by its kind: the entries, and where the node is.
pub struct NodeTable<'t, 'a, 'i> {
    /// The table's entries; a kind takes each key it knows, the rest are reported.
    pub entries: &'t mut Entries<'a, 'i>,
    /// The node's name.
    pub name: &'t str,
    /// Where the node's name is written (`[nodes.NAME]`): problems of a missing key.
    pub name_span: Range<usize>,
    /// The folder relative paths are resolved against.
    pub base_dir: &'t Path,
    /// True when the table sets `input` or `inputs` (the node reads another).
    pub reads: bool,
}

impl NodeTable<'_, '_, '_> {
    /// "in node `NAME`", the place messages name.
    pub fn at(&self) -> String {
        format!("in node `{}`", self.name)
    }
}

/// Reads a kind's parameters from its node's table, reporting problems to the checker;
/// `None` when they are too broken to describe the node (each problem was reported).
pub type ReadParams =
    fn(&mut Checker<'_>, &mut NodeTable<'_, '_, '_>) -> Option<Arc<dyn KindParams>>;

/// One node kind, as the graph file spells and reads it.
#[derive(Clone, Copy)]
pub struct KindDef {
    /// `kind = "NAME"`.
    pub name: &'static str,
    /// The kind's own keys (besides the common ones): for "did you mean" hints.
    pub keys: fn() -> Vec<&'static str>,
    /// Reads the node's table.
    pub read: ReadParams,
}

impl KindDef {
    /// The registry entry of kind `K`, whose table is read with serde through
    /// [`crate::read::Check`].
    pub const fn of<K: crate::check::Kind>() -> KindDef {
        KindDef {
            name: K::NAME,
            keys: K::keys,
            read: read_kind::<K>,
        }
    }
}

/// [`KindDef::read`] of a [`crate::check::Kind`].
fn read_kind<K: crate::check::Kind>(
    checker: &mut Checker<'_>,
    table: &mut NodeTable<'_, '_, '_>,
) -> Option<Arc<dyn KindParams>> {
    let mut check = crate::check::Check::new(checker, table);
    let params = K::read(&mut check);
    check.finish();
    params.map(|p| Arc::new(p) as Arc<dyn KindParams>)
}

impl fmt::Debug for KindDef {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.debug_struct("KindDef").field("name", &self.name).finish()
    }
}

/// A node's kind with its parameters.
#[derive(Clone)]
pub struct NodeKind {
    name: &'static str,
    params: Arc<dyn KindParams>,
}

impl NodeKind {
    /// Kind `name` with `params` (what a [`KindDef`]'s reader returns).
    pub fn new(name: &'static str, params: Arc<dyn KindParams>) -> Self {
        NodeKind { name, params }
    }

    /// The kind's spelling in a graph file.
    pub fn name(&self) -> &'static str {
        self.name
    }

    /// The parameters, as the graph sees them.
    pub fn params(&self) -> &dyn KindParams {
        self.params.as_ref()
    }

    /// The parameters as the kind's own type, if it is `T`.
    pub fn get<T: KindParams>(&self) -> Option<&T> {
        let any: &dyn Any = self.params.as_ref();
        any.downcast_ref()
    }

    /// The data the kind reads; `None` for a source.
    pub fn consumes(&self) -> Option<DataKind> {
        self.params.consumes()
    }

    /// The data the kind publishes; `None` for a sink.
    pub fn produces(&self) -> Option<DataKind> {
        self.params.produces()
    }

    /// True for a kind that reads several inputs (see [`KindParams::reads_several`]).
    pub fn reads_several(&self) -> bool {
        self.params.reads_several()
    }
}

impl fmt::Debug for NodeKind {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{} {:?}", self.name, self.params)
    }
}
