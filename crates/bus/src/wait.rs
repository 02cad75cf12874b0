//! Waiting on several inputs at once (a merge node's), without allocating per wake-up.
//!
//! iceoryx2 0.10's `WaitSet` collects the triggered file descriptors into a new `Vec` on
//! every wake-up, and a node must not allocate per frame. Underneath, it is a select(2)
//! over the listeners' file descriptors: [`AnyInput`] is that select, set up once (the
//! descriptor set is built when the wait is made, so a wake-up only copies a fixed-size
//! `fd_set` on the stack), after which it drains every listener's notifications.

use std::time::Duration;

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

/// Runs `body` with a wait over `subscribers`' events; the subscribers stay readable
/// (receives take `&self`) while it runs. select(2) takes descriptors below
/// `FD_SETSIZE` (1024): a node process holds a few dozen, so this is not a limit in
/// practice, but a process with a thousand open files could not use it.
pub fn with_any_input<T: Item, R>(
    subscribers: &[ItemSubscriber<T>],
    body: impl FnOnce(&AnyInput<'_, T>) -> R,
) -> Result<R, OpenError> {
    let set = FileDescriptorSet::new();
    let mut guards: Vec<FileDescriptorSetGuard<'_, '_>> = Vec::with_capacity(subscribers.len());
    for subscriber in subscribers {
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
