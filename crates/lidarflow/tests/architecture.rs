//! `ARCHITECTURE.md`'s crate table is true: every workspace package has its row, and no
//! crate depends (for its build, not its tests) on a workspace crate its row does not
//! allow, as `cargo metadata` reports the manifests.
#![allow(clippy::unwrap_used, clippy::expect_used)]

use std::collections::{BTreeMap, BTreeSet};
use std::path::Path;
use std::process::Command;

/// The table's rows: package name -> the workspace crates (short names, `lidarflow-`
/// dropped) it may depend on; `None` for "any crate".
fn allowed(
    table: &str,
    short_names: &BTreeSet<String>,
) -> BTreeMap<String, Option<BTreeSet<String>>> {
    let mut rows = BTreeMap::new();
    for line in table.lines().filter(|l| l.starts_with("| `")) {
        let cells: Vec<&str> = line.trim_matches('|').split(" | ").map(str::trim).collect();
        let package = cells[0].trim_matches('`').to_string();
        let column = cells[3];
        if column.starts_with("any crate") {
            rows.insert(package, None);
            continue;
        }
        // Parenthesised remarks say why or what for; the names outside them are the rule.
        let mut outside = String::new();
        let mut depth = 0;
        for c in column.chars() {
            match c {
                '(' => depth += 1,
                ')' => depth -= 1,
                _ if depth == 0 => outside.push(c),
                _ => {}
            }
        }
        let names = outside
            .split(|c: char| !(c.is_ascii_alphanumeric() || c == '-' || c == '_'))
            .filter(|w| short_names.contains(*w))
            .map(str::to_string)
            .collect();
        rows.insert(package, Some(names));
    }
    rows
}

#[test]
fn every_crate_depends_only_on_what_architecture_md_allows() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("../..");
    let cargo = std::env::var("CARGO").unwrap_or_else(|_| "cargo".into());
    let out = Command::new(cargo)
        .args([
            "metadata",
            "--format-version",
            "1",
            "--no-deps",
            "--offline",
        ])
        .current_dir(&root)
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let metadata: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    let packages = metadata["packages"].as_array().unwrap();
    let short = |name: &str| name.strip_prefix("lidarflow-").unwrap_or(name).to_string();
    let names: BTreeSet<String> = packages
        .iter()
        .map(|p| p["name"].as_str().unwrap().to_string())
        .collect();
    let short_names: BTreeSet<String> = names.iter().map(|n| short(n)).collect();
    let table = std::fs::read_to_string(root.join("ARCHITECTURE.md")).unwrap();
    let rows = allowed(&table, &short_names);

    let mut problems = Vec::new();
    for package in packages {
        let name = package["name"].as_str().unwrap();
        let Some(rule) = rows.get(name) else {
            problems.push(format!("`{name}` has no row in ARCHITECTURE.md"));
            continue;
        };
        let Some(rule) = rule else { continue };
        for dep in package["dependencies"].as_array().unwrap() {
            let dep_name = dep["name"].as_str().unwrap();
            let for_build = dep["kind"].is_null();
            if for_build && names.contains(dep_name) && !rule.contains(&short(dep_name)) {
                problems.push(format!(
                    "`{name}` depends on `{dep_name}`, which its row in ARCHITECTURE.md does \
                     not allow (it allows {rule:?})"
                ));
            }
        }
    }
    assert!(problems.is_empty(), "{}", problems.join("\n"));
}

#[test]
fn the_rule_is_read_outside_the_remarks() {
    let names: BTreeSet<String> = ["cloud", "graph", "bus", "sha2"].map(String::from).into();
    let rows = allowed(
        "| `a` | x | y | cloud (not graph), bus |\n| `b` | x | y | any crate (all) |\n| `c` | x | y | — |",
        &names,
    );
    assert_eq!(rows["a"], Some(["bus", "cloud"].map(String::from).into()));
    assert_eq!(rows["b"], None);
    assert_eq!(rows["c"], Some(BTreeSet::new()));
}
