//! Simulated VLP-16 street frames, decoded by the real Velodyne decoder.

use lidarflow_cloud::Point;
use lidarflow_sim::{
    GroundTruth, PacketSimulator, Scene, Trajectory, Vlp16Config, DATA_PACKET_BYTES,
    RETURNS_PER_PACKET,
};
use lidarflow_velodyne::{Decoder, DecoderConfig, FrameInfo, FrameSink, Model, PointSink};

/// Street layout seed of [`street_frames`] and [`merged_street_cloud`].
pub const STREET_SEED: u64 = 7;

/// Packets simulated at most while looking for frames (about 13 s of scanning).
const MAX_PACKETS: u64 = 10_000;

/// One decoded revolution and the time of its first point, ns since the epoch.
type Frame = (Vec<Point>, u64);

/// Collects the current frame, keeping only complete revolutions.
struct Collect {
    current: Vec<Point>,
    frames: Vec<Frame>,
}

impl PointSink for Collect {
    fn push(&mut self, point: Point) -> bool {
        self.current.push(point);
        true
    }
}

impl FrameSink for Collect {
    fn finish(&mut self, frame: &FrameInfo) {
        let points = std::mem::take(&mut self.current);
        if !frame.partial {
            self.frames.push((points, frame.first_point_ns));
        }
    }
}

/// The first `count` complete revolutions of the default street drive (about 28 k
/// points each), in the sensor frame of each revolution.
pub fn street_frames(count: usize) -> Vec<Vec<Point>> {
    street_frames_of(STREET_SEED, count)
}

/// [`street_frames`] in the street of `seed`.
pub fn street_frames_of(seed: u64, count: usize) -> Vec<Vec<Point>> {
    simulate(seed, count)
        .map(|(_, frames)| frames.into_iter().map(|(points, _)| points).collect())
        .unwrap_or_default()
}

/// The first `count` complete revolutions merged into one cloud in the sensor frame
/// at the first point of the first revolution, each point moved by the true pose at
/// its firing time (so the merge is also free of motion skew): a denser cloud of the
/// same street, as a map chunk or a many-beam sensor gives.
pub fn merged_street_cloud(count: usize) -> Vec<Point> {
    let Some((sim, frames)) = simulate(STREET_SEED, count) else {
        return Vec::new();
    };
    let Some(&(_, reference_ns)) = frames.first() else {
        return Vec::new();
    };
    let reference = sim.pose_at_ns(reference_ns);
    let mut merged = Vec::new();
    for (points, first_ns) in &frames {
        for p in points {
            let pose = sim.pose_at_ns(first_ns + u64::from(p.time_offset_ns));
            let world = pose.sensor_to_world([f64::from(p.x), f64::from(p.y), f64::from(p.z)]);
            let [x, y, z] = reference.world_to_sensor(world);
            let time_offset_ns = (first_ns + u64::from(p.time_offset_ns))
                .saturating_sub(reference_ns)
                .min(u64::from(u32::MAX)) as u32;
            merged.push(Point {
                x: x as f32,
                y: y as f32,
                z: z as f32,
                time_offset_ns,
                ..*p
            });
        }
    }
    merged
}

/// Simulates the street drive in the street of `seed` until `count` complete
/// revolutions are decoded.
fn simulate(seed: u64, count: usize) -> Option<(PacketSimulator, Vec<Frame>)> {
    let mut sim = PacketSimulator::new(
        Scene::street(seed),
        Trajectory::street(),
        Vlp16Config::default(),
    )
    .ok()?;
    let mut decoder = Decoder::new(DecoderConfig::new(Model::Vlp16)).ok()?;
    let mut sink = Collect {
        current: Vec::new(),
        frames: Vec::new(),
    };
    let mut packet = [0u8; DATA_PACKET_BYTES];
    let mut truth = [GroundTruth::default(); RETURNS_PER_PACKET];
    for _ in 0..MAX_PACKETS {
        if sink.frames.len() >= count {
            break;
        }
        let stamp = sim.next_packet(&mut packet, &mut truth);
        decoder.push_packet(&packet, stamp.capture_ns, &mut sink);
    }
    sink.frames.truncate(count);
    Some((sim, sink.frames))
}
