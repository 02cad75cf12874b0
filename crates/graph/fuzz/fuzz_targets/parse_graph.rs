//! Any bytes (as UTF-8, invalid sequences replaced) through the graph parser and validator:
//! must return a graph or diagnostics, never panic; a graph's derived queries must not
//! panic either.
//!
//! The validator reads the files a graph names (an Ouster node's `metadata`; it checks
//! that an `initial_map` exists) and writes nothing. So that fuzzing never reads a device
//! (`/dev/zero`, `/dev/stdin`), a FIFO or a huge file outside this folder, every `/` and
//! `\` is replaced by `_` before parsing: paths can then only name entries of the current
//! folder (this fuzz crate), and escapes (`\u002f`) and line continuations cannot spell a
//! slash either.
#![no_main]

use std::path::Path;

use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    let text = String::from_utf8_lossy(data).replace(['/', '\\'], "_");
    match lidarflow_kinds::parse(&text, Path::new("fuzz.toml")) {
        Ok(graph) => {
            let _ = graph.is_batch();
            for node in &graph.nodes {
                let _ = graph.node(&node.name);
                let _ = graph.consumers(node.id).count();
                let _ = graph.end_to_end_budget_of(node.id);
                let _ = graph.is_leaf(node.id);
                let _ = format!("{node:?}");
            }
        }
        Err(diagnostics) => {
            // Rendering computes lines, columns and carets from spans.
            let _ = diagnostics.to_string();
        }
    }
});
