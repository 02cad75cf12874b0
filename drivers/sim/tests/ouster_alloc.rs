//! The simulated Ouster allocates nothing per packet: its tables and candidate buffer
//! are sized when it is made.

// Tests may panic on the unexpected: the workspace warns on unwrap outside tests only.
#![allow(clippy::unwrap_used)]

use lidarflow_sim::{GroundTruth, OusterConfig, OusterSimulator, Scene, Trajectory};

#[global_allocator]
static GLOBAL: lidarflow_testkit::CountingAllocator = lidarflow_testkit::CountingAllocator;

#[test]
fn making_packets_allocates_nothing() {
    let mut sim = OusterSimulator::new(
        Scene::street(3),
        Trajectory::street(),
        OusterConfig::default(),
    )
    .unwrap();
    let mut packet = vec![0u8; sim.packet_bytes()];
    let mut truth = vec![GroundTruth::default(); sim.pixels_per_packet()];
    let frames = 3 * sim.packets_per_frame();
    let mut hits = 0usize;
    let allocations = lidarflow_testkit::allocations_in(|| {
        // From the very first packet: nothing is left to grow.
        for _ in 0..frames {
            sim.next_packet(&mut packet, &mut truth).unwrap();
            hits += truth
                .iter()
                .filter(|t| t.echo == lidarflow_sim::Echo::Hit)
                .count();
        }
        // Far down the street (another tile), and re-making an old packet.
        sim.seek(1_000_000);
        sim.next_packet(&mut packet, &mut truth).unwrap();
        sim.packet(5, &mut packet, &mut truth).unwrap();
    });
    assert_eq!(allocations, 0);
    assert!(
        hits > 100_000,
        "the packets were really made: {hits} returns"
    );
}
