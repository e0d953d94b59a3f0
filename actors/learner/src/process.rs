//! The learner's process in a pipeline run (`huge actor learner`): it blocks until
//! trajectories arrive, owes the schedule's GCSL updates for each explore episode, does them
//! in chunks of `snapshot_every_updates` and publishes the weights after each chunk.

use crate::Learner;
use anyhow::Result;
use huge_config::{RunConfig, Schedule};
use huge_ipc::{RunNode, TrajectorySubscriber, Waiter, WakeSource};
use huge_protocol::{EpisodeKind, Model, Trajectory};
use huge_runtime::{role_seed, ActorRuntime, LearnerStatus, SeedRole};
use std::time::{Duration, Instant};

/// What the learner owes the schedule: `updates_after(episode)` for each training episode it
/// received, less what it did. The lockstep driver pays the same debt at once after each
/// episode; here it is paid in chunks, as trajectories arrive.
#[derive(Clone, Debug, Default)]
pub struct UpdateDebt {
    pub due: u64,
}

impl UpdateDebt {
    /// Adds what `trajectory` is owed (`episode` is its worker's count; evaluations owe none).
    pub fn on_trajectory(&mut self, schedule: &Schedule, kind: EpisodeKind, episode: u64) {
        if kind != EpisodeKind::Eval {
            self.due += schedule.updates_after(episode);
        }
    }

    /// The next chunk to do, at most `max`.
    pub fn take(&mut self, max: u64) -> u64 {
        let n = self.due.min(max);
        self.due -= n;
        n
    }
}

pub fn run(config: &RunConfig, rt: &mut ActorRuntime<LearnerStatus>) -> Result<()> {
    let run_dir = rt.run_dir().clone();
    let seed = role_seed(config.seed, SeedRole::Learner, rt.incarnation());
    let env = config.env.build();
    let spec = env.spec();
    let actions = huge_learn::policy::ActionKind::of(&spec.action_space);
    let guard = huge_learn::init_torch(seed, config.runtime.torch_threads);
    let mut learner = Learner::new(
        config,
        spec.obs_dim,
        spec.goal_range.clone(),
        &actions,
        seed,
    )?;
    drop(guard);
    // A restarted learner resumes from what its earlier incarnation saved: the weights and
    // the replay buffer (without it, the random episodes would be gone for good, and GCSL
    // can get stuck imitating its own first actions).
    let (checkpoint, replay) = (run_dir.checkpoint("policy"), run_dir.checkpoint("replay"));
    if checkpoint.exists() {
        learner.load_checkpoint(&checkpoint)?;
    }
    rt.status.trajectories = 0;
    rt.status.restored_trajectories = 0;
    if replay.exists() {
        learner.load_replay(&replay)?;
        rt.status.restored_trajectories = learner.buffer().len() as u64;
        tracing::info!(
            trajectories = learner.buffer().len(),
            steps = learner.buffer().steps(),
            "replay buffer restored"
        );
    }
    // Versions count updates across incarnations: a restarted learner must not publish
    // "older" weights that the rollout workers would ignore.
    let mut updates = rt.status.updates;
    // BC + HUGE: the first incarnation trains on the demonstrations before any episode (a
    // restarted one has them in its saved replay buffer and its weights).
    if let (Some(path), false) = (&config.run.demos, checkpoint.exists()) {
        let demos = huge_learn::replay_file::load_demos(
            path,
            spec.obs_dim,
            actions.stored_dim(),
            spec.goal_dim(),
        )?;
        let chunk = config.pipeline.snapshot_every_updates;
        learner.learn_demonstrations(demos, config.bc.updates as u64, chunk, |n| {
            updates += n;
            rt.status.updates = updates;
            rt.beat()
        })?;
        tracing::info!(
            demos = learner.buffer().len(),
            "trained on the demonstrations"
        );
    }
    let node = RunNode::join(&run_dir.run_id()?, "learner")?;
    let trajectories = node.trajectory_subscriber()?;
    let mut snapshot = learner.snapshot();
    let weights = node.weight_publisher(Model::Policy, snapshot.weights.len())?;
    weights.publish_weights(updates, &snapshot.weights)?;
    let waiter = Waiter::new()?;
    let schedule = Schedule::of(config);
    let chunk_max = config.pipeline.snapshot_every_updates;
    let mut debt = UpdateDebt::default();
    let mut last_checkpoint = Instant::now();
    while !rt.should_stop() {
        let timeout = if debt.due == 0 {
            rt.until_next_beat()
        } else {
            Duration::ZERO
        };
        waiter.wait(&[&trajectories as &dyn WakeSource], timeout)?;
        receive_all(
            &trajectories,
            &mut learner,
            &mut debt,
            &schedule,
            updates,
            &mut rt.status,
        )?;
        rt.status.refused_messages = trajectories.stats().refused;
        let chunk = debt.take(chunk_max);
        if chunk > 0 && learner.buffer().len() > 0 {
            learner.train(chunk as usize);
            updates += chunk;
            learner.snapshot_into(&mut snapshot);
            // Persist the count before publishing it: a learner killed in between would
            // otherwise restart below the version the workers hold, and they ignore "older"
            // weights.
            rt.status.updates = updates;
            rt.status.updates_due = debt.due;
            rt.beat_now()?;
            weights.publish_weights(updates, &snapshot.weights)?;
        }
        weights.offer_to_late_joiners()?;
        if last_checkpoint.elapsed() > Duration::from_secs_f64(config.pipeline.checkpoint_every_s) {
            learner.save_checkpoint(&checkpoint)?;
            learner.save_replay(&replay)?;
            last_checkpoint = Instant::now();
        }
        rt.status.updates_due = debt.due;
        rt.beat()?;
    }
    // Producers stopped first: whatever is still queued is the last of the run.
    receive_all(
        &trajectories,
        &mut learner,
        &mut debt,
        &schedule,
        updates,
        &mut rt.status,
    )?;
    learner.save_checkpoint(&checkpoint)?;
    learner.save_replay(&replay)?;
    rt.status.refused_messages = trajectories.stats().refused;
    rt.beat_now()
}

/// Takes every trajectory waiting in shared memory (one copy out of it each).
fn receive_all(
    trajectories: &TrajectorySubscriber,
    learner: &mut Learner,
    debt: &mut UpdateDebt,
    schedule: &Schedule,
    updates: u64,
    status: &mut LearnerStatus,
) -> Result<()> {
    while let Some(view) = trajectories.receive()? {
        let t = view.to_owned();
        drop(view);
        receive(learner, debt, schedule, updates, t, status);
    }
    Ok(())
}

fn receive(
    learner: &mut Learner,
    debt: &mut UpdateDebt,
    schedule: &Schedule,
    updates: u64,
    t: Trajectory,
    status: &mut LearnerStatus,
) {
    debt.on_trajectory(schedule, t.kind, t.episode);
    if t.kind != EpisodeKind::Eval {
        status.steps_received += t.len() as u64;
        if t.kind == EpisodeKind::Explore {
            status.explore_episodes += 1;
        }
        // Policy lag: how many updates behind the learner the policy that acted was. Sum
        // and count, so that a reader can take the mean over any window.
        let lag = updates.saturating_sub(t.policy_version);
        status.policy_lag_sum += lag;
        status.policy_lag_trajectories += 1;
        status.policy_lag = lag;
    }
    learner.on_trajectory(t);
    status.trajectories += 1;
}
