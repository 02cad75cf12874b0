//! Stop requests (SIGINT, SIGTERM) that are never lost.
//!
//! iceoryx2 0.10 keeps the last signal in one global that several of its calls reset:
//! a `Node::wait` that sees a termination request consumes it (the launcher used to
//! discard that result), and every shared-memory creation clears it
//! (`SignalHandler::call_and_fetch` around its `memset`). About 1 in 20 early SIGINTs
//! and, once, a SIGTERM ten minutes into a run were lost that way. So the commands that
//! must stop on a signal (`run`, `profile`, `node`) block SIGINT and SIGTERM for the
//! whole process before any thread exists and read them from a `signalfd`: a blocked
//! signal stays pending until read, nobody else's handler runs, and a wait on the
//! descriptor wakes the moment one arrives. Children start with an empty signal mask
//! (Rust's `Command` resets it before `exec`).
//!
//! Signal dispositions belong to the process, so this is process-wide state: one
//! descriptor, installed once from `main`.

use std::os::fd::AsFd;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::OnceLock;
use std::time::Duration;

use nix::poll::{PollFd, PollFlags};
use nix::sys::signal::{SigSet, Signal};
use nix::sys::signalfd::{SfdFlags, SignalFd};
use nix::sys::time::TimeSpec;

static SIGNALS: OnceLock<SignalFd> = OnceLock::new();
static REQUESTED: AtomicBool = AtomicBool::new(false);

/// Blocks SIGINT and SIGTERM in this process and opens the descriptor they are read
/// from. Call first thing in `main`, before any thread is spawned (threads inherit the
/// mask of the thread that creates them).
pub fn install() -> nix::Result<()> {
    let mut mask = SigSet::empty();
    mask.add(Signal::SIGINT);
    mask.add(Signal::SIGTERM);
    mask.thread_block()?;
    let fd = SignalFd::with_flags(&mask, SfdFlags::SFD_NONBLOCK | SfdFlags::SFD_CLOEXEC)?;
    let _ = SIGNALS.set(fd);
    Ok(())
}

/// True once SIGINT or SIGTERM has arrived (remembered for the rest of the process).
pub fn requested() -> bool {
    if REQUESTED.load(Ordering::Relaxed) {
        return true;
    }
    if let Some(fd) = SIGNALS.get() {
        if let Ok(Some(_)) = fd.read_signal() {
            REQUESTED.store(true, Ordering::Relaxed);
        }
    }
    REQUESTED.load(Ordering::Relaxed)
}

/// Sleeps up to `timeout`, waking at once when a stop is requested; true if one was.
pub fn wait(timeout: Duration) -> bool {
    if requested() {
        return true;
    }
    let Some(fd) = SIGNALS.get() else {
        std::thread::sleep(timeout);
        return requested();
    };
    let mut fds = [PollFd::new(fd.as_fd(), PollFlags::POLLIN)];
    // ppoll, not poll: poll's whole milliseconds made every wait under 1 ms a zero
    // timeout, so a paced source spun through the last fraction of each nap (most of a
    // VLP-16 replay's CPU). EINTR (another signal) just ends the sleep early.
    let _ = nix::poll::ppoll(&mut fds, Some(TimeSpec::from_duration(timeout)), None);
    requested()
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]
    use super::*;

    /// Raised while blocked, a signal waits in the descriptor: a SIGTERM sent before
    /// anyone looks (or while something else runs) is seen by the next look, and a
    /// wait returns at once instead of sleeping out its timeout.
    #[test]
    fn a_signal_sent_before_anyone_looks_is_not_lost() {
        install().unwrap();
        assert!(!requested());
        // `raise` signals this thread (which blocks it), not the process: the test
        // harness's other threads do not block SIGTERM and would die of it.
        nix::sys::signal::raise(Signal::SIGTERM).unwrap();
        let started = std::time::Instant::now();
        assert!(wait(Duration::from_secs(10)));
        assert!(started.elapsed() < Duration::from_secs(5));
        assert!(requested(), "remembered");
    }
}
