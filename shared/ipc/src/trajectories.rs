//! Trajectories: rollout workers publish whole episodes; the learner and the selector trainer
//! (and workers keeping a goal-candidate pool) read them in place.
//!
//! Back-pressure: [`Delivery::BlockPublisher`](crate::Delivery::BlockPublisher). Each consumer
//! queues up to 16 episodes; then the producing worker waits (no episode is ever dropped) until
//! the consumer takes one, at most the node's `max_block`.

use std::marker::PhantomData;
use std::mem::MaybeUninit;

use huge_protocol::{EpisodeKind, Trajectory};
use iceoryx2::port::listener::Listener;
use iceoryx2::prelude::*;
use iceoryx2::sample::Sample;

use crate::error::IpcError;
use crate::port::{
    configure, member_port_name, no_heartbeat, open_error, protocol_attribute, Heartbeat, Inbox,
    Outbox, TopicName,
};
use crate::run::{Reader, ReceiveStats, RunNode, SendStats, Topic};
use crate::waiter::{sealed, WakeSource};
use crate::wire::{TrajectoryHeader, TrajectoryLayout};

type TrajectoryService = iceoryx2::service::port_factory::publish_subscribe::PortFactory<
    ipc::Service,
    [f32],
    TrajectoryHeader,
>;

fn open_service(node: &RunNode, topic: &TopicName) -> Result<TrajectoryService, IpcError> {
    let attributes = protocol_attribute(topic, node.protocol_version())?;
    let builder = node
        .node()
        .service_builder(&topic.service)
        .publish_subscribe::<[f32]>()
        .user_header::<TrajectoryHeader>();
    configure(builder, Topic::Trajectories.settings())
        .open_or_create_with_attributes(&attributes)
        .map_err(|e| open_error(topic, node.protocol_version(), e))
}

/// Sends trajectories: one copy from the [`Trajectory`] into the loaned shared-memory sample.
pub struct TrajectoryPublisher {
    outbox: Outbox<[f32], TrajectoryHeader>,
    protocol_version: u32,
}

impl TrajectoryPublisher {
    pub(crate) fn create(node: &RunNode, floats_hint: usize) -> Result<Self, IpcError> {
        let topic = TopicName::of(node, Topic::Trajectories)?;
        let service = open_service(node, &topic)?;
        let full = topic.full.clone();
        let outbox = Outbox::new(
            node,
            topic,
            service,
            Topic::Trajectories.delivery(),
            |service, strategy, handler| {
                service
                    .publisher_builder()
                    .initial_max_slice_len(floats_hint.max(1))
                    .allocation_strategy(AllocationStrategy::PowerOfTwo)
                    .backpressure_strategy(strategy)
                    .set_backpressure_handler(handler)
                    .create()
                    .map_err(|e| IpcError::transport(&full, "creating the publisher", e))
            },
        )?;
        Ok(TrajectoryPublisher {
            outbox,
            protocol_version: node.protocol_version(),
        })
    }

    /// Publishes `t` to every consumer and wakes them. Blocks while a consumer's queue is full
    /// (see the module documentation). A trajectory published while no consumer is connected
    /// reaches nobody: start consumers first, or wait until [`Self::consumers`] is non-zero.
    pub fn publish(&self, t: &Trajectory) -> Result<(), IpcError> {
        self.publish_with_heartbeat(t, &mut no_heartbeat)
    }

    /// [`Self::publish`] for an actor: `heartbeat` keeps its heartbeat going while a full
    /// queue makes it wait (see [`Heartbeat`]).
    pub fn publish_with_heartbeat(
        &self,
        t: &Trajectory,
        heartbeat: Heartbeat<'_>,
    ) -> Result<(), IpcError> {
        self.send(t, self.protocol_version, heartbeat)
    }

    /// Publishes with `protocol_version` in the header. Only for tests of version mismatches.
    #[doc(hidden)]
    pub fn publish_claiming_protocol(
        &self,
        t: &Trajectory,
        protocol_version: u32,
    ) -> Result<(), IpcError> {
        self.send(t, protocol_version, &mut no_heartbeat)
    }

    fn send(
        &self,
        t: &Trajectory,
        protocol_version: u32,
        heartbeat: Heartbeat<'_>,
    ) -> Result<(), IpcError> {
        let topic = &self.outbox.topic.full;
        let header = TrajectoryHeader::describe(t, protocol_version)
            .map_err(|reason| IpcError::unsendable(topic, reason))?;
        let layout = header.layout();
        let floats = layout
            .payload_len()
            .ok_or_else(|| IpcError::unsendable(topic, "payload size overflows"))?;
        let publisher = &self.outbox.publisher;
        self.outbox.send(
            |sequence| {
                let mut sample = publisher
                    .loan_slice_uninit(floats)
                    .map_err(|e| IpcError::transport(topic, "loaning a sample", e))?;
                *sample.user_header_mut() = TrajectoryHeader { sequence, ..header };
                let payload = sample.payload_mut();
                let (goal, rest) = payload.split_at_mut(layout.states_start());
                let (states, actions) =
                    rest.split_at_mut(layout.actions_start() - layout.states_start());
                write_floats(goal, &t.commanded_goal);
                write_floats(states, &t.states);
                write_floats(actions, &t.actions);
                // SAFETY: `describe` checked that goal, states and actions have exactly the lengths
                // of the three parts, which together are the whole payload: every float is written.
                Ok(unsafe { sample.assume_init() })
            },
            heartbeat,
        )
    }

    /// Consumers connected right now, in any process of the run.
    pub fn consumers(&self) -> usize {
        self.outbox.consumers()
    }

    pub fn stats(&self) -> SendStats {
        self.outbox.stats()
    }

    pub fn topic(&self) -> &str {
        &self.outbox.topic.full
    }
}

fn write_floats(dst: &mut [MaybeUninit<f32>], src: &[f32]) {
    assert_eq!(
        dst.len(),
        src.len(),
        "payload part and source differ in length"
    );
    for (d, s) in dst.iter_mut().zip(src) {
        d.write(*s);
    }
}

/// Receives trajectories as borrowed views of the shared memory. Wait for them with a
/// [`crate::Waiter`]; then call [`Self::receive`] until it returns `None`.
pub struct TrajectorySubscriber {
    inbox: Inbox<[f32], TrajectoryHeader>,
}

impl TrajectorySubscriber {
    pub(crate) fn create(node: &RunNode, reader: Reader) -> Result<Self, IpcError> {
        let topic = TopicName::of(node, Topic::Trajectories)?;
        let service = open_service(node, &topic)?;
        let inbox = Inbox::new(node, topic, service, |service| match reader {
            Reader::Member => service
                .subscriber_builder()
                .name(&member_port_name())
                .create(),
            Reader::Outside => service.subscriber_builder().create(),
        })?;
        Ok(TrajectorySubscriber { inbox })
    }

    /// The next trajectory, if one is waiting. A message of another protocol version or with a
    /// header that disagrees with its payload is skipped: counted ([`ReceiveStats::refused`])
    /// and logged, naming the topic, once per publisher. An error is the transport's own.
    ///
    /// At most 4 views may be held at once; drop them (or call [`TrajectoryView::to_owned`])
    /// before receiving more.
    pub fn receive(&self) -> Result<Option<TrajectoryView<'_>>, IpcError> {
        let inbox = &self.inbox;
        loop {
            let Some(sample) = inbox
                .subscriber
                .receive()
                .map_err(|e| inbox.receive_error(e))?
            else {
                return Ok(None);
            };
            let header = *sample.user_header();
            let valid = || header.validate(sample.payload().len());
            let Some(kind) = inbox.accept(sample.origin(), header.protocol_version, valid) else {
                continue;
            };
            if inbox.is_repeat(sample.origin(), header.sequence) {
                continue;
            }
            inbox.count_received();
            return Ok(Some(TrajectoryView {
                layout: header.layout(),
                kind,
                sample,
                _subscriber: PhantomData,
            }));
        }
    }

    pub fn stats(&self) -> ReceiveStats {
        self.inbox.stats()
    }

    pub fn topic(&self) -> &str {
        &self.inbox.topic.full
    }
}

impl sealed::Sealed for TrajectorySubscriber {}

impl WakeSource for TrajectorySubscriber {
    fn listener(&self) -> &Listener<ipc::Service> {
        &self.inbox.listener
    }
}

/// A received trajectory, read in place from shared memory (no copy). Holding it keeps the
/// sample borrowed from the publisher; drop it when done.
pub struct TrajectoryView<'a> {
    sample: Sample<ipc::Service, [f32], TrajectoryHeader>,
    layout: TrajectoryLayout,
    kind: EpisodeKind,
    _subscriber: PhantomData<&'a TrajectorySubscriber>,
}

impl TrajectoryView<'_> {
    pub fn header(&self) -> &TrajectoryHeader {
        self.sample.user_header()
    }

    pub fn worker(&self) -> u32 {
        self.header().worker
    }

    pub fn episode(&self) -> u64 {
        self.header().episode
    }

    pub fn kind(&self) -> EpisodeKind {
        self.kind
    }

    pub fn policy_version(&self) -> u64 {
        self.header().policy_version
    }

    pub fn selector_version(&self) -> u64 {
        self.header().selector_version
    }

    pub fn obs_dim(&self) -> usize {
        self.layout.obs_dim
    }

    pub fn action_dim(&self) -> usize {
        self.layout.action_dim
    }

    /// Number of actions; there are `len() + 1` states.
    pub fn len(&self) -> usize {
        self.layout.len
    }

    pub fn is_empty(&self) -> bool {
        self.layout.len == 0
    }

    pub fn commanded_goal(&self) -> &[f32] {
        &self.sample.payload()[..self.layout.states_start()]
    }

    /// All `len() + 1` states, row-major.
    pub fn states(&self) -> &[f32] {
        &self.sample.payload()[self.layout.states_start()..self.layout.actions_start()]
    }

    /// All `len()` actions, row-major.
    pub fn actions(&self) -> &[f32] {
        &self.sample.payload()[self.layout.actions_start()..]
    }

    pub fn state(&self, t: usize) -> &[f32] {
        let d = self.layout.obs_dim;
        &self.states()[t * d..(t + 1) * d]
    }

    pub fn action(&self, t: usize) -> &[f32] {
        let d = self.layout.action_dim;
        &self.actions()[t * d..(t + 1) * d]
    }

    pub fn final_state(&self) -> &[f32] {
        self.state(self.len())
    }

    /// Copies the trajectory out of shared memory (and releases nothing: drop the view for that).
    pub fn to_owned(&self) -> Trajectory {
        let h = self.header();
        Trajectory {
            worker: h.worker,
            episode: h.episode,
            kind: self.kind,
            policy_version: h.policy_version,
            selector_version: h.selector_version,
            obs_dim: self.layout.obs_dim,
            action_dim: self.layout.action_dim,
            commanded_goal: self.commanded_goal().to_vec(),
            states: self.states().to_vec(),
            actions: self.actions().to_vec(),
        }
    }
}

impl std::fmt::Debug for TrajectoryView<'_> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("TrajectoryView")
            .field("header", self.header())
            .finish_non_exhaustive()
    }
}
