//! Frames from the simulator's street drive, decoded by the real VLP-16 decoder, with
//! the ground truth the simulator knows.
#![allow(dead_code, clippy::unwrap_used, clippy::expect_used)]

use lidarflow_cloud::Point;
use lidarflow_register::Pose;
use lidarflow_sim::{Echo, GroundTruth, PacketSimulator, Scene, Trajectory, Vlp16Config};
use lidarflow_velodyne::{Decoder, DecoderConfig, FrameInfo, FrameSink, Model, PointSink};

/// One decoded revolution.
pub struct Frame {
    pub points: Vec<Point>,
    /// Ground truth of each point, in the same order (the decoder emits returns in
    /// firing order, skipping misses and dropouts; so does this list).
    pub truth: Vec<GroundTruth>,
    pub start_ns: u64,
    pub end_ns: u64,
}

struct Collect {
    current: Vec<Point>,
    frames: Vec<(Vec<Point>, FrameInfo)>,
}

impl PointSink for Collect {
    fn push(&mut self, point: Point) -> bool {
        self.current.push(point);
        true
    }
}

impl FrameSink for Collect {
    fn finish(&mut self, frame: &FrameInfo) {
        self.frames
            .push((std::mem::take(&mut self.current), *frame));
    }
}

/// A simulated drive: whole frames and the simulator (for `pose_at_ns`).
pub struct Drive {
    pub frames: Vec<Frame>,
    pub sim: PacketSimulator,
}

impl Drive {
    /// `world_from_sensor` at `t_ns`.
    pub fn truth(&self, t_ns: u64) -> Pose {
        let p = self.sim.pose_at_ns(t_ns);
        Pose {
            translation_m: p.position_m,
            rotation_xyzw: p.quaternion_xyzw(),
        }
    }

    /// The points of frame `k` moved to the sensor pose at the frame's end with the
    /// true trajectory (a perfectly deskewed scan).
    pub fn deskewed(&self, k: usize) -> Vec<Point> {
        let f = &self.frames[k];
        let end = self.truth(f.end_ns).to_isometry().inverse();
        f.points
            .iter()
            .map(|p| {
                let at = self
                    .truth(f.start_ns + u64::from(p.time_offset_ns))
                    .to_isometry();
                let q = end
                    * at
                    * nalgebra::Point3::new(f64::from(p.x), f64::from(p.y), f64::from(p.z));
                Point {
                    x: q.x as f32,
                    y: q.y as f32,
                    z: q.z as f32,
                    ..*p
                }
            })
            .collect()
    }

    /// The points of frame `k` in the world frame (true per-point poses).
    pub fn world(&self, k: usize) -> Vec<Point> {
        let end = self.truth(self.frames[k].end_ns);
        self.deskewed(k)
            .iter()
            .map(|p| {
                let q = end.transform_point([f64::from(p.x), f64::from(p.y), f64::from(p.z)]);
                Point {
                    x: q[0] as f32,
                    y: q[1] as f32,
                    z: q[2] as f32,
                    ..*p
                }
            })
            .collect()
    }
}

/// `seconds` of the default street drive (seed 7), only whole revolutions.
pub fn street(seconds: f64) -> Drive {
    street_of(7, seconds)
}

/// `seconds` of the default street drive in the street of `seed` (the sensor's noise
/// and dropouts drawn from the same seed), only whole revolutions.
pub fn street_of(seed: u64, seconds: f64) -> Drive {
    drive(
        seconds,
        Trajectory::street(),
        Vlp16Config {
            seed,
            ..Vlp16Config::default()
        },
    )
}

/// `seconds` along `trajectory` in the street whose layout seed is `config.seed`.
pub fn drive(seconds: f64, trajectory: Trajectory, config: Vlp16Config) -> Drive {
    let mut sim = PacketSimulator::new(Scene::street(config.seed), trajectory, config).unwrap();
    let mut decoder = Decoder::new(DecoderConfig::new(Model::Vlp16)).unwrap();
    let mut sink = Collect {
        current: Vec::new(),
        frames: Vec::new(),
    };
    let mut truths: Vec<GroundTruth> = Vec::new();
    let mut truth_frames: Vec<Vec<GroundTruth>> = Vec::new();
    let packets = (seconds * PacketSimulator::packets_per_second()).ceil() as u64;
    let mut packet = [0u8; lidarflow_sim::DATA_PACKET_BYTES];
    let mut truth = [GroundTruth::default(); lidarflow_sim::RETURNS_PER_PACKET];
    for _ in 0..packets {
        let stamp = sim.next_packet(&mut packet, &mut truth);
        let before = sink.frames.len();
        let points_before = sink.current.len();
        decoder.push_packet(&packet, stamp.capture_ns, &mut sink);
        // Pair this packet's hits with the points it produced, across a frame cut.
        let hits: Vec<GroundTruth> = truth
            .iter()
            .copied()
            .filter(|t| t.echo == Echo::Hit)
            .collect();
        if sink.frames.len() > before {
            let closed = sink.frames[before].0.len();
            let into_closed = closed - points_before;
            truths.extend_from_slice(&hits[..into_closed.min(hits.len())]);
            truth_frames.push(std::mem::take(&mut truths));
            truths.extend_from_slice(&hits[into_closed.min(hits.len())..]);
        } else {
            truths.extend_from_slice(&hits);
        }
    }
    let frames = sink
        .frames
        .into_iter()
        .zip(truth_frames)
        .filter(|((_, info), _)| !info.partial)
        .map(|((points, info), truth)| Frame {
            points,
            truth,
            start_ns: info.first_point_ns,
            end_ns: info.last_point_ns,
        })
        .collect();
    Drive { frames, sim }
}
