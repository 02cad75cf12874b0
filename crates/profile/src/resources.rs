//! Resource samples over a run (memory, file descriptors, shared memory per process)
//! and the verdict on whether they stay flat: what a soak test and a week on a robot
//! need to show that nothing leaks.
//!
//! The launcher reads `/proc` every few seconds and [`ResourceLog::push`]es what it
//! saw; this module only keeps the samples (bounded: when full, every other sample is
//! dropped and the period doubles) and judges the trend.

use serde::Serialize;

/// Most samples kept; a full log halves itself. 2048 samples at 5 s are 2.8 hours
/// before the first halving, and any run stays under ~1 MB of report.
pub const MAX_SAMPLES: usize = 2048;

/// Memory growth that counts as growing: this fraction of the early level...
pub const RSS_GROWTH_FRACTION: f64 = 0.05;
/// ...or at least this much, kilobytes (allocator and page-cache noise of a few MB is
/// not a leak; a leak of a frame per minute shows within the hour).
pub const RSS_GROWTH_MIN_KB: u64 = 4096;

/// One process at one moment.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize)]
pub struct ProcessSample {
    /// Resident memory, kilobytes (`VmRSS`, shared memory pages it touched included).
    pub rss_kb: u64,
    /// Open file descriptors.
    pub fds: u32,
}

/// Every process of the graph at one moment.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct ResourceSample {
    /// Seconds since the run started.
    pub t_s: f64,
    /// Per process, in [`ResourceLog::names`] order; `None` while it is not running.
    pub processes: Vec<Option<ProcessSample>>,
    /// Bytes of the distinct shared memory files the graph's processes map.
    pub shm_bytes: u64,
}

/// The samples of one run, bounded.
#[derive(Debug, Clone)]
pub struct ResourceLog {
    names: Vec<String>,
    period_s: f64,
    samples: Vec<ResourceSample>,
    /// Every how many pushes one is kept (doubles at each halving).
    keep_every: u32,
    pushed: u64,
}

impl ResourceLog {
    /// A log of the processes `names`, sampled every `period_s`.
    pub fn new(names: Vec<String>, period_s: f64) -> Self {
        Self {
            names,
            period_s,
            samples: Vec::new(),
            keep_every: 1,
            pushed: 0,
        }
    }

    /// The processes, in sample order.
    pub fn names(&self) -> &[String] {
        &self.names
    }

    /// Adds a sample; a full log keeps every other sample and from then on keeps every
    /// other push, so the whole run stays covered at half the resolution.
    pub fn push(&mut self, sample: ResourceSample) {
        let index = self.pushed;
        self.pushed += 1;
        if !index.is_multiple_of(u64::from(self.keep_every)) {
            return;
        }
        if self.samples.len() >= MAX_SAMPLES {
            // Kept sample k was push k * keep_every: keeping even k keeps the pushes
            // that are multiples of the doubled step.
            let mut k = 0;
            self.samples.retain(|_| {
                k += 1;
                k % 2 == 1
            });
            self.keep_every = self.keep_every.saturating_mul(2);
            self.period_s *= 2.0;
            if !index.is_multiple_of(u64::from(self.keep_every)) {
                return;
            }
        }
        self.samples.push(sample);
    }

    /// The samples kept so far.
    pub fn samples(&self) -> &[ResourceSample] {
        &self.samples
    }

    /// The report: every sample, the trend per process and of shared memory.
    pub fn report(&self) -> ResourceReport {
        let processes = self
            .names
            .iter()
            .enumerate()
            .map(|(i, name)| {
                let rss: Vec<u64> = self.series(|s| s.processes[i].map(|p| p.rss_kb));
                let fds: Vec<u64> = self.series(|s| s.processes[i].map(|p| u64::from(p.fds)));
                let rss_trend = Trend::of(&rss);
                let fds_trend = Trend::of(&fds);
                let rss_growing = rss_trend.is_some_and(|t| {
                    let allowed =
                        (t.early as f64 * RSS_GROWTH_FRACTION).max(RSS_GROWTH_MIN_KB as f64);
                    t.late as f64 - t.early as f64 > allowed
                });
                let fds_growing = fds_trend.is_some_and(|t| t.late > t.early);
                ProcessTrend {
                    name: name.clone(),
                    rss_kb: rss_trend,
                    fds: fds_trend,
                    growing: rss_growing || fds_growing,
                }
            })
            .collect::<Vec<_>>();
        let shm = Trend::of(&self.series(|s| Some(s.shm_bytes)));
        let shm_growing = shm.is_some_and(|t| t.late > t.early);
        let growing: Vec<String> = processes
            .iter()
            .filter(|p| p.growing)
            .map(|p| p.name.clone())
            .chain(shm_growing.then(|| "shared memory".to_string()))
            .collect();
        let verdict = if self.samples.len() < Trend::MIN_SAMPLES {
            format!(
                "too few samples ({} of at least {}) to judge a trend",
                self.samples.len(),
                Trend::MIN_SAMPLES
            )
        } else if growing.is_empty() {
            "flat: memory, file descriptors and shared memory held steady".to_string()
        } else {
            format!("GROWING: {}", growing.join(", "))
        };
        ResourceReport {
            period_s: self.period_s,
            flat: self.samples.len() >= Trend::MIN_SAMPLES && growing.is_empty(),
            verdict,
            processes,
            shm_bytes: shm,
            samples: self.samples.clone(),
        }
    }

    /// One value per sample where `value` has one.
    fn series(&self, value: impl Fn(&ResourceSample) -> Option<u64>) -> Vec<u64> {
        self.samples.iter().filter_map(value).collect()
    }
}

/// Where a series started, ended and peaked, judged after a warm-up.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
pub struct Trend {
    /// First value.
    pub first: u64,
    /// Last value.
    pub last: u64,
    /// Largest value.
    pub max: u64,
    /// Median of the second quarter of the samples (the first quarter is warm-up:
    /// maps filling, caches, first localisation).
    pub early: u64,
    /// Median of the last quarter.
    pub late: u64,
}

impl Trend {
    /// Fewest samples a trend is judged on.
    pub const MIN_SAMPLES: usize = 8;

    /// The trend of `values`; `None` below [`Trend::MIN_SAMPLES`].
    pub fn of(values: &[u64]) -> Option<Self> {
        if values.len() < Self::MIN_SAMPLES {
            return None;
        }
        let quarter = values.len() / 4;
        let median = |part: &[u64]| {
            let mut part = part.to_vec();
            part.sort_unstable();
            part[part.len() / 2]
        };
        Some(Self {
            first: values[0],
            last: values[values.len() - 1],
            max: values.iter().copied().max().unwrap_or(0),
            early: median(&values[quarter..2 * quarter]),
            late: median(&values[values.len() - quarter..]),
        })
    }
}

/// One process over the run.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct ProcessTrend {
    /// Node name (or `launcher`).
    pub name: String,
    /// Resident memory, kilobytes.
    pub rss_kb: Option<Trend>,
    /// Open file descriptors.
    pub fds: Option<Trend>,
    /// Memory grew by more than [`RSS_GROWTH_FRACTION`] / [`RSS_GROWTH_MIN_KB`], or
    /// descriptors grew at all, from the early to the late part of the run.
    pub growing: bool,
}

/// The `resources` section of a run's report.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct ResourceReport {
    /// Seconds between kept samples (doubles each time a full log halves).
    pub period_s: f64,
    /// Enough samples, and nothing grew.
    pub flat: bool,
    /// In words: flat, too short to tell, or what grew.
    pub verdict: String,
    /// Per process.
    pub processes: Vec<ProcessTrend>,
    /// The graph's shared memory, bytes.
    pub shm_bytes: Option<Trend>,
    /// Every kept sample.
    pub samples: Vec<ResourceSample>,
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]
    use super::*;

    fn sample(t_s: f64, rss_kb: u64, fds: u32, shm_bytes: u64) -> ResourceSample {
        ResourceSample {
            t_s,
            processes: vec![Some(ProcessSample { rss_kb, fds })],
            shm_bytes,
        }
    }

    fn log_of(values: impl Iterator<Item = (u64, u32, u64)>) -> ResourceLog {
        let mut log = ResourceLog::new(vec!["lidar".into()], 1.0);
        for (i, (rss, fds, shm)) in values.enumerate() {
            log.push(sample(i as f64, rss, fds, shm));
        }
        log
    }

    #[test]
    fn a_steady_run_after_warm_up_is_flat() {
        // Warm-up from 10 MB to 50 MB, then +-1 MB noise.
        let log = log_of((0..40u64).map(|i| {
            let rss = if i < 8 {
                10_000 + i * 5_000
            } else {
                50_000 + (i % 3) * 1_000
            };
            (rss, 12, 1 << 20)
        }));
        let report = log.report();
        assert!(report.flat, "{}", report.verdict);
        assert!(!report.processes[0].growing);
        let rss = report.processes[0].rss_kb.unwrap();
        assert_eq!((rss.first, rss.max), (10_000, 52_000));
    }

    #[test]
    fn a_leak_of_memory_descriptors_or_shared_memory_is_named() {
        let leak = log_of((0..40u64).map(|i| (50_000 + i * 500, 12, 1 << 20))).report();
        assert!(!leak.flat);
        assert_eq!(leak.verdict, "GROWING: lidar");
        let fds = log_of((0..40u64).map(|i| (50_000, 12 + (i / 20) as u32, 1 << 20))).report();
        assert_eq!(fds.verdict, "GROWING: lidar");
        let shm = log_of((0..40u64).map(|i| (50_000, 12, (1 << 20) + i * 4096))).report();
        assert_eq!(shm.verdict, "GROWING: shared memory");
    }

    #[test]
    fn a_short_run_is_not_judged() {
        let report = log_of((0..5u64).map(|_| (1, 1, 1))).report();
        assert!(!report.flat);
        assert!(
            report.verdict.starts_with("too few samples"),
            "{}",
            report.verdict
        );
    }

    #[test]
    fn a_full_log_halves_and_keeps_covering_the_run() {
        let mut log = ResourceLog::new(vec!["lidar".into()], 5.0);
        for i in 0..(3 * MAX_SAMPLES) {
            log.push(sample(i as f64, 1, 1, 1));
        }
        let samples = log.samples();
        assert!(samples.len() <= MAX_SAMPLES);
        assert_eq!(samples[0].t_s, 0.0);
        // The last kept sample is near the end, and spacing is even.
        let last = samples.last().unwrap().t_s;
        assert!(last >= (3 * MAX_SAMPLES - 4) as f64, "{last}");
        let step = samples[1].t_s - samples[0].t_s;
        assert!(samples.windows(2).all(|w| w[1].t_s - w[0].t_s == step));
        assert_eq!(
            log.report().period_s,
            5.0 * (samples[1].t_s - samples[0].t_s)
        );
    }

    #[test]
    fn a_process_not_running_is_left_out_of_its_trend() {
        let mut log = ResourceLog::new(vec!["a".into()], 1.0);
        for i in 0..20 {
            let running = i % 5 != 0;
            log.push(ResourceSample {
                t_s: i as f64,
                processes: vec![running.then_some(ProcessSample {
                    rss_kb: 100,
                    fds: 3,
                })],
                shm_bytes: 0,
            });
        }
        let report = log.report();
        assert_eq!(report.processes[0].rss_kb.unwrap().first, 100);
        assert!(report.flat, "{}", report.verdict);
    }
}
