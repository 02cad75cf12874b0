//! `--cpu-latency-us`: the longest wake-up latency the kernel may let an idle CPU take,
//! held for a run through Linux's PM QoS interface (`/dev/cpu_dma_latency`).
//!
//! A node that sleeps until its input's frame arrives is woken by the kernel on an idle
//! CPU, and a deep idle state (C6 on x86, a cluster power-down on ARM) takes tens to
//! hundreds of microseconds to leave: that is the tail of a sleeping hop, not the
//! hop's own calls. The kernel keeps every CPU out of idle states slower than the
//! smallest value any process holds in this file, for as long as that process keeps it
//! open (what `cyclictest` and tuned's `latency-performance` profile do). Writing needs
//! root or a udev rule. A guest without a cpuidle driver (`/sys/devices/system/cpu/
//! cpuidle/current_driver` says `none`, as on this project's CI VMs) always halts the
//! same way, so there the setting is held but changes nothing (`bench/README.md`,
//! "What a sleeping hop waits for").

use std::fs::File;
use std::io::{Read, Write};
use std::path::Path;

/// The PM QoS file.
const QOS_PATH: &str = "/dev/cpu_dma_latency";

/// Largest value accepted, microseconds: the kernel's default (no limit) is 2 000
/// seconds; anything near that asks for nothing.
const MAX_US: u32 = 2_000_000_000;

/// `--cpu-latency-us` of `lidarflow run` and `lidarflow profile`.
#[derive(clap::Args, Debug, Default, Clone)]
pub struct WakeLatencyArgs {
    /// Keep every CPU out of idle states that take longer than this to wake from, for
    /// the run (Linux PM QoS, /dev/cpu_dma_latency; needs root). 0 keeps them awake:
    /// the lowest wake-up latency, the most power.
    #[arg(long, value_name = "MICROSECONDS")]
    pub cpu_latency_us: Option<u32>,
}

impl WakeLatencyArgs {
    /// Takes hold of the limit when one was asked for; the run keeps the returned value
    /// alive (dropping it lets the CPUs idle deeply again).
    pub fn hold(&self) -> anyhow::Result<Option<WakeLatencyHold>> {
        let Some(us) = self.cpu_latency_us else {
            return Ok(None);
        };
        let hold = WakeLatencyHold::at(Path::new(QOS_PATH), us)?;
        tracing::info!(
            "lidarflow: CPU wake-up latency held at {us} us ({QOS_PATH}; it was {} us) until \
             the run ends",
            hold.before_us
        );
        Ok(Some(hold))
    }
}

/// An open `/dev/cpu_dma_latency` holding a limit; the kernel lifts it when this is
/// dropped (the file is closed).
#[derive(Debug)]
pub struct WakeLatencyHold {
    _file: File,
    /// The system's limit before this hold, microseconds.
    pub before_us: i32,
}

impl WakeLatencyHold {
    /// Holds `us` through the PM QoS file at `path`.
    fn at(path: &Path, us: u32) -> Result<Self, crate::ConfigError> {
        if us > MAX_US {
            return Err(crate::ConfigError(format!(
                "--cpu-latency-us {us}: expected at most {MAX_US} (the kernel's \"no limit\")"
            )));
        }
        let before_us = current_us(path)?;
        let refused = |e: std::io::Error| {
            crate::ConfigError(format!(
                "--cpu-latency-us {us}: cannot write {}: {e} ({}; or leave the option out)",
                path.display(),
                remedy(&e)
            ))
        };
        let mut file = File::options().write(true).open(path).map_err(refused)?;
        // The kernel reads a 4-byte native-endian s32 (a write of any other length is
        // parsed as hex text).
        file.write_all(&(us as i32).to_ne_bytes())
            .map_err(refused)?;
        Ok(Self {
            _file: file,
            before_us,
        })
    }
}

/// The limit the kernel applies now (the smallest one held), microseconds.
fn current_us(path: &Path) -> Result<i32, crate::ConfigError> {
    let mut bytes = [0u8; 4];
    File::open(path)
        .and_then(|mut f| f.read_exact(&mut bytes))
        .map_err(|e| {
            crate::ConfigError(format!(
                "--cpu-latency-us: cannot read {}: {e} ({}; or leave the option out)",
                path.display(),
                remedy(&e)
            ))
        })?;
    Ok(i32::from_ne_bytes(bytes))
}

/// What to do about a failed open of the PM QoS file.
fn remedy(e: &std::io::Error) -> &'static str {
    match e.kind() {
        std::io::ErrorKind::NotFound => {
            "no such device: a kernel without PM QoS, or a container without it"
        }
        _ => {
            "it needs root, or a udev rule such as KERNEL==\"cpu_dma_latency\", \
             GROUP=\"lidarflow\", MODE=\"0660\""
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// As root (CI), the limit is ours while held and the one before once dropped;
    /// otherwise the refusal says what is needed. (Only this test and the e2e
    /// `graph_run` one hold the limit; `cargo test` runs their binaries one after the
    /// other.)
    #[test]
    fn the_limit_holds_while_open_and_lifts_when_dropped() {
        let path = Path::new(QOS_PATH);
        // Below what is held now, so that holding it shows; 100, not a single digit,
        // reads differently as hex text (a wrong write format fails).
        let us = current_us(path).map_or(100, |b| b.saturating_sub(1).clamp(0, 100)) as u32;
        match WakeLatencyHold::at(path, us) {
            Ok(hold) => {
                let before = hold.before_us;
                let held = current_us(path).unwrap_or_else(|e| panic!("{e}"));
                assert_eq!(held, us as i32, "held: {held}, before: {before}");
                drop(hold);
                let after = current_us(path).unwrap_or_else(|e| panic!("{e}"));
                assert_eq!(after, before, "after the drop: {after}, before: {before}");
            }
            Err(e) => {
                let text = e.to_string();
                assert!(text.contains(QOS_PATH), "{text}");
                assert!(
                    text.contains("it needs root") || text.contains("no such device"),
                    "{text}"
                );
            }
        }
    }

    #[test]
    fn a_value_beyond_the_kernels_range_is_refused_by_name() {
        let e = WakeLatencyHold::at(Path::new(QOS_PATH), MAX_US + 1)
            .err()
            .map(|e| e.to_string())
            .unwrap_or_default();
        assert!(e.contains("--cpu-latency-us 2000000001"), "{e}");
    }

    #[test]
    fn a_missing_file_is_a_readable_error() {
        let e = WakeLatencyHold::at(Path::new("/nonexistent/cpu_dma_latency"), 0)
            .err()
            .map(|e| e.to_string())
            .unwrap_or_default();
        assert!(
            e.contains("cannot read /nonexistent/cpu_dma_latency") && e.contains("no such device"),
            "{e}"
        );
    }
}
