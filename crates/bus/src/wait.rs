//! Waiting on several inputs at once (a merge node's), without allocating per wake-up.
//!
//! iceoryx2 0.10's `WaitSet` collects the triggered file descriptors into a new `Vec` on
//! every wake-up, and a node must not allocate per frame. Underneath, it is a select(2)
//! over the listeners' file descriptors: [`AnyInput`] is that select, set up once (the
//! descriptor set is built when the wait is made, so a wake-up only copies a fixed-size
//! `fd_set` on the stack), after which it drains every listener's notifications.

use std::time::Duration;

use iceoryx2_bb_posix::file_descriptor::FileDescriptorBased;
use iceoryx2_bb_posix::file_descriptor_set::{
    FileDescriptorSet, FileDescriptorSetGuard, FileDescriptorSetWaitError, FileEvent,
};

use crate::{FrameError, Item, ItemSubscriber, OpenError};

/// A wait on the wake-up events of several subscribers: [`Self::wait`] returns when any
/// of their producers signals a frame, or at the timeout.
pub struct AnyInput<'s, T: Item> {
    set: &'s FileDescriptorSet,
    subscribers: &'s [ItemSubscriber<T>],
}

/// Whether select(2) can wait on `port`'s descriptor: its number is below `FD_SETSIZE`
/// (1024). iceoryx2's `FileDescriptorSet::add` does not check the number, and a larger
/// one would be written past the end of the `fd_set`. The number is only exposed by an
/// `unsafe` accessor, so it is read from the descriptor's `Debug` form (`FileDescriptor
/// { value: N, .. }`); anything else reads as "no".
pub(crate) fn selectable(port: &impl FileDescriptorBased) -> bool {
    descriptor_number(&format!("{:?}", port.file_descriptor()))
        .is_some_and(|fd| fd < FileDescriptorSet::capacity())
}

/// The `N` of `FileDescriptor { value: N, .. }`.
fn descriptor_number(debug: &str) -> Option<usize> {
    let rest = debug.strip_prefix("FileDescriptor { value: ")?;
    rest.split(|c: char| !c.is_ascii_digit())
        .next()?
        .parse()
        .ok()
}

/// Runs `body` with a wait over `subscribers`' events; the subscribers stay readable
/// (receives take `&self`) while it runs. select(2) takes descriptors below
/// `FD_SETSIZE` (1024): a node process holds a few dozen, so this is not a limit in
/// practice, but in a process with a thousand open files the wait is refused.
pub fn with_any_input<T: Item, R>(
    subscribers: &[ItemSubscriber<T>],
    body: impl FnOnce(&AnyInput<'_, T>) -> R,
) -> Result<R, OpenError> {
    let set = FileDescriptorSet::new();
    let mut guards: Vec<FileDescriptorSetGuard<'_, '_>> = Vec::with_capacity(subscribers.len());
    for subscriber in subscribers {
        if !selectable(subscriber.listener()) {
            return Err(OpenError::Port {
                port: "fan-in wait",
                service: subscriber.service_name(),
                reason: "its event descriptor is 1024 or above, beyond select(2): the \
                         process has too many files open"
                    .into(),
            });
        }
        let guard = set
            .add(subscriber.listener())
            .map_err(|e| OpenError::Port {
                port: "fan-in wait",
                service: subscriber.service_name(),
                reason: format!("{e:?}"),
            })?;
        guards.push(guard);
    }
    let any = AnyInput {
        set: &set,
        subscribers,
    };
    let result = body(&any);
    drop(guards); // before the set they borrow
    Ok(result)
}

impl<T: Item> AnyInput<'_, T> {
    /// Blocks until any producer signals a frame, a signal arrives, or `timeout`
    /// passes, then consumes every subscriber's pending notifications; the caller drains
    /// each subscriber with [`ItemSubscriber::receive`]. An error is a broken event
    /// channel (a signal only ends the wait early: the caller checks its stop request).
    pub fn wait(&self, timeout: Duration) -> Result<(), FrameError> {
        match self.set.timed_wait(timeout, FileEvent::Read, |_| {}) {
            Ok(_) | Err(FileDescriptorSetWaitError::Interrupt) => {}
            Err(_) => return Err(FrameError::Event),
        }
        for subscriber in self.subscribers {
            subscriber.clear_events()?;
        }
        Ok(())
    }

    /// The subscribers waited on, in the order given.
    pub fn subscribers(&self) -> &[ItemSubscriber<T>] {
        self.subscribers
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_listener_descriptor_is_read_and_a_high_one_is_refused() {
        let graph = format!("wait-unit-{}", std::process::id());
        let node = crate::open_node(&graph, "n", false).unwrap_or_else(|e| panic!("{e}"));
        let spec = crate::TopicSpec {
            graph,
            node: "n".into(),
            max_points: 4,
            consumers: 1,
            buffer: 1,
            lossless: false,
        };
        let sub = crate::FrameSubscriber::create(&node, &spec, 1).unwrap_or_else(|e| panic!("{e}"));
        let debug = format!("{:?}", sub.listener().file_descriptor());
        let fd = descriptor_number(&debug);
        assert!(fd.is_some_and(|n| n > 2 && n < 1024), "{debug}: {fd:?}");
        assert!(selectable(sub.listener()));
        assert_eq!(
            descriptor_number("FileDescriptor { value: 1500, is_owned: true }"),
            Some(1500)
        );
        assert_eq!(
            descriptor_number("FileDescriptor { value: -1, is_owned: true }"),
            None
        );
        assert_eq!(descriptor_number("Fd(7)"), None);
    }
}
