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

    /// A `sleep` holding `extra` descriptors beyond 0-2, sampled once it runs.
    fn sleeper_sample(extra: usize) -> ProcessSample {
        let redirects: String = (3..3 + extra)
            .map(|fd| format!(" {fd}</dev/null"))
            .collect();
        let mut child = std::process::Command::new("sh")
            .arg("-c")
            .arg(format!("exec sleep 10{redirects}"))
            .stdin(std::process::Stdio::null())
            .stdout(std::process::Stdio::null())
            .stderr(std::process::Stdio::null())
            .spawn()
            .unwrap();
        let comm = format!("/proc/{}/comm", child.id());
        let deadline = std::time::Instant::now() + std::time::Duration::from_secs(10);
        while std::fs::read_to_string(&comm).unwrap_or_default().trim() != "sleep" {
            assert!(std::time::Instant::now() < deadline, "sleep never ran");
            std::thread::sleep(std::time::Duration::from_millis(5));
        }
        let sample = sample_process(child.id()).unwrap();
        let _ = child.kill();
        let _ = child.wait();
        sample
    }

    #[test]
    fn a_process_is_sampled_and_its_descriptors_counted() {
        // Other processes, not this one: the test harness's other threads open and
        // close descriptors of their own while this runs.
        // A child also inherits whatever descriptor another test thread holds open
        // without close-on-exec at the moment it forks (once 1 more in the second
        // child than in the first), so the pair is sampled again, up to 5 times, until
        // both inherited the same: a count that is wrong never differs by exactly 5.
        let mut pairs = Vec::new();
        for _ in 0..5 {
            let plain = sleeper_sample(0);
            let holding = sleeper_sample(5);
            assert!(plain.rss_kb > 0, "{plain:?}");
            // 0-2, plus any descriptor the harness left inheritable (cargo's jobserver).
            assert!(plain.fds >= 3, "{plain:?}");
            let exact = holding.fds == plain.fds + 5;
            pairs.push((plain, holding));
            if exact {
                break;
            }
        }
        let (plain, holding) = pairs.last().unwrap();
        assert_eq!(holding.fds, plain.fds + 5, "plain -> holding: {pairs:?}");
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
