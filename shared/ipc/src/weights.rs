//! Weight snapshots: the learner (policy) and the selector trainer (selector) publish all
//! parameters as one flat `f32` slice; rollout workers read the newest one in place.
//!
//! Back-pressure: [`Delivery::NewestWins`](crate::Delivery::NewestWins). A worker's queue holds
//! one snapshot; a newer one replaces it unread. The publisher never waits.
//!
//! Late joiners: the service keeps the last snapshot (history 1), but iceoryx2 hands history to
//! a new subscriber only when the publisher next sends or updates its connections. So a
//! publisher calls [`WeightPublisher::offer_to_late_joiners`] in its idle loop (every Waiter
//! timeout); it delivers the latest snapshot to subscribers that joined since, and wakes them.

use std::cell::RefCell;
use std::marker::PhantomData;
use std::mem::MaybeUninit;

use huge_protocol::{Model, WeightSnapshot};
use iceoryx2::identifiers::UniqueSubscriberId;
use iceoryx2::port::listener::Listener;
use iceoryx2::port::update_connections::UpdateConnections;
use iceoryx2::prelude::*;
use iceoryx2::sample::Sample;

use crate::error::IpcError;
use crate::port::{
    configure, member_port_name, no_heartbeat, open_error, protocol_attribute, Inbox, Outbox,
    TopicName,
};
use crate::run::{ReceiveStats, RunNode, SendStats, Topic};
use crate::waiter::{sealed, WakeSource};
use crate::wire::{model_from_u8, WeightSnapshotHeader};

type WeightService = iceoryx2::service::port_factory::publish_subscribe::PortFactory<
    ipc::Service,
    [f32],
    WeightSnapshotHeader,
>;

fn open_service(
    node: &RunNode,
    topic: &TopicName,
    model: Model,
) -> Result<WeightService, IpcError> {
    let attributes = protocol_attribute(topic, node.protocol_version())?;
    let builder = node
        .node()
        .service_builder(&topic.service)
        .publish_subscribe::<[f32]>()
        .user_header::<WeightSnapshotHeader>();
    configure(builder, Topic::Weights(model).settings())
        .open_or_create_with_attributes(&attributes)
        .map_err(|e| open_error(topic, node.protocol_version(), e))
}

/// Publishes one model's weight snapshots.
pub struct WeightPublisher {
    outbox: Outbox<[f32], WeightSnapshotHeader>,
    model: Model,
    protocol_version: u32,
    /// Subscribers already offered the latest snapshot, sorted.
    known_subscribers: RefCell<Vec<UniqueSubscriberId>>,
}

impl WeightPublisher {
    pub(crate) fn create(
        node: &RunNode,
        model: Model,
        floats_hint: usize,
    ) -> Result<Self, IpcError> {
        let topic = TopicName::of(node, Topic::Weights(model))?;
        let service = open_service(node, &topic, model)?;
        let full = topic.full.clone();
        let outbox = Outbox::new(
            node,
            topic,
            service,
            Topic::Weights(model).delivery(),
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
        Ok(WeightPublisher {
            outbox,
            model,
            protocol_version: node.protocol_version(),
            known_subscribers: RefCell::new(Vec::new()),
        })
    }

    /// Publishes `snapshot` (whose model must be this publisher's) and wakes the readers.
    pub fn publish(&self, snapshot: &WeightSnapshot) -> Result<(), IpcError> {
        if snapshot.model != self.model {
            return Err(IpcError::unsendable(
                &self.outbox.topic.full,
                format!(
                    "a {:?} snapshot on the {:?} topic",
                    snapshot.model, self.model
                ),
            ));
        }
        self.publish_weights(snapshot.version, &snapshot.weights)
    }

    /// Publishes `weights` as version `version`: one copy into the loaned sample.
    pub fn publish_weights(&self, version: u64, weights: &[f32]) -> Result<(), IpcError> {
        let topic = &self.outbox.topic.full;
        let header = WeightSnapshotHeader {
            version,
            len: weights.len() as u64,
            protocol_version: self.protocol_version,
            model: self.model as u8,
            reserved: [0; 3],
        };
        self.refresh_known_subscribers();
        let publisher = &self.outbox.publisher;
        self.outbox.send(
            |_sequence| {
                let mut sample = publisher
                    .loan_slice_uninit(weights.len())
                    .map_err(|e| IpcError::transport(topic, "loaning a sample", e))?;
                *sample.user_header_mut() = header;
                for (d, s) in sample.payload_mut().iter_mut().zip(weights) {
                    *d = MaybeUninit::new(*s);
                }
                // SAFETY: the payload has exactly `weights.len()` floats and each was written above.
                Ok(unsafe { sample.assume_init() })
            },
            &mut no_heartbeat,
        ) // newest wins: never waits
    }

    /// Hands the latest snapshot to subscribers that joined since the last publish or offer,
    /// and wakes them. Cheap when nobody joined; call it on every idle wake-up. Returns whether
    /// anyone new was found.
    pub fn offer_to_late_joiners(&self) -> Result<bool, IpcError> {
        if !self.refresh_known_subscribers() {
            return Ok(false);
        }
        let topic = &self.outbox.topic.full;
        self.outbox
            .publisher
            .update_connections()
            .map_err(|e| IpcError::transport(topic, "offering history", e))?;
        self.outbox.wake_consumers()?;
        Ok(true)
    }

    /// Updates the list of known subscribers; true if one is new.
    fn refresh_known_subscribers(&self) -> bool {
        let mut now = Vec::new();
        self.outbox
            .service()
            .dynamic_config()
            .list_subscribers(|details| {
                now.push(details.subscriber_id);
                CallbackProgression::Continue
            });
        now.sort();
        let mut known = self.known_subscribers.borrow_mut();
        let someone_new = now.iter().any(|id| known.binary_search(id).is_err());
        *known = now;
        someone_new
    }

    /// Readers connected right now.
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

/// Reads one model's newest weight snapshot in place.
pub struct WeightSubscriber {
    inbox: Inbox<[f32], WeightSnapshotHeader>,
    model: Model,
}

impl WeightSubscriber {
    pub(crate) fn create(node: &RunNode, model: Model) -> Result<Self, IpcError> {
        let topic = TopicName::of(node, Topic::Weights(model))?;
        let service = open_service(node, &topic, model)?;
        let inbox = Inbox::new(node, topic, service, |service| {
            service
                .subscriber_builder()
                .name(&member_port_name())
                .buffer_size(1)
                .create()
        })?;
        Ok(WeightSubscriber { inbox, model })
    }

    /// The newest snapshot that arrived since the last call, if any (older unread ones are
    /// skipped). A refused message (another protocol version, wrong model, length mismatch) is
    /// skipped, counted and logged once per publisher, as for trajectories.
    pub fn receive_latest(&self) -> Result<Option<WeightView<'_>>, IpcError> {
        let inbox = &self.inbox;
        let mut latest = None;
        while let Some(sample) = inbox
            .subscriber
            .receive()
            .map_err(|e| inbox.receive_error(e))?
        {
            let header = *sample.user_header();
            let valid = || header.validate(sample.payload().len(), self.model);
            if inbox
                .accept(sample.origin(), header.protocol_version, valid)
                .is_none()
            {
                continue;
            }
            inbox.count_received();
            latest = Some(sample);
        }
        Ok(latest.map(|sample| WeightView {
            sample,
            _subscriber: PhantomData,
        }))
    }

    pub fn stats(&self) -> ReceiveStats {
        self.inbox.stats()
    }

    pub fn topic(&self) -> &str {
        &self.inbox.topic.full
    }
}

impl sealed::Sealed for WeightSubscriber {}

impl WakeSource for WeightSubscriber {
    fn listener(&self) -> &Listener<ipc::Service> {
        &self.inbox.listener
    }
}

/// A received snapshot, read in place. Holding it keeps the sample borrowed; a reader holds at
/// most one, so copy the weights into the network and drop it.
pub struct WeightView<'a> {
    sample: Sample<ipc::Service, [f32], WeightSnapshotHeader>,
    _subscriber: PhantomData<&'a WeightSubscriber>,
}

impl WeightView<'_> {
    pub fn model(&self) -> Model {
        model_from_u8(self.sample.user_header().model).expect("validated on receipt")
    }

    pub fn version(&self) -> u64 {
        self.sample.user_header().version
    }

    pub fn weights(&self) -> &[f32] {
        self.sample.payload()
    }

    pub fn to_owned(&self) -> WeightSnapshot {
        WeightSnapshot {
            model: self.model(),
            version: self.version(),
            weights: self.weights().to_vec(),
        }
    }
}

impl std::fmt::Debug for WeightView<'_> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("WeightView")
            .field("header", self.sample.user_header())
            .finish_non_exhaustive()
    }
}
