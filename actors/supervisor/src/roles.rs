//! The actor processes: each wraps one role's struct (the same ones the lockstep driver
//! uses) with its ports, its heartbeat and its pacing. Plumbing only: the algorithm stays in
//! the role crates.
//!
//! Pacing, so that 2 cores can carry every actor and nobody spins:
//! - the learner blocks until trajectories arrive, then does `updates_per_step` updates per
//!   new env step (or runs free when that is 0), publishing weights every
//!   `snapshot_every_updates`;
//! - a rollout worker waits (blocking on the weights topic) while the learner is more than an
//!   episode behind that ratio, so exploration never races ahead of learning;
//! - the selector trainer asks `labels.per_round` queries every `labels.every_episodes`
//!   episodes, trains when all are answered or `query_timeout_s` passed (unanswered ones count
//!   as timed out and training goes on with what it has);
//! - a labeller blocks until queries arrive.

use crate::actor_runtime::ActorRuntime;
use crate::pipeline::keys;
use anyhow::{Context, Result};
use huge_config::{Algorithm, RunConfig};
use huge_ipc::{RunId, RunNode, Waiter, WakeSource};
use huge_labeller::{SyntheticLabeller, SyntheticSettings};
use huge_learn::policy::ActionKind;
use huge_learner::Learner;
use huge_protocol::{Answer, EpisodeKind, Label, Model, WeightSnapshot};
use huge_rollout::{EpisodeScore, RolloutWorker};
use huge_selector::SelectorActor;
use std::path::Path;
use std::time::{Duration, Instant};

/// The iceoryx2 namespace of a run, kept in the run directory so that labellers attaching
/// later (`huge label --run DIR`) find it.
pub fn run_id(run_dir: &Path) -> Result<RunId> {
    let path = run_dir.join("control").join("run_id");
    let text = std::fs::read_to_string(&path).with_context(|| {
        format!(
            "reading {}: is {} a multi-process run directory?",
            path.display(),
            run_dir.display()
        )
    })?;
    Ok(RunId::new(text.trim())?)
}

/// Creates the run id file: `r<pid>-<seconds>`, unique on this machine, iceoryx2-safe.
pub fn create_run_id(run_dir: &Path) -> Result<RunId> {
    let secs = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map(|d| d.as_secs())
        .unwrap_or(0);
    let id = RunId::new(&format!("r{}-{secs}", std::process::id()))?;
    let path = run_dir.join("control").join("run_id");
    std::fs::create_dir_all(path.parent().expect("has a parent"))?;
    std::fs::write(&path, id.as_str())?;
    Ok(id)
}

fn role_seed(seed: u64, role: u64, incarnation: u64) -> u64 {
    seed.wrapping_mul(0x9E37_79B9_7F4A_7C15)
        .wrapping_add(role)
        .wrapping_add(incarnation << 32)
}

/// Dimensions, goal slice, action kind and task goal of the run's environment.
fn env_facts(config: &RunConfig) -> (usize, std::ops::Range<usize>, ActionKind, Vec<f32>) {
    let env = config.env.build();
    let spec = env.spec();
    (
        spec.obs_dim,
        spec.goal_range.clone(),
        huge_rollout::action_kind(&spec.action_space),
        env.final_goal().to_vec(),
    )
}

pub fn run_learner(config: &RunConfig, run_dir: &Path, rt: &mut ActorRuntime) -> Result<()> {
    let before = rt.previous().clone();
    let incarnation = before.counters.get("incarnation").map_or(0, |n| n + 1);
    rt.set_counter("incarnation", incarnation);
    let (obs_dim, goal_range, actions, _) = env_facts(config);
    let guard = huge_learn::init_torch(
        role_seed(config.seed, 1, incarnation),
        config.runtime.torch_threads,
    );
    let mut learner = Learner::new(
        config,
        obs_dim,
        goal_range,
        &actions,
        role_seed(config.seed, 1, incarnation),
    )?;
    drop(guard);
    // A restarted learner resumes from what its earlier incarnation saved: the weights and
    // the replay buffer (without it, the random episodes would be gone for good, and GCSL
    // can get stuck imitating its own first actions).
    let checkpoint = run_dir.join("checkpoints").join("policy.safetensors");
    let replay = run_dir.join("checkpoints").join("replay.safetensors");
    if checkpoint.exists() {
        learner.load_checkpoint(&checkpoint)?;
    }
    if replay.exists() {
        learner.load_replay(&replay)?;
        rt.set_counter("restored_trajectories", learner.buffer().len() as u64);
        tracing::info!(
            trajectories = learner.buffer().len(),
            steps = learner.buffer().steps(),
            "replay buffer restored"
        );
    }
    // Versions count updates across incarnations: a restarted learner must not publish
    // "older" weights that the rollout workers would ignore.
    let mut updates = before.counters.get(keys::UPDATES).copied().unwrap_or(0);
    let node = RunNode::join(&run_id(run_dir)?, "learner")?;
    let trajectories = node.trajectory_subscriber()?;
    let mut snapshot = learner.snapshot();
    let weights = node.weight_publisher(Model::Policy, snapshot.weights.len())?;
    weights.publish_weights(updates, &snapshot.weights)?;
    let waiter = Waiter::new()?;
    let p = &config.pipeline;
    let mut steps_received = before.counters.get("steps_received").copied().unwrap_or(0) as f64;
    let mut updates_due = 0.0f64;
    let mut last_checkpoint = Instant::now();
    while !rt.should_stop() {
        let free_running = p.updates_per_step == 0.0;
        let idle = !free_running && updates_due < 1.0;
        let timeout = if idle {
            rt.until_next_beat()
        } else {
            Duration::ZERO
        };
        waiter.wait(&[&trajectories as &dyn WakeSource], timeout)?;
        while let Some(view) = trajectories.receive()? {
            let t = view.to_owned();
            drop(view);
            if t.kind != EpisodeKind::Eval {
                steps_received += t.len() as f64;
                if t.kind == EpisodeKind::Explore {
                    updates_due += p.updates_per_step * t.len() as f64;
                }
                // Policy lag: how many updates behind the learner the policy that acted was.
                // Sum and count, so that a reader can take the mean over any window.
                let lag = updates.saturating_sub(t.policy_version);
                rt.add("policy_lag_sum", lag);
                rt.add("policy_lag_trajectories", 1);
                rt.set("policy_lag", lag as f64);
            }
            learner.on_trajectory(t);
            rt.add("trajectories", 1);
        }
        let chunk = if free_running {
            p.snapshot_every_updates as usize
        } else {
            (updates_due.floor() as usize).min(p.snapshot_every_updates as usize)
        };
        if chunk > 0 && learner.buffer().len() > 0 {
            learner.train(chunk);
            updates += chunk as u64;
            updates_due = (updates_due - chunk as f64).max(0.0);
            learner.snapshot_into(&mut snapshot);
            // Persist the count before publishing it: a learner killed in between would
            // otherwise restart below the version the workers hold, and they ignore "older"
            // weights, stalling one episode per LEARNER_STALL until it caught up (regression).
            rt.set_counter(keys::UPDATES, updates);
            rt.set("policy_version", updates as f64);
            rt.beat_now()?;
            weights.publish_weights(updates, &snapshot.weights)?;
        }
        weights.offer_to_late_joiners()?;
        if last_checkpoint.elapsed() > Duration::from_secs_f64(p.checkpoint_every_s) {
            learner.save_checkpoint(&checkpoint)?;
            learner.save_replay(&replay)?;
            last_checkpoint = Instant::now();
        }
        rt.set_counter("steps_received", steps_received as u64);
        rt.set("queue_updates_due", updates_due);
        rt.beat()?;
    }
    // Producers stopped first: whatever is still queued is the last of the run.
    while let Some(view) = trajectories.receive()? {
        learner.on_trajectory(view.to_owned());
        rt.add("trajectories", 1);
    }
    learner.save_checkpoint(&checkpoint)?;
    learner.save_replay(&replay)?;
    rt.beat_now()
}

/// A rollout worker that waits this long for a learner whose version does not move takes
/// the learner for restarted and starts counting afresh from its version.
const LEARNER_STALL: Duration = Duration::from_secs(5);

pub fn run_rollout(
    config: &RunConfig,
    run_dir: &Path,
    index: usize,
    rt: &mut ActorRuntime,
) -> Result<()> {
    let name = format!("rollout-{index}");
    let before = rt.previous().clone();
    let incarnation = before.counters.get("incarnation").map_or(0, |n| n + 1);
    rt.set_counter("incarnation", incarnation);
    // A restarted worker keeps counting where it stopped: its totals are the run's budget.
    for key in [keys::ENV_STEPS, keys::EPISODES, keys::EVALS] {
        rt.set_counter(key, before.counters.get(key).copied().unwrap_or(0));
    }
    let seed = role_seed(config.seed, 10 + index as u64, incarnation);
    let guard = huge_learn::init_torch(seed, config.runtime.torch_threads);
    let mut worker = RolloutWorker::new(index as u32, config, seed);
    drop(guard);
    worker.episodes = before.counters.get(keys::EPISODES).copied().unwrap_or(0);
    let node = RunNode::join(&run_id(run_dir)?, &name)?;
    let policy = node.weight_subscriber(Model::Policy)?;
    let selector = node.weight_subscriber(Model::Selector)?;
    let trajectories = node.trajectory_publisher(config.rollout.horizon * 4)?;
    let waiter = Waiter::new()?;
    let p = &config.pipeline;
    let workers = p.rollout_workers as f64;
    let eval_every = (config.eval.every_episodes / p.rollout_workers).max(1) as u64;
    let mut steps_after_random = 0.0f64;
    // Since when, and at which version, the learner has not moved while this worker waits.
    let mut stall: Option<(Instant, f64)> = None;
    // Returns true when new policy weights were loaded.
    let load_latest = |worker: &mut RolloutWorker| -> Result<bool> {
        let mut got_policy = false;
        if let Some(v) = policy.receive_latest()? {
            worker.load_weights(Model::Policy, v.version(), v.weights())?;
            got_policy = true;
        }
        if let Some(v) = selector.receive_latest()? {
            worker.load_weights(Model::Selector, v.version(), v.weights())?;
        }
        Ok(got_policy)
    };
    // Start once the learner's weights are in (every worker acts with the learner's network)
    // and both consumers listen (a trajectory published to nobody would be lost).
    let mut have_policy = false;
    while !(have_policy && trajectories.consumers() >= 2) && !rt.should_stop() {
        waiter.wait(
            &[&policy as &dyn WakeSource],
            Duration::from_millis(50).min(rt.until_next_beat().max(Duration::from_millis(1))),
        )?;
        have_policy |= load_latest(&mut worker)?;
        rt.beat()?;
    }
    // The episode count of the last evaluation: a worker that waits for the learner comes back
    // to the top of the loop with the same count, and must not evaluate again (it did, once
    // per wake-up, before: repeated rows in metrics.csv). A restarted worker 0 whose earlier
    // incarnation already evaluated the point it resumes at (episodes 0, every, 2 every, ...:
    // episodes / every + 1 of them) does not evaluate it again either (regression).
    let evals_before = before.counters.get(keys::EVALS).copied().unwrap_or(0);
    let mut evaluated_at = (evals_before > worker.episodes / eval_every).then_some(worker.episodes);
    while !rt.should_stop() {
        load_latest(&mut worker)?;
        if index == 0 && worker.episodes % eval_every == 0 && evaluated_at != Some(worker.episodes)
        {
            evaluate(&mut worker, config, run_dir, rt)?;
            evaluated_at = Some(worker.episodes);
        }
        let random_phase = worker.episodes < config.rollout.random_episodes as u64;
        // Bounded ratio: wait while the learner lags more than one episode behind.
        if p.updates_per_step > 0.0 && !random_phase {
            let version = worker.versions().0 as f64;
            let owed =
                p.updates_per_step * (steps_after_random * workers - config.rollout.horizon as f64);
            if version < owed {
                rt.set("queue_waiting_for_learner", owed - version);
                // A learner that makes no progress at all while we wait has lost the steps
                // it owes us (it restarted: what was sent to the dead one is gone, and its
                // replay buffer starts empty). Forgive the debt and go on with an episode
                // (the learner needs one to move at all) rather than wait for ever.
                let stalled = stall.get_or_insert((Instant::now(), version));
                if stalled.1 != version {
                    *stalled = (Instant::now(), version);
                }
                if stalled.0.elapsed() < LEARNER_STALL {
                    waiter.wait(&[&policy as &dyn WakeSource], rt.until_next_beat())?;
                    rt.beat()?;
                    continue;
                }
                // Start over from the learner's version with the slack a run starts with
                // (one episode). Regression: an episode's worth of steps was added on top, so
                // the next episode began at the limit, fell a fraction of an update short and
                // stalled again: one episode per LEARNER_STALL for the rest of the run.
                steps_after_random = version / p.updates_per_step / workers;
                rt.add("learner_resyncs", 1);
            }
            stall = None;
        }
        let t = worker.explore_episode();
        trajectories.publish(&t)?;
        if !random_phase {
            steps_after_random += t.len() as f64;
        }
        rt.add(keys::ENV_STEPS, t.len() as u64);
        rt.add(keys::EPISODES, 1);
        let (pv, sv) = worker.versions();
        rt.set("policy_version", pv as f64);
        rt.set("selector_version", sv as f64);
        // Diagnostics by the oracle (NaN/infinite ones are left out of the status).
        rt.set(
            "frontier_goal_distance",
            worker.frontier_goal_distance() as f64,
        );
        rt.set(
            "best_explored_distance",
            worker.best_explored_distance() as f64,
        );
        rt.set("go_end_distance", worker.go_end_distance() as f64);
        let stats = trajectories.stats();
        rt.set_counter("sent_trajectories", stats.sent);
        rt.set_counter("waited_sends", stats.waited);
        rt.set_counter("dropped_trajectories", stats.undelivered);
        rt.beat()?;
    }
    rt.beat_now()
}

/// The run's evaluation (`eval.episodes` greedy episodes); weights that reach
/// `run.success_threshold` are saved as the run's solved policy, before the learner moves on
/// from them (its own checkpoint is its latest weights, and on a deterministic start a greedy
/// policy's success can come and go within a few hundred updates). Lockstep and the rollout
/// role both evaluate through it.
pub(crate) fn evaluate_keeping_solved(
    worker: &mut RolloutWorker,
    config: &RunConfig,
    run_dir: &Path,
) -> Result<EpisodeScore> {
    let score = worker.evaluate(config.eval.episodes);
    if score.success >= config.run.success_threshold as f64 {
        worker.save_policy_checkpoint(&crate::run_dir::solved_policy_path(run_dir))?;
    }
    Ok(score)
}

fn evaluate(
    worker: &mut RolloutWorker,
    config: &RunConfig,
    run_dir: &Path,
    rt: &mut ActorRuntime,
) -> Result<()> {
    let EpisodeScore { success, distance } = evaluate_keeping_solved(worker, config, run_dir)?;
    rt.set(keys::EVAL_SUCCESS, success);
    rt.set(keys::EVAL_DISTANCE, distance);
    tracing::info!(
        episodes = worker.episodes,
        success,
        distance,
        frontier_goal_distance = worker.frontier_goal_distance(),
        best_explored_distance = worker.best_explored_distance(),
        go_end_distance = worker.go_end_distance(),
        "eval"
    );
    rt.add(keys::EVALS, 1);
    rt.beat_now()
}

pub fn run_selector(config: &RunConfig, run_dir: &Path, rt: &mut ActorRuntime) -> Result<()> {
    let before = rt.previous().clone();
    let incarnation = before.counters.get("incarnation").map_or(0, |n| n + 1);
    rt.set_counter("incarnation", incarnation);
    let (obs_dim, _, _, final_goal) = env_facts(config);
    let seed = role_seed(config.seed, 2, incarnation);
    let guard = huge_learn::init_torch(seed, config.runtime.torch_threads);
    let mut selector = SelectorActor::new(config, obs_dim, final_goal, seed, incarnation)?;
    drop(guard);
    let checkpoint = run_dir.join("checkpoints").join("selector.safetensors");
    if checkpoint.exists() {
        selector.load_checkpoint(&checkpoint)?;
    }
    let mut rounds = before.counters.get("rounds").copied().unwrap_or(0);
    let mut labels = before.counters.get(keys::LABELS).copied().unwrap_or(0);
    let run = run_id(run_dir)?;
    // People's labels are durable in the web labeller's database: a restarted trainer starts
    // from all of them, and takes answers to an earlier incarnation's queries from there.
    let mut label_db = LabelDatabase::new(run_dir.join(huge_labels::DB_FILE), run.as_str());
    let recovered = label_db.sync(&mut selector)?;
    let replayed = match &config.labels.replay_from {
        Some(path) => {
            let stored = huge_labels::Store::open(path)?.comparisons(None, 0)?;
            let n = selector.add_stored(&stored, true);
            tracing::info!(labels = n, from = %path.display(), "replaying recorded labels");
            n
        }
        None => 0,
    };
    rt.set_counter("replayed_labels", replayed as u64);
    // Counted per incarnation: what this trainer took from the database (a restart's catch-up
    // and answers to an earlier incarnation's queries).
    rt.set_counter("recovered_labels", recovered as u64);
    let node = RunNode::join(&run, "selector")?;
    let trajectories = node.trajectory_subscriber()?;
    let label_in = node.label_subscriber()?;
    let queries = node.query_publisher()?;
    let first = selector.snapshot();
    let weights = node.weight_publisher(Model::Selector, first.weights.len())?;
    weights.publish_weights(rounds, &first.weights)?;
    let waiter = Waiter::new()?;
    let uses_selector = config.run.algorithm == Algorithm::Huge;
    let timeout = Duration::from_secs_f64(config.pipeline.query_timeout_s);
    let (mut explore_episodes, mut next_round_at) =
        (0u64, (config.rollout.random_episodes + 1) as u64);
    let by_time = (config.labels.every_seconds > 0.0)
        .then(|| Duration::from_secs_f64(config.labels.every_seconds));
    let mut last_round_at: Option<Instant> = None;
    let mut round: Option<(Instant, Vec<u64>)> = None;
    if uses_selector && selector.comparisons() > 0 && (recovered > 0 || replayed > 0) {
        let stats = selector.train_round_with(|| {
            let _ = rt.beat();
        });
        if !stats.loss.is_nan() {
            rounds += 1;
            weights.publish(&WeightSnapshot {
                version: rounds,
                ..selector.snapshot()
            })?;
        }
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
                explore_episodes += 1;
            }
            selector.on_trajectory(t);
            rt.add("trajectories", 1);
        }
        while let Some(label) = label_in.receive()? {
            let before = selector.counts.answered();
            selector.on_label(&label);
            labels += selector.counts.answered() - before;
            if let Some((_, ids)) = &mut round {
                ids.retain(|id| *id != label.query_id);
            }
        }
        // A new round of queries every `labels.every_episodes` episodes (or every
        // `labels.every_seconds`), one round at a time.
        let due = match by_time {
            Some(every) => {
                explore_episodes >= next_round_at
                    && last_round_at.is_none_or(|at| at.elapsed() >= every)
            }
            None => explore_episodes >= next_round_at,
        };
        if uses_selector && round.is_none() && due {
            last_round_at = Some(Instant::now());
            let asked = selector.make_queries(config.labels.per_round);
            let mut ids = Vec::with_capacity(asked.len());
            for q in &asked {
                match queries.publish(q) {
                    Ok(()) => ids.push(q.id),
                    // A full labeller: the query is not asked; count it as timed out at once.
                    Err(huge_ipc::IpcError::ConsumerFull { .. }) => selector.on_label(&Label {
                        query_id: q.id,
                        answer: Answer::TimedOut,
                    }),
                    Err(e) => return Err(e.into()),
                }
            }
            rt.add("queries", ids.len() as u64);
            round = Some((Instant::now(), ids));
            next_round_at = explore_episodes + config.labels.every_episodes as u64;
        }
        // The round ends when every query is answered or the rest expired.
        if let Some((asked_at, ids)) = &round {
            if ids.is_empty() || asked_at.elapsed() >= timeout {
                for id in ids.clone() {
                    selector.on_label(&Label {
                        query_id: id,
                        answer: Answer::TimedOut,
                    });
                }
                round = None;
                rt.add("recovered_labels", label_db.sync(&mut selector)? as u64);
                // A round can take seconds on a busy machine: keep the heartbeat going, or
                // the supervisor would take the trainer for hung.
                let stats = selector.train_round_with(|| {
                    let _ = rt.beat();
                });
                if !stats.loss.is_nan() {
                    rounds += 1;
                    weights.publish(&WeightSnapshot {
                        version: rounds,
                        ..selector.snapshot()
                    })?;
                    selector.save_checkpoint(&checkpoint)?;
                }
                if let Some(acc) = stats.validation_accuracy {
                    rt.set("validation_accuracy", acc as f64);
                }
            }
        }
        weights.offer_to_late_joiners()?;
        rt.set_counter(keys::LABELS, labels);
        rt.set_counter("rounds", rounds);
        rt.set_counter("timed_out", selector.counts.timed_out);
        // Answers that came after their query expired: a slow labeller shows up here.
        rt.set_counter("unknown_labels", selector.counts.unknown_query);
        rt.set("queue_pending_queries", selector.pending_queries() as f64);
        rt.set("selector_version", rounds as f64);
        rt.set("comparisons", selector.comparisons() as f64);
        rt.beat()?;
    }
    // Producers stopped first: count what is still queued so nothing goes unaccounted.
    while trajectories.receive()?.is_some() {
        rt.add("trajectories", 1);
    }
    while let Some(label) = label_in.receive()? {
        let before = selector.counts.answered();
        selector.on_label(&label);
        labels += selector.counts.answered() - before;
    }
    rt.set_counter(keys::LABELS, labels);
    rt.set_counter("unknown_labels", selector.counts.unknown_query);
    rt.beat_now()
}

/// The run's label database, followed as it grows (it appears when a web labeller first
/// attaches).
struct LabelDatabase {
    path: std::path::PathBuf,
    run_id: String,
    store: Option<huge_labels::Store>,
    last_row: i64,
}

impl LabelDatabase {
    fn new(path: std::path::PathBuf, run_id: &str) -> LabelDatabase {
        LabelDatabase {
            path,
            run_id: run_id.to_owned(),
            store: None,
            last_row: 0,
        }
    }

    /// Adds the preferences stored since the last call that the trainer does not have yet.
    fn sync(&mut self, selector: &mut SelectorActor) -> Result<usize> {
        if self.store.is_none() {
            if !self.path.exists() {
                return Ok(0);
            }
            self.store = Some(huge_labels::Store::open(&self.path)?);
        }
        let store = self.store.as_ref().expect("opened above");
        let stored = store.comparisons(Some(&self.run_id), self.last_row)?;
        if let Some(last) = stored.last() {
            self.last_row = last.row;
        }
        Ok(selector.add_stored(&stored, false))
    }
}

pub fn run_labeller(
    config: &RunConfig,
    run_dir: &Path,
    name: &str,
    seed: u64,
    rt: &mut ActorRuntime,
) -> Result<()> {
    let settings = SyntheticSettings {
        noise_std: config.labels.noise_std,
        min_difference: config.labels.min_difference,
    };
    let mut labeller = SyntheticLabeller::new(config.env.build(), settings, seed);
    let node = RunNode::join(&run_id(run_dir)?, name)?;
    let queries = node.query_subscriber()?;
    let labels = node.label_publisher()?;
    let waiter = Waiter::new()?;
    while !rt.should_stop() {
        waiter.wait(&[&queries as &dyn WakeSource], rt.until_next_beat())?;
        while let Some(query) = queries.receive()? {
            labels.publish(&labeller.answer(&query))?;
            rt.add(keys::LABELS, 1);
        }
        rt.beat()?;
    }
    rt.beat_now()
}
