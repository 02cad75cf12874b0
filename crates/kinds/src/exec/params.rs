//! `kind = "exec"`: a program of the user's own, built on the node SDK, as a node.
//!
//! The graph checks what the launcher needs (the command, what the node publishes, how
//! large its frames can be); every other key of the node's table is the program's own
//! parameter, which the program reads and checks itself when it starts
//! (`lidarflow_node::NodeSpec::params`), with the same line-and-column messages.

use std::os::unix::fs::PermissionsExt;
use std::path::{Path, PathBuf};
use std::sync::Arc;

use lidarflow_graph::read::{Checker, DataKind, Entries, KindDef, KindParams, NodeTable, Value};
use toml::de::DeValue;

use crate::read::Reader;

pub use lidarflow_graph::EXEC_KEYS;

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

impl Reader<'_, '_> {
    /// Reads an `exec` node's own keys; the rest of its table is left to the program.
    pub(crate) fn exec(
        &mut self,
        entries: &mut Entries<'_, '_>,
        name: &str,
        key_at: usize,
        reads: bool,
        base_dir: &Path,
    ) -> Option<ExecParams> {
        let at = format!("in node `{name}`");
        let command = match entries.take("command") {
            None => {
                self.error(
                    key_at,
                    format!(
                        "node `{name}` (kind exec) has no `command`; add `command = \
                         [\"path/to/program\", \"arg\", ...]` (relative to the graph file)"
                    ),
                );
                None
            }
            Some((_, value)) => self.command(value, &at, base_dir),
        };
        let publishes = match entries.take("publishes") {
            None => None,
            Some((_, value)) => match value.get_ref() {
                DeValue::String(s) if s.as_ref() == "points" => Some(DataKind::Points),
                _ => {
                    let found = self.found(value);
                    self.error(
                        value.span().start,
                        format!(
                            "`publishes` {at} must be \"points\" (leave it out for a sink), \
                             found {found}"
                        ),
                    );
                    None
                }
            },
        };
        let max_points = entries.take("max_points").and_then(|(_, value)| {
            let n = self.integer(
                value,
                &format!("`max_points` {at}"),
                1..=MAX_EXEC_POINTS as i128,
                "points",
            )?;
            usize::try_from(n).ok()
        });
        if !reads && publishes.is_some() && max_points.is_none() {
            self.error(
                key_at,
                format!(
                    "node `{name}` (kind exec) is a source: add `max_points = N`, the most \
                     points one of its frames carries (its shared memory is sized for it)"
                ),
            );
        }
        if !reads && publishes.is_none() {
            self.error(
                key_at,
                format!(
                    "node `{name}` (kind exec) has neither `input` nor `publishes`: give it \
                     an `input` to read, or `publishes = \"points\"` for a source"
                ),
            );
        }
        Some(ExecParams {
            command: command?,
            publishes,
            reads,
            max_points,
        })
    }

    /// `command = ["program", "arg", ...]`, the program checked to be executable.
    pub(crate) fn command(
        &mut self,
        value: &Value<'_>,
        at: &str,
        base_dir: &Path,
    ) -> Option<Vec<String>> {
        let DeValue::Array(items) = value.get_ref() else {
            let found = self.found(value);
            self.error(
                value.span().start,
                format!("`command` {at} must be an array of strings, `[\"program\", \"arg\"]`, found {found}"),
            );
            return None;
        };
        let mut words = Vec::with_capacity(items.len());
        for item in items.iter() {
            match item.get_ref() {
                DeValue::String(s) => words.push(s.to_string()),
                _ => {
                    let found = self.found(item);
                    self.error(
                        item.span().start,
                        format!("`command` {at} must hold strings only, found {found}"),
                    );
                    return None;
                }
            }
        }
        let Some(program) = words.first_mut() else {
            self.error(
                value.span().start,
                format!("`command` {at} is empty; its first word is the program to run"),
            );
            return None;
        };
        if program.contains('/') {
            let path = base_dir.join(&*program);
            if !self.path_fits(value, &format!("the program of `command` {at}"), &path) {
                return None;
            }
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
                self.error(
                    value.span().start,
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
            self.error(
                value.span().start,
                format!(
                    "the program of `command` {at}, `{program}`, is not in PATH (a program \
                     next to the graph file is written `./{program}`)"
                ),
            );
            return None;
        }
        Some(words)
    }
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

/// The `exec` kind, for the registry.
pub const KIND: KindDef = KindDef {
    name: "exec",
    keys: || EXEC_KEYS.to_vec(),
    read,
};

fn read(c: &mut Checker<'_>, t: &mut NodeTable<'_, '_, '_>) -> Option<Arc<dyn KindParams>> {
    let exec = Reader(c).exec(t.entries, t.name, t.name_span.start, t.reads, t.base_dir);
    // The rest of the table is the program's: it checks its keys itself.
    let program_keys: Vec<String> = t
        .entries
        .unread()
        .map(|(k, _)| k.get_ref().to_string())
        .collect();
    for key in &program_keys {
        t.entries.take(key);
    }
    Some(Arc::new(exec?))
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
