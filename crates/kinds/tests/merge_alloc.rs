//! The `merge` stage allocates nothing per set in steady state: two inputs' frames
//! (about 28 k and 65 k points, a VLP-16's and an OS1-64's sweep) received from shared
//! memory, held, and copied once into the merged frame's loaned sample, whether the set
//! is whole or goes out on its timeout without one input. Measured with a counting
//! global allocator around the SDK's join pass ([`JoinHarness::step`]): the only
//! allocation is iceoryx2 0.10's own small block per loan (the `Arc` of its sample,
//! `crates/bus/tests/alloc.rs`), one per merged frame sent.
#![allow(clippy::unwrap_used, clippy::expect_used)]

use lidarflow_cloud::{frame_flags, FrameHeader, Point};
use lidarflow_kinds::merge::{Merge, MergeParams};
use lidarflow_node::testing::{allocations_in, CountingAllocator, JoinHarness};
use lidarflow_profile::clock::monotonic_ns;

#[global_allocator]
static GLOBAL: CountingAllocator = CountingAllocator;

/// Points of a sweep of input `input`: `n` points whose `time_offset_ns` count up.
fn sweep(input: usize, n: usize) -> Vec<Point> {
    (0..n)
        .map(|i| Point {
            x: 1.0 + input as f32,
            y: i as f32 * 1e-3,
            z: 0.5,
            time_offset_ns: (i * 1000) as u32,
            sensor: 9, // the merge writes its own
            ..Point::default()
        })
        .collect()
}

/// The header of sweep `k` of an input whose sweeps start `phase_ns` after the others'.
fn header(k: u64, phase_ns: u64) -> FrameHeader {
    let first_point_ns = 1_700_000_000_000_000_000 + k * 100_000_000 + phase_ns;
    FrameHeader {
        sequence: k,
        first_point_ns,
        last_point_ns: first_point_ns + 99_000_000,
        source_complete_ns: monotonic_ns(),
        flags: frame_flags::ROBOT_FRAME,
        ..FrameHeader::default()
    }
}

const ROOF_POINTS: usize = 28_000;
const FRONT_POINTS: usize = 65_000;

/// One round: a whole set (both inputs) and a set the roof sensor misses, sent on its
/// timeout (the roof, input 0, is handed over first in the next round and so revives
/// before the front arrives: the next set is whole again). Returns the allocations of the merge's passes (not of the test's sends).
fn round(h: &mut JoinHarness, merge: &mut Merge, k: u64, roof: &[Point], front: &[Point]) -> u64 {
    let mut allocations = 0;
    h.send(0, &header(2 * k, 0), roof).unwrap();
    h.send(1, &header(2 * k, 10_000_000), front).unwrap();
    allocations += allocations_in(|| {
        assert_eq!(h.step(merge, monotonic_ns()).unwrap(), 2);
    });
    h.send(1, &header(2 * k + 1, 10_000_000), front).unwrap();
    allocations += allocations_in(|| {
        assert_eq!(h.step(merge, monotonic_ns()).unwrap(), 1);
        // Past the 100 ms timeout: the set goes out without the roof sensor.
        assert_eq!(h.step(merge, monotonic_ns() + 200_000_000).unwrap(), 0);
    });
    allocations
}

#[test]
fn a_merge_allocates_nothing_per_set_after_warm_up() {
    let mut h = JoinHarness::new(2, FRONT_POINTS).unwrap();
    // No frame turns stale however long this machine stalls between send and step.
    let params = MergeParams {
        max_age_ms: lidarflow_kinds::merge::MAX_SYNC_MS,
        ..MergeParams::default()
    };
    let mut merge = Merge::new(&params, vec!["roof".to_string(), "front".to_string()]);
    let roof = sweep(0, ROOF_POINTS);
    let front = sweep(1, FRONT_POINTS);

    // Warm-up: the first sets open the shared-memory segments and grow the stats.
    for k in 0..3 {
        round(&mut h, &mut merge, k, &roof, &front);
        while h.output().unwrap().is_some() {}
    }

    let mut allocations = 0;
    let rounds = 5;
    for k in 3..3 + rounds {
        allocations += round(&mut h, &mut merge, k, &roof, &front);
        // What went out: the whole set, then the front alone, flagged incomplete.
        let whole = h.output().unwrap().expect("the whole set was published");
        let points = whole.points();
        assert_eq!(points.len(), ROOF_POINTS + FRONT_POINTS);
        assert!(points[..ROOF_POINTS].iter().all(|p| p.sensor == 0));
        assert!(points[ROOF_POINTS..].iter().all(|p| p.sensor == 1));
        // The front sweep started 10 ms after the roof's: its point times shift so.
        assert_eq!(points[ROOF_POINTS].time_offset_ns, 10_000_000);
        assert_eq!(whole.header().flags & frame_flags::INCOMPLETE, 0);
        assert_ne!(whole.header().flags & frame_flags::ROBOT_FRAME, 0);
        assert_eq!(
            whole.header().first_point_ns,
            header(2 * k, 0).first_point_ns
        );
        drop(whole);
        let alone = h
            .output()
            .unwrap()
            .expect("the timed-out set was published");
        assert_eq!(alone.points().len(), FRONT_POINTS);
        assert!(alone.points().iter().all(|p| p.sensor == 1));
        assert_ne!(alone.header().flags & frame_flags::INCOMPLETE, 0);
        drop(alone);
        assert!(h.output().unwrap().is_none(), "one frame per set");
    }
    let sets = 2 * rounds;
    assert_eq!(
        allocations, sets,
        "allocations in {sets} merged sets: iceoryx2's one per loan, none of the merge's"
    );
}
