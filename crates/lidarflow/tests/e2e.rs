//! The launcher's end-to-end tests, one module per file beside this one, in one test
//! binary: `cargo test --release -p lidarflow --test e2e viewer::` runs one file's tests.
//!
//! One binary rather than one per file: each binary compiled its own copy of `common`
//! and of the dependencies' generic code (about 14 s of CPU each in release, 21 of them),
//! and Cargo runs test binaries one after another, so a file whose tests wait on a
//! replay's pace left the second core idle. Tests of different files now share the test
//! threads; tests that must not overlap (the example binary, a node's iceoryx2 files)
//! still take their file's lock, and every graph, folder and port is named per test.
//! `overload.rs`, which needs the machine to itself, is a binary of its own.

mod common;

mod architecture;
mod bridge;
mod exec;
mod faults;
mod files;
mod graph_run;
mod introspect;
mod mapping;
mod merge;
mod ouster;
mod perception;
mod profile;
mod python;
mod restart;
mod ros2;
mod rosbag;
mod sim_rig;
mod soak;
mod velodyne_sources;
mod viewer;
