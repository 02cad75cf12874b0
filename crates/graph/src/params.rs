//! A node's own parameters, read with serde from its table of the graph file.
//!
//! A kind declares its parameters as a `#[derive(Deserialize)]` struct with
//! `#[serde(deny_unknown_fields)]`; [`node_params`] deserialises the node's table into
//! it and reports every problem of the table at once, each at its line and column, an
//! unknown key with the closest valid one suggested: serde stops at the first problem,
//! so the table is read again without each key found wrong until it reads cleanly.

use std::ops::Range;
use std::path::Path;

use serde::de::DeserializeOwned;
use toml::de::{DeTable, DeValue};
use toml::Spanned;

use crate::diagnostics::{Diagnostic, Diagnostics, LineIndex};
use crate::suggest::hint;
use crate::LoadError;

/// Keys of an `exec` node the graph reads (its kind is `lidarflow-kinds`'s `exec`); the
/// others are the program's, which [`read_node_params`] leaves to it.
pub const EXEC_KEYS: &[&str] = &["command", "publishes", "max_points"];

/// Keys valid in every node table, whatever its kind: the launcher's, not the kind's.
pub const COMMON_KEYS: &[&str] = &[
    "kind",
    "input",
    "budget_ms",
    "end_to_end_budget_ms",
    "restart",
    "hang_timeout_ms",
    "buffer",
];

/// Reads node `node`'s parameters from the graph file at `path` (see [`node_params`]).
pub fn read_node_params<T: DeserializeOwned>(
    path: &Path,
    node: &str,
    kind_keys: &[&str],
) -> Result<T, LoadError> {
    let text = std::fs::read_to_string(path).map_err(|source| LoadError::Read {
        path: path.to_path_buf(),
        source,
    })?;
    node_params(&text, path, node, kind_keys).map_err(LoadError::Invalid)
}

/// Deserialises node `node`'s table of the graph text into `T`, leaving out the keys
/// every node has ([`COMMON_KEYS`]) and `kind_keys` (ones the graph itself reads, such
/// as an `exec` node's `command`). `origin` names the file in the messages.
pub fn node_params<T: DeserializeOwned>(
    text: &str,
    origin: &Path,
    node: &str,
    kind_keys: &[&str],
) -> Result<T, Diagnostics> {
    let lines = LineIndex::new(text);
    let fail = |found: Vec<(usize, String)>| {
        let mut found = found;
        found.sort_by_key(|(at, _)| *at);
        Diagnostics {
            file: origin.to_path_buf(),
            items: found
                .into_iter()
                .map(|(at, message)| {
                    let (line, column) = lines.line_col(at);
                    Diagnostic {
                        line,
                        column,
                        message: crate::diagnostics::clip_message(&message),
                    }
                })
                .collect(),
        }
    };
    let doc = DeTable::parse(text).map_err(|e| {
        let at = e.span().map_or(0, |s| s.start);
        fail(vec![(at, e.message().to_string())])
    })?;
    let table = find_node(doc.get_ref(), node)
        .ok_or_else(|| fail(vec![(0, format!("the graph has no node `{node}`"))]))?;
    let (span, DeValue::Table(entries)) = (table.span(), table.get_ref()) else {
        return Err(fail(vec![(
            table.span().start,
            format!("node `{node}` must be a table (`[nodes.{node}]`)"),
        )]));
    };
    let mut entries: DeTable<'_> = entries
        .iter()
        .filter(|(k, _)| {
            let k: &str = k.get_ref();
            !COMMON_KEYS.contains(&k) && !kind_keys.contains(&k)
        })
        .map(|(k, v)| (k.clone(), v.clone()))
        .collect();
    let fields = crate::check::fields::<T>();
    let mut found = Vec::new();
    // Each round drops one key found wrong; a table has few keys.
    for _ in 0..=entries.len() {
        let de = toml::de::Deserializer::from(Spanned::new(span.clone(), entries.clone()));
        let error = match T::deserialize(de) {
            Ok(params) if found.is_empty() => return Ok(params),
            Ok(_) => break,
            Err(error) => error,
        };
        let message = error.message();
        let at = error.span().unwrap_or(span.clone());
        let key = entries
            .iter()
            .find(|(k, v)| overlaps(&k.span(), &at) || overlaps(&v.span(), &at))
            .map(|(k, _)| k.clone());
        match key {
            Some(key) => {
                let word: &str = key.get_ref();
                let text = if message.starts_with("unknown field") {
                    let hint = hint(word, &fields, "valid keys are");
                    format!("unknown key `{word}` in node `{node}`{hint}")
                } else {
                    format!("`{word}` in node `{node}`: {message}")
                };
                found.push((key.span().start, text));
                entries = entries
                    .into_iter()
                    .filter(|(k, _)| k.get_ref() != key.get_ref())
                    .collect();
            }
            None => {
                // A missing key dropped above, or suggested for a misspelt one, is no news.
                let dropped_missing = found.iter().any(|(_, m)| {
                    message
                        .strip_prefix("missing field `")
                        .and_then(|rest| rest.split('`').next())
                        .is_some_and(|k| {
                            m.starts_with(&format!("`{k}`"))
                                || m.contains(&format!("did you mean `{k}`?"))
                        })
                });
                if !dropped_missing {
                    let text = match message.strip_prefix("missing field ") {
                        Some(field) => format!("node `{node}` has no {field}; add it to its table"),
                        None => format!("node `{node}`: {message}"),
                    };
                    found.push((span.start, text));
                }
                break;
            }
        }
    }
    Err(fail(found))
}

/// The table `[nodes.<node>]` of a parsed graph file.
fn find_node<'a, 'i>(doc: &'a DeTable<'i>, node: &str) -> Option<&'a Spanned<DeValue<'i>>> {
    let nodes = doc.iter().find(|(k, _)| k.get_ref() == "nodes")?.1;
    let DeValue::Table(nodes) = nodes.get_ref() else {
        return None;
    };
    nodes
        .iter()
        .find(|(k, _)| k.get_ref() == node)
        .map(|(_, v)| v)
}

fn overlaps(a: &Range<usize>, b: &Range<usize>) -> bool {
    a.start <= b.start && b.start < a.end.max(a.start + 1)
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]
    use super::*;

    #[derive(Debug, serde::Deserialize, PartialEq)]
    #[serde(deny_unknown_fields)]
    struct Band {
        min_z_m: f64,
        #[serde(default)]
        max_z_m: Option<f64>,
        #[serde(default)]
        label: String,
    }

    const GRAPH: &str =
        "name = \"g\"\n\n[nodes.band]\nkind = \"exec\"\ncommand = [\"./x\"]\ninput = \"lidar\"\n";

    fn read(extra: &str) -> Result<Band, Diagnostics> {
        let text = format!("{GRAPH}{extra}");
        node_params(&text, Path::new("g.toml"), "band", &["command"])
    }

    #[test]
    fn a_clean_table_reads_with_the_launchers_keys_left_out() {
        let band = read("min_z_m = -1.5\nmax_z_m = 2\n").unwrap();
        assert_eq!(
            band,
            Band {
                min_z_m: -1.5,
                max_z_m: Some(2.0),
                label: String::new()
            }
        );
    }

    #[test]
    fn every_problem_is_reported_at_once_with_its_line_and_column() {
        let err = read("min_z_m = -1\nmax_zm = 2\nlabel = 3\n").unwrap_err();
        let text = err.to_string();
        let lines: Vec<&str> = text.lines().collect();
        assert_eq!(lines.len(), 2, "{text}");
        assert!(
            lines[0].starts_with(
                "g.toml:8:1: unknown key `max_zm` in node `band`; did you mean `max_z_m`?"
            ),
            "{text}"
        );
        assert!(
            lines[1].starts_with("g.toml:9:1: `label` in node `band`: invalid type"),
            "{text}"
        );
    }

    #[test]
    fn a_missing_key_is_named() {
        let err = read("").unwrap_err();
        assert!(
            err.to_string().contains("node `band` has no `min_z_m`"),
            "{err}"
        );
    }

    #[test]
    fn field_names_come_from_the_struct() {
        assert_eq!(
            crate::check::fields::<Band>(),
            ["min_z_m", "max_z_m", "label"]
        );
    }
}
