//! Graph files in, graphs or diagnostics out: one bad file per kind of problem (exact line,
//! column and wording), good files resolved as documented, and every graph in `graphs/`.
#![allow(clippy::unwrap_used, clippy::expect_used)]

use std::path::{Path, PathBuf};
use std::time::Duration;

use lidarflow_graph::{
    Diagnostic, LoadError, RestartPolicy, DEFAULT_BUFFER, DEFAULT_HANG_TIMEOUT, MAX_CHAIN_DEPTH,
};
use lidarflow_kinds::{load, parse};

fn here() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("tests")
}

/// The problems found in `tests/bad/NAME.toml` (which must be refused).
fn problems(name: &str) -> Vec<Diagnostic> {
    let path = here().join("bad").join(format!("{name}.toml"));
    match load(&path) {
        Err(LoadError::Invalid(diagnostics)) => {
            assert_eq!(diagnostics.file, path);
            assert!(!diagnostics.items.is_empty());
            diagnostics.items
        }
        Err(other) => panic!("{name}: {other}"),
        Ok(graph) => panic!("{name}: accepted:\n{graph}"),
    }
}

/// `tests/bad/NAME.toml` has exactly one problem, at `line`:`column`, whose message
/// contains `phrase`.
fn expect(name: &str, line: usize, column: usize, phrase: &str) {
    let items = problems(name);
    assert_eq!(
        items.len(),
        1,
        "{name}: expected one problem, got {items:#?}"
    );
    let item = &items[0];
    assert_eq!(
        (item.line, item.column),
        (line, column),
        "{name}: {}",
        item.message
    );
    assert!(
        item.message.contains(phrase),
        "{name}: {:?} does not contain {phrase:?}",
        item.message
    );
}

// 1. TOML syntax
#[test]
fn syntax_error() {
    expect("syntax", 4, 18, "invalid TOML: invalid basic string");
}

// 2. unknown keys
#[test]
fn unknown_parameter_suggests_the_closest() {
    expect(
        "unknown_param",
        5,
        1,
        "unknown key `rate_hx` in node `lidar` (kind synthetic); did you mean `rate_hz`?",
    );
}

#[test]
fn unknown_common_key_suggests_the_closest() {
    expect(
        "unknown_common_key",
        5,
        1,
        "unknown key `budget` in node `lidar` (kind synthetic); did you mean `budget_ms`?",
    );
}

#[test]
fn unknown_top_level_key_suggests_the_closest() {
    expect(
        "unknown_top_key",
        2,
        1,
        "unknown top-level key `end_to_end_budget`; did you mean `end_to_end_budget_ms`?",
    );
}

#[test]
fn unknown_key_lists_valid_keys_when_nothing_is_close() {
    expect(
        "unknown_key_no_suggestion",
        9,
        1,
        "unknown key `voxel_size` in node `relay` (kind passthrough); valid keys are `kind`, \
         `input`, `budget_ms`, `end_to_end_budget_ms`, `restart`, `hang_timeout_ms`, `buffer`, \
         `work_ms`, `sleep_ms`",
    );
}

// 3. unknown kind
#[test]
fn unknown_kind_suggests_the_closest() {
    expect(
        "unknown_kind",
        4,
        8,
        "unknown node kind `synthtic` in node `lidar`; did you mean `synthetic`?",
    );
}

// 4. kind and input
#[test]
fn missing_kind() {
    expect("missing_kind", 3, 8, "node `lidar` has no `kind`");
}

#[test]
fn missing_input_on_a_consumer() {
    expect(
        "missing_input",
        6,
        8,
        "node `relay` (kind passthrough) has no `input`",
    );
}

#[test]
fn input_on_a_source() {
    expect(
        "input_on_source",
        8,
        1,
        "node `second` (kind synthetic) is a source and reads nothing; remove `input`",
    );
}

#[test]
fn input_naming_no_node_suggests_the_closest() {
    expect(
        "unknown_input",
        8,
        9,
        "node `relay` reads `lidr`, but there is no node named `lidr`; did you mean `lidar`?",
    );
}

// 5. cycles and depth
#[test]
fn cycle_names_its_nodes_in_order() {
    expect("cycle", 8, 9, "cycle: a -> b -> a");
}

#[test]
fn chain_deeper_than_the_header_holds() {
    assert_eq!(MAX_CHAIN_DEPTH, 16);
    expect(
        "too_deep",
        68,
        9,
        "n01 -> n02 -> n03 -> n04 -> n05 -> n06 -> n07 -> n08 -> n09 -> n10 -> n11 -> n12 -> \
         n13 -> n14 -> n15 -> n16 -> n17 has 17 nodes",
    );
}

// 6. duplicates
#[test]
fn node_defined_twice() {
    expect(
        "duplicate_node",
        6,
        8,
        "node `lidar` is defined twice (first at line 3)",
    );
}

#[test]
fn key_defined_twice() {
    expect(
        "duplicate_key",
        6,
        1,
        "key `rings` is defined twice in node `lidar` (first at line 5)",
    );
}

// 7. budgets
#[test]
fn budget_zero() {
    expect(
        "budget_zero",
        5,
        13,
        "`budget_ms` in node `lidar` must be a positive number of milliseconds",
    );
}

#[test]
fn budget_string() {
    expect(
        "budget_string",
        5,
        13,
        "must be a positive number of milliseconds, at most 3600000 (an hour), found the \
         string \"2 ms\"",
    );
}

#[test]
fn budget_nan() {
    expect("budget_nan", 5, 13, "found nan");
}

#[test]
fn end_to_end_budget_negative() {
    expect(
        "end_to_end_budget_negative",
        2,
        24,
        "`end_to_end_budget_ms` must be a positive number of milliseconds",
    );
}

#[test]
fn end_to_end_budget_infinite() {
    expect("end_to_end_budget_inf", 2, 24, "found inf");
}

// 8. data along an edge
#[test]
fn consumer_reading_a_sink() {
    expect(
        "reads_sink",
        13,
        9,
        "node `after` reads `rec`, but `rec` (kind record) publishes no data",
    );
}

// 9. parameter values
#[test]
fn parameter_of_the_wrong_type() {
    expect(
        "wrong_type",
        5,
        9,
        "`rings` in node `lidar` must be an integer from 1 to 128, found the string \"sixteen\"",
    );
}

#[test]
fn parameter_out_of_range() {
    expect(
        "out_of_range",
        5,
        9,
        "`rings` in node `lidar` must be an integer from 1 to 128, found 0",
    );
}

#[test]
fn negative_rate() {
    expect(
        "negative_rate",
        5,
        11,
        "`rate_hz` in node `lidar` must be a number of frames per second from 0.25 to 1000",
    );
}

#[test]
fn unknown_restart_policy() {
    expect(
        "bad_restart",
        5,
        11,
        "`restart` in node `lidar` must be one of \"always\", \"on-failure\", \"never\", found \
         the string \"sometimes\"",
    );
}

// 10. the graph itself
#[test]
fn missing_name() {
    expect("missing_name", 1, 1, "missing top-level `name`");
}

#[test]
fn invalid_name() {
    expect(
        "bad_name",
        1,
        8,
        "graph name \"my demo\" may contain only ASCII letters, digits, `_` and `-`",
    );
}

#[test]
fn no_nodes() {
    expect("no_nodes", 1, 1, "the graph has no nodes");
}

#[test]
fn every_problem_is_reported_in_file_order() {
    let items = problems("several_problems");
    let found: Vec<(usize, usize)> = items.iter().map(|d| (d.line, d.column)).collect();
    assert_eq!(
        found,
        [
            (2, 24),
            (6, 9),
            (7, 1),
            (10, 8),
            (13, 8),
            (15, 9),
            (16, 9),
            (17, 11),
            (19, 8)
        ],
        "{items:#?}"
    );
    let phrases = [
        "`end_to_end_budget_ms` must be a positive number",
        "`rings` in node `lidar` must be an integer from 1 to 128, found 200",
        "did you mean `rate_hz`?",
        "unknown node kind `passthru` in node `relay`; did you mean `passthrough`?",
        "node `rec` (kind record) has no `dir`",
        "there is no node named `nowhere`",
        "`every` in node `rec` must be an integer of at least 1, found 0",
        "`restart` in node `rec` must be one of",
        "node `orphan` (kind passthrough) has no `input`",
    ];
    for (item, phrase) in items.iter().zip(phrases) {
        assert!(item.message.contains(phrase), "{item:?} vs {phrase:?}");
    }
}

#[test]
fn every_bad_file_is_refused() {
    let mut count = 0;
    for entry in std::fs::read_dir(here().join("bad")).unwrap() {
        let path = entry.unwrap().path();
        if path.extension().is_some_and(|e| e == "toml") {
            let name = path.file_stem().unwrap().to_str().unwrap().to_string();
            problems(&name);
            count += 1;
        }
    }
    assert!(count >= 28, "only {count} bad files");
}

#[test]
fn diagnostics_display_as_file_line_column_message() {
    let origin = Path::new("graphs/x.toml");
    let error = parse(
        "name = \"x\"\n[nodes.a]\nkind = \"synthetic\"\nbogus = 1\n",
        origin,
    )
    .expect_err("bogus key");
    assert_eq!(
        error.to_string(),
        "graphs/x.toml:4:1: unknown key `bogus` in node `a` (kind synthetic); valid keys are \
         `kind`, `budget_ms`, `end_to_end_budget_ms`, `restart`, `hang_timeout_ms`, `rate_hz`, \
         `rings`, `columns`, `frames`, `range_noise_m`, `seed`"
    );
    let load_error = LoadError::Invalid(error.clone());
    assert_eq!(load_error.to_string(), error.to_string());
}

#[test]
fn a_missing_file_is_a_read_error() {
    let path = here().join("no-such-file.toml");
    match load(&path) {
        Err(LoadError::Read { path: p, source }) => {
            assert_eq!(p, path);
            assert_eq!(source.kind(), std::io::ErrorKind::NotFound);
        }
        other => panic!("{other:?}"),
    }
}

#[test]
fn columns_count_characters() {
    // `é` is two bytes but one column.
    let error = parse(
        "name = \"é\"\n[nodes.a]\nkind = \"synthetic\"\n",
        Path::new("x.toml"),
    )
    .expect_err("é is not a valid name");
    assert_eq!((error.items[0].line, error.items[0].column), (1, 8));
    let error = parse(
        "name = \"x\" # é\n[nodes.a]\nkind = \"synthetic\" # ü\nrings = \"é\"\n",
        Path::new("x.toml"),
    )
    .expect_err("rings is a string");
    assert_eq!((error.items[0].line, error.items[0].column), (4, 9));
    let error = parse(
        "name = \"x\"\n[nodes.a]\nkind = \"synthetic\"\n\"été\" = 1\nrate_hx = 2\n",
        Path::new("x.toml"),
    )
    .expect_err("two unknown keys");
    assert_eq!(error.items.len(), 2);
    assert_eq!((error.items[1].line, error.items[1].column), (5, 1));
}

#[test]
fn a_duplicated_node_does_not_hide_other_problems() {
    let text = "name = \"d\"\n\
                [nodes.a]\nkind = \"synthetic\"\n\
                [nodes.b]\nkind = \"passthrough\"\ninput = \"a\"\n\
                [nodes.a]\nkind = \"passthrough\"\ninput = \"zz\"\n\
                [nodes.c]\nkind = \"passthrough\"\ninput = \"b\"\nwork_ms = -1\n";
    let error = parse(text, Path::new("x.toml")).expect_err("a is defined twice");
    let found: Vec<(usize, usize)> = error.items.iter().map(|d| (d.line, d.column)).collect();
    assert_eq!(found, [(7, 8), (13, 11)], "{error}");
    assert!(error.items[0].message.contains("node `a` is defined twice"));
    assert!(error.items[1].message.contains("`work_ms` in node `c`"));
}

#[test]
fn a_negative_sleep_is_refused_with_its_key() {
    let text = "name = \"s\"\n\
                [nodes.a]\nkind = \"synthetic\"\n\
                [nodes.b]\nkind = \"passthrough\"\ninput = \"a\"\nsleep_ms = -2\n";
    let error = parse(text, Path::new("x.toml")).expect_err("a negative sleep");
    assert_eq!(error.items.len(), 1, "{error}");
    assert_eq!(
        (error.items[0].line, error.items[0].column),
        (7, 12),
        "{error}"
    );
    assert!(
        error.items[0]
            .message
            .contains("`sleep_ms` in node `b` must be a number of milliseconds from 0 to 3600000"),
        "{error}"
    );
}

// ---- good files ---------------------------------------------------------------------

#[test]
fn defaults_are_filled_in_and_nodes_come_source_first() {
    let path = here().join("good").join("defaults.toml");
    let graph = load(&path).unwrap();
    assert_eq!(graph.name, "defaults");
    assert_eq!(graph.file, path);
    assert_eq!(graph.base_dir, here().join("good"));
    assert_eq!(graph.end_to_end_budget, None);

    let names: Vec<&str> = graph.nodes.iter().map(|n| n.name.as_str()).collect();
    assert_eq!(names, ["lidar", "relay", "rec"]);
    for (i, node) in graph.nodes.iter().enumerate() {
        assert_eq!(usize::from(node.id), i);
        assert_eq!(node.budget, None);
        assert_eq!(node.restart, RestartPolicy::OnFailure);
        assert_eq!(node.buffer, DEFAULT_BUFFER);
        assert_eq!(node.max_points, 16 * 1800);
    }
    assert_eq!(graph.nodes[0].input(), None);
    assert_eq!(graph.nodes[1].input(), Some(0));
    assert_eq!(graph.nodes[2].input(), Some(1));

    let Some(lidar) = graph.nodes[0]
        .kind
        .get::<lidarflow_kinds::synthetic::SyntheticParams>()
    else {
        panic!("{:?}", graph.nodes[0].kind)
    };
    assert_eq!(lidar.rate_hz, 10.0);
    assert_eq!(lidar.rings, 16);
    assert_eq!(lidar.columns, 1800);
    assert_eq!(lidar.frames, None);
    assert_eq!(lidar.range_noise_m, 0.01);
    assert_eq!(lidar.seed, 0);
    let Some(relay) = graph.nodes[1]
        .kind
        .get::<lidarflow_kinds::passthrough::PassthroughParams>()
    else {
        panic!("{:?}", graph.nodes[1].kind)
    };
    assert_eq!(relay.work_ms, 0.0);
    let Some(rec) = graph.nodes[2]
        .kind
        .get::<lidarflow_kinds::record::RecordParams>()
    else {
        panic!("{:?}", graph.nodes[2].kind)
    };
    assert_eq!(rec.dir, here().join("good").join("out/frames"));
    assert_eq!(rec.every, 1);

    assert_eq!(graph.node("relay").map(|n| n.id), Some(1));
    assert!(graph.node("nope").is_none());
    let consumers: Vec<&str> = graph.consumers(0).map(|n| n.name.as_str()).collect();
    assert_eq!(consumers, ["relay"]);
    assert!(!graph.is_leaf(0));
    assert!(!graph.is_leaf(1));
    assert!(graph.is_leaf(2));
}

#[test]
fn every_key_is_read() {
    let graph = load(&here().join("good").join("full.toml")).unwrap();
    assert_eq!(graph.name, "full_graph-1");
    assert_eq!(graph.end_to_end_budget, Some(Duration::from_micros(40_500)));
    // Ready nodes keep file order: rec_a (listed before relay) waits for relay.
    let names: Vec<&str> = graph.nodes.iter().map(|n| n.name.as_str()).collect();
    assert_eq!(names, ["lidar", "relay", "rec_a", "rec_b"]);

    let lidar = &graph.nodes[0];
    assert_eq!(lidar.budget, Some(Duration::from_millis(2)));
    assert_eq!(lidar.restart, RestartPolicy::Always);
    assert_eq!(lidar.max_points, 32 * 1024);
    let Some(p) = lidar
        .kind
        .get::<lidarflow_kinds::synthetic::SyntheticParams>()
    else {
        panic!("{:?}", lidar.kind)
    };
    assert_eq!(
        (
            p.rate_hz,
            p.rings,
            p.columns,
            p.frames,
            p.range_noise_m,
            p.seed
        ),
        (20.0, 32, 1024, Some(100), 0.0, 7)
    );

    let relay = graph.node("relay").unwrap();
    assert_eq!(relay.input(), Some(0));
    assert_eq!(relay.budget, Some(Duration::from_micros(250)));
    assert_eq!(relay.buffer, 8);
    assert_eq!(relay.max_points, 32 * 1024);
    let Some(p) = relay
        .kind
        .get::<lidarflow_kinds::passthrough::PassthroughParams>()
    else {
        panic!("{:?}", relay.kind)
    };
    assert_eq!(p.work_ms, 1.5);
    assert_eq!(p.sleep_ms, 2.0);

    let rec_a = graph.node("rec_a").unwrap();
    assert_eq!(rec_a.input(), Some(relay.id));
    assert_eq!(rec_a.restart, RestartPolicy::Never);
    assert_eq!(rec_a.max_points, 32 * 1024);
    let Some(p) = rec_a.kind.get::<lidarflow_kinds::record::RecordParams>() else {
        panic!("{:?}", rec_a.kind)
    };
    assert_eq!(p.dir, PathBuf::from("/tmp/lidarflow-frames")); // absolute: kept as is
    assert_eq!(p.every, 5);

    let rec_b = graph.node("rec_b").unwrap();
    assert_eq!(rec_b.input(), Some(0));
    let consumers: Vec<&str> = graph.consumers(0).map(|n| n.name.as_str()).collect();
    assert_eq!(consumers, ["relay", "rec_b"]);

    let listing = graph.to_string();
    for phrase in [
        "graph full_graph-1",
        "end-to-end budget: 40.5 ms",
        "relay  passthrough  lidar",
        "0.25 ms",
        "on-failure",
        "rate_hz = 20, rings = 32, columns = 1024, frames = 100, range_noise_m = 0, seed = 7",
        "work_ms = 1.5, sleep_ms = 2",
        "dir = /tmp/lidarflow-frames, every = 5",
        "32768",
    ] {
        assert!(listing.contains(phrase), "{phrase:?} not in\n{listing}");
    }
}

#[test]
fn relative_dirs_resolve_against_the_given_path() {
    let text = "name = \"x\"\n[nodes.a]\nkind = \"synthetic\"\n\
                [nodes.r]\nkind = \"record\"\ninput = \"a\"\ndir = \"out\"\n";
    let graph = parse(text, Path::new("graphs/x.toml")).unwrap();
    assert_eq!(graph.base_dir, PathBuf::from("graphs"));
    let Some(p) = graph.nodes[1]
        .kind
        .get::<lidarflow_kinds::record::RecordParams>()
    else {
        panic!()
    };
    assert_eq!(p.dir, PathBuf::from("graphs/out"));
    // A bare file name: the folder is the current one.
    let graph = parse(text, Path::new("x.toml")).unwrap();
    assert_eq!(graph.base_dir, PathBuf::from("."));
}

// ---- the shipped graphs ----------------------------------------------------------------

#[test]
fn every_graph_in_the_graphs_folder_is_valid() {
    let folder = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../graphs");
    let Ok(entries) = std::fs::read_dir(&folder) else {
        return; // no graphs folder (yet): nothing to check
    };
    let mut failures = Vec::new();
    for entry in entries {
        let path = entry.unwrap().path();
        if path.extension().is_none_or(|e| e != "toml") {
            continue;
        }
        if let Err(error) = load(&path) {
            failures.push(error.to_string());
        }
    }
    assert!(failures.is_empty(), "{}", failures.join("\n"));
}

#[test]
fn the_example_in_the_graphs_readme_is_valid() {
    let readme = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../graphs/README.md");
    let text = std::fs::read_to_string(&readme).unwrap();
    let example = text
        .split("```toml\n")
        .nth(1)
        .and_then(|rest| rest.split("```").next())
        .expect("a ```toml block");
    let graph = parse(example, &readme).unwrap_or_else(|e| panic!("{e}"));
    let names: Vec<&str> = graph.nodes.iter().map(|n| n.name.as_str()).collect();
    assert_eq!(names, ["lidar", "relay", "rec"]);
}

fn inline(text: &str) -> Result<lidarflow_graph::Graph, lidarflow_graph::Diagnostics> {
    lidarflow_kinds::parse(text, std::path::Path::new("inline.toml"))
}

const SOURCE: &str = "name = \"g\"\n[nodes.lidar]\nkind = \"synthetic\"\n";

/// A graph of the synthetic source and one cluster node `c` with `keys`.
fn cluster_node(keys: &str) -> Result<lidarflow_graph::Graph, lidarflow_graph::Diagnostics> {
    inline(&format!(
        "{SOURCE}[nodes.c]\nkind = \"cluster\"\ninput = \"lidar\"\n{keys}\n"
    ))
}

/// Each set of cluster-node keys is refused with a message holding its phrase.
fn cluster_node_refuses(cases: &[(&str, &str)]) {
    for (keys, phrase) in cases {
        let message = cluster_node(keys).unwrap_err().to_string();
        assert!(message.contains(phrase), "{keys}: {message}");
    }
}

/// The ring bridging parameters of a graph's first cluster node.
fn bridging_of(g: &lidarflow_graph::Graph) -> lidarflow_cluster::RingBridgingParams {
    let p = g
        .first::<lidarflow_kinds::cluster::ClusterParams>()
        .expect("a cluster node");
    let lidarflow_cluster::Method::RingBridging(b) = p.method else {
        panic!("{:?}", p.method);
    };
    b
}

/// The ring bridging parameters of the shipped `graphs/<file>`.
fn shipped_bridging(file: &str) -> lidarflow_cluster::RingBridgingParams {
    let path = PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("../../graphs")
        .join(file);
    bridging_of(&load(&path).unwrap())
}

#[test]
fn the_bridging_cluster_method_reads_its_ring_keys_in_degrees() {
    let g = inline(&format!(
        "{SOURCE}[nodes.c]\nkind = \"cluster\"\ninput = \"lidar\"\nmethod = \"bridging\"\n\
         tolerance_m = 0.3\nring_spacing_deg = 1.0\nring_gaps = 2.5\nmin_cluster_points = 4\n"
    ))
    .unwrap();
    let Some(p) = g
        .node("c")
        .unwrap()
        .kind
        .get::<lidarflow_kinds::cluster::ClusterParams>()
    else {
        panic!("not a cluster node");
    };
    let lidarflow_cluster::Method::RingBridging(b) = p.method else {
        panic!("{:?}", p.method);
    };
    assert_eq!((b.tolerance_m, b.ring_gaps, b.min_points), (0.3, 2.5, 4));
    assert!((b.ring_spacing_rad - 1f32.to_radians()).abs() < 1e-7);
    let foreign = inline(&format!(
        "{SOURCE}[nodes.c]\nkind = \"cluster\"\ninput = \"lidar\"\nmethod = \"bridging\"\neps_m = 0.3\n"
    ))
    .unwrap_err()
    .to_string();
    assert!(
        foreign.contains("`eps_m`") && foreign.contains("does not apply"),
        "{foreign}"
    );
}

#[test]
fn the_bridging_object_merge_reads_its_keys_and_refuses_them_elsewhere() {
    let node = cluster_node;
    let merge_of = |g: &lidarflow_graph::Graph| bridging_of(g).object_merge;
    let g = node("method = \"bridging\"").unwrap();
    assert_eq!(merge_of(&g), None, "off unless asked for");
    let g = node("method = \"bridging\"\nobject_merge = true").unwrap();
    assert_eq!(
        merge_of(&g),
        Some(lidarflow_cluster::ObjectMergeParams::default())
    );
    let g = node(
        "method = \"bridging\"\nobject_merge = true\nmerge_max_gap_m = 1.2\n\
         merge_min_part_width_m = 0.9\nmerge_min_overlap = 0.6\nmerge_max_length_m = 5\n\
         merge_max_width_m = 2.2\nmerge_max_height_m = 2.3\nmerge_min_range_m = 4",
    )
    .unwrap();
    assert_eq!(
        merge_of(&g),
        Some(lidarflow_cluster::ObjectMergeParams {
            max_gap_m: 1.2,
            min_part_width_m: 0.9,
            min_overlap: 0.6,
            max_length_m: 5.0,
            max_width_m: 2.2,
            max_height_m: 2.3,
            min_range_m: 4.0,
        })
    );
    cluster_node_refuses(&[
        ("object_merge = true", "does not apply"),
        ("method = \"dbscan\"\nmerge_max_gap_m = 1", "does not apply"),
        ("method = \"bridging\"\nobject_merge = 1", "true or false"),
        (
            "method = \"bridging\"\nmerge_max_gap_m = 1",
            "only with `object_merge = true`",
        ),
        (
            "method = \"bridging\"\nobject_merge = true\nmerge_min_overlap = 2",
            "min_overlap",
        ),
    ]);
    // The shipped VLP-16 graphs run it.
    for file in ["vlp16.toml", "replay-vlp16.toml"] {
        assert!(shipped_bridging(file).object_merge.is_some(), "{file}");
    }
}

#[test]
fn the_bridging_ring_neighbours_read_their_step_and_refuse_it_alone() {
    let node = cluster_node;
    let neighbours_of = |g: &lidarflow_graph::Graph| bridging_of(g).ring_neighbours;
    let g = node("method = \"bridging\"").unwrap();
    assert_eq!(neighbours_of(&g), None, "off unless asked for");
    let g = node("method = \"bridging\"\nring_neighbours = true").unwrap();
    assert_eq!(
        neighbours_of(&g),
        Some(lidarflow_cluster::RingNeighbourParams::default())
    );
    let g =
        node("method = \"bridging\"\nring_neighbours = true\nring_max_step_deg = 0.53").unwrap();
    let step = neighbours_of(&g).unwrap().max_step_rad;
    assert!((step - 0.53f32.to_radians()).abs() < 1e-7, "{step}");
    cluster_node_refuses(&[
        ("ring_neighbours = true", "does not apply"),
        (
            "method = \"dbscan\"\nring_max_step_deg = 1",
            "does not apply",
        ),
        (
            "method = \"bridging\"\nring_neighbours = 1",
            "true or false",
        ),
        (
            "method = \"bridging\"\nring_max_step_deg = 0.5",
            "only with `ring_neighbours = true`",
        ),
        (
            "method = \"bridging\"\nring_neighbours = true\nring_max_step_deg = 95",
            "max_step_rad",
        ),
    ]);
    // The shipped single-VLP-16 graphs run it.
    for file in ["vlp16.toml", "replay-vlp16.toml"] {
        assert!(shipped_bridging(file).ring_neighbours.is_some(), "{file}");
    }
}

#[test]
fn the_bridging_wall_split_is_read_and_refused_elsewhere() {
    let node = cluster_node;
    let split_of = |g: &lidarflow_graph::Graph| bridging_of(g).wall_split;
    let g = node("method = \"bridging\"").unwrap();
    assert_eq!(split_of(&g), None, "off unless asked for");
    let g = node("method = \"bridging\"\nwall_split = true").unwrap();
    assert_eq!(
        split_of(&g),
        Some(lidarflow_cluster::WallSplitParams::default())
    );
    // A part splits off only as big as a cluster may be.
    let g = node("method = \"bridging\"\nwall_split = true\nmin_cluster_points = 5").unwrap();
    assert_eq!(split_of(&g).unwrap().min_part_points, 5);
    cluster_node_refuses(&[
        ("wall_split = true", "does not apply"),
        ("method = \"dbscan\"\nwall_split = true", "does not apply"),
        (
            "method = \"bridging\"\nwall_split = \"yes\"",
            "true or false",
        ),
    ]);
    // The shipped single-VLP-16 graphs run it.
    for file in ["vlp16.toml", "replay-vlp16.toml"] {
        assert!(shipped_bridging(file).wall_split.is_some(), "{file}");
    }
}

#[test]
fn mapper_files_are_checked_before_anything_runs() {
    let mapper = |keys: &str| {
        inline(&format!(
            "{SOURCE}[nodes.m]\nkind = \"mapper\"\ninput = \"lidar\"\n{keys}\n"
        ))
    };
    let g = mapper("trajectory = \"t.txt\"\nformat = \"kitti\"\nmap = \"m.ply\"\nmax_range_m = 50")
        .unwrap();
    let Some(p) = g
        .node("m")
        .unwrap()
        .kind
        .get::<lidarflow_kinds::mapper::MapperParams>()
    else {
        panic!("not a mapper");
    };
    assert_eq!(
        p.trajectory.as_ref().unwrap().format,
        lidarflow_kinds::mapper::TrajectoryFormat::Kitti
    );
    assert_eq!(
        p.map.as_ref().unwrap().format,
        lidarflow_kinds::mapper::CloudFormat::Ply
    );
    assert_eq!(
        (p.odometry.max_range_m, p.odometry.voxel_size_m),
        (50.0, 0.5)
    );
    for (keys, phrase) in [
        ("format = \"tum\"", "there is no `trajectory"),
        ("map = \"map.las\"", "must end in .pcd or .ply"),
        ("initial_map = \"no-such-map.pcd\"", "no file"),
        ("metric = \"point_to_line\"", "point_to_plane"),
        ("voxel_size_m = -1", "positive number of metres"),
    ] {
        let message = mapper(keys).unwrap_err().to_string();
        assert!(message.contains(phrase), "{keys}: {message}");
    }
}

// ---- per-leaf end-to-end budgets, frame limits, base_dir ------------------------------

#[test]
fn a_leaf_budget_overrides_the_graphs_and_is_refused_on_a_node_that_feeds_another() {
    let text = "name = \"b\"\nend_to_end_budget_ms = 30\n\
                [nodes.a]\nkind = \"synthetic\"\n\
                [nodes.fast]\nkind = \"passthrough\"\ninput = \"a\"\nend_to_end_budget_ms = 10\n\
                [nodes.slow]\nkind = \"passthrough\"\ninput = \"a\"\n";
    let graph = parse(text, Path::new("x.toml")).unwrap();
    let id = |name: &str| graph.node(name).unwrap().id;
    assert_eq!(
        graph.end_to_end_budget_of(id("fast")),
        Some(Duration::from_millis(10))
    );
    assert_eq!(
        graph.end_to_end_budget_of(id("slow")),
        Some(Duration::from_millis(30))
    );
    assert_eq!(graph.end_to_end_budget_of(id("a")), None, "not a leaf");

    let text = "name = \"b\"\n[nodes.a]\nkind = \"synthetic\"\nend_to_end_budget_ms = 5\n\
                [nodes.b]\nkind = \"passthrough\"\ninput = \"a\"\n";
    let error = parse(text, Path::new("x.toml")).expect_err("a feeds b");
    assert_eq!((error.items[0].line, error.items[0].column), (4, 24));
    assert!(
        error.items[0].message.contains("`b` reads this node"),
        "{error}"
    );
}

#[test]
fn sensor_sources_take_a_frame_limit_and_base_dir_moves_relative_paths() {
    let text = "name = \"f\"\nbase_dir = \"/data/captures\"\n\
                [nodes.l]\nkind = \"velodyne\"\nmodel = \"VLP-16\"\n\
                source = \"pcap://drive.pcap\"\nframes = 25\n";
    let graph = parse(text, Path::new("graphs/x.toml")).unwrap();
    assert_eq!(graph.base_dir, PathBuf::from("/data/captures"));
    let Some(p) = graph.nodes[0]
        .kind
        .get::<lidarflow_kinds::velodyne::VelodyneParams>()
    else {
        panic!("velodyne")
    };
    assert_eq!(p.frames, Some(25));
    match &p.source {
        lidarflow_kinds::sources::Source::Pcap(c) => {
            assert_eq!(c.path, PathBuf::from("/data/captures/drive.pcap"));
        }
        other => panic!("{other:?}"),
    }
    let text = "name = \"f\"\n[nodes.l]\nkind = \"velodyne\"\nmodel = \"VLP-16\"\n\
                source = \"sim://street\"\nframes = 0\n";
    let error = parse(text, Path::new("x.toml")).expect_err("0 frames");
    assert!(
        error.items[0].message.contains("`frames` in node `l`"),
        "{error}"
    );
    let error = parse(
        "name = \"f\"\nbase_dir = 3\n[nodes.a]\nkind = \"synthetic\"\n",
        Path::new("x.toml"),
    )
    .expect_err("base_dir is a number");
    assert_eq!((error.items[0].line, error.items[0].column), (2, 12));
}

#[test]
fn a_bag_source_takes_the_drivers_topic_unless_told_and_refuses_a_topic_elsewhere() {
    use lidarflow_kinds::sources::{BagSource, Source, Speed};
    let source = |kind: &str, keys: &str| -> Result<Source, String> {
        let text = format!("name = \"b\"\n[nodes.l]\n{kind}\n{keys}\n");
        let graph = parse(&text, Path::new("graphs/x.toml")).map_err(|e| e.to_string())?;
        Ok(lidarflow_kinds::sources::of(&graph.nodes[0].kind)
            .unwrap()
            .clone())
    };
    let velodyne = "kind = \"velodyne\"\nmodel = \"VLP-16\"";
    assert_eq!(
        source(velodyne, "source = \"bag://drive\"").unwrap(),
        Source::Bag(BagSource {
            path: PathBuf::from("graphs/drive"),
            topic: "/velodyne_packets".into(),
            speed: Speed::Factor(1.0),
            looping: false,
        })
    );
    let Ok(Source::Bag(b)) = source(
        velodyne,
        "source = \"bag://d.mcap\"\ntopic = \"/front/velodyne_packets\"\nspeed = \"max\"\nloop = true",
    ) else {
        panic!("a bag source")
    };
    assert_eq!(
        (b.topic.as_str(), b.speed, b.looping),
        ("/front/velodyne_packets", Speed::Max, true)
    );
    for (keys, says) in [
        ("source = \"pcap://d.pcap\"\ntopic = \"/x\"", "`topic`"),
        (
            "source = \"bag://d.db3\"\ntopic = \"x\"",
            "absolute ROS name",
        ),
        ("source = \"bag://\"", "names no file after bag://"),
        (
            "source = \"bag://d.db3\"\nseconds = 3",
            "applies only to sim://",
        ),
        ("source = \"bga://d.db3\"", "did you mean `bag`"),
    ] {
        let e = source(velodyne, keys).unwrap_err();
        assert!(e.contains(says), "{keys}: {e}");
    }
}

// hang timeouts
#[test]
fn hang_timeout_defaults_and_a_node_overrides_the_graph() {
    let origin = Path::new("graphs/h.toml");
    let text = "name = \"h\"\n[nodes.a]\nkind = \"synthetic\"\n\
                [nodes.b]\nkind = \"passthrough\"\ninput = \"a\"\n";
    let graph = parse(text, origin).unwrap();
    assert_eq!(graph.hang_timeout, DEFAULT_HANG_TIMEOUT);
    assert!(graph
        .nodes
        .iter()
        .all(|n| n.hang_timeout == DEFAULT_HANG_TIMEOUT));

    let text = "name = \"h\"\nhang_timeout_ms = 5000\n[nodes.a]\nkind = \"synthetic\"\n\
                [nodes.b]\nkind = \"passthrough\"\ninput = \"a\"\nhang_timeout_ms = 2500.5\n";
    let graph = parse(text, origin).unwrap();
    assert_eq!(graph.hang_timeout, Duration::from_secs(5));
    assert_eq!(
        graph.node("a").unwrap().hang_timeout,
        Duration::from_secs(5)
    );
    assert_eq!(
        graph.node("b").unwrap().hang_timeout,
        Duration::from_micros(2_500_500)
    );
    let listing = graph.to_string();
    assert!(listing.contains("hang timeout: 5000 ms"), "{listing}");
    assert!(listing.contains("hang_timeout = 2500.5 ms"), "{listing}");
}

#[test]
fn hang_timeout_at_or_below_the_stats_interval_is_refused_with_its_position() {
    let origin = Path::new("graphs/h.toml");
    let text = "name = \"h\"\nhang_timeout_ms = 1000\n[nodes.a]\nkind = \"synthetic\"\n\
                hang_timeout_ms = \"3 s\"\n[nodes.b]\nkind = \"passthrough\"\ninput = \"a\"\n\
                hang_timeout_ms = nan\n";
    let error = parse(text, origin).expect_err("bad hang timeouts");
    let items: Vec<_> = error
        .items
        .iter()
        .map(|d| (d.line, d.column, d.message.clone()))
        .collect();
    assert_eq!(items.len(), 3, "{items:#?}");
    assert_eq!((items[0].0, items[0].1), (2, 19), "{items:#?}");
    assert_eq!(
        items[0].2,
        "`hang_timeout_ms` must be a number of milliseconds from 1500 to 3600000 (longer than \
         the nodes' 1 s stats interval), found 1000"
    );
    assert_eq!((items[1].0, items[1].1), (5, 19), "{items:#?}");
    assert!(
        items[1]
            .2
            .starts_with("`hang_timeout_ms` in node `a` must be")
            && items[1].2.ends_with("found the string \"3 s\""),
        "{items:#?}"
    );
    assert_eq!((items[2].0, items[2].1), (9, 19), "{items:#?}");
    assert!(
        items[2]
            .2
            .starts_with("`hang_timeout_ms` in node `b` must be")
            && items[2].2.ends_with("found nan"),
        "{items:#?}"
    );
}

#[test]
fn sensor_address_may_name_the_port_the_sensor_sends_from() {
    let graph = |address: &str| {
        parse(
            &format!(
                "name = \"s\"\n[nodes.lidar]\nkind = \"velodyne\"\nmodel = \"VLP-16\"\n\
                 source = \"udp://0.0.0.0:2368\"\nsensor_address = \"{address}\"\n"
            ),
            Path::new("s.toml"),
        )
    };
    let udp = |address: &str| {
        let g = graph(address).unwrap();
        match lidarflow_kinds::sources::of(&g.nodes[0].kind) {
            Some(lidarflow_kinds::sources::Source::Udp(u)) => (u.sensor_address, u.sensor_port),
            other => panic!("{other:?}"),
        }
    };
    let ip = Some(std::net::Ipv4Addr::new(192, 168, 1, 201));
    assert_eq!(udp("192.168.1.201"), (ip, None));
    assert_eq!(udp("192.168.1.201:2368"), (ip, Some(2368)));
    for (bad, phrase) in [
        ("192.168.1.201:0", "port 0 is no sender's port"),
        ("192.168.1.201:99999", "or \"IP:PORT\""),
        ("sensor", "or \"IP:PORT\""),
    ] {
        let Err(d) = graph(bad) else {
            panic!("{bad} accepted")
        };
        assert_eq!((d.items[0].line, d.items[0].column), (6, 18), "{bad}");
        assert!(
            d.items[0].message.contains(phrase),
            "{bad}: {}",
            d.items[0].message
        );
    }
}

/// The one problem `parse` finds in `text`: (line, column, message).
fn one_problem(text: &str) -> (usize, usize, String) {
    let err = parse(text, Path::new("inline.toml")).expect_err("must be refused");
    assert_eq!(err.items.len(), 1, "{err}");
    let item = &err.items[0];
    (item.line, item.column, item.message.clone())
}

/// Regression: `work_ms = 1e308` passed `check` and the passthrough panicked converting
/// it to a Duration; `rate_hz = 1e-12` ran at ~5800 frames/s, `speed = 1e-300` at 74 Hz,
/// and `seconds = 1e308` ended a simulator at once. Each key now has a range.
#[test]
fn panics_on_float_to_duration_and_rate_conversions_are_refused_with_ranges() {
    let relay = |key: &str| {
        format!(
            "name = \"g\"\n[nodes.src]\nkind = \"synthetic\"\n[nodes.relay]\n\
             kind = \"passthrough\"\ninput = \"src\"\n{key}\n"
        )
    };
    for key in [
        "work_ms = 1e308",
        "sleep_ms = 1e308",
        "sleep_ms = 3600000.5",
    ] {
        let (line, column, message) = one_problem(&relay(key));
        let key_len = key.find(' ').unwrap();
        assert_eq!((line, column), (7, key_len + 4), "{message}");
        assert!(message.contains("from 0 to 3600000"), "{message}");
    }
    assert!(parse(&relay("work_ms = 3600000"), Path::new("g.toml")).is_ok());

    let synthetic = |key: &str| format!("name = \"g\"\n[nodes.src]\nkind = \"synthetic\"\n{key}\n");
    let (line, column, message) = one_problem(&synthetic("rate_hz = 1e-12"));
    assert_eq!((line, column), (4, 11));
    assert!(message.contains("from 0.25 to 1000"), "{message}");

    let sim = |key: &str| {
        format!(
            "name = \"g\"\n[nodes.lidar]\nkind = \"velodyne\"\nmodel = \"VLP-16\"\n\
             source = \"sim://street\"\n{key}\n"
        )
    };
    let (line, column, message) = one_problem(&sim("speed = 1e-300"));
    assert_eq!((line, column), (6, 9));
    assert!(message.contains("from 0.001 to 1000"), "{message}");
    let (_, _, message) = one_problem(&sim("seconds = 1e308"));
    assert!(message.contains("at most 31536000"), "{message}");
    assert!(parse(&sim("seconds = 5\nspeed = 0.001"), Path::new("g.toml")).is_ok());
}

/// The conversions themselves saturate, so a value that bypassed validation cannot panic.
#[test]
fn duration_conversions_saturate_instead_of_panicking() {
    use lidarflow_graph::{duration_ns, ms_to_duration, period_ns, seconds_to_ns};
    assert_eq!(ms_to_duration(1e308), Duration::MAX);
    assert_eq!(ms_to_duration(f64::NAN), Duration::ZERO);
    assert_eq!(ms_to_duration(-5.0), Duration::ZERO);
    assert_eq!(ms_to_duration(1.5), Duration::from_micros(1500));
    assert_eq!(duration_ns(Duration::MAX), u64::MAX);
    assert_eq!(seconds_to_ns(1e308), u64::MAX);
    assert_eq!(period_ns(1e-12), u64::MAX);
    assert_eq!(period_ns(10.0), 100_000_000);
    assert_eq!(period_ns(0.0), u64::MAX);
}

/// Regression: 10 000 nodes grew the launcher to 7.5 GB before it failed, and a node's
/// consumers beyond iceoryx2's limits failed at run time; both are refused by `check`.
#[test]
fn limits_check_did_not_catch_too_many_nodes_and_consumers_are_refused() {
    let mut text = "name = \"big\"\n[nodes.src]\nkind = \"synthetic\"\n".to_string();
    for i in 0..10_000 {
        text += &format!("[nodes.c{i}]\nkind = \"passthrough\"\ninput = \"src\"\n");
    }
    let start = std::time::Instant::now();
    let (line, column, message) = one_problem(&text);
    assert!(
        start.elapsed() < Duration::from_secs(2),
        "{:?}",
        start.elapsed()
    );
    // Node 257 is `c255`, whose table starts on line 2 + 3 + 255 * 3 + 1.
    assert_eq!((line, column), (3 + 255 * 3 + 1, 8), "{message}");
    assert!(
        message.contains("10001 nodes, more than the 256 a graph may have (MAX_NODES"),
        "{message}"
    );

    let mut text = "name = \"fan\"\n[nodes.src]\nkind = \"synthetic\"\n".to_string();
    for i in 0..65 {
        text += &format!("[nodes.c{i}]\nkind = \"passthrough\"\ninput = \"src\"\n");
    }
    let (line, column, message) = one_problem(&text);
    assert_eq!((line, column), (4 + 64 * 3 + 2, 9), "{message}");
    assert!(
        message.contains("`src` has 65 consumers, more than the 64 a node may feed"),
        "{message}"
    );
}

/// Regression: a 5 MB value was repeated whole in its error (30 MB of stderr in 6 s).
#[test]
fn messages_cut_long_quoted_values_to_80_characters_and_their_length() {
    let long = "k".repeat(5_000_000);
    let text = format!("name = \"g\"\n[nodes.x]\nkind = \"{long}\"\n");
    let (line, column, message) = one_problem(&text);
    assert_eq!((line, column), (3, 8));
    assert!(message.len() < 1000, "{} bytes", message.len());
    assert!(
        message.contains(&format!("`{}... (5000000 bytes)`", "k".repeat(80))),
        "{message}"
    );
    let dir = "d".repeat(5_000_000);
    let text = format!(
        "name = \"g\"\n[nodes.s]\nkind = \"synthetic\"\n[nodes.r]\nkind = \"record\"\n\
         input = \"s\"\ndir = \"{dir}\"\n"
    );
    let (line, column, message) = one_problem(&text);
    assert_eq!((line, column), (7, 7));
    assert!(message.len() < 1000, "{} bytes", message.len());
    assert!(message.contains("PATH_MAX"), "{message}");
}

/// Regression: a graph file with a non-UTF-8 byte was refused with no line or column.
#[test]
fn messages_give_non_utf8_bytes_a_line_and_column() {
    let dir = std::env::temp_dir().join(format!("lidarflow-graph-utf8-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let path = dir.join("bad.toml");
    std::fs::write(
        &path,
        b"name = \"x\"\n[nodes.a]\nkind = \"synt\xffhetic\"\n",
    )
    .unwrap();
    match load(&path) {
        Err(LoadError::Invalid(d)) => {
            assert_eq!((d.items[0].line, d.items[0].column), (3, 13), "{d}");
            assert!(d.items[0].message.contains("0xff"), "{d}");
            assert!(d.to_string().contains("bad.toml:3:13"), "{d}");
        }
        other => panic!("{other:?}"),
    }
    std::fs::remove_dir_all(&dir).unwrap();
}

/// Regression: `voxel_m = 1e-300` was reported as "leaf_m = 0", a key and a value the
/// user never wrote.
#[test]
fn messages_name_the_key_and_value_written_voxel_m_not_leaf_m() {
    let text = "name = \"g\"\n[nodes.s]\nkind = \"synthetic\"\n[nodes.f]\nkind = \"filter\"\n\
                input = \"s\"\nvoxel_m = 1e-300\n";
    let (line, column, message) = one_problem(text);
    assert_eq!((line, column), (7, 11));
    assert!(
        message.contains("`voxel_m`") && message.contains("found 1e-300"),
        "{message}"
    );
    assert!(!message.contains("leaf_m"), "{message}");
}

/// A kind's table is read with serde; a misspelt required key is both missing and
/// unknown, and the unknown one gets its suggestion even though the node cannot be
/// built (the old readers said only "has no `model`").
#[test]
fn a_misspelt_required_key_is_named_missing_and_suggested() {
    let text = "name = \"g\"\n[nodes.lidar]\nkind = \"velodyne\"\nmoel = \"VLP-16\"\n\
                source = \"sim://street\"\n";
    let err = parse(text, Path::new("g.toml")).expect_err("refused");
    let messages: Vec<String> = err
        .items
        .iter()
        .map(|d| format!("{}:{}: {}", d.line, d.column, d.message))
        .collect();
    assert_eq!(messages.len(), 2, "{messages:#?}");
    assert!(
        messages[0].starts_with("2:8: node `lidar` (kind velodyne) has no `model`"),
        "{messages:#?}"
    );
    assert!(
        messages[1].starts_with(
            "4:1: unknown key `moel` in node `lidar` (kind velodyne); did you mean `model`?"
        ),
        "{messages:#?}"
    );
}

/// Inside an inline table only the key at fault is dropped before the table is read
/// again, so every problem of a filter step is found (the old reader stopped at the
/// first), each in the kind's own words.
#[test]
fn every_problem_of_an_inline_table_is_reported() {
    let text = "name = \"g\"\n[nodes.src]\nkind = \"synthetic\"\n[nodes.f]\nkind = \"filter\"\n\
                input = \"src\"\nstatistical = { k = 1, std_ratio = -1, kk = 3 }\n";
    let err = parse(text, Path::new("g.toml")).expect_err("refused");
    let messages: Vec<String> = err
        .items
        .iter()
        .map(|d| format!("{}:{}: {}", d.line, d.column, d.message))
        .collect();
    assert_eq!(
        messages,
        [
            "7:21: `k` of `statistical` in node `f` must be an integer from 2 to 10000 \
             (neighbours), found 1",
            "7:36: `std_ratio` of `statistical` in node `f` must be a positive number, found -1",
            "7:40: unknown key `kk` in `statistical` in node `f`; did you mean `k`?",
        ]
    );
}

/// A value of the wrong type is reported in the kind's words, with the range it must be
/// in, exactly as one of the right type out of the range.
#[test]
fn a_wrong_type_and_a_wrong_value_read_the_same() {
    let relay =
        |value: &str| format!("name = \"g\"\n[nodes.src]\nkind = \"synthetic\"\nrings = {value}\n");
    let (_, _, typed) = one_problem(&relay("\"sixteen\""));
    let (_, _, ranged) = one_problem(&relay("200"));
    let expect = "`rings` in node `src` must be an integer from 1 to 128, found";
    assert_eq!(typed, format!("{expect} the string \"sixteen\""));
    assert_eq!(ranged, format!("{expect} 200"));
}

#[test]
fn a_sensor_s_mount_is_read_and_its_mistakes_are_reported_where_they_are() {
    let graph = |mount: &str| {
        parse(
            &format!(
                "name = \"m\"\n[nodes.lidar]\nkind = \"velodyne\"\nmodel = \"VLP-16\"\n\
                 source = \"sim://street\"\nmount = {mount}\n"
            ),
            Path::new("m.toml"),
        )
    };
    let g = graph("{ xyz_m = [1.0, 0.0, 1.8], rpy_deg = [0.0, 0.0, 90.0] }").unwrap();
    let velodyne = g.nodes[0]
        .kind
        .get::<lidarflow_kinds::velodyne::VelodyneParams>()
        .unwrap();
    let mount = velodyne.mount.expect("a mount");
    let turned = mount.apply_xyz([1.0, 0.0, 0.0]);
    assert!((turned[0] - 1.0).abs() < 1e-6 && (turned[1] - 1.0).abs() < 1e-6);
    assert!((turned[2] - 1.8).abs() < 1e-6);
    for (bad, column, phrase) in [
        (
            "{ xyz_m = [1.0, 0.0] }",
            19,
            "3 numbers, the sensor's x, y, z",
        ),
        ("{ xyz_m = [0.0, 0.0, 500.0] }", 19, "each within 100 m"),
        (
            "{ rpy_deg = [0.0, 0.0, \"north\"] }",
            21,
            "3 angles, roll, pitch, yaw",
        ),
        (
            "{ rpy_deg = [0.0, 0.0, 90.0], quaternion_xyzw = [0.0, 0.0, 0.0, 1.0] }",
            39,
            "gives its rotation twice",
        ),
        ("{ quaternion_xyzw = [0.0, 0.0, 0.0, 0.0] }", 29, "is zero"),
        ("{ xyz = [0.0, 0.0, 1.0] }", 11, "unknown key `xyz`"),
        ("[1.0, 0.0, 1.8]", 9, "an inline table such as"),
    ] {
        let Err(d) = graph(bad) else {
            panic!("{bad} accepted")
        };
        let item = &d.items[0];
        assert!(item.message.contains(phrase), "{bad}: {}", item.message);
        assert_eq!(
            (item.line, item.column),
            (6, column),
            "{bad}: {}",
            item.message
        );
    }
}

// Fan-in: `inputs = [...]` on a merge.

/// The problems of graph text `text` (which must be refused), as (line, column, message).
fn refused(text: &str) -> Vec<(usize, usize, String)> {
    match parse(text, Path::new("fan_in.toml")) {
        Err(d) => d
            .items
            .into_iter()
            .map(|i| (i.line, i.column, i.message))
            .collect(),
        Ok(graph) => panic!("accepted:\n{graph}"),
    }
}

const TWO_SOURCES: &str = "name = \"g\"\n\
    [nodes.a]\nkind = \"synthetic\"\n\
    [nodes.b]\nkind = \"synthetic\"\nrings = 4\n";

#[test]
fn a_merge_reads_several_inputs_and_holds_their_points_together() {
    let text = format!(
        "{TWO_SOURCES}[nodes.rec]\nkind = \"record\"\ninput = \"m\"\ndir = \"out\"\n\
         [nodes.m]\nkind = \"merge\"\ninputs = [\"b\", \"a\"]\n"
    );
    let graph = parse(&text, Path::new("fan_in.toml")).unwrap();
    let (a, b, m) = (
        graph.node("a").unwrap(),
        graph.node("b").unwrap(),
        graph.node("m").unwrap(),
    );
    // The file's order of inputs is kept; the merge comes after both, before its reader.
    assert_eq!(m.inputs, vec![b.id, a.id]);
    assert!(m.id > a.id && m.id > b.id && graph.node("rec").unwrap().id > m.id);
    assert_eq!(m.max_points, a.max_points + b.max_points);
    assert_eq!(graph.consumers(a.id).count(), 1);
    assert!(!graph.is_leaf(b.id));
    // `lidarflow check`'s table names both inputs.
    assert!(graph.to_string().contains("a,b") || graph.to_string().contains("b,a"));
}

#[test]
fn inputs_on_a_kind_that_reads_one_is_refused() {
    let text = format!("{TWO_SOURCES}[nodes.f]\nkind = \"passthrough\"\ninputs = [\"a\", \"b\"]\n");
    let found = refused(&text);
    assert_eq!(found.len(), 1, "{found:#?}");
    assert_eq!((found[0].0, found[0].1), (9, 1));
    assert!(
        found[0]
            .2
            .contains("(kind passthrough) reads one input; write `input = \"...\"`"),
        "{}",
        found[0].2
    );
}

#[test]
fn bad_inputs_lists_are_refused_at_their_item() {
    let cases = [
        (
            "inputs = [\"a\", \"c\"]",
            16,
            "reads `c`, but there is no node named `c`",
        ),
        ("inputs = [\"a\", \"a\"]", 16, "names `a` twice"),
        ("inputs = []", 1, "is empty"),
        ("inputs = \"a\"", 10, "must be an array of node names"),
        (
            "inputs = [\"a\", 3]",
            16,
            "must list node names (strings), found",
        ),
        (
            "input = \"a\"\ninputs = [\"a\", \"b\"]",
            1,
            "sets both `input` and `inputs`",
        ),
    ];
    for (line, column, phrase) in cases {
        let text = format!("{TWO_SOURCES}[nodes.m]\nkind = \"merge\"\n{line}\n");
        let found = refused(&text);
        assert_eq!(found.len(), 1, "{line}: {found:#?}");
        assert_eq!(found[0].1, column, "{line}: {}", found[0].2);
        assert!(found[0].2.contains(phrase), "{line}: {}", found[0].2);
    }
}

#[test]
fn a_merge_without_inputs_is_told_to_name_them() {
    let found = refused(&format!("{TWO_SOURCES}[nodes.m]\nkind = \"merge\"\n"));
    assert_eq!(found.len(), 1, "{found:#?}");
    assert!(
        found[0].2.contains("add `inputs = [\"...\", \"...\"]`"),
        "{}",
        found[0].2
    );
}

#[test]
fn a_cycle_through_a_merge_is_refused() {
    let text = format!(
        "{TWO_SOURCES}[nodes.m]\nkind = \"merge\"\ninputs = [\"a\", \"f\"]\n\
         [nodes.f]\nkind = \"passthrough\"\ninput = \"m\"\n"
    );
    let found = refused(&text);
    // At the entry that closes the loop: `"f"` in m's inputs, not its first input.
    assert!(
        found
            .iter()
            .any(|(l, c, m)| (*l, *c) == (9, 16) && m.contains("cycle: m -> f -> m")),
        "{found:#?}"
    );
}

#[test]
fn merge_sync_values_are_checked() {
    let text = format!(
        "{TWO_SOURCES}[nodes.m]\nkind = \"merge\"\ninputs = [\"a\", \"b\"]\n\
         timeout_ms = 200\nmax_age_ms = 100\nclock = \"gps\"\n"
    );
    let found = refused(&text);
    assert_eq!(found.len(), 2, "{found:#?}");
    assert!(found
        .iter()
        .any(|(l, _, m)| *l == 11 && m.contains("is below `timeout_ms`")));
    assert!(
        found
            .iter()
            .any(|(l, _, m)| *l == 12 && m.contains("`clock`")),
        "{found:#?}"
    );
}
