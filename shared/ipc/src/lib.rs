//! Typed zero-copy ports over iceoryx2 0.10 for the messages HUGE's roles exchange between
//! processes (see `huge_protocol` for the messages and ARCHITECTURE.md for the roles).
//!
//! ```text
//! rollout --trajectories--> learner, selector trainer
//! learner --weights/policy--> rollout        selector trainer --weights/selector--> rollout
//! selector trainer --queries--> labeller --labels--> selector trainer
//! rollout worker 0 --evals--> supervisor
//! ```
//!
//! # Shape
//! - A run is a namespace ([`RunId`]): its services are `huge/<run>/<topic>` and its iceoryx2
//!   files are named `huge_<run>_...`, so runs on one machine never meet and a run's leftovers
//!   can be found ([`leftover_files`]) and removed ([`cleanup_stale`]).
//! - A process joins a run once ([`RunNode::join`]) and makes its ports from that node.
//! - Each topic is a publish-subscribe service whose samples are laid out by [`wire`]
//!   (`#[repr(C)]` headers and `f32` slices: no serialization), plus an event service of the
//!   same name that publishers notify once per message. Consumers block in a [`Waiter`] until a
//!   notification or a timeout; nobody polls.
//! - Trajectories and weights are received as views of the shared memory
//!   ([`TrajectoryView`], [`WeightView`]); sending copies once into the loaned sample.
//!
//! # Back-pressure, per topic ([`Topic::delivery`])
//! | topic | queue per consumer | when full |
//! |---|---|---|
//! | trajectories | 16 | the publisher waits ([`Delivery::BlockPublisher`]), at most `max_block` (30 s), then [`IpcError::DeliveryTimedOut`] |
//! | weights/policy, weights/selector | 1 | the newest replaces the unread one ([`Delivery::NewestWins`]) |
//! | queries | 64 | refused at once with [`IpcError::ConsumerFull`] ([`Delivery::RefuseWhenFull`]) |
//! | labels | 256 | the publisher waits, as for trajectories |
//! | evals | 64 | the publisher waits, as for trajectories |
//!
//! Publishers wait only for the run's own consumers (the subscribers this crate makes, named
//! `huge-member`). Any other subscriber is an outside reader (a tap made with
//! [`RunNode::trajectory_tap`], a client of iceoryx2's own bindings): what does not fit in its
//! queue is dropped for it and counted ([`SendStats::outside_dropped`]), so a monitor that
//! stops reading cannot hold up a run, and it does not count among [`TrajectoryPublisher::consumers`].
//!
//! Nothing is dropped silently: waits and failed deliveries are counted per publisher
//! ([`SendStats`]). iceoryx2's own default (safe overflow) would drop the oldest unread sample
//! without a word; only weights use it, on purpose. While blocked, iceoryx2 first yields the CPU
//! about 10 000 times, then sleeps in steps growing to 10 ms: a publisher blocked for long
//! costs little CPU but may notice free room up to 10 ms late.
//!
//! iceoryx2 also drops without a word in one more case, safe overflow or not: a subscriber
//! connects to a publisher newer than itself only at its next `receive`, and until then a
//! sample that does not fit in its queue is skipped for it. So every trajectory and label
//! carries a per-publisher sequence number; a send that reached fewer consumers than are
//! registered is sent again (after waking them) until all have it or `max_block` passes, and
//! consumers drop the repeats they already have ([`ReceiveStats::repeats`]). Queries are
//! refused instead ([`IpcError::ConsumerFull`]).
//!
//! A message published while no consumer is connected reaches nobody (publish-subscribe has no
//! memory, except the last weight snapshot): start consumers first, or wait for
//! `consumers() > 0`.
//!
//! # Mismatched peers
//! Every service carries the attribute `huge.protocol_version`; a process of another version
//! cannot open it ([`IpcError::IncompatiblePeer`], naming the topic), nor can one whose message
//! types differ in name, size or alignment (iceoryx2 checks). Every message carries the version
//! too and is refused on receipt if it differs ([`IpcError::ProtocolMismatch`]); a header that
//! disagrees with its payload is refused as [`IpcError::Malformed`]. A refused message is
//! skipped: counted ([`ReceiveStats::refused`], which each actor reports in its status) and
//! logged once per publisher; it never ends the stream nor the actor (a receive fails only
//! when the transport does).
//!
//! # Heartbeats while blocked
//! A blocking send (`publish_with_heartbeat`) calls the caller's [`Heartbeat`] before each
//! attempt and waits at most as long as it says, sending the same sample again (a repeat the
//! consumers that have it drop), so an actor waiting on a full queue keeps beating and is not
//! taken for hung.
//!
//! # Threads
//! iceoryx2's `ipc::Service` ports are not `Send`, and neither are this crate's ports and views
//! (the compiler enforces it). Create each port on the thread that uses it and keep a process's
//! ports on one thread; a second thread that needs ports makes its own `RunNode` and `Waiter`.
//!
//! ```compile_fail
//! fn needs_send<T: Send>() {}
//! needs_send::<huge_ipc::TrajectorySubscriber>();
//! ```
//!
//! # Crashes
//! A killed process leaves its resources behind until a process of the same run creates a node
//! (iceoryx2 then removes dead nodes' resources) or calls [`cleanup_stale`]. Until then a killed
//! consumer still counts as registered: once its queue is full, each send to it waits
//! `max_block` and fails with [`IpcError::DeliveryTimedOut`]. Supervisors clean up right after
//! reaping a crashed child.

mod cleanup;
mod error;
mod port;
mod queries;
mod run;
mod trajectories;
mod waiter;
mod weights;
pub mod wire;

pub use cleanup::{cleanup_stale, leftover_files, process_alive, remove_run_files, CleanupReport};
pub use error::IpcError;
pub use port::{no_heartbeat, Heartbeat};
pub use queries::{
    EvalPublisher, EvalSubscriber, LabelPublisher, LabelSubscriber, QueryPublisher, QuerySubscriber,
};
pub use run::{Delivery, ReceiveStats, RunId, RunNode, SendStats, Topic, DEFAULT_MAX_BLOCK};
pub use trajectories::{TrajectoryPublisher, TrajectorySubscriber, TrajectoryView};
pub use waiter::{Waiter, Wake, WakeSource, MAX_WAKE_SOURCES};
pub use weights::{WeightPublisher, WeightSubscriber, WeightView};
