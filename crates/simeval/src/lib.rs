//! Perception scored against the simulator's ground truth: decoded street drives with each point's truth, a graph file's obstacle chain on them, object recall.
//!
//! The benchmarks (`bench/cluster`) and the accuracy tests share this, so the claims
//! the README makes are measured by one piece of code:
//!
//! - [`street_frames`] simulates a VLP-16 drive down [`Scene::street`] (genuine
//!   packets), decodes it with `lidarflow-velodyne` and pairs every decoded point with
//!   the simulator's truth of the firing it came from ([`Frame`]);
//!   [`street_frames_every`] gives every n-th of those frames without simulating the
//!   others (the simulator seeks), for tests.
//! - [`Chain`] is a graph file's `filter -> ground -> cluster` (e.g.
//!   `graphs/vlp16.toml`), run in one thread on such frames with the truth carried
//!   through the filter.
//! - [`objects`] matches clusters to the true cars and pedestrians: object recall and
//!   precision per class.

pub mod objects;

use std::path::Path;

use anyhow::{bail, Context};
use lidarflow_cloud::{label, ClusterBox, Point};
use lidarflow_kinds::cluster::ClusterParams;
use lidarflow_kinds::filter::FilterParams;
use lidarflow_kinds::ground::GroundParams;
use lidarflow_sim::{
    Echo, GroundTruth, PacketSimulator, Scene, Trajectory, Vlp16Config, DATA_PACKET_BYTES,
    RETURNS_PER_PACKET,
};
use lidarflow_velodyne::{Decoder, DecoderConfig, FrameInfo, FrameSink, Model, PointSink};

/// One decoded revolution with the truth of every point.
#[derive(Debug, Clone)]
pub struct Frame {
    /// The decoded points, in decoder order; each point's `label` is its truth's
    /// ground or not ground (what a perfect ground stage would write).
    pub points: Vec<Point>,
    /// The truth of `points[i]` (its echo is always [`Echo::Hit`]).
    pub truth: Vec<GroundTruth>,
    /// Sensor time of the first and last point, ns since the epoch.
    pub first_point_ns: u64,
    /// See `first_point_ns`.
    pub last_point_ns: u64,
}

/// Collects decoded points, pairing each with the next returned firing's truth.
struct Collect {
    returns: Vec<GroundTruth>,
    cursor: usize,
    points: Vec<Point>,
    truth: Vec<GroundTruth>,
    frames: Vec<Frame>,
    unpaired: usize,
}

impl PointSink for Collect {
    fn push(&mut self, point: Point) -> bool {
        match self.returns.get(self.cursor) {
            Some(&t) => {
                let mut p = point;
                p.label = if t.class.is_ground() {
                    label::GROUND
                } else {
                    label::NOT_GROUND
                };
                self.points.push(p);
                self.truth.push(t);
            }
            None => self.unpaired += 1,
        }
        self.cursor += 1;
        true
    }
}

impl FrameSink for Collect {
    fn finish(&mut self, frame: &FrameInfo) {
        let points = std::mem::take(&mut self.points);
        let truth = std::mem::take(&mut self.truth);
        if !frame.partial {
            self.frames.push(Frame {
                points,
                truth,
                first_point_ns: frame.first_point_ns,
                last_point_ns: frame.last_point_ns,
            });
        }
    }
}

/// A simulated drive being decoded packet by packet.
struct Stream {
    sim: PacketSimulator,
    decoder: Decoder,
    sink: Collect,
    packet: [u8; DATA_PACKET_BYTES],
    truth: [GroundTruth; RETURNS_PER_PACKET],
}

impl Stream {
    /// The default street drive (5 m/s down the right lane) in the street of `seed`,
    /// with the default sensor (its range noise and dropouts from its own seed, 0).
    fn street(seed: u64) -> anyhow::Result<Self> {
        let sim = PacketSimulator::new(
            Scene::street(seed),
            Trajectory::street(),
            Vlp16Config::default(),
        )
        .map_err(|e| anyhow::anyhow!("simulator: {e}"))?;
        Ok(Self {
            sim,
            decoder: Decoder::new(DecoderConfig::new(Model::Vlp16))?,
            sink: Collect {
                returns: Vec::with_capacity(RETURNS_PER_PACKET),
                cursor: 0,
                points: Vec::new(),
                truth: Vec::new(),
                frames: Vec::new(),
                unpaired: 0,
            },
            packet: [0; DATA_PACKET_BYTES],
            truth: [GroundTruth::default(); RETURNS_PER_PACKET],
        })
    }

    /// Simulates and decodes the next packet.
    fn step(&mut self) -> anyhow::Result<()> {
        let stamp = self.sim.next_packet(&mut self.packet, &mut self.truth);
        // The decoder emits the returned firings in (block, channel) order, skipping
        // misses and dropouts (distance 0); the count is checked below.
        self.sink.returns.clear();
        self.sink
            .returns
            .extend(self.truth.iter().filter(|t| t.echo == Echo::Hit));
        self.sink.cursor = 0;
        self.decoder
            .push_packet(&self.packet, stamp.capture_ns, &mut self.sink);
        if self.sink.cursor != self.sink.returns.len() {
            bail!(
                "packet {}: decoded {} points but the truth has {} returns",
                stamp.index,
                self.sink.cursor,
                self.sink.returns.len()
            );
        }
        if self.sink.unpaired > 0 {
            bail!("{} decoded points had no truth", self.sink.unpaired);
        }
        Ok(())
    }
}

/// Data packets in `seconds` of a drive.
fn packets_in(seconds: f64) -> u64 {
    (seconds * PacketSimulator::packets_per_second()).ceil() as u64
}

/// The whole revolutions decoded from the first `seconds` of the default street drive
/// in the street of `seed` (see [`Scene::street`]; the sensor is the default
/// [`Vlp16Config`]), and the simulator (for its true poses).
pub fn street_frames(seconds: f64, seed: u64) -> anyhow::Result<(Vec<Frame>, PacketSimulator)> {
    let mut stream = Stream::street(seed)?;
    for _ in 0..packets_in(seconds) {
        stream.step()?;
    }
    // The open frame is partial: dropped.
    stream.decoder.flush(&mut stream.sink);
    Ok((stream.sink.frames, stream.sim))
}

/// Every `every`-th frame of [`street_frames`]`(seconds, seed)`, starting with the first,
/// the same points and truth, simulating only the packets around them: the simulator
/// seeks to a few packets before each wanted revolution and the decoder starts afresh
/// there (its first, partial frame is dropped).
pub fn street_frames_every(seconds: f64, seed: u64, every: usize) -> anyhow::Result<Vec<Frame>> {
    let every = every.max(1) as u64;
    let mut stream = Stream::street(seed)?;
    let packets = packets_in(seconds);
    let revolution_ns = 60e9 / f64::from(stream.sim.config().rpm);
    let packet_ns = 1e9 / PacketSimulator::packets_per_second();
    let epoch_ns = stream.sim.config().start_epoch_ns;
    // The first whole revolution, found by decoding from the start.
    while stream.sink.frames.is_empty() && stream.sim.next_index() < packets {
        stream.step()?;
    }
    let Some(first_ns) = stream.sink.frames.first().map(|f| f.first_point_ns) else {
        return Ok(Vec::new());
    };
    let mut wanted = 0u64;
    loop {
        wanted += every;
        let start_ns = first_ns as f64 + wanted as f64 * revolution_ns;
        // Three packets (4 ms) early: the decoder's rate estimate settles before the
        // revolution starts, and the previous revolution's end stays out.
        let at = ((start_ns - epoch_ns as f64) / packet_ns).floor() as u64;
        let at = at.saturating_sub(3);
        if at >= packets {
            break;
        }
        stream.decoder.flush(&mut stream.sink);
        stream.sim.seek(at);
        let have = stream.sink.frames.len();
        while stream.sink.frames.len() == have && stream.sim.next_index() < packets {
            stream.step()?;
        }
        let Some(frame) = stream.sink.frames.get(have) else {
            break;
        };
        let off_ns = frame.first_point_ns as f64 - start_ns;
        if off_ns.abs() > 0.5 * revolution_ns {
            bail!(
                "revolution {wanted} began {:.1} ms from where it was expected",
                off_ns * 1e-6
            );
        }
    }
    Ok(stream.sink.frames)
}

/// A graph file's obstacle chain, `filter -> ground -> cluster`, run on frames with
/// truth in one thread (each stage as its node runs it).
#[derive(Debug)]
pub struct Chain {
    /// The filter node's steps.
    pub steps: Vec<lidarflow_filter::Step>,
    /// The ground node's method.
    pub ground: lidarflow_segment::Method,
    /// The cluster node's parameters.
    pub cluster: ClusterParams,
    filter_ws: lidarflow_filter::Workspace,
    ground_ws: lidarflow_segment::Workspace,
    cluster_ws: lidarflow_cluster::Workspace,
    out: Vec<Point>,
    boxes: Vec<ClusterBox>,
}

impl Chain {
    /// The first `filter`, `ground` and `cluster` nodes of the graph file at `path`
    /// (e.g. `graphs/vlp16.toml`).
    pub fn from_graph(path: &Path) -> anyhow::Result<Self> {
        let graph = lidarflow_kinds::load(path).with_context(|| format!("{}", path.display()))?;
        let steps = graph.first::<FilterParams>().map(|p| p.steps.clone());
        let ground = graph.first::<GroundParams>().map(|p| p.method);
        let cluster = graph.first::<ClusterParams>().cloned();
        let (Some(steps), Some(ground), Some(cluster)) = (steps, ground, cluster) else {
            bail!("{} lacks a filter, ground or cluster node", path.display());
        };
        Ok(Self {
            boxes: vec![ClusterBox::default(); cluster.max_clusters],
            steps,
            ground,
            cluster,
            filter_ws: lidarflow_filter::Workspace::new(),
            ground_ws: lidarflow_segment::Workspace::new(),
            cluster_ws: lidarflow_cluster::Workspace::new(),
            out: Vec::new(),
        })
    }

    /// The frame through the filter and ground stages, with each kept point's truth
    /// (the filter steps keep points in order and unchanged, so the k-th output point
    /// is the next equal input point).
    pub fn ground(&mut self, frame: &Frame) -> anyhow::Result<Frame> {
        let mut filtered = vec![Point::default(); frame.points.len()];
        let n = lidarflow_filter::apply(
            &self.steps,
            &frame.points,
            &mut filtered,
            &mut self.filter_ws,
        )?;
        filtered.truncate(n);
        let mut truth = Vec::with_capacity(n);
        let mut at = 0;
        for p in &filtered {
            while at < frame.points.len() && frame.points[at] != *p {
                at += 1;
            }
            let Some(&t) = frame.truth.get(at) else {
                bail!("a filtered point is not in its frame (a filter step that moves points?)");
            };
            truth.push(t);
            at += 1;
        }
        let mut points = vec![Point::default(); n];
        lidarflow_segment::segment(&self.ground, &filtered, &mut points, &mut self.ground_ws)?;
        Ok(Frame {
            points,
            truth,
            first_point_ns: frame.first_point_ns,
            last_point_ns: frame.last_point_ns,
        })
    }

    /// The whole chain: the frame after the ground stage (see [`Self::ground`]), its
    /// points as the cluster stage writes them (cluster ids set) and the boxes (at most
    /// the node's `max_clusters`, the largest kept, as the node does).
    pub fn run(&mut self, frame: &Frame) -> anyhow::Result<(Frame, &[Point], &[ClusterBox])> {
        let grounded = self.ground(frame)?;
        let n = grounded.points.len();
        self.out.resize(n, Point::default());
        let r = lidarflow_cluster::cluster(
            &self.cluster.method,
            self.cluster.box_fit,
            &grounded.points,
            &mut self.out,
            &mut self.boxes,
            &mut self.cluster_ws,
        )?;
        Ok((grounded, &self.out[..n], &self.boxes[..r.clusters]))
    }
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]
    use super::*;

    #[test]
    fn seeking_gives_the_same_frames_as_decoding_the_whole_drive() {
        let (all, _) = street_frames(3.2, 8).unwrap();
        let some = street_frames_every(3.2, 8, 4).unwrap();
        let expected: Vec<&Frame> = all.iter().step_by(4).collect();
        assert!(expected.len() >= 7, "{} frames", expected.len());
        assert_eq!(some.len(), expected.len());
        for (a, b) in some.iter().zip(expected) {
            assert_eq!(
                (a.first_point_ns, a.last_point_ns),
                (b.first_point_ns, b.last_point_ns)
            );
            assert!(a.points == b.points, "points differ");
            assert!(a.truth == b.truth, "truth differs");
            assert!(a.points.len() > 20_000);
        }
    }
}
