//! `stop::wait` sleeps for waits shorter than a millisecond instead of spinning (poll's
//! whole-millisecond timeout once made them zero: a paced replay burned a core).
#![allow(clippy::unwrap_used)]

use std::time::{Duration, Instant};

use nix::sys::resource::{getrusage, UsageWho};

/// This thread's CPU time (user + system).
fn thread_cpu() -> Duration {
    let usage = getrusage(UsageWho::RUSAGE_THREAD).unwrap();
    let us = |t: nix::sys::time::TimeVal| t.tv_sec() as u64 * 1_000_000 + t.tv_usec() as u64;
    Duration::from_micros(us(usage.user_time()) + us(usage.system_time()))
}

#[test]
fn sub_millisecond_waits_sleep_their_time_without_spinning() {
    lidarflow_node::stop::install().unwrap();
    let (wall, cpu) = (Instant::now(), thread_cpu());
    for _ in 0..400 {
        assert!(!lidarflow_node::stop::wait(Duration::from_micros(500)));
    }
    let (wall, cpu) = (wall.elapsed(), thread_cpu() - cpu);
    assert!(
        wall >= Duration::from_millis(200),
        "400 waits of 0.5 ms took {wall:?}"
    );
    assert!(
        cpu * 4 < wall,
        "the waits spun: {cpu:?} of CPU in {wall:?} (a sleeping wait costs a few us each)"
    );
}
