//! Queries (selector trainer -> labeller), labels (labeller -> selector trainer) and
//! evaluation records (rollout worker 0 -> supervisor): small fixed-size messages, copied out
//! on receipt.
//!
//! Back-pressure:
//! - queries: [`Delivery::RefuseWhenFull`](crate::Delivery::RefuseWhenFull). A labeller (maybe
//!   a person) queues up to 128 unanswered queries; beyond that `publish` fails at once with
//!   [`IpcError::ConsumerFull`], and the selector trainer keeps training and asks again later.
//! - labels: [`Delivery::BlockPublisher`](crate::Delivery::BlockPublisher). Labels are the
//!   expensive data: up to 256 wait for the selector trainer, then the labeller waits.
//! - evals: [`Delivery::BlockPublisher`](crate::Delivery::BlockPublisher), 64 queued: every
//!   evaluation becomes one row of metrics.csv.
//!
//! Each query goes to every connected labeller (publish-subscribe): run one labeller per run,
//! or let the selector trainer keep the first answer per query id.

use huge_protocol::{EvalRecord, Label, Query};
use iceoryx2::port::listener::Listener;
use iceoryx2::prelude::*;

use crate::error::IpcError;
use crate::port::{
    configure, member_port_name, no_heartbeat, open_error, protocol_attribute, Heartbeat, Inbox,
    Outbox, TopicName,
};
use crate::run::{ReceiveStats, RunNode, SendStats, Topic};
use crate::waiter::{sealed, WakeSource};
use crate::wire::{EvalMessage, LabelMessage, QueryMessage};

type FixedService<M> =
    iceoryx2::service::port_factory::publish_subscribe::PortFactory<ipc::Service, M, ()>;

fn open_service<M: std::fmt::Debug + ZeroCopySend>(
    node: &RunNode,
    topic_kind: Topic,
) -> Result<(TopicName, FixedService<M>), IpcError> {
    let topic = TopicName::of(node, topic_kind)?;
    let attributes = protocol_attribute(&topic, node.protocol_version())?;
    let builder = node
        .node()
        .service_builder(&topic.service)
        .publish_subscribe::<M>();
    let service = configure(builder, topic_kind.settings())
        .open_or_create_with_attributes(&attributes)
        .map_err(|e| open_error(&topic, node.protocol_version(), e))?;
    Ok((topic, service))
}

fn outbox<M: std::fmt::Debug + ZeroCopySend>(
    node: &RunNode,
    topic_kind: Topic,
) -> Result<Outbox<M, ()>, IpcError> {
    let (topic, service) = open_service::<M>(node, topic_kind)?;
    let full = topic.full.clone();
    Outbox::new(
        node,
        topic,
        service,
        topic_kind.delivery(),
        |service, strategy, handler| {
            service
                .publisher_builder()
                .backpressure_strategy(strategy)
                .set_backpressure_handler(handler)
                .create()
                .map_err(|e| IpcError::transport(&full, "creating the publisher", e))
        },
    )
}

fn inbox<M: std::fmt::Debug + ZeroCopySend>(
    node: &RunNode,
    topic_kind: Topic,
) -> Result<Inbox<M, ()>, IpcError> {
    let (topic, service) = open_service::<M>(node, topic_kind)?;
    Inbox::new(node, topic, service, |service| {
        service
            .subscriber_builder()
            .name(&member_port_name())
            .create()
    })
}

/// Sends the message `make(sequence)`.
fn send<M: std::fmt::Debug + ZeroCopySend>(
    outbox: &Outbox<M, ()>,
    make: impl Fn(u64) -> M,
    heartbeat: Heartbeat<'_>,
) -> Result<(), IpcError> {
    outbox.send(
        |sequence| {
            let sample = outbox
                .publisher
                .loan_uninit()
                .map_err(|e| IpcError::transport(&outbox.topic.full, "loaning a sample", e))?;
            Ok(sample.write_payload(make(sequence)))
        },
        heartbeat,
    )
}

/// A fixed message sent with a sequence number (labels, evaluation records), so that a
/// consumer drops the repeats of a send that was retried.
trait Sequenced: std::fmt::Debug + ZeroCopySend {
    type Decoded;
    fn protocol_version(&self) -> u32;
    fn sequence(&self) -> u64;
    fn decode(&self) -> Result<Self::Decoded, String>;
}

impl Sequenced for LabelMessage {
    type Decoded = Label;
    fn protocol_version(&self) -> u32 {
        LabelMessage::protocol_version(self)
    }
    fn sequence(&self) -> u64 {
        self.sequence
    }
    fn decode(&self) -> Result<Label, String> {
        LabelMessage::decode(self)
    }
}

impl Sequenced for EvalMessage {
    type Decoded = EvalRecord;
    fn protocol_version(&self) -> u32 {
        self.protocol_version
    }
    fn sequence(&self) -> u64 {
        self.sequence
    }
    fn decode(&self) -> Result<EvalRecord, String> {
        Ok(EvalMessage::decode(self))
    }
}

/// The next message that is not a repeat, if one is waiting; a refused one is skipped.
fn receive_sequenced<M: Sequenced>(inbox: &Inbox<M, ()>) -> Result<Option<M::Decoded>, IpcError> {
    loop {
        let Some(sample) = inbox
            .subscriber
            .receive()
            .map_err(|e| inbox.receive_error(e))?
        else {
            return Ok(None);
        };
        let message = sample.payload();
        let decode = || message.decode();
        let Some(decoded) = inbox.accept(sample.origin(), message.protocol_version(), decode)
        else {
            continue;
        };
        if inbox.is_repeat(sample.origin(), message.sequence()) {
            continue;
        }
        inbox.count_received();
        return Ok(Some(decoded));
    }
}

/// Sends comparison queries to the labeller(s).
pub struct QueryPublisher {
    outbox: Outbox<QueryMessage, ()>,
    protocol_version: u32,
}

impl QueryPublisher {
    pub(crate) fn create(node: &RunNode) -> Result<Self, IpcError> {
        Ok(QueryPublisher {
            outbox: outbox(node, Topic::Queries)?,
            protocol_version: node.protocol_version(),
        })
    }

    /// Sends `query` (goal and states of at most [`crate::wire::MAX_QUERY_DIM`] floats). Fails
    /// at once with [`IpcError::ConsumerFull`] if a labeller already has 128 unanswered.
    pub fn publish(&self, query: &Query) -> Result<(), IpcError> {
        let message = QueryMessage::encode(query, self.protocol_version)
            .map_err(|reason| IpcError::unsendable(&self.outbox.topic.full, reason))?;
        send(&self.outbox, |_sequence| message, &mut no_heartbeat) // refused when full: never waits
    }

    pub fn consumers(&self) -> usize {
        self.outbox.consumers()
    }

    pub fn stats(&self) -> SendStats {
        self.outbox.stats()
    }
}

/// Receives queries (a labeller).
pub struct QuerySubscriber {
    inbox: Inbox<QueryMessage, ()>,
}

impl QuerySubscriber {
    pub(crate) fn create(node: &RunNode) -> Result<Self, IpcError> {
        Ok(QuerySubscriber {
            inbox: inbox(node, Topic::Queries)?,
        })
    }

    /// The next query, if one is waiting; a refused message is skipped, as for trajectories.
    pub fn receive(&self) -> Result<Option<Query>, IpcError> {
        let inbox = &self.inbox;
        loop {
            let Some(sample) = inbox
                .subscriber
                .receive()
                .map_err(|e| inbox.receive_error(e))?
            else {
                return Ok(None);
            };
            let message = sample.payload();
            let decode = || message.decode();
            if let Some(query) = inbox.accept(sample.origin(), message.protocol_version, decode) {
                inbox.count_received();
                return Ok(Some(query));
            }
        }
    }

    pub fn stats(&self) -> ReceiveStats {
        self.inbox.stats()
    }
}

impl sealed::Sealed for QuerySubscriber {}

impl WakeSource for QuerySubscriber {
    fn listener(&self) -> &Listener<ipc::Service> {
        &self.inbox.listener
    }
}

/// Sends labels back to the selector trainer.
pub struct LabelPublisher {
    outbox: Outbox<LabelMessage, ()>,
    protocol_version: u32,
}

impl LabelPublisher {
    pub(crate) fn create(node: &RunNode) -> Result<Self, IpcError> {
        Ok(LabelPublisher {
            outbox: outbox(node, Topic::Labels)?,
            protocol_version: node.protocol_version(),
        })
    }

    /// Sends `label`; waits while the selector trainer's queue (256) is full.
    pub fn publish(&self, label: &Label) -> Result<(), IpcError> {
        self.publish_with_heartbeat(label, &mut no_heartbeat)
    }

    /// [`Self::publish`] for an actor: `heartbeat` keeps its heartbeat going while it waits.
    pub fn publish_with_heartbeat(
        &self,
        label: &Label,
        heartbeat: Heartbeat<'_>,
    ) -> Result<(), IpcError> {
        let message = LabelMessage::encode(label, self.protocol_version, 0)
            .map_err(|reason| IpcError::unsendable(&self.outbox.topic.full, reason))?;
        let with_sequence = |sequence| LabelMessage {
            sequence,
            ..message
        };
        send(&self.outbox, with_sequence, heartbeat)
    }

    pub fn consumers(&self) -> usize {
        self.outbox.consumers()
    }

    pub fn stats(&self) -> SendStats {
        self.outbox.stats()
    }
}

/// Receives labels (the selector trainer).
pub struct LabelSubscriber {
    inbox: Inbox<LabelMessage, ()>,
}

impl LabelSubscriber {
    pub(crate) fn create(node: &RunNode) -> Result<Self, IpcError> {
        Ok(LabelSubscriber {
            inbox: inbox(node, Topic::Labels)?,
        })
    }

    /// The next label, if one is waiting; a refused message is skipped, as for trajectories.
    pub fn receive(&self) -> Result<Option<Label>, IpcError> {
        receive_sequenced(&self.inbox)
    }

    pub fn stats(&self) -> ReceiveStats {
        self.inbox.stats()
    }
}

impl sealed::Sealed for LabelSubscriber {}

impl WakeSource for LabelSubscriber {
    fn listener(&self) -> &Listener<ipc::Service> {
        &self.inbox.listener
    }
}

/// Sends evaluation records (rollout worker 0).
pub struct EvalPublisher {
    outbox: Outbox<EvalMessage, ()>,
    protocol_version: u32,
}

impl EvalPublisher {
    pub(crate) fn create(node: &RunNode) -> Result<Self, IpcError> {
        Ok(EvalPublisher {
            outbox: outbox(node, Topic::Evals)?,
            protocol_version: node.protocol_version(),
        })
    }

    /// Sends `record`; waits while the supervisor's queue (64) is full.
    pub fn publish(&self, record: &EvalRecord) -> Result<(), IpcError> {
        self.publish_with_heartbeat(record, &mut no_heartbeat)
    }

    /// [`Self::publish`] for an actor: `heartbeat` keeps its heartbeat going while it waits.
    pub fn publish_with_heartbeat(
        &self,
        record: &EvalRecord,
        heartbeat: Heartbeat<'_>,
    ) -> Result<(), IpcError> {
        let encode = |sequence| EvalMessage::encode(record, self.protocol_version, sequence);
        send(&self.outbox, encode, heartbeat)
    }

    pub fn consumers(&self) -> usize {
        self.outbox.consumers()
    }
}

/// Receives evaluation records (the supervisor).
pub struct EvalSubscriber {
    inbox: Inbox<EvalMessage, ()>,
}

impl EvalSubscriber {
    pub(crate) fn create(node: &RunNode) -> Result<Self, IpcError> {
        Ok(EvalSubscriber {
            inbox: inbox(node, Topic::Evals)?,
        })
    }

    /// The next record, if one is waiting.
    pub fn receive(&self) -> Result<Option<EvalRecord>, IpcError> {
        receive_sequenced(&self.inbox)
    }
}

impl sealed::Sealed for EvalSubscriber {}

impl WakeSource for EvalSubscriber {
    fn listener(&self) -> &Listener<ipc::Service> {
        &self.inbox.listener
    }
}
