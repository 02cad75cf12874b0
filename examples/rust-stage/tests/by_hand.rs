//! The example's programs started by hand, not by `lidarflow run`: each says how to
//! start it and exits 2 (the SDK's edge, what a user sees who runs their stage alone).
//!
//! Being an integration test also makes `cargo test --workspace` build the three
//! programs, with the workspace's features, for the launcher's `exec` tests
//! (`crates/lidarflow/tests/exec.rs`); a separate `cargo build -p rust-stage` compiled
//! about 120 of their dependencies a second time with other features.
#![allow(clippy::unwrap_used, clippy::expect_used)]

use std::process::Command;

/// The example's three programs: a transform, a source and a sink.
const PROGRAMS: [&str; 3] = [
    env!("CARGO_BIN_EXE_rust-stage"),
    env!("CARGO_BIN_EXE_ramp"),
    env!("CARGO_BIN_EXE_band-check"),
];

/// Runs `program` with `LIDARFLOW_NODE_SPEC` set to `spec` (unset for `None`): its exit
/// status and stderr.
fn by_hand(program: &str, spec: Option<&str>) -> (Option<i32>, String) {
    let mut command = Command::new(program);
    match spec {
        Some(spec) => command.env("LIDARFLOW_NODE_SPEC", spec),
        None => command.env_remove("LIDARFLOW_NODE_SPEC"),
    };
    let out = command.output().unwrap();
    (
        out.status.code(),
        String::from_utf8_lossy(&out.stderr).into_owned(),
    )
}

#[test]
fn started_without_a_graph_each_program_says_how_to_start_it_and_exits_2() {
    for program in PROGRAMS {
        let (code, stderr) = by_hand(program, None);
        assert_eq!(code, Some(2), "{program}: {stderr}");
        assert!(
            stderr.contains("this program is a lidarflow node: start it through its graph")
                && stderr.contains("LIDARFLOW_NODE_SPEC is not set"),
            "{program}: {stderr}"
        );
        assert_eq!(
            stderr.lines().count(),
            1,
            "{program}: one line, no panic: {stderr}"
        );
    }
}

#[test]
fn a_spec_it_cannot_read_is_refused_with_the_reason_and_exit_2() {
    for program in PROGRAMS {
        let (code, stderr) = by_hand(program, Some("{\"bad json"));
        assert_eq!(code, Some(2), "{program}: {stderr}");
        assert!(
            stderr.contains("LIDARFLOW_NODE_SPEC is not a node spec of this lidarflow version")
                && stderr.contains("line 1 column 10"),
            "{program}: {stderr}"
        );
    }
}
