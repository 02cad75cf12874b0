//! The wire contract: what a node process and the rest of its graph agree on, written
//! down once. A node built on this crate keeps it by construction; the Python package
//! (`python/`) runs on this crate too and checks its point layout against [`POINT_LAYOUT`]
//! at import; the tests below pin every number here, so a change to any is a test
//! failure, not a silent mismatch between processes.
//!
//! **Start.** The launcher starts a node with its [`crate::NodeSpec`] as JSON in
//! `LIDARFLOW_NODE_SPEC` (its graph, name, id, topic sizes, budgets, buffer) and its own
//! pid in `LIDARFLOW_PARENT_PID`. The node asks the kernel for SIGTERM when the launcher
//! dies and reads its parameters from the graph file itself. A configuration it refuses
//! ends it with exit status 2 (the graph stops); any other failure with 1 (it is
//! restarted as its `restart` says).
//!
//! **Topics** (iceoryx2 services, all of one graph's under `lidarflow/{graph}/`):
//! - `lidarflow/{graph}/{node}/points`: the node's frames, publish-subscribe of
//!   `[Point]` (type name `lidarflow::Point`, 24 bytes, [`POINT_LAYOUT`]) with a
//!   [`crate::FrameHeader`] user header (`lidarflow::FrameHeader`, [`HEADER_LAYOUT`]); an
//!   event service of the same name wakes its subscribers after each frame.
//!   `.../boxes` and `.../poses` are the cluster's and mapper's side topics.
//! - `lidarflow/{graph}/{node}/ready`: an event service. Each consumer, once it has
//!   looked at its input's publisher, notifies it with its own node id as the event id;
//!   the producer sends its first frame when every consumer has (at most 1 s in a live
//!   graph; as long as it takes in a batch replay).
//! - `lidarflow/{graph}/{node}/stats`: once a second, the node's counters and latency
//!   histograms (a `lidarflow::StatsHeader` and its encoded payload), which the
//!   launcher's table, `profile`, `list` and hang detection read.
//!
//! **A frame.** The source numbers frames from 0, one up per frame (`sequence`; a gap
//! downstream is a frame lost upstream) and stamps point times (realtime clock) and
//! `source_complete_ns` (monotonic clock, shared by every process). Each stage that
//! publishes copies the input's header, appends one `StageStamp` (its node id, its own
//! output count, when it received and when it published the frame; at most 16 stages),
//! and sets `point_count`. The points are the first `point_count` places of the sample.
//!
//! **Stop.** SIGINT or SIGTERM asks a node to stop: it finishes the frame in hand, calls
//! its stage's `finish`, sends its last stats and exits 0 within about 2 s (or the
//! launcher kills it). A source that has ended stays up until the launcher stops the
//! graph.

use lidarflow_cloud::{FrameHeader, Point, StageStamp};

/// One field of a `#[repr(C)]` record on the wire: its name, byte offset and size.
pub type Field = (&'static str, usize, usize);

/// `size_of` a field of `$t`, without a value.
macro_rules! field {
    ($t:ty, $name:ident, $wire:literal) => {
        (
            $wire,
            std::mem::offset_of!($t, $name),
            size_of_field(|r: &$t| &r.$name),
        )
    };
}

/// The size of the field a projection returns.
const fn size_of_field<T, F>(_: fn(&T) -> &F) -> usize {
    std::mem::size_of::<F>()
}

/// A point: the fields of `lidarflow_cloud::Point`, little-endian, as the Python
/// package's `POINT_DTYPE` names them (`time_ns` is `time_offset_ns`, `return` is
/// `return_index`).
pub const POINT_LAYOUT: [Field; 10] = [
    field!(Point, x, "x"),
    field!(Point, y, "y"),
    field!(Point, z, "z"),
    field!(Point, intensity, "intensity"),
    field!(Point, ring, "ring"),
    field!(Point, return_index, "return"),
    field!(Point, time_offset_ns, "time_ns"),
    field!(Point, cluster, "cluster"),
    field!(Point, label, "label"),
    field!(Point, sensor, "sensor"),
];

/// A frame's header, before its stamps (`stages`, 16 of [`STAMP_LAYOUT`]).
pub const HEADER_LAYOUT: [Field; 10] = [
    field!(FrameHeader, sequence, "sequence"),
    field!(FrameHeader, first_point_ns, "first_point_ns"),
    field!(FrameHeader, last_point_ns, "last_point_ns"),
    field!(FrameHeader, source_complete_ns, "source_complete_ns"),
    field!(FrameHeader, point_count, "point_count"),
    field!(FrameHeader, stage_count, "stage_count"),
    field!(FrameHeader, flags, "flags"),
    field!(FrameHeader, reserved, "reserved"),
    field!(FrameHeader, ground_plane, "ground_plane"),
    field!(FrameHeader, stages, "stages"),
];

/// One stage's stamp in a header.
pub const STAMP_LAYOUT: [Field; 4] = [
    field!(StageStamp, node_id, "node_id"),
    field!(StageStamp, output_index, "output_index"),
    field!(StageStamp, received_ns, "received_ns"),
    field!(StageStamp, published_ns, "published_ns"),
];

#[cfg(test)]
mod tests {
    use super::*;
    use lidarflow_bus::TopicSpec;

    fn spec() -> TopicSpec {
        TopicSpec {
            graph: "g".into(),
            node: "n".into(),
            max_points: 1,
            consumers: 1,
            buffer: 1,
            lossless: false,
        }
    }

    #[test]
    fn the_topics_are_named_as_written() {
        assert_eq!(spec().service::<Point>(), "lidarflow/g/n/points");
        assert_eq!(
            spec().service::<lidarflow_cloud::ClusterBox>(),
            "lidarflow/g/n/boxes"
        );
        assert_eq!(spec().stats_service(), "lidarflow/g/n/stats");
    }

    #[test]
    fn a_point_is_24_bytes_laid_out_as_written() {
        assert_eq!(std::mem::size_of::<Point>(), 24);
        let written: Vec<(&str, usize, usize)> = vec![
            ("x", 0, 4),
            ("y", 4, 4),
            ("z", 8, 4),
            ("intensity", 12, 2),
            ("ring", 14, 1),
            ("return", 15, 1),
            ("time_ns", 16, 4),
            ("cluster", 20, 2),
            ("label", 22, 1),
            ("sensor", 23, 1),
        ];
        assert_eq!(POINT_LAYOUT.to_vec(), written);
    }

    #[test]
    fn a_header_is_laid_out_as_written_with_16_stamps_of_24_bytes() {
        let written: Vec<(&str, usize, usize)> = vec![
            ("sequence", 0, 8),
            ("first_point_ns", 8, 8),
            ("last_point_ns", 16, 8),
            ("source_complete_ns", 24, 8),
            ("point_count", 32, 4),
            ("stage_count", 36, 4),
            ("flags", 40, 4),
            ("reserved", 44, 4),
            ("ground_plane", 48, 16),
            ("stages", 64, 16 * 24),
        ];
        assert_eq!(HEADER_LAYOUT.to_vec(), written);
        assert_eq!(
            STAMP_LAYOUT.to_vec(),
            vec![
                ("node_id", 0, 4),
                ("output_index", 4, 4),
                ("received_ns", 8, 8),
                ("published_ns", 16, 8)
            ]
        );
        assert_eq!(std::mem::size_of::<FrameHeader>(), 64 + 16 * 24);
    }
}
