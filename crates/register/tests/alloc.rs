//! `Odometry::register_frame` (and `add_imu` with `use_imu`) allocates nothing once
//! warmed up: a counting global allocator watches the frames after the first few.
#![allow(unsafe_code)]
#![allow(clippy::unwrap_used)]

mod common;

use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;
use std::sync::atomic::{AtomicUsize, Ordering};

use lidarflow_cloud::ImuSample;
use lidarflow_register::{Metric, Odometry, OdometryConfig};

struct Counting;

static ALLOCATIONS: AtomicUsize = AtomicUsize::new(0);

thread_local! {
    /// Only the measuring thread counts (the test harness allocates on its own).
    static COUNTING: Cell<bool> = const { Cell::new(false) };
}

fn note() {
    if COUNTING.with(Cell::get) {
        ALLOCATIONS.fetch_add(1, Ordering::Relaxed);
    }
}

// SAFETY: every call is forwarded unchanged to the system allocator; the counter is
// an atomic and the flag a const-initialised thread-local, neither of which allocates.
unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        note();
        // SAFETY: same contract as the caller's.
        unsafe { System.alloc(layout) }
    }
    unsafe fn alloc_zeroed(&self, layout: Layout) -> *mut u8 {
        note();
        // SAFETY: same contract as the caller's.
        unsafe { System.alloc_zeroed(layout) }
    }
    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        note();
        // SAFETY: same contract as the caller's.
        unsafe { System.realloc(ptr, layout, new_size) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        // SAFETY: same contract as the caller's.
        unsafe { System.dealloc(ptr, layout) }
    }
}

#[global_allocator]
static GLOBAL: Counting = Counting;

#[test]
fn register_frame_does_not_allocate_in_steady_state() {
    let drive = common::street(2.5);
    let warmup = 5;
    assert!(drive.frames.len() > warmup + 10);
    // A 100 Hz gyro reading the drive's yaw rate (pitch and roll are constant on the
    // street's plane), for the `use_imu` pass: made before anything is counted.
    let first_ns = drive.frames[0].start_ns.saturating_sub(100_000_000);
    let last_ns = drive.frames[drive.frames.len() - 1].end_ns;
    let gyro: Vec<ImuSample> = (first_ns..=last_ns)
        .step_by(10_000_000)
        .map(|t| {
            let yaw = |t_ns: u64| drive.sim.pose_at_ns(t_ns).yaw_rad;
            let rate = (yaw(t + 1_000_000) - yaw(t - 1_000_000)) / 2e-3;
            ImuSample {
                stamp_ns: t,
                gyro_stamp_ns: t,
                gyro_radps: [0.0, 0.0, rate as f32],
                ..ImuSample::default()
            }
        })
        .collect();
    for (metric, use_imu) in [
        (Metric::PointToPlane, false),
        (Metric::PointToPoint, false),
        (Metric::PointToPlane, true),
    ] {
        let config = OdometryConfig {
            metric,
            use_imu,
            ..OdometryConfig::default()
        };
        let mut odometry = Odometry::new(config).unwrap();
        let mut next_imu = 0;
        for (k, f) in drive.frames.iter().enumerate() {
            if k == warmup {
                ALLOCATIONS.store(0, Ordering::Relaxed);
                COUNTING.with(|c| c.set(true));
            }
            while next_imu < gyro.len() && gyro[next_imu].gyro_stamp_ns <= f.end_ns {
                odometry.add_imu(&gyro[next_imu]);
                next_imu += 1;
            }
            let r = odometry.register_frame(&f.points, f.start_ns, f.end_ns);
            COUNTING.with(|c| c.set(false));
            assert!(r.quality.is_usable(), "{metric:?} frame {k}: {r:?}");
            if k >= warmup {
                COUNTING.with(|c| c.set(true));
            }
        }
        COUNTING.with(|c| c.set(false));
        if use_imu {
            assert!(odometry.imu_predicted_frames() > 0);
        }
        let n = ALLOCATIONS.load(Ordering::Relaxed);
        assert_eq!(
            n,
            0,
            "{metric:?} (use_imu {use_imu}): {n} allocations in {} frames",
            drive.frames.len() - warmup
        );
    }
}
