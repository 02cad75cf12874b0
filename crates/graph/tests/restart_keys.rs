//! The keys that decide what a restarted stage keeps: `record`'s `fsync` and the
//! mapper's `checkpoint_s`, accepted as documented and refused at their line and column.
#![allow(clippy::unwrap_used, clippy::expect_used)]

use std::path::Path;

use lidarflow_kinds::parse;
use lidarflow_kinds::record::{RecordFsync, DEFAULT_RECORD_FSYNC};

/// A synthetic source and a recorder with `extra` lines (from line 7).
fn record_graph(extra: &str) -> String {
    format!(
        "name = \"x\"\n[nodes.a]\nkind = \"synthetic\"\n[nodes.r]\nkind = \"record\"\n\
         input = \"a\"\n{extra}\ndir = \"out\"\n"
    )
}

fn record_fsync(extra: &str) -> RecordFsync {
    let graph = parse(&record_graph(extra), Path::new("x.toml")).unwrap();
    let Some(p) = graph.nodes[1]
        .kind
        .get::<lidarflow_kinds::record::RecordParams>()
    else {
        panic!("not a recorder")
    };
    p.fsync
}

/// The one problem of a graph file, as `line:column: message`.
fn refused(text: &str) -> String {
    let problems = parse(text, Path::new("x.toml")).unwrap_err().items;
    assert_eq!(problems.len(), 1, "{problems:#?}");
    let p = &problems[0];
    format!("{}:{}: {}", p.line, p.column, p.message)
}

#[test]
fn record_fsync_takes_never_frame_or_a_number_of_frames() {
    assert_eq!(record_fsync(""), DEFAULT_RECORD_FSYNC);
    assert_eq!(DEFAULT_RECORD_FSYNC, RecordFsync::Never);
    assert_eq!(record_fsync("fsync = \"never\""), RecordFsync::Never);
    assert_eq!(record_fsync("fsync = \"frame\""), RecordFsync::Frame);
    assert_eq!(record_fsync("fsync = 10"), RecordFsync::EveryFrames(10));
}

#[test]
fn a_bad_record_fsync_is_refused_at_its_value() {
    let expected = "`fsync` in node `r` must be \"never\", \"frame\" or a number of frames \
                    from 1 to 1000";
    for (value, found) in [
        ("\"always\"", "the string \"always\""),
        ("0", "0"),
        ("1001", "1001"),
        ("-3", "-3"),
        ("true", "true"),
        ("2.5", "2.5"),
    ] {
        let message = refused(&record_graph(&format!("fsync = {value}")));
        assert_eq!(message, format!("7:9: {expected}, found {found}"));
    }
}

/// A source and a mapper with `extra` lines (from line 7).
fn mapper_graph(extra: &str) -> String {
    format!(
        "name = \"x\"\n[nodes.a]\nkind = \"synthetic\"\n[nodes.m]\nkind = \"mapper\"\n\
         input = \"a\"\n{extra}\n"
    )
}

#[test]
fn mapper_checkpoint_s_defaults_to_10_and_needs_a_map() {
    let graph = parse(&mapper_graph("map = \"map.pcd\""), Path::new("x.toml")).unwrap();
    let Some(p) = graph.nodes[1]
        .kind
        .get::<lidarflow_kinds::mapper::MapperParams>()
    else {
        panic!("not a mapper")
    };
    assert_eq!(
        p.checkpoint_s,
        lidarflow_kinds::mapper::DEFAULT_CHECKPOINT_S
    );
    assert_eq!(p.checkpoint_s, 10.0);
    let graph = parse(
        &mapper_graph("checkpoint_s = 0\nmap = \"map.pcd\""),
        Path::new("x.toml"),
    )
    .unwrap();
    let Some(p) = graph.nodes[1]
        .kind
        .get::<lidarflow_kinds::mapper::MapperParams>()
    else {
        panic!("not a mapper")
    };
    assert_eq!(p.checkpoint_s, 0.0);
    assert_eq!(
        refused(&mapper_graph("checkpoint_s = 5")),
        "7:1: `checkpoint_s` in node `m` is how often the map is written, but there is no \
         `map = \"path\"`; add one or remove `checkpoint_s`"
    );
    assert_eq!(
        refused(&mapper_graph("map = \"map.pcd\"\ncheckpoint_s = -1")),
        "8:16: `checkpoint_s` in node `m` must be a number of seconds from 0 (only at the \
         stop) to 86400, found -1"
    );
}
