//! Latency stamps, histograms, budget checks and reports for lidarflow stages.
//!
//! A node keeps a [`StageRecorder`]: it records each frame's processing time and age,
//! counts budget misses itself, and once a second hands out the interval's histograms
//! (hdrhistogram's V2 encoding) with a [`StatsHeader`] of counters. The launcher merges
//! those intervals into [`StageTotals`] per node, which survive node restarts, and
//! renders them as the live table and the JSON [`Report`]. Each interval also carries
//! one [`FrameRecord`] per frame (processing, queueing before the stage, age), from
//! which [`profile`] builds `lidarflow profile`'s report (per stage and per path, the
//! budget verdict, the noise-aware [`profile::compare`]) and [`html`] its page.
//! [`resources`] keeps the launcher's samples of each process's memory, descriptors
//! and shared memory over a run, and judges whether they stayed flat (soak tests).

pub mod clock;
pub mod html;
pub mod profile;
mod recorder;
mod report;
pub mod resources;

pub use recorder::{
    stats_flags, FrameRecord, MissNotice, StageRecorder, StatsError, StatsHeader,
    FRAME_RECORD_BYTES, MAX_RECORDS_PER_INTERVAL,
};
pub use report::{render_table, LatencySummary, Report, StageReport, StageTotals};

/// Largest latency a histogram tracks, nanoseconds (60 s); longer values saturate.
/// A frame older than a minute is a failure whatever its exact age.
pub const MAX_TRACKED_NS: u64 = 60_000_000_000;

/// Significant decimal digits the histograms keep: 0.1 % error, enough for
/// microsecond-level p99s of millisecond stages, at about 200 kB per histogram.
pub const SIGNIFICANT_DIGITS: u8 = 3;

/// A histogram of nanosecond latencies with lidarflow's bounds.
pub fn new_histogram() -> hdrhistogram::Histogram<u64> {
    // The bounds are constants that satisfy hdrhistogram's rules (low >= 1,
    // high >= 2 * low, sigfig <= 5), so creation cannot fail.
    #[allow(clippy::expect_used)]
    hdrhistogram::Histogram::new_with_bounds(1, MAX_TRACKED_NS, SIGNIFICANT_DIGITS)
        .expect("constant histogram bounds are valid")
}
