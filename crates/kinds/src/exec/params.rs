//! `kind = "exec"`: a program of the user's own, built on the node SDK, as a node.
//!
//! The graph checks what the launcher needs (the command, what the node publishes, how
//! large its frames can be); every other key of the node's table is the program's own
//! parameter, which the program reads and checks itself when it starts
//! (`lidarflow_node::NodeSpec::params`), with the same line-and-column messages.

use std::os::unix::fs::PermissionsExt;
use std::path::{Path, PathBuf};
use std::sync::Arc;

use lidarflow_graph::read::{
    fields, Check, Checker, DataKind, Kind, KindDef, KindParams, NodeTable,
};
use serde::Deserialize;
use toml::de::DeValue;

/// The most points one frame of an `exec` source may carry (as a `file` source's
/// frames): 2^26 points are 1.6 GB of shared memory per buffered frame.
pub const MAX_EXEC_POINTS: usize = 1 << 26;

/// What a graph says of an `exec` node.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct ExecParams {
    /// The program and its arguments; the program resolved against the graph file's
    /// folder when it is a relative path (a bare name is looked up in `PATH`).
    pub command: Vec<String>,
    /// The data the program publishes (`publishes = "points"`); `None` for a sink.
    pub publishes: Option<DataKind>,
    /// Whether the node reads an input (it has `input`); `false` for a source.
    pub reads: bool,
    /// The most points of one output frame: the key, else the input's.
    pub max_points: Option<usize>,
}

/// `key = value` pairs for `lidarflow check`.
pub fn describe(p: &ExecParams) -> Vec<(&'static str, String)> {
    let mut out = vec![
        ("command", format!("{:?}", p.command)),
        (
            "publishes",
            p.publishes
                .map_or_else(|| "nothing".to_string(), |d| d.to_string()),
        ),
    ];
    if let Some(n) = p.max_points {
        out.push(("max_points", n.to_string()));
    }
    out
}

/// An `exec` node's own keys as written, [`lidarflow_graph::EXEC_KEYS`]: the graph
/// checks these, the program the others.
#[derive(Debug, Default, Deserialize)]
#[serde(default, deny_unknown_fields)]
struct ExecTable {
    /// `command`: the program and its arguments.
    command: Option<Vec<String>>,
    /// `publishes`: `"points"`, or nothing for a sink.
    publishes: Option<String>,
    /// `max_points`: a source's most points per frame.
    max_points: Option<i64>,
}

impl Kind for ExecParams {
    const NAME: &'static str = "exec";
    fn keys() -> Vec<&'static str> {
        fields::<ExecTable>()
    }
    /// Reads an `exec` node's own keys (this module's `read` left the others to the program).
    fn read(t: &mut Check<'_, '_, '_, '_>) -> Option<Self> {
        let e: ExecTable = t.read()?;
        let name = t.name;
        let command = if !t.has("command") {
            t.missing(format!(
                "node `{name}` (kind exec) has no `command`; add `command = \
                 [\"path/to/program\", \"arg\", ...]` (relative to the graph file)"
            ));
            None
        } else {
            // Not an array (refused by serde), or items this module's `read` reported.
            let expect = "an array of strings, `[\"program\", \"arg\"]`";
            t.expect("command", expect, true);
            e.command.and_then(|words| command(t, words))
        };
        let publishes_ok = e.publishes.as_deref().is_none_or(|p| p == "points");
        let publishes_ok = t.expect(
            "publishes",
            "\"points\" (leave it out for a sink)",
            publishes_ok,
        );
        let publishes = e
            .publishes
            .filter(|_| publishes_ok)
            .map(|_| DataKind::Points);
        let max_ok = t.integer(
            "max_points",
            e.max_points,
            1..=MAX_EXEC_POINTS as i128,
            "points",
        );
        let max_points = e.max_points.filter(|_| max_ok).map(|n| n as usize);
        if !t.reads && publishes.is_some() && max_points.is_none() {
            t.missing(format!(
                "node `{name}` (kind exec) is a source: add `max_points = N`, the most \
                 points one of its frames carries (its shared memory is sized for it)"
            ));
        }
        if !t.reads && publishes.is_none() {
            t.missing(format!(
                "node `{name}` (kind exec) has neither `input` nor `publishes`: give it \
                 an `input` to read, or `publishes = \"points\"` for a source"
            ));
        }
        Some(ExecParams {
            command: command?,
            publishes,
            reads: t.reads,
            max_points,
        })
    }
}

/// `command = ["program", "arg", ...]` with the program checked to be executable and
/// resolved against the graph file's folder when it is a path; `None` when it is not
/// (reported). This module's `read` has checked that a program path fits Linux's limits.
fn command(t: &mut Check<'_, '_, '_, '_>, mut words: Vec<String>) -> Option<Vec<String>> {
    let at = t.at();
    let Some(program) = words.first_mut() else {
        t.error_at(
            "command",
            format!("`command` {at} is empty; its first word is the program to run"),
        );
        return None;
    };
    if program.contains('/') {
        let path = t.base_dir.join(&*program);
        let problem = match std::fs::metadata(&path) {
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => {
                Some("does not exist".to_string())
            }
            Err(e) => Some(format!("cannot be read: {e}")),
            Ok(m) if !m.is_file() => Some("is not a file".to_string()),
            Ok(m) if m.permissions().mode() & 0o111 == 0 => {
                Some("is not executable (chmod +x?)".to_string())
            }
            Ok(_) => None,
        };
        if let Some(problem) = problem {
            t.error_at(
                "command",
                format!(
                    "the program of `command` {at}, `{}`, {problem}{}",
                    path.display(),
                    build_hint(&path)
                ),
            );
            return None;
        }
        *program = path.display().to_string();
    } else if which(program).is_none() {
        t.error_at(
            "command",
            format!(
                "the program of `command` {at}, `{program}`, is not in PATH (a program \
                 next to the graph file is written `./{program}`)"
            ),
        );
        return None;
    }
    Some(words)
}

/// A hint for a program under a cargo `target/` folder that is not built yet.
fn build_hint(path: &Path) -> &'static str {
    if path.components().any(|c| c.as_os_str() == "target") {
        " (not built yet? `cargo build --release` first)"
    } else {
        ""
    }
}

/// The first executable `name` in `PATH`.
fn which(name: &str) -> Option<PathBuf> {
    let path = std::env::var_os("PATH")?;
    std::env::split_paths(&path)
        .map(|dir| dir.join(name))
        .find(|p| {
            std::fs::metadata(p).is_ok_and(|m| m.is_file() && m.permissions().mode() & 0o111 != 0)
        })
}

/// The `exec` kind, for the registry: read by this module's `read`, which leaves the
/// program's keys to it before [`ExecParams`]'s [`Kind::read`].
pub const KIND: KindDef = KindDef {
    name: ExecParams::NAME,
    keys: ExecParams::keys,
    read,
};

/// Reads an `exec` node's table: every key but the kind's own is the program's, which
/// it checks itself when it starts (`lidarflow_graph::node_params`), so it is marked read
/// here and not reported; `command`'s items are checked here too, as their messages
/// quote the file's text (an item's "found", a program path too long for Linux).
fn read(c: &mut Checker<'_>, t: &mut NodeTable<'_, '_, '_>) -> Option<Arc<dyn KindParams>> {
    let own = ExecParams::keys();
    let program_keys: Vec<String> = t
        .entries
        .unread()
        .map(|(k, _)| k.get_ref().to_string())
        .filter(|k| !own.contains(&k.as_str()))
        .collect();
    for key in &program_keys {
        t.entries.take(key);
    }
    if !command_items_fit(c, t) {
        // Reported: `ExecParams::read` sees the key written but not its value.
        t.entries.take("command");
    }
    (KindDef::of::<ExecParams>().read)(c, t)
}

/// False when `command` is an array holding a non-string, or whose program path is
/// beyond Linux's limits (reported); true otherwise, including when it is no array.
fn command_items_fit(c: &mut Checker<'_>, t: &NodeTable<'_, '_, '_>) -> bool {
    let Some((_, value)) = t.entries.peek("command") else {
        return true;
    };
    let DeValue::Array(items) = value.get_ref() else {
        return true;
    };
    let at = t.at();
    if let Some(item) = items
        .iter()
        .find(|i| !matches!(i.get_ref(), DeValue::String(_)))
    {
        let found = c.found(item);
        c.error(
            item.span().start,
            format!("`command` {at} must hold strings only, found {found}"),
        );
        return false;
    }
    match items.first().map(|i| i.get_ref()) {
        Some(DeValue::String(program)) if program.contains('/') => {
            let what = format!("the program of `command` {at}");
            c.path_fits(value, &what, &t.base_dir.join(program.as_ref()))
        }
        _ => true,
    }
}

impl KindParams for ExecParams {
    fn consumes(&self) -> Option<DataKind> {
        self.reads.then_some(DataKind::Points)
    }
    fn produces(&self) -> Option<DataKind> {
        self.publishes
    }
    fn frame_capacity(&self) -> Option<usize> {
        self.max_points
    }
    fn describe(&self) -> Vec<(&'static str, String)> {
        describe(self)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_graph_leaves_the_keys_exec_reads() {
        // `node_params` leaves these out of the program's parameters.
        assert_eq!(ExecParams::keys(), lidarflow_graph::EXEC_KEYS);
    }
}
