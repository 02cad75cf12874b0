//! Samples the graph's processes from `/proc` for the report's `resources` section:
//! resident memory, open file descriptors, and the shared memory files they map.

use std::collections::BTreeSet;
use std::os::unix::fs::MetadataExt;

use lidarflow_profile::resources::{ProcessSample, ResourceSample};

/// Default time between samples, seconds: an hour's soak gives 720 points, and a
/// sample (a few `/proc` reads per process) costs well under a millisecond.
pub const DEFAULT_SAMPLE_EVERY_S: f64 = 5.0;

/// Resident memory and descriptors of process `pid`; `None` if it is gone.
pub fn sample_process(pid: u32) -> Option<ProcessSample> {
    let status = std::fs::read_to_string(format!("/proc/{pid}/status")).ok()?;
    let rss_kb = status
        .lines()
        .find_map(|l| l.strip_prefix("VmRSS:"))
        .and_then(|v| v.trim().trim_end_matches("kB").trim().parse().ok())?;
    let fds = std::fs::read_dir(format!("/proc/{pid}/fd")).ok()?.count() as u32;
    Some(ProcessSample { rss_kb, fds })
}

/// Adds the shared memory files process `pid` maps (`/dev/shm/...`) to `files`.
pub fn shm_files_of(pid: u32, files: &mut BTreeSet<String>) {
    let Ok(maps) = std::fs::read_to_string(format!("/proc/{pid}/maps")) else {
        return;
    };
    files.extend(shm_paths(&maps).map(str::to_string));
}

/// The `/dev/shm` files in a `/proc/PID/maps` text (one line per mapping).
fn shm_paths(maps: &str) -> impl Iterator<Item = &str> {
    maps.lines().filter_map(|line| {
        let at = line.find("/dev/shm/")?;
        Some(line[at..].trim_end_matches(" (deleted)"))
    })
}

/// One sample of `pids` (in report order; `None`: not running), `t_s` into the run.
pub fn sample(t_s: f64, pids: &[Option<u32>]) -> ResourceSample {
    let mut files = BTreeSet::new();
    let processes = pids
        .iter()
        .map(|pid| {
            let pid = (*pid)?;
            shm_files_of(pid, &mut files);
            sample_process(pid)
        })
        .collect();
    let shm_bytes = files
        .iter()
        .filter_map(|f| std::fs::metadata(f).ok())
        .map(|m| m.size())
        .sum();
    ResourceSample {
        t_s,
        processes,
        shm_bytes,
    }
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]
    use super::*;

    #[test]
    fn this_process_is_sampled_and_a_new_descriptor_shows() {
        let me = std::process::id();
        let before = sample_process(me).unwrap();
        assert!(before.rss_kb > 0);
        let held: Vec<std::fs::File> = (0..5)
            .map(|_| std::fs::File::open("/proc/self/status").unwrap())
            .collect();
        let after = sample_process(me).unwrap();
        assert!(after.fds >= before.fds + 5, "{before:?} -> {after:?}");
        drop(held);
        assert!(sample_process(u32::MAX).is_none());
    }

    #[test]
    fn shared_memory_mappings_are_read_from_maps() {
        let maps = "7f1c0000-7f1c2000 rw-s 00000000 00:1a 123 /dev/shm/iox2_abc.data\n\
            7f1c2000-7f1c4000 rw-s 00000000 00:1a 124 /dev/shm/iox2_abc.data\n\
            7f1d0000-7f1d1000 r--p 00000000 08:01 99 /usr/lib/libc.so.6\n\
            7f1e0000-7f1e1000 rw-s 00000000 00:1a 125 /dev/shm/iox2_old (deleted)\n";
        let paths: BTreeSet<&str> = shm_paths(maps).collect();
        assert_eq!(
            paths.into_iter().collect::<Vec<_>>(),
            ["/dev/shm/iox2_abc.data", "/dev/shm/iox2_old"]
        );
        let mut files = BTreeSet::new();
        shm_files_of(u32::MAX, &mut files);
        assert!(files.is_empty());
        let sample = sample(1.5, &[Some(std::process::id()), None]);
        assert!(sample.processes[0].is_some() && sample.processes[1].is_none());
    }
}
