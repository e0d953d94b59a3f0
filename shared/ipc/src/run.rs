//! A run's namespace: its id, the iceoryx2 configuration every process of the run shares, the
//! topics and their settings, and [`RunNode`], a process's membership in the run.

use std::fmt;
use std::time::Duration;

use huge_protocol::{Model, PROTOCOL_VERSION};
use iceoryx2::config::Config;
use iceoryx2::prelude::*;

use crate::error::IpcError;
use crate::queries::{
    EvalPublisher, EvalSubscriber, LabelPublisher, LabelSubscriber, QueryPublisher, QuerySubscriber,
};
use crate::trajectories::{TrajectoryPublisher, TrajectorySubscriber};
use crate::weights::{WeightPublisher, WeightSubscriber};

/// How long a blocking publisher waits for a consumer with a full queue before giving up, unless
/// [`RunNode::with_max_block`] says otherwise. Long enough for a learner busy with a burst of
/// updates, short enough that a producer notices a consumer that died without cleanup.
pub const DEFAULT_MAX_BLOCK: Duration = Duration::from_secs(30);

/// Names one run. Every iceoryx2 file of the run starts with `huge_<run id>_` and every service
/// is called `huge/<run id>/<topic>`, so two runs on one machine never meet and a run's leftovers
/// can be found by name. Allowed: 1 to 32 characters of `A-Z a-z 0-9 -` (no `_`, which ends the
/// prefix, so that run `a` never claims the files of run `a_b`).
#[derive(Clone, Debug, PartialEq, Eq, Hash)]
pub struct RunId(String);

impl RunId {
    pub fn new(id: &str) -> Result<Self, IpcError> {
        let valid = !id.is_empty()
            && id.len() <= 32
            && id.bytes().all(|b| b.is_ascii_alphanumeric() || b == b'-');
        if valid {
            Ok(RunId(id.to_string()))
        } else {
            Err(IpcError::InvalidRunId(id.to_string()))
        }
    }

    pub fn as_str(&self) -> &str {
        &self.0
    }

    /// The file-name prefix of all of this run's iceoryx2 resources.
    pub fn file_prefix(&self) -> String {
        format!("huge_{}_", self.0)
    }

    /// The iceoryx2 configuration of this run: the defaults (no config file is read, so every
    /// process of the run agrees) with the run's own file prefix.
    pub(crate) fn iceoryx2_config(&self) -> Config {
        let mut config = Config::default();
        config.global.prefix = FileName::new(self.file_prefix().as_bytes())
            .expect("a validated run id always makes a valid file name");
        config
    }
}

impl fmt::Display for RunId {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(&self.0)
    }
}

/// What travels between the roles. Each topic is one publish-subscribe service plus one event
/// service of the same name ("a message is ready").
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum Topic {
    /// rollout -> learner, selector trainer (and rollout workers keeping a candidate pool)
    Trajectories,
    /// learner -> rollout (policy), selector trainer -> rollout (selector)
    Weights(Model),
    /// selector trainer -> labeller
    Queries,
    /// labeller -> selector trainer
    Labels,
    /// rollout worker 0 -> supervisor
    Evals,
}

impl Topic {
    pub fn suffix(self) -> &'static str {
        match self {
            Topic::Trajectories => "trajectories",
            Topic::Weights(Model::Policy) => "weights/policy",
            Topic::Weights(Model::Selector) => "weights/selector",
            Topic::Queries => "queries",
            Topic::Labels => "labels",
            Topic::Evals => "evals",
        }
    }

    /// The full service name within `run`: `huge/<run>/<suffix>`.
    pub fn service_name(self, run: &RunId) -> String {
        format!("huge/{}/{}", run, self.suffix())
    }

    /// What a publisher does when a consumer's queue is full (see the crate documentation).
    pub fn delivery(self) -> Delivery {
        self.settings().delivery
    }

    /// How many publishers the topic holds (a config's counts are bounded by it).
    pub fn max_publishers(self) -> usize {
        self.settings().max_publishers
    }

    /// How many subscribers the topic holds.
    pub fn max_subscribers(self) -> usize {
        self.settings().max_subscribers
    }

    /// How many messages wait for one consumer before the topic's delivery rule applies.
    pub fn queue_per_consumer(self) -> usize {
        self.settings().subscriber_buffer
    }

    pub(crate) fn settings(self) -> TopicSettings {
        match self {
            // A learner and a selector trainer, plus room for rollout workers that keep a
            // candidate pool; 16 queued per consumer before the producer waits.
            Topic::Trajectories => TopicSettings {
                max_publishers: 16,
                max_subscribers: 8,
                subscriber_buffer: 16,
                subscriber_borrowed: 4,
                history: 0,
                delivery: Delivery::BlockPublisher,
            },
            // One writer (two while a restarted one overlaps a dead one), every rollout worker
            // reads. Buffer 1: an unread snapshot is replaced by a newer one. Two borrowed: the
            // one a reader holds and the newer one it receives.
            Topic::Weights(_) => TopicSettings {
                max_publishers: 2,
                max_subscribers: 16,
                subscriber_buffer: 1,
                subscriber_borrowed: 2,
                history: 1,
                delivery: Delivery::NewestWins,
            },
            // Up to 128 unanswered queries (a round of the paper's largest, 100) wait for a slow
            // (human) labeller; beyond that the selector trainer is told at once and keeps
            // training instead of waiting.
            Topic::Queries => TopicSettings {
                max_publishers: 2,
                max_subscribers: 4,
                subscriber_buffer: 128,
                subscriber_borrowed: 2,
                history: 0,
                delivery: Delivery::RefuseWhenFull,
            },
            // Labels are the scarce, expensive data: never dropped, the labeller waits.
            Topic::Labels => TopicSettings {
                max_publishers: 4,
                max_subscribers: 2,
                subscriber_buffer: 256,
                subscriber_borrowed: 2,
                history: 0,
                delivery: Delivery::BlockPublisher,
            },
            // Every evaluation is a row of metrics.csv: none dropped. Two publishers while a
            // restarted worker 0 overlaps its dead incarnation.
            Topic::Evals => TopicSettings {
                max_publishers: 2,
                max_subscribers: 2,
                subscriber_buffer: 64,
                subscriber_borrowed: 2,
                history: 0,
                delivery: Delivery::BlockPublisher,
            },
        }
    }
}

/// A topic's back-pressure policy: what happens when a consumer's queue is full.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Delivery {
    /// The publisher waits until the consumer takes a message, at most the node's `max_block`;
    /// then the send fails with [`IpcError::DeliveryTimedOut`]. Counted in [`SendStats`].
    BlockPublisher,
    /// The send fails at once with [`IpcError::ConsumerFull`] and the caller keeps the message.
    /// Counted in [`SendStats`].
    RefuseWhenFull,
    /// The newest message replaces an unread older one; the publisher never waits. Right for
    /// state where only the latest matters (weights).
    NewestWins,
}

/// The iceoryx2 settings of one topic. Every process opens a topic with the same settings (they
/// live only here), which iceoryx2 requires of `open_or_create`.
#[derive(Clone, Copy, Debug)]
pub(crate) struct TopicSettings {
    pub max_publishers: usize,
    pub max_subscribers: usize,
    pub subscriber_buffer: usize,
    pub subscriber_borrowed: usize,
    pub history: usize,
    pub delivery: Delivery,
}

/// Most processes that may have one topic open at once.
pub(crate) const MAX_NODES_PER_TOPIC: usize = 32;

/// What a publisher has done so far.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct SendStats {
    /// Messages handed to iceoryx2 and delivered to every consumer connected at the time.
    pub sent: u64,
    /// Sends that found a consumer's queue full and had to wait (they may still have succeeded).
    pub waited: u64,
    /// Sends that did not reach some consumer: timed out while blocking, or refused when full.
    pub undelivered: u64,
    /// Messages dropped for an outside reader (a subscriber that is not one of the run's own,
    /// see [`RunNode::trajectory_tap`]) because its queue was full.
    pub outside_dropped: u64,
}

/// Whether a subscriber is one of the run's consumers, which producers wait for, or an outside
/// reader, which they never wait for.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(crate) enum Reader {
    Member,
    Outside,
}

/// What a subscriber has done so far.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct ReceiveStats {
    pub received: u64,
    /// Messages refused: another protocol version, or a header that disagrees with its payload.
    pub refused: u64,
    /// Repeats dropped: a message this subscriber already had, sent again for another consumer.
    pub repeats: u64,
}

/// This process's membership in a run: one iceoryx2 node, from which all its ports are made.
///
/// The ports made from it are not `Send` (iceoryx2's `ipc::Service` ports are single-threaded):
/// create and use them on one thread; a role that needs a second thread gives it its own
/// `RunNode`.
pub struct RunNode {
    run: RunId,
    role: String,
    node: Node<ipc::Service>,
    max_block: Duration,
    protocol_version: u32,
}

impl RunNode {
    /// Joins `run` as `role` (a name for logs and `iox2 node list`, e.g. `learner`, `rollout-3`).
    /// Creating the node also removes the resources of the run's dead nodes (iceoryx2 does that
    /// on node creation).
    pub fn join(run: &RunId, role: &str) -> Result<Self, IpcError> {
        Self::join_speaking_protocol(run, role, PROTOCOL_VERSION)
    }

    /// Joins as a peer that speaks `protocol_version`. Only for tests of version mismatches.
    #[doc(hidden)]
    pub fn join_speaking_protocol(
        run: &RunId,
        role: &str,
        protocol_version: u32,
    ) -> Result<Self, IpcError> {
        let role_ok = !role.is_empty()
            && role.len() <= 32
            && role
                .bytes()
                .all(|b| b.is_ascii_alphanumeric() || b == b'-' || b == b'_');
        if !role_ok {
            return Err(IpcError::InvalidRoleName(role.to_string()));
        }
        let what = format!("huge/{run}");
        let name = NodeName::new(&format!("huge/{run}/{role}"))
            .map_err(|e| IpcError::transport(&what, "naming the node", e))?;
        let node = NodeBuilder::new()
            .name(&name)
            .config(&run.iceoryx2_config())
            // Signals belong to the process (the actors use ctrlc), not to iceoryx2.
            .signal_handling_mode(SignalHandlingMode::Disabled)
            .create::<ipc::Service>()
            .map_err(|e| IpcError::transport(&what, "creating the node", e))?;
        Ok(RunNode {
            run: run.clone(),
            role: role.to_string(),
            node,
            max_block: DEFAULT_MAX_BLOCK,
            protocol_version,
        })
    }

    /// Publishers made from now on give up a blocked send after `max_block`.
    pub fn with_max_block(mut self, max_block: Duration) -> Self {
        self.max_block = max_block;
        self
    }

    pub fn run_id(&self) -> &RunId {
        &self.run
    }

    pub fn role(&self) -> &str {
        &self.role
    }

    pub fn max_block(&self) -> Duration {
        self.max_block
    }

    pub(crate) fn protocol_version(&self) -> u32 {
        self.protocol_version
    }

    pub(crate) fn node(&self) -> &Node<ipc::Service> {
        &self.node
    }

    /// A publisher of trajectories. `floats_hint` is the payload size to reserve at first
    /// (goal + states + actions of a typical episode); larger trajectories still go through,
    /// the shared memory grows by powers of two.
    pub fn trajectory_publisher(
        &self,
        floats_hint: usize,
    ) -> Result<TrajectoryPublisher, IpcError> {
        TrajectoryPublisher::create(self, floats_hint)
    }

    /// A consumer of trajectories: producers wait for it when its queue is full.
    pub fn trajectory_subscriber(&self) -> Result<TrajectorySubscriber, IpcError> {
        TrajectorySubscriber::create(self, Reader::Member)
    }

    /// A reader from outside the run (a monitor, a recorder): it sees the trajectories that fit
    /// in its queue, and the ones that arrive while it is full are dropped for it, so a tap
    /// that stops reading never holds up the run. Any subscriber not made by this crate, such
    /// as a client of iceoryx2's own bindings, is treated the same way.
    pub fn trajectory_tap(&self) -> Result<TrajectorySubscriber, IpcError> {
        TrajectorySubscriber::create(self, Reader::Outside)
    }

    /// A publisher of `model`'s weights, reserving `floats_hint` parameters at first.
    pub fn weight_publisher(
        &self,
        model: Model,
        floats_hint: usize,
    ) -> Result<WeightPublisher, IpcError> {
        WeightPublisher::create(self, model, floats_hint)
    }

    pub fn weight_subscriber(&self, model: Model) -> Result<WeightSubscriber, IpcError> {
        WeightSubscriber::create(self, model)
    }

    pub fn query_publisher(&self) -> Result<QueryPublisher, IpcError> {
        QueryPublisher::create(self)
    }

    pub fn query_subscriber(&self) -> Result<QuerySubscriber, IpcError> {
        QuerySubscriber::create(self)
    }

    pub fn label_publisher(&self) -> Result<LabelPublisher, IpcError> {
        LabelPublisher::create(self)
    }

    pub fn label_subscriber(&self) -> Result<LabelSubscriber, IpcError> {
        LabelSubscriber::create(self)
    }

    pub fn eval_publisher(&self) -> Result<EvalPublisher, IpcError> {
        EvalPublisher::create(self)
    }

    pub fn eval_subscriber(&self) -> Result<EvalSubscriber, IpcError> {
        EvalSubscriber::create(self)
    }
}

impl fmt::Debug for RunNode {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.debug_struct("RunNode")
            .field("run", &self.run)
            .field("role", &self.role)
            .field("max_block", &self.max_block)
            .finish()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn run_ids_are_short_and_cannot_contain_the_prefix_terminator() {
        assert!(RunId::new("fourrooms-7").is_ok());
        assert!(RunId::new("").is_err());
        assert!(RunId::new("a_b").is_err());
        assert!(RunId::new("a/b").is_err());
        assert!(RunId::new(&"x".repeat(33)).is_err());
    }

    #[test]
    fn service_names_carry_the_run() {
        let run = RunId::new("r1").unwrap();
        assert_eq!(
            Topic::Trajectories.service_name(&run),
            "huge/r1/trajectories"
        );
        assert_eq!(
            Topic::Weights(Model::Selector).service_name(&run),
            "huge/r1/weights/selector"
        );
        assert_eq!(run.file_prefix(), "huge_r1_");
    }

    #[test]
    fn only_weights_may_overwrite_unread_messages() {
        for topic in [Topic::Trajectories, Topic::Labels] {
            assert_eq!(topic.delivery(), Delivery::BlockPublisher);
        }
        assert_eq!(Topic::Queries.delivery(), Delivery::RefuseWhenFull);
        assert_eq!(
            Topic::Weights(Model::Policy).delivery(),
            Delivery::NewestWins
        );
    }
}
