//! The goal-selector trainer's process in a pipeline run (`huge actor selector`): it keeps
//! recent trajectories, asks a round of queries at the schedule's points (or every
//! `labels.every_seconds`), one round at a time, and trains when every query of the round is
//! answered or `pipeline.query_timeout_s` passed (unanswered ones count as timed out).

use crate::SelectorActor;
use anyhow::Result;
use huge_config::{RunConfig, Schedule};
use huge_ipc::{RunNode, Waiter, WakeSource};
use huge_protocol::{EpisodeKind, Model, WeightSnapshot};
use huge_runtime::{role_seed, ActorRuntime, SeedRole, SelectorStatus};
use std::time::{Duration, Instant};

/// When the next label round is due: after each training episode the schedule marks (in the
/// order the trainer receives them), and, with rounds by time, not before `every` since the
/// last round began. Points that pass while a round is open make one round when it closes.
#[derive(Clone, Debug)]
pub struct RoundClock {
    episodes: u64,
    due: bool,
    every: Option<Duration>,
    last_round: Option<Instant>,
}

impl RoundClock {
    pub fn new(every_seconds: f64) -> RoundClock {
        RoundClock {
            episodes: 0,
            due: false,
            every: (every_seconds > 0.0).then(|| Duration::from_secs_f64(every_seconds)),
            last_round: None,
        }
    }

    /// A training (random or explore) episode arrived.
    pub fn on_episode(&mut self, schedule: &Schedule) {
        self.due |= schedule.label_round_after(self.episodes);
        self.episodes += 1;
    }

    /// True when a round should begin now (and marks it begun).
    pub fn begin(&mut self) -> bool {
        let waited = match (self.every, self.last_round) {
            (Some(every), Some(at)) => at.elapsed() >= every,
            _ => true,
        };
        if self.due && waited {
            self.due = false;
            self.last_round = Some(Instant::now());
            return true;
        }
        false
    }
}

pub fn run(config: &RunConfig, rt: &mut ActorRuntime<SelectorStatus>) -> Result<()> {
    let run_dir = rt.run_dir().clone();
    let env = config.env.build();
    let (obs_dim, final_goal) = (env.spec().obs_dim, env.final_goal().to_vec());
    let goal_dim = final_goal.len();
    let seed = role_seed(config.seed, SeedRole::Selector, rt.incarnation());
    let guard = huge_learn::init_torch(seed, config.runtime.torch_threads);
    let mut selector = SelectorActor::new(config, obs_dim, final_goal, seed, rt.incarnation())?;
    drop(guard);
    let checkpoint = run_dir.checkpoint("selector");
    if checkpoint.exists() {
        selector.load_checkpoint(&checkpoint)?;
    }
    let node = RunNode::join(&run_dir.run_id()?, "selector")?;
    let trajectories = node.trajectory_subscriber()?;
    // Subscribed before the label database is read: an answer stored after the read is sent
    // after it too, and arrives here.
    let label_in = node.label_subscriber()?;
    let queries = node.query_publisher()?;
    // People's labels are durable in the web labeller's database: a restarted trainer starts
    // from all of them.
    let db = run_dir.labels_db();
    let recovered = if db.exists() {
        let stored =
            huge_labels::Store::open(&db)?.comparisons(Some(run_dir.run_id()?.as_str()), 0)?;
        selector.add_stored(&stored, false)
    } else {
        0
    };
    let replayed = match &config.labels.replay_from {
        Some(path) => {
            // A database of another env is refused at start (huge-config, by the config.toml
            // beside it); one copied away from its run is read row by row, and a row of
            // another shape is skipped with a warning, never handed to the trainer.
            let shape = huge_labels::Shape {
                state_dim: obs_dim,
                goal_dim,
            };
            let stored =
                huge_labels::Store::open(path)?.comparisons_of_shape(None, 0, Some(shape))?;
            let n = selector.add_stored(&stored, true);
            tracing::info!(labels = n, from = %path.display(), "replaying recorded labels");
            n
        }
        None => 0,
    };
    // BC + HUGE: pairs from the demonstrations, the later state closer (every incarnation:
    // a restarted trainer's comparisons start empty).
    let warm = match &config.run.demos {
        Some(path) => {
            let spec = env.spec();
            let demos = huge_learn::replay_file::load_demos(
                path,
                obs_dim,
                spec.action_space.stored_dim(),
                goal_dim,
            )?;
            selector.warm_start_from_demos(&demos, config.bc.selector_pairs)
        }
        None => 0,
    };
    rt.status.recovered_labels = recovered as u64;
    rt.status.replayed_labels = replayed as u64;
    rt.status.trajectories = 0;
    let first = selector.snapshot();
    let weights = node.weight_publisher(Model::Selector, first.weights.len())?;
    let mut rounds = rt.status.rounds;
    weights.publish_weights(rounds, &first.weights)?;
    let waiter = Waiter::new()?;
    let schedule = Schedule::of(config);
    let timeout = Duration::from_secs_f64(config.pipeline.query_timeout_s);
    let mut clock = RoundClock::new(config.labels.every_seconds);
    let mut round: Option<(Instant, Vec<u64>)> = None;
    let answered_before = rt.status.labels;
    let train = |selector: &mut SelectorActor,
                 rt: &mut ActorRuntime<SelectorStatus>,
                 rounds: &mut u64|
     -> Result<()> {
        // A round can take seconds on a busy machine: keep the heartbeat going, or the
        // supervisor would take the trainer for hung.
        let stats = selector.train_round_with(|| {
            let _ = rt.beat();
        });
        if !stats.loss.is_nan() {
            *rounds += 1;
            weights.publish(&WeightSnapshot {
                version: *rounds,
                ..selector.snapshot()
            })?;
            selector.save_checkpoint(&checkpoint)?;
        }
        rt.status.validation_accuracy = stats.validation_accuracy.map(f64::from);
        Ok(())
    };
    if schedule.label_every.is_some() && recovered + replayed + warm > 0 {
        train(&mut selector, rt, &mut rounds)?;
    }
    while !rt.should_stop() {
        waiter.wait(
            &[&trajectories as &dyn WakeSource, &label_in],
            rt.until_next_beat(),
        )?;
        while let Some(view) = trajectories.receive()? {
            let t = view.to_owned();
            drop(view);
            if t.kind != EpisodeKind::Eval {
                clock.on_episode(&schedule);
            }
            selector.on_trajectory(t);
            rt.status.trajectories += 1;
        }
        while let Some(label) = label_in.receive()? {
            selector.on_label(&label);
            if let Some((_, ids)) = &mut round {
                ids.retain(|id| *id != label.query.id);
            }
        }
        let left = schedule.queries_in_round(rt.status.queries);
        if schedule.label_every.is_some() && round.is_none() && left > 0 && clock.begin() {
            let asked = selector.make_queries(left);
            // Counted and written down before they go out: a trainer killed in between must
            // not ask them again against `labels.limit`.
            rt.status.queries += asked.len() as u64;
            rt.beat_now()?;
            let mut ids = Vec::with_capacity(asked.len());
            for q in &asked {
                match queries.publish(q) {
                    Ok(()) => ids.push(q.id),
                    // A full labeller: the query is not asked; count it as timed out at once.
                    Err(huge_ipc::IpcError::ConsumerFull { .. }) => selector.on_timeout(q.id),
                    Err(e) => return Err(e.into()),
                }
            }
            round = Some((Instant::now(), ids));
        }
        // The round ends when every query is answered or the rest expired.
        if let Some((asked_at, ids)) = &round {
            if ids.is_empty() || asked_at.elapsed() >= timeout {
                // An answer stored by a labeller that died before sending it is an answer.
                if !ids.is_empty() && db.exists() {
                    let store = huge_labels::Store::open(&db)?;
                    for stored in store.answers_to(run_dir.run_id()?.as_str(), ids)? {
                        selector.on_stored_answer(&stored);
                    }
                }
                for id in ids.clone() {
                    selector.on_timeout(id);
                }
                round = None;
                train(&mut selector, rt, &mut rounds)?;
            }
        }
        weights.offer_to_late_joiners()?;
        report(&selector, rounds, answered_before, &mut rt.status);
        rt.status.refused_messages = trajectories.stats().refused + label_in.stats().refused;
        rt.beat()?;
    }
    // Producers stopped first: count what is still queued so nothing goes unaccounted.
    while trajectories.receive()?.is_some() {
        rt.status.trajectories += 1;
    }
    while let Some(label) = label_in.receive()? {
        selector.on_label(&label);
    }
    report(&selector, rounds, answered_before, &mut rt.status);
    rt.status.refused_messages = trajectories.stats().refused + label_in.stats().refused;
    rt.beat_now()
}

fn report(selector: &SelectorActor, rounds: u64, answered_before: u64, s: &mut SelectorStatus) {
    s.labels = answered_before + selector.counts.answered();
    s.rounds = rounds;
    s.timed_out = selector.counts.timed_out;
    s.unknown_labels = selector.counts.unknown_query;
    s.late_labels = selector.counts.late;
    s.pending_queries = selector.pending_queries() as u64;
    s.comparisons = selector.comparisons() as u64;
}
