//! Encoding a frame, its boxes and its pose allocates nothing once the output buffers
//! and the trajectory have reached their size.
#![allow(clippy::unwrap_used)]

use lidarflow_cloud::{ClusterBox, FrameHeader, FramePose, Point};
use lidarflow_foxglove::{BoxEncoder, PointCloudEncoder, PoseEncoder};
use lidarflow_testkit::{allocations_in, CountingAllocator};

#[global_allocator]
static GLOBAL: CountingAllocator = CountingAllocator;

#[test]
fn steady_state_encoding_allocates_nothing() {
    let points: Vec<Point> = (0..28_800)
        .map(|i| Point::at(i as f32 * 0.01, 1.0, -1.0))
        .collect();
    let boxes = vec![ClusterBox::default(); 64];
    let header = FrameHeader::default();
    let (mut clouds, mut cubes, mut poses) = (
        PointCloudEncoder::new("sensor", "base_link"),
        BoxEncoder::new("sensor"),
        PoseEncoder::new("sensor", 10),
    );
    let (mut a, mut b, mut c, mut d) = (Vec::new(), Vec::new(), Vec::new(), Vec::new());
    let mut one_frame = |i: u64| {
        clouds.encode(&header, &points, &mut a);
        cubes.encode(i, &boxes, &mut b);
        let pose = FramePose {
            stamp_ns: i,
            orientation_xyzw: [0.0, 0.0, 0.0, 1.0],
            ..Default::default()
        };
        poses.encode_transform(&pose, &mut c);
        poses.encode_trajectory(&mut d);
    };
    for i in 0..20 {
        one_frame(i);
    }
    assert_eq!(allocations_in(|| one_frame(20)), 0);
    assert!(a.len() > 28_800 * 24);
}
