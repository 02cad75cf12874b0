//! Test helpers: the simulated street decoded into frames with per-point truth, and
//! synthetic clouds.
#![allow(dead_code)]

use lidarflow_cloud::Point;
use lidarflow_sim::{Class, Echo, GroundTruth, PacketSimulator, Scene, Trajectory, Vlp16Config};
use lidarflow_velodyne::{Decoder, DecoderConfig, FrameInfo, FrameSink, Model, PointSink};

/// One decoded VLP-16 revolution and the truth class of each of its points.
pub struct Frame {
    pub points: Vec<Point>,
    pub classes: Vec<Class>,
}

/// Pairs each decoded point with the truth of the next returned firing: the decoder
/// emits a packet's returns in (block, channel) order and skips exactly the firings
/// without a return, so the k-th point of a packet is its k-th hit.
struct Collect {
    truth: Vec<Class>,
    cursor: usize,
    points: Vec<Point>,
    classes: Vec<Class>,
    frames: Vec<Frame>,
}

impl PointSink for Collect {
    fn push(&mut self, point: Point) -> bool {
        self.points.push(point);
        self.classes.push(
            self.truth
                .get(self.cursor)
                .copied()
                .unwrap_or(Class::Unlabelled),
        );
        self.cursor += 1;
        true
    }
}

impl FrameSink for Collect {
    fn finish(&mut self, frame: &FrameInfo) {
        let points = std::mem::take(&mut self.points);
        let classes = std::mem::take(&mut self.classes);
        if !frame.partial {
            self.frames.push(Frame { points, classes });
        }
    }
}

/// The whole revolutions of `seconds` of the default street drive (scene seed 7).
pub fn street_frames(seconds: f64) -> Vec<Frame> {
    street_frames_of(7, seconds)
}

/// The whole revolutions of `seconds` of the default street drive in the street of
/// `seed` (the sensor's own noise seed stays the default).
pub fn street_frames_of(seed: u64, seconds: f64) -> Vec<Frame> {
    let mut sim = PacketSimulator::new(
        Scene::street(seed),
        Trajectory::street(),
        Vlp16Config::default(),
    )
    .unwrap();
    let mut decoder = Decoder::new(DecoderConfig::new(Model::Vlp16)).unwrap();
    let mut sink = Collect {
        truth: Vec::new(),
        cursor: 0,
        points: Vec::new(),
        classes: Vec::new(),
        frames: Vec::new(),
    };
    let mut packet = [0u8; 1206];
    let mut truth = [GroundTruth::default(); 384];
    let packets = (seconds * PacketSimulator::packets_per_second()) as usize;
    for _ in 0..packets {
        let stamp = sim.next_packet(&mut packet, &mut truth);
        sink.truth.clear();
        sink.truth.extend(
            truth
                .iter()
                .filter(|t| t.echo == Echo::Hit)
                .map(|t| t.class),
        );
        sink.cursor = 0;
        decoder.push_packet(&packet, stamp.capture_ns, &mut sink);
        assert_eq!(
            sink.cursor,
            sink.truth.len(),
            "packet {}: points vs truth",
            stamp.index
        );
    }
    sink.frames
}

/// A point grid on `z = f(x, y)` over `[x0, x1] × [y0, y1]` at `step_m` spacing.
pub fn surface(
    x: (f32, f32),
    y: (f32, f32),
    step_m: f32,
    f: impl Fn(f32, f32) -> f32,
) -> Vec<Point> {
    let mut out = Vec::new();
    let nx = ((x.1 - x.0) / step_m).round() as usize;
    let ny = ((y.1 - y.0) / step_m).round() as usize;
    for i in 0..=nx {
        for j in 0..=ny {
            let (px, py) = (x.0 + i as f32 * step_m, y.0 + j as f32 * step_m);
            out.push(Point::at(px, py, f(px, py)));
        }
    }
    out
}

/// A vertical wall at `y = y_m` over `[x0, x1]`, from `z0` to `z1`, at `step_m`.
pub fn wall_y(y_m: f32, x: (f32, f32), z: (f32, f32), step_m: f32) -> Vec<Point> {
    let mut out = Vec::new();
    let nx = ((x.1 - x.0) / step_m).round() as usize;
    let nz = ((z.1 - z.0) / step_m).round() as usize;
    for i in 0..=nx {
        for k in 0..=nz {
            out.push(Point::at(
                x.0 + i as f32 * step_m,
                y_m,
                z.0 + k as f32 * step_m,
            ));
        }
    }
    out
}

/// Adds ±`amplitude_m` of deterministic pseudo-random noise to z (a hash of the index).
pub fn jitter(points: &mut [Point], amplitude_m: f32) {
    for (i, p) in points.iter_mut().enumerate() {
        let h = (i as u64 + 1).wrapping_mul(0x9E37_79B9_7F4A_7C15) >> 40;
        p.z += amplitude_m * ((h as f32 / (1u64 << 24) as f32) * 2.0 - 1.0);
    }
}
