//! Plumbing shared by all typed ports: opening a topic's two services with the topic's settings,
//! the back-pressure handler with its counters, and sending + notifying.

use std::cell::{Cell, RefCell};
use std::fmt::Debug;
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use iceoryx2::identifiers::UniquePublisherId;
use iceoryx2::port::listener::Listener;
use iceoryx2::port::notifier::Notifier;
use iceoryx2::port::publisher::Publisher;
use iceoryx2::port::subscriber::{Subscriber, SubscriberCreateError};
use iceoryx2::port::{BackpressureAction, BackpressureInfo, ReceiveError, SendError};
use iceoryx2::prelude::*;
use iceoryx2::sample_mut::SampleMut;
use iceoryx2::service::builder::publish_subscribe::{
    Builder as PubSubBuilder, PublishSubscribeOpenError, PublishSubscribeOpenOrCreateError,
};
use iceoryx2::service::port_factory::event::PortFactory as EventService;
use iceoryx2::service::port_factory::publish_subscribe::PortFactory as PubSubService;

use crate::error::IpcError;
use crate::run::{
    Delivery, ReceiveStats, RunNode, SendStats, Topic, TopicSettings, MAX_NODES_PER_TOPIC,
};

/// The service attribute that carries the protocol version; iceoryx2 refuses to open a service
/// whose creator defined another value.
const PROTOCOL_ATTRIBUTE: &str = "huge.protocol_version";

/// Enough for the most ports of any topic (16 trajectory publishers, 16 weight subscribers).
const MAX_EVENT_PORTS: usize = 16;

/// The port name of a run's own consumers (the subscribers this crate makes). A blocking send
/// waits for these only; any other subscriber of a topic (a monitoring tap, a client of
/// iceoryx2's own bindings) is an *outside reader*: it gets what fits in its queue, the rest is
/// dropped for it and counted ([`SendStats::outside_dropped`]), so it can never hold up a run.
pub(crate) const MEMBER_PORT: &str = "huge-member";

/// The name a member subscriber is created with.
pub(crate) fn member_port_name() -> PortName {
    PortName::new(MEMBER_PORT).expect("MEMBER_PORT is a valid port name")
}

/// A topic as one process sees it: its full name (for errors) and its iceoryx2 service name.
pub(crate) struct TopicName {
    pub full: String,
    pub service: ServiceName,
}

impl TopicName {
    pub fn of(node: &RunNode, topic: Topic) -> Result<Self, IpcError> {
        let full = topic.service_name(node.run_id());
        let service = ServiceName::new(&full)
            .map_err(|e| IpcError::transport(&full, "naming the service", e))?;
        Ok(TopicName { full, service })
    }
}

/// Applies a topic's settings to a publish-subscribe builder.
pub(crate) fn configure<P, H>(
    builder: PubSubBuilder<P, H, ipc::Service>,
    settings: TopicSettings,
) -> PubSubBuilder<P, H, ipc::Service>
where
    P: Debug + IceoryxSend + ?Sized,
    H: Debug + ZeroCopySend,
{
    builder
        .max_publishers(settings.max_publishers)
        .max_subscribers(settings.max_subscribers)
        .max_nodes(MAX_NODES_PER_TOPIC)
        .subscriber_max_buffer_size(settings.subscriber_buffer)
        .subscriber_max_borrowed_samples(settings.subscriber_borrowed)
        .history_size(settings.history)
        // iceoryx2's default (true) silently drops the oldest unread sample: only weights want that.
        .enable_safe_overflow(settings.delivery == Delivery::NewestWins)
}

/// Requires (when opening) or defines (when creating) our protocol version on a service.
pub(crate) fn protocol_attribute(
    topic: &TopicName,
    protocol_version: u32,
) -> Result<AttributeVerifier, IpcError> {
    let fail = |e: &dyn Debug| IpcError::transport(&topic.full, "defining attributes", e);
    let key = PROTOCOL_ATTRIBUTE.try_into().map_err(|e| fail(&e))?;
    let value = protocol_version
        .to_string()
        .as_str()
        .try_into()
        .map_err(|e| fail(&e))?;
    AttributeVerifier::new()
        .require(&key, &value)
        .map_err(|e| fail(&e))
}

/// Turns iceoryx2's refusal to open a service into an error that says what differs.
pub(crate) fn open_error(
    topic: &TopicName,
    protocol_version: u32,
    e: PublishSubscribeOpenOrCreateError,
) -> IpcError {
    use PublishSubscribeOpenError as Open;
    let incompatible = |detail: String| IpcError::IncompatiblePeer {
        topic: topic.full.clone(),
        detail,
        expected: protocol_version,
    };
    match e {
        PublishSubscribeOpenOrCreateError::PublishSubscribeOpenError(open) => match open {
            Open::IncompatibleAttributes => {
                incompatible("it was created for another protocol version".into())
            }
            Open::IncompatibleTypes => {
                incompatible("its message types differ in name, size or alignment".into())
            }
            Open::IncompatibleOverflowBehavior
            | Open::DoesNotSupportRequestedMinBufferSize
            | Open::DoesNotSupportRequestedMinHistorySize
            | Open::DoesNotSupportRequestedMinSubscriberBorrowedSamples
            | Open::DoesNotSupportRequestedAmountOfPublishers
            | Open::DoesNotSupportRequestedAmountOfSubscribers
            | Open::DoesNotSupportRequestedAmountOfNodes => {
                incompatible(format!("its settings differ from ours ({open:?})"))
            }
            other => IpcError::transport(&topic.full, "opening the service", other),
        },
        other => IpcError::transport(&topic.full, "opening the service", other),
    }
}

/// The event service ("a message is ready") that goes with a topic.
pub(crate) fn open_events(
    node: &RunNode,
    topic: &TopicName,
) -> Result<EventService<ipc::Service>, IpcError> {
    node.node()
        .service_builder(&topic.service)
        .event()
        .max_listeners(MAX_EVENT_PORTS)
        .max_notifiers(MAX_EVENT_PORTS)
        .max_nodes(MAX_NODES_PER_TOPIC)
        .open_or_create()
        .map_err(|e| IpcError::transport(&topic.full, "opening the event service", e))
}

pub(crate) fn create_listener(
    events: &EventService<ipc::Service>,
    topic: &TopicName,
) -> Result<Listener<ipc::Service>, IpcError> {
    events
        .listener_builder()
        .create()
        .map_err(|e| IpcError::transport(&topic.full, "creating the listener", e))
}

/// Counters shared with the back-pressure handler, which iceoryx2 requires to be `Send`.
#[derive(Default)]
pub(crate) struct SendCounters {
    sent: AtomicU64,
    /// Incremented by the handler each time a delivery first finds a full queue.
    full_queue_encounters: AtomicU64,
    /// How long the handler may still let the current send wait, in nanoseconds.
    block_budget_ns: AtomicU64,
    waited: AtomicU64,
    undelivered: AtomicU64,
    outside_dropped: AtomicU64,
    /// The ids of the topic's member subscribers, refreshed before each send, so that the
    /// handler can tell a member's full queue (wait) from an outside reader's (drop).
    members: Mutex<Vec<u128>>,
}

impl SendCounters {
    pub fn stats(&self) -> SendStats {
        SendStats {
            sent: self.sent.load(Ordering::Relaxed),
            waited: self.waited.load(Ordering::Relaxed),
            undelivered: self.undelivered.load(Ordering::Relaxed),
            outside_dropped: self.outside_dropped.load(Ordering::Relaxed),
        }
    }
}

/// The sending half of a topic: the publisher, the notifier that wakes consumers, the policy.
pub(crate) struct Outbox<
    P: Debug + IceoryxSend + ?Sized + 'static,
    H: Debug + ZeroCopySend + 'static,
> {
    pub topic: TopicName,
    pub publisher: Publisher<ipc::Service, P, H>,
    notifier: Notifier<ipc::Service>,
    delivery: Delivery,
    max_block: Duration,
    counters: Arc<SendCounters>,
    /// Numbers this publisher's messages from 1, so that consumers drop repeats.
    next_sequence: Cell<u64>,
    service: PubSubService<ipc::Service, P, H>,
    // Kept so that the event service outlives the notifier made from it.
    _events: EventService<ipc::Service>,
}

/// What a producer does while a send waits on a full queue: it beats (writes its heartbeat
/// if one is due) and returns how long the send may wait before calling it again. A send
/// made with [`no_heartbeat`] waits up to `max_block` in one go.
pub type Heartbeat<'a> = &'a mut dyn FnMut() -> Duration;

/// For a send whose caller has no heartbeat to keep (tests, the supervisor's own ports).
pub fn no_heartbeat() -> Duration {
    Duration::MAX
}

/// The shortest wait between two calls of a send's heartbeat, so that a heartbeat that is
/// due at once does not turn the wait into a spin.
const MIN_ATTEMPT: Duration = Duration::from_millis(1);

/// The back-pressure handler iceoryx2 calls while a consumer's queue is full.
pub(crate) type BackpressureHandler = Box<dyn Fn(&BackpressureInfo) -> BackpressureAction + Send>;

impl<P: Debug + IceoryxSend + ?Sized + 'static, H: Debug + ZeroCopySend + 'static> Outbox<P, H> {
    /// Builds the publisher with `make_publisher` (given the back-pressure strategy and handler
    /// that implement `delivery`) and the topic's notifier.
    pub fn new(
        node: &RunNode,
        topic: TopicName,
        service: PubSubService<ipc::Service, P, H>,
        delivery: Delivery,
        make_publisher: impl FnOnce(
            &PubSubService<ipc::Service, P, H>,
            BackpressureStrategy,
            BackpressureHandler,
        ) -> Result<Publisher<ipc::Service, P, H>, IpcError>,
    ) -> Result<Self, IpcError> {
        let counters = Arc::new(SendCounters::default());
        let max_block = node.max_block();
        let shared = Arc::clone(&counters);
        let handler = move |info: &BackpressureInfo| {
            let member = shared
                .members
                .lock()
                .map_or(true, |m| m.contains(&info.receiver_port_id));
            if !member {
                shared.outside_dropped.fetch_add(1, Ordering::Relaxed);
                return BackpressureAction::DiscardData;
            }
            if info.retries == 0 {
                shared.full_queue_encounters.fetch_add(1, Ordering::Relaxed);
            }
            let budget = Duration::from_nanos(shared.block_budget_ns.load(Ordering::Relaxed));
            match delivery {
                Delivery::BlockPublisher if info.elapsed_time < budget => BackpressureAction::Retry,
                _ => BackpressureAction::DiscardDataAndFail,
            }
        };
        let strategy = match delivery {
            Delivery::BlockPublisher => BackpressureStrategy::RetryUntilDelivered,
            Delivery::RefuseWhenFull | Delivery::NewestWins => BackpressureStrategy::DiscardData,
        };
        let publisher = make_publisher(&service, strategy, Box::new(handler))?;
        let events = open_events(node, &topic)?;
        let notifier = events
            .notifier_builder()
            .create()
            .map_err(|e| IpcError::transport(&topic.full, "creating the notifier", e))?;
        Ok(Outbox {
            topic,
            publisher,
            notifier,
            delivery,
            max_block,
            counters,
            next_sequence: Cell::new(1),
            service,
            _events: events,
        })
    }

    pub fn stats(&self) -> SendStats {
        self.counters.stats()
    }

    /// Writes a sample with `write` (given the message's sequence number), sends it, and wakes
    /// the consumers. Fails, after counting, if some consumer did not get it; the consumers that
    /// did are still woken.
    ///
    /// iceoryx2 delivers to a subscriber's queue before that subscriber has connected to a new
    /// publisher (it connects on its next receive), but once that queue is full it drops the
    /// sample for it without a word, even with safe overflow off. So a send that reached fewer
    /// consumers than are registered is written and sent again, with the same sequence number
    /// (which the consumers that already have it drop), until all have it or `max_block`
    /// passes; for a refusing topic it fails at once.
    ///
    /// `heartbeat` is called before each attempt and says how long that attempt may wait on a
    /// full queue; a blocked send is cut into such attempts (the same sample again, as above),
    /// so that a producer waiting on back-pressure still beats and is not taken for hung.
    pub fn send(
        &self,
        mut write: impl FnMut(u64) -> Result<SampleMut<ipc::Service, P, H>, IpcError>,
        heartbeat: Heartbeat<'_>,
    ) -> Result<(), IpcError> {
        let sequence = self.next_sequence.get();
        let started = Instant::now();
        let mut pause = Duration::from_micros(100);
        let mut waited = false;
        loop {
            let left = self.max_block.saturating_sub(started.elapsed());
            let budget = left.min(heartbeat().max(MIN_ATTEMPT));
            let budget_ns = u64::try_from(budget.as_nanos()).unwrap_or(u64::MAX);
            self.counters
                .block_budget_ns
                .store(budget_ns, Ordering::Relaxed);
            let registered = self.refresh_members();
            let sample = write(sequence)?;
            let encounters_before = self.counters.full_queue_encounters.load(Ordering::Relaxed);
            let result = sample.send();
            waited |=
                self.counters.full_queue_encounters.load(Ordering::Relaxed) != encounters_before;
            let missed_someone = matches!(result, Ok(n) if n < registered);
            let may_wait_more =
                self.delivery == Delivery::BlockPublisher && started.elapsed() < self.max_block;
            let outcome = match result {
                Ok(_) if !missed_someone || self.delivery == Delivery::NewestWins => Ok(()),
                Ok(_) if may_wait_more => {
                    // Wake the late consumer so that it connects, then try again.
                    self.wake_consumers()?;
                    waited = true;
                    std::thread::sleep(pause);
                    pause = (pause * 2).min(Duration::from_millis(10));
                    continue;
                }
                // This attempt's share of the wait is over, not the send's.
                Err(SendError::UnableToDeliver) if may_wait_more => continue,
                Ok(_) | Err(SendError::UnableToDeliver) => Err(match self.delivery {
                    Delivery::BlockPublisher => IpcError::DeliveryTimedOut {
                        topic: self.topic.full.clone(),
                        waited: self.max_block,
                    },
                    _ => IpcError::ConsumerFull {
                        topic: self.topic.full.clone(),
                    },
                }),
                Err(e) => Err(IpcError::transport(&self.topic.full, "sending", e)),
            };
            if waited {
                self.counters.waited.fetch_add(1, Ordering::Relaxed);
            }
            let counter = match outcome {
                Ok(()) => &self.counters.sent,
                Err(_) => &self.counters.undelivered,
            };
            counter.fetch_add(1, Ordering::Relaxed);
            self.next_sequence.set(sequence + 1);
            self.wake_consumers()?;
            return outcome;
        }
    }

    pub fn wake_consumers(&self) -> Result<(), IpcError> {
        self.notifier
            .notify()
            .map(|_| ())
            .map_err(|e| IpcError::transport(&self.topic.full, "notifying", e))
    }

    pub fn service(&self) -> &PubSubService<ipc::Service, P, H> {
        &self.service
    }

    /// The run's consumers (member subscribers) connected to the topic right now, in any
    /// process; outside readers do not count.
    pub fn consumers(&self) -> usize {
        let mut members = 0;
        self.for_each_member(|_| members += 1);
        members
    }

    /// Records which subscribers are members for the back-pressure handler; returns how many.
    fn refresh_members(&self) -> usize {
        let Ok(mut members) = self.counters.members.lock() else {
            return self.consumers();
        };
        members.clear();
        self.for_each_member(|id| members.push(id));
        members.len()
    }

    /// Calls `each` with the id of every member subscriber of the topic.
    fn for_each_member(&self, mut each: impl FnMut(u128)) {
        self.service.dynamic_config().list_subscribers(|s| {
            if s.subscriber_name.as_str() == MEMBER_PORT {
                each(s.subscriber_id.value());
            }
            CallbackProgression::Continue
        });
    }
}

/// The receiving half of a topic: the subscriber, the listener a [`crate::Waiter`] waits on, and
/// the counters.
pub(crate) struct Inbox<
    P: Debug + IceoryxSend + ?Sized + 'static,
    H: Debug + ZeroCopySend + 'static,
> {
    pub topic: TopicName,
    pub subscriber: Subscriber<ipc::Service, P, H>,
    pub listener: Listener<ipc::Service>,
    pub protocol_version: u32,
    stats: Cell<ReceiveStats>,
    /// The last sequence number seen from each publisher.
    last_sequence: RefCell<Vec<(UniquePublisherId, u64)>>,
    /// Publishers whose first refused message was logged.
    reported_peers: RefCell<Vec<UniquePublisherId>>,
    // Kept so that the services outlive the ports made from them.
    _service: PubSubService<ipc::Service, P, H>,
    _events: EventService<ipc::Service>,
}

impl<P: Debug + IceoryxSend + ?Sized + 'static, H: Debug + ZeroCopySend + 'static> Inbox<P, H> {
    pub fn new(
        node: &RunNode,
        topic: TopicName,
        service: PubSubService<ipc::Service, P, H>,
        make_subscriber: impl FnOnce(
            &PubSubService<ipc::Service, P, H>,
        )
            -> Result<Subscriber<ipc::Service, P, H>, SubscriberCreateError>,
    ) -> Result<Self, IpcError> {
        let subscriber = make_subscriber(&service)
            .map_err(|e| IpcError::transport(&topic.full, "creating the subscriber", e))?;
        let events = open_events(node, &topic)?;
        let listener = create_listener(&events, &topic)?;
        Ok(Inbox {
            topic,
            subscriber,
            listener,
            protocol_version: node.protocol_version(),
            stats: Cell::new(ReceiveStats::default()),
            last_sequence: RefCell::new(Vec::new()),
            reported_peers: RefCell::new(Vec::new()),
            _service: service,
            _events: events,
        })
    }

    pub fn stats(&self) -> ReceiveStats {
        self.stats.get()
    }

    pub fn count_received(&self) {
        let mut s = self.stats.get();
        s.received += 1;
        self.stats.set(s);
    }

    /// True (and counted) if `sequence` from `origin` was seen already: a repeat to drop.
    pub fn is_repeat(&self, origin: UniquePublisherId, sequence: u64) -> bool {
        let mut last = self.last_sequence.borrow_mut();
        let repeat = match last.iter_mut().find(|(o, _)| *o == origin) {
            Some((_, seen)) if sequence <= *seen => true,
            Some((_, seen)) => {
                *seen = sequence;
                false
            }
            None => {
                last.push((origin, sequence));
                false
            }
        };
        if repeat {
            let mut s = self.stats.get();
            s.repeats += 1;
            self.stats.set(s);
        }
        repeat
    }

    /// Checks a message from `origin`: its protocol version, then its content (`decode`). A
    /// message that fails is counted, logged for the first refusal from its publisher (a bad
    /// peer sends many), and None: the caller skips it. A bad message never ends the stream,
    /// nor the actor that reads it.
    pub fn accept<T>(
        &self,
        origin: UniquePublisherId,
        protocol_version: u32,
        decode: impl FnOnce() -> Result<T, String>,
    ) -> Option<T> {
        let refusal = if protocol_version != self.protocol_version {
            IpcError::ProtocolMismatch {
                topic: self.topic.full.clone(),
                found: protocol_version,
                expected: self.protocol_version,
            }
        } else {
            match decode() {
                Ok(decoded) => return Some(decoded),
                Err(reason) => IpcError::malformed(&self.topic.full, reason),
            }
        };
        let mut s = self.stats.get();
        s.refused += 1;
        self.stats.set(s);
        let mut reported = self.reported_peers.borrow_mut();
        if !reported.contains(&origin) {
            reported.push(origin);
            tracing::warn!(
                "{refusal} (skipped; further refusals from this publisher are only counted)"
            );
        }
        None
    }

    pub fn receive_error(&self, e: ReceiveError) -> IpcError {
        IpcError::transport(&self.topic.full, "receiving", e)
    }
}
