//! Blocking waits: a [`Waiter`] sleeps in the kernel (epoll, through iceoryx2's `WaitSet`) until
//! one of several subscribers is notified or a timeout passes. It never polls.
//!
//! Publishers notify once per message (per trajectory, per snapshot), never per env step: a
//! blocking wake-up costs about 40 us on the target machine.
//!
//! ```no_run
//! # use std::time::Duration;
//! # use huge_ipc::{RunId, RunNode, Waiter};
//! # fn main() -> Result<(), huge_ipc::IpcError> {
//! let node = RunNode::join(&RunId::new("demo")?, "learner")?;
//! let trajectories = node.trajectory_subscriber()?;
//! let waiter = Waiter::new()?;
//! loop {
//!     while let Some(t) = trajectories.receive()? {
//!         println!("episode {} of worker {}", t.episode(), t.worker());
//!     }
//!     let wake = waiter.wait(&[&trajectories], Duration::from_millis(100))?;
//!     if wake.timed_out() {
//!         // heartbeat: metrics, offer_to_late_joiners(), stop flag ...
//!     }
//! }
//! # }
//! ```

use std::time::Duration;

use iceoryx2::port::listener::{Listener, ListenerWaitError};
use iceoryx2::prelude::*;

use crate::error::IpcError;

pub(crate) mod sealed {
    pub trait Sealed {}
}

/// Something a [`Waiter`] can wait on: every subscriber of this crate.
pub trait WakeSource: sealed::Sealed {
    #[doc(hidden)]
    fn listener(&self) -> &Listener<ipc::Service>;
}

/// The most sources one wait may watch.
pub const MAX_WAKE_SOURCES: usize = 64;

/// Which sources had news when a [`Waiter::wait`] returned.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct Wake {
    ready: u64,
}

impl Wake {
    /// True if `sources[index]` of the wait was notified.
    pub fn is_ready(&self, index: usize) -> bool {
        index < MAX_WAKE_SOURCES && self.ready & (1 << index) != 0
    }

    /// True if no source was notified: the timeout passed (or a signal interrupted the wait).
    pub fn timed_out(&self) -> bool {
        self.ready == 0
    }
}

/// Waits on several subscribers at once; one per thread that waits.
pub struct Waiter {
    waitset: WaitSet<ipc::Service>,
}

impl Waiter {
    pub fn new() -> Result<Self, IpcError> {
        let waitset = WaitSetBuilder::new()
            .signal_handling_mode(SignalHandlingMode::Disabled)
            .create::<ipc::Service>()
            .map_err(|e| IpcError::transport("waiter", "creating the wait set", e))?;
        Ok(Waiter { waitset })
    }

    /// Blocks until a notification arrives on one of `sources` or `timeout` passes
    /// (`Duration::MAX`: no timeout), then consumes those notifications. The messages stay in
    /// their subscribers: receive them until `None` after each wake-up. A notification that
    /// arrived before the call returns at once, so no message is missed between draining a
    /// subscriber and waiting again; a wake may find nothing new (the message was already
    /// taken).
    pub fn wait(&self, sources: &[&dyn WakeSource], timeout: Duration) -> Result<Wake, IpcError> {
        if sources.len() > MAX_WAKE_SOURCES {
            return Err(IpcError::transport(
                "waiter",
                "waiting",
                format!("{} sources, at most {MAX_WAKE_SOURCES}", sources.len()),
            ));
        }
        if sources.is_empty() {
            std::thread::sleep(timeout);
            return Ok(Wake::default());
        }
        if let [source] = sources {
            // One source (every actor's main loop): wait on its listener itself. A WaitSet
            // would attach and detach it around every wait (two epoll_ctl calls and a read of
            // /proc/sys/fs/epoll/max_user_watches each time: most of a same-thread hand-off's
            // cost in the transport bench's profile), and the listener consumes what it
            // collected in the same call.
            let listener = source.listener();
            let waited = if timeout == Duration::MAX {
                listener.blocking_wait(|_| {})
            } else if timeout < Duration::from_micros(1) {
                // iceoryx2's timed wait sets SO_RCVTIMEO, where a zero timeval means "no
                // timeout": a zero (or sub-microsecond) wait would block until the next
                // event. The learner polls with a zero timeout while it owes updates; blocked
                // instead, it trained only when a trajectory came, and its rollout worker,
                // waiting for those updates, sent none for 5 s at a time.
                listener.try_wait(|_| {})
            } else {
                listener.timed_wait(|_| {}, timeout)
            };
            let notifications = match waited {
                Ok(n) => n,
                // A signal (the supervisor's SIGTERM, a Ctrl-C) interrupted the wait: a wake
                // with no news, as a WaitSet with signal handling disabled reports it, so the
                // caller looks at its stop flag instead of failing.
                Err(ListenerWaitError::InterruptSignal) => 0,
                Err(e) => return Err(IpcError::transport("waiter", "waiting", e)),
            };
            return Ok(Wake {
                ready: u64::from(notifications > 0),
            });
        }
        // Several sources: attaching per call keeps this type free of borrows.
        let guards = sources
            .iter()
            .map(|s| self.waitset.attach_notification(s.listener()))
            .collect::<Result<Vec<_>, _>>()
            .map_err(|e| IpcError::transport("waiter", "attaching a listener", e))?;
        let mut wake = Wake::default();
        self.waitset
            .wait_and_process_once_with_timeout(
                |id| {
                    for (i, guard) in guards.iter().enumerate() {
                        if id.has_event_from(guard) {
                            wake.ready |= 1 << i;
                        }
                    }
                    CallbackProgression::Continue
                },
                timeout,
            )
            .map_err(|e| IpcError::transport("waiter", "waiting", e))?;
        drop(guards);
        for (i, source) in sources.iter().enumerate() {
            if wake.is_ready(i) {
                // Consume the notifications, or the next wait would return at once.
                source
                    .listener()
                    .try_wait(|_| {})
                    .map_err(|e| IpcError::transport("waiter", "consuming notifications", e))?;
            }
        }
        Ok(wake)
    }
}

impl std::fmt::Debug for Waiter {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str("Waiter")
    }
}
