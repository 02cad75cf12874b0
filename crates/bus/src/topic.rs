//! How big each service is, and what it costs in shared memory.

use lidarflow_cloud::{FrameHeader, Point};

use crate::Item;

/// Subscriber places a points topic keeps beyond its consumers, for monitors
/// (`lidarflow echo`, `profile`, a test) that attach to a running graph.
pub const MONITOR_SLOTS: usize = 2;

/// Frames a subscriber may hold at once: the one it works on, plus one so a stage can
/// keep its previous frame (e.g. registration against the last scan).
pub const MAX_BORROWED: usize = 2;

/// Samples a publisher may have loaned at once: one being filled.
pub const MAX_LOANED: usize = 1;

/// Stats samples the launcher's subscriber buffers per node (one arrives per second).
pub const STATS_BUFFER: usize = 8;

/// Largest encoded stats payload, bytes: two V2 histograms of lidarflow's bounds stay
/// far below this (run-length encoded; ~200 bytes each for typical distributions).
pub const STATS_MAX_BYTES: usize = 64 * 1024;

/// The most node ids a graph's ready handshake carries: consumers signal with their id,
/// so every id stays below this (the graph crate's `MAX_NODES` must not exceed it).
pub const MAX_NODE_IDS: usize = 256;

/// Everything that sizes one node's output topic; every process of a graph computes the
/// same spec from the same graph file (`lidarflow_node::spec` builds it from a graph).
#[derive(Debug, Clone, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub struct TopicSpec {
    /// Graph name.
    pub graph: String,
    /// Publishing node's name.
    pub node: String,
    /// Most points one frame may carry.
    pub max_points: usize,
    /// Consumers in the graph (monitor slots are added on top).
    pub consumers: usize,
    /// Largest subscriber buffer among the consumers, frames.
    pub buffer: usize,
    /// Every frame must be delivered (a batch replay): a full subscriber buffer makes
    /// the publisher wait instead of overwriting the oldest frame.
    pub lossless: bool,
}

impl TopicSpec {
    /// The points service name: `lidarflow/{graph}/{node}/points`.
    pub fn points_service(&self) -> String {
        self.service::<Point>()
    }

    /// The service name of this node's frames of `T`: `lidarflow/{graph}/{node}/{T::TOPIC}`.
    pub fn service<T: Item>(&self) -> String {
        format!("lidarflow/{}/{}/{}", self.graph, self.node, T::TOPIC)
    }

    /// The stats service name: `lidarflow/{graph}/{node}/stats`.
    pub fn stats_service(&self) -> String {
        format!("lidarflow/{}/{}/stats", self.graph, self.node)
    }

    /// Subscriber places: consumers plus monitors.
    pub fn max_subscribers(&self) -> usize {
        self.consumers + MONITOR_SLOTS
    }

    /// iceoryx2 nodes (processes) that may have the topic's services open at once: the
    /// producer, each subscriber place, and the launcher, twice over, since a crashed
    /// process's node stays registered until the next one that opens the service
    /// cleans it up. iceoryx2's default (20 for publish-subscribe, 36 for events) made
    /// the 20th consumer of a node fail with `ExceedsMaxNumberOfNodes`.
    pub fn max_nodes(&self) -> usize {
        2 * (self.max_subscribers() + 2)
    }

    /// Samples the publisher preallocates: iceoryx2 reserves, per publisher, room for
    /// every subscriber's full buffer and borrowed samples plus its own loans
    /// (`max_subscribers * (buffer + borrowed) + history + loaned`, history = 0).
    pub fn samples(&self) -> usize {
        self.max_subscribers() * (self.buffer + MAX_BORROWED) + MAX_LOANED
    }

    /// Bytes of one sample: the frame header and `max_points` points (iceoryx2's own
    /// chunk header of a few dozen bytes is not counted).
    pub fn sample_bytes(&self) -> usize {
        std::mem::size_of::<FrameHeader>() + self.max_points * std::mem::size_of::<Point>()
    }

    /// Shared memory the topic's data segment takes: `samples() * sample_bytes()`.
    ///
    /// Example: a VLP-16 frame (16 x 1800 = 28 800 points, 691 kB), two consumers,
    /// buffer 4: (2 + 2) * (4 + 2) + 1 = 25 samples = 17.3 MB.
    pub fn shared_memory_bytes(&self) -> usize {
        self.samples() * self.sample_bytes()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn vlp16_example_in_the_docs_holds() {
        let spec = TopicSpec {
            graph: "g".into(),
            node: "lidar".into(),
            max_points: 28_800,
            consumers: 2,
            buffer: 4,
            lossless: false,
        };
        assert_eq!(spec.samples(), 25);
        let mb = spec.shared_memory_bytes() as f64 / 1e6;
        assert!((mb - 17.3).abs() < 0.05, "{mb}");
        assert_eq!(spec.points_service(), "lidarflow/g/lidar/points");
    }
}
