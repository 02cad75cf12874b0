//! A node's own parameters, read with serde from its table of the graph file.
//!
//! A kind declares its parameters as a `#[derive(Deserialize)]` struct with
//! `#[serde(deny_unknown_fields)]`; [`node_params`] deserialises the node's table into
//! it and reports every problem of the table at once, each at its line and column, an
//! unknown key with the closest valid one suggested: serde stops at the first problem,
//! so the table is read again without each key found wrong until it reads cleanly.

use std::path::Path;

use serde::de::DeserializeOwned;

use crate::check::Check;
use crate::diagnostics::Diagnostics;
use crate::LoadError;

/// Keys of an `exec` node the graph reads (its kind is `lidarflow-kinds`'s `exec`); the
/// others are the program's, which [`read_node_params`] leaves to it.
pub const EXEC_KEYS: &[&str] = &["command", "publishes", "max_points"];

/// Keys valid in every node table, whatever its kind: the launcher's, not the kind's.
pub const COMMON_KEYS: &[&str] = &[
    "kind",
    "input",
    "inputs",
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
    read_node_params_checked(path, node, kind_keys, |_, _| {})
}

/// [`read_node_params`], then `check` of the values a type cannot say (ranges, keys
/// that only apply together), each problem at its key's line and column.
pub fn read_node_params_checked<T: DeserializeOwned>(
    path: &Path,
    node: &str,
    kind_keys: &[&str],
    check: impl FnOnce(&mut Check<'_, '_, '_, '_>, &T),
) -> Result<T, LoadError> {
    let text = std::fs::read_to_string(path).map_err(|source| LoadError::Read {
        path: path.to_path_buf(),
        source,
    })?;
    crate::validate::read_node(&text, path, node, kind_keys, check).map_err(LoadError::Invalid)
}

/// Deserialises node `node`'s table of the graph text into `T`, leaving out the keys
/// every node has ([`COMMON_KEYS`]) and `kind_keys` (ones the graph itself reads, such
/// as an `exec` node's `command`). `origin` names the file in the messages; every
/// problem of the table is reported at once, as for a built-in kind's table.
pub fn node_params<T: DeserializeOwned>(
    text: &str,
    origin: &Path,
    node: &str,
    kind_keys: &[&str],
) -> Result<T, Diagnostics> {
    crate::validate::read_node(text, origin, node, kind_keys, |_, _| {})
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
            lines[1].starts_with("g.toml:9:9: `label` in node `band` must be a string, found 3"),
            "{text}"
        );
    }

    #[test]
    fn a_programs_check_reports_at_the_keys_line_and_column() {
        let text = format!("{GRAPH}min_z_m = 3\nmax_z_m = 1\n");
        let path = std::env::temp_dir().join(format!("lf-params-{}.toml", std::process::id()));
        std::fs::write(&path, &text).unwrap();
        let read = read_node_params_checked::<Band>(&path, "band", &["command"], |t, b| {
            if b.max_z_m.is_some_and(|max| max < b.min_z_m) {
                let what = t.what("max_z_m");
                t.error_at("max_z_m", format!("{what} is below `min_z_m`"));
            }
        });
        std::fs::remove_file(&path).unwrap();
        let Err(LoadError::Invalid(err)) = read else {
            panic!("accepted: {read:?}")
        };
        assert_eq!(err.items.len(), 1, "{err}");
        assert_eq!((err.items[0].line, err.items[0].column), (8, 11), "{err}");
        assert!(
            err.items[0]
                .message
                .contains("`max_z_m` in node `band` is below `min_z_m`"),
            "{err}"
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
