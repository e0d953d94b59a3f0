//! A rollout worker's process in a pipeline run (`huge actor rollout --index I`): it runs
//! training episodes and publishes them, paced so that it never runs more than one episode
//! ahead of the learner's schedule; worker 0 also evaluates at the schedule's points and
//! publishes each evaluation as a record.

use crate::{Evaluation, RolloutWorker};
use anyhow::Result;
use huge_config::{RunConfig, Schedule};
use huge_ipc::{RunNode, Waiter, WakeSource};
use huge_protocol::{EvalRecord, Model};
use huge_runtime::run_dir::SolvedEvaluation;
use huge_runtime::{role_seed, ActorRuntime, RolloutStatus, RunDir, SeedRole};
use std::time::{Duration, Instant};

/// A rollout worker that waits this long for a learner whose version does not move takes
/// the learner for restarted and starts counting afresh from its version.
const LEARNER_STALL: Duration = Duration::from_secs(5);

/// Where worker 0 evaluates: at the schedule's points, counted in the run's episodes (this
/// worker's times the number of workers), each point once, also across restarts.
#[derive(Clone, Debug)]
pub struct EvalClock {
    workers: u64,
    /// The run's episode count of the last evaluation.
    evaluated_at: Option<u64>,
}

impl EvalClock {
    /// `last_eval_episodes`: the run's episode count of an evaluation an earlier incarnation
    /// already did at the point this one starts from.
    pub fn new(workers: u64, last_eval_episodes: Option<u64>) -> EvalClock {
        EvalClock {
            workers: workers.max(1),
            evaluated_at: last_eval_episodes,
        }
    }

    /// True when an evaluation is due now that this worker has run `own_episodes`.
    pub fn due(&mut self, schedule: &Schedule, own_episodes: u64) -> bool {
        let run_episodes = own_episodes * self.workers;
        let due = (run_episodes..run_episodes + self.workers).any(|e| schedule.evaluates_at(e))
            && self.evaluated_at != Some(run_episodes);
        if due {
            self.evaluated_at = Some(run_episodes);
        }
        due
    }
}

/// The run's evaluation, the paper's and the robust one; weights whose robust success reaches
/// `run.success_threshold` (what makes a run solved) are saved as the run's solved policy,
/// with the evaluation that passed, before the learner moves on from them (its own checkpoint
/// is its latest weights, and a policy's success can come and go within a few hundred
/// updates). Lockstep and the rollout process both evaluate through it.
pub fn evaluate_keeping_solved(
    worker: &mut RolloutWorker,
    config: &RunConfig,
    run_dir: &RunDir,
) -> Result<Evaluation> {
    let (paper_episodes, robust_episodes) = (config.eval.episodes, config.eval.robust_episodes);
    let evaluation = worker.evaluate(paper_episodes, robust_episodes);
    if reaches_threshold(evaluation.robust.success, config.run.success_threshold) {
        worker.save_policy_checkpoint(&run_dir.solved_policy())?;
        let record = SolvedEvaluation {
            episodes: worker.episodes * config.pipeline.rollout_workers.max(1) as u64,
            seed: evaluation.seed,
            paper_episodes,
            paper_success: evaluation.paper.success,
            robust_episodes,
            robust_success: evaluation.robust.success,
        };
        huge_runtime::status::write_json_atomic(&run_dir.solved_evaluation(), &record)?;
    }
    Ok(evaluation)
}

/// Whether a success ratio reaches `run.success_threshold`, compared in f32 as the metrics
/// rows (which decide whether a run is solved) store it: in f64, 8/10 falls short of 0.8f32.
pub fn reaches_threshold(success: f64, threshold: f32) -> bool {
    success as f32 >= threshold
}

/// The learner's version a worker waits for before its next episode, when the run's workers
/// have finished `run_episodes` episodes: the updates owed for all but the last
/// `lag_episodes` of each worker's.
pub fn updates_to_wait_for(
    schedule: &Schedule,
    run_episodes: u64,
    workers: u64,
    lag_episodes: u64,
) -> u64 {
    schedule.updates_owed(run_episodes.saturating_sub(workers * lag_episodes))
}

fn finite(v: f32) -> Option<f64> {
    v.is_finite().then_some(v as f64)
}

pub fn run(config: &RunConfig, index: u32, rt: &mut ActorRuntime<RolloutStatus>) -> Result<()> {
    let run_dir = rt.run_dir().clone();
    rt.status.index = index;
    let seed = role_seed(config.seed, SeedRole::Rollout(index), rt.incarnation());
    let guard = huge_learn::init_torch(seed, config.runtime.torch_threads);
    let mut worker = RolloutWorker::new(index, config, seed);
    drop(guard);
    // A restarted worker keeps counting where it stopped: its totals are the run's budget.
    worker.episodes = rt.status.episodes;
    let node = RunNode::join(&run_dir.run_id()?, &format!("rollout-{index}"))?;
    let policy = node.weight_subscriber(Model::Policy)?;
    let selector = node.weight_subscriber(Model::Selector)?;
    let trajectories = node.trajectory_publisher(config.rollout.horizon * 4)?;
    let evals = (index == 0).then(|| node.eval_publisher()).transpose()?;
    let waiter = Waiter::new()?;
    let schedule = Schedule::of(config);
    let workers = config.pipeline.rollout_workers as u64;
    // A restarted worker 0 does not evaluate again a point its earlier incarnation did.
    let resumed_at = rt.status.episodes * workers;
    let mut clock = EvalClock::new(
        workers,
        (rt.status.evals >= schedule.evaluations_through(resumed_at)).then_some(resumed_at),
    );
    // Since when, and at which version, the learner has not moved while this worker waits.
    let mut stall: Option<(Instant, u64)> = None;
    // Episodes whose updates the learner is taken to owe (reset when it is forgiven).
    let mut paced_from = 0u64;
    let lag_episodes = config.pipeline.policy_lag_episodes;
    // Returns which of the policy and the selector sent new weights.
    let load_latest = |worker: &mut RolloutWorker| -> Result<(bool, bool)> {
        let mut got = (false, false);
        if let Some(v) = policy.receive_latest()? {
            worker.load_weights(Model::Policy, v.version(), v.weights())?;
            got.0 = true;
        }
        if let Some(v) = selector.receive_latest()? {
            worker.load_weights(Model::Selector, v.version(), v.weights())?;
            got.1 = true;
        }
        Ok(got)
    };
    // Start once the learner's and the selector trainer's first weights are in: each of them
    // subscribes to trajectories before it publishes, so both listen then (a trajectory
    // published to nobody would be lost). Counting the topic's subscribers instead would take
    // an outside reader for one of them.
    let (mut have_policy, mut have_selector) = (false, false);
    rt.status.waiting_for_weights = true;
    while !(have_policy && have_selector) && !rt.should_stop() {
        waiter.wait(
            &[&policy as &dyn WakeSource, &selector],
            Duration::from_millis(50).min(rt.until_next_beat().max(Duration::from_millis(1))),
        )?;
        let (policy_now, selector_now) = load_latest(&mut worker)?;
        have_policy |= policy_now;
        have_selector |= selector_now;
        rt.beat()?;
    }
    rt.status.waiting_for_weights = false;
    while !rt.should_stop() {
        load_latest(&mut worker)?;
        // Bounded ratio: wait while the learner owes more than `policy_lag_episodes` episodes
        // of updates. The evaluation waits too: it scores the policy the schedule says.
        let version = worker.versions().0;
        let run_episodes = worker.episodes.saturating_sub(paced_from) * workers;
        let owed = updates_to_wait_for(&schedule, run_episodes, workers, lag_episodes);
        if version < owed {
            rt.status.waiting_for_learner = owed - version;
            // A learner that makes no progress at all while we wait has lost the episodes
            // it owes us (it restarted: what was sent to the dead one is gone, and its
            // replay buffer starts where it was saved). Forgive the debt and go on with an
            // episode rather than wait for ever.
            let stalled = stall.get_or_insert((Instant::now(), version));
            if stalled.1 != version {
                *stalled = (Instant::now(), version);
            }
            if stalled.0.elapsed() < LEARNER_STALL {
                waiter.wait(&[&policy as &dyn WakeSource], rt.until_next_beat())?;
                rt.beat()?;
                continue;
            }
            // Start over from the learner's version, with the slack a run starts with.
            paced_from = worker.episodes.saturating_sub(
                version / schedule.updates_per_episode.max(1) / workers + schedule.random_episodes,
            );
            rt.status.learner_resyncs += 1;
        }
        rt.status.waiting_for_learner = 0;
        stall = None;
        if let Some(evals) = &evals {
            if clock.due(&schedule, worker.episodes) {
                let Evaluation { paper, robust, .. } =
                    evaluate_keeping_solved(&mut worker, config, &run_dir)?;
                rt.status.evals += 1;
                rt.status.eval_success = Some(paper.success);
                rt.status.eval_distance = Some(paper.distance);
                rt.status.robust_success = Some(robust.success);
                // The counters first: the supervisor reads them when the record arrives.
                rt.beat_now()?;
                let record = EvalRecord {
                    evaluation: rt.status.evals,
                    episodes: worker.episodes * workers,
                    success: paper.success,
                    distance: paper.distance,
                    robust_success: robust.success,
                    robust_distance: robust.distance,
                };
                evals.publish_with_heartbeat(&record, &mut || rt.beat_while_blocked())?;
                tracing::info!(
                    episodes = worker.episodes,
                    success = paper.success,
                    distance = paper.distance,
                    robust_success = robust.success,
                    frontier_goal_distance = worker.frontier_goal_distance(),
                    best_explored_distance = worker.best_explored_distance(),
                    go_end_distance = worker.go_end_distance(),
                    "eval"
                );
            }
        }
        let t = worker.explore_episode();
        // A consumer with a full queue makes this wait: the heartbeat goes on meanwhile.
        trajectories.publish_with_heartbeat(&t, &mut || rt.beat_while_blocked())?;
        rt.status.env_steps += t.len() as u64;
        rt.status.episodes += 1;
        let (pv, sv) = worker.versions();
        rt.status.policy_version = pv;
        rt.status.selector_version = sv;
        rt.status.frontier_goal_distance = finite(worker.frontier_goal_distance());
        rt.status.best_explored_distance = finite(worker.best_explored_distance());
        rt.status.visited_cells = worker.visited_cells() as u64;
        rt.status.go_end_distance = finite(worker.go_end_distance());
        let stats = trajectories.stats();
        rt.status.sent_trajectories = stats.sent;
        rt.status.waited_sends = stats.waited;
        rt.status.dropped_trajectories = stats.undelivered;
        rt.status.dropped_for_outside_readers = stats.outside_dropped;
        rt.status.refused_messages = policy.stats().refused + selector.stats().refused;
        rt.beat()?;
    }
    rt.beat_now()
}

#[cfg(test)]
mod tests {
    use super::{reaches_threshold, updates_to_wait_for};
    use huge_config::Schedule;

    #[test]
    fn with_no_policy_lag_an_episode_waits_for_every_update_owed_before_it() {
        let path =
            std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../../configs/four_rooms.toml");
        let config = huge_config::RunConfig::load(&path, &[]).unwrap();
        let schedule = Schedule::of(&config);
        let random = schedule.random_episodes;
        // Random episodes owe nothing: the first explore episode starts at once.
        assert_eq!(updates_to_wait_for(&schedule, random, 1, 0), 0);
        for done in random + 1..random + 30 {
            let all = schedule.updates_owed(done);
            assert!(all > 0);
            assert_eq!(updates_to_wait_for(&schedule, done, 1, 0), all);
            // Lag 1: all but the last episode's; with 2 workers, all but the last 2 episodes.
            assert_eq!(
                updates_to_wait_for(&schedule, done, 1, 1),
                schedule.updates_owed(done - 1)
            );
            assert_eq!(
                updates_to_wait_for(&schedule, done, 2, 1),
                schedule.updates_owed(done - 2)
            );
        }
    }

    #[test]
    fn a_success_equal_to_the_threshold_reaches_it_as_the_metrics_rows_count_it() {
        // A metrics row stores the success as f32 and counts it solved at f32 equality; the
        // solved policy must be saved at the same evaluations, or a solved run has none.
        for (solved, episodes, threshold) in
            [(8, 10, 0.8f32), (3, 10, 0.3), (6, 10, 0.6), (9, 10, 0.9)]
        {
            let success = solved as f64 / episodes as f64;
            assert!(
                reaches_threshold(success, threshold),
                "{solved}/{episodes} vs {threshold}"
            );
            assert_eq!(
                reaches_threshold(success, threshold),
                success as f32 >= threshold
            );
        }
        assert!(!reaches_threshold(7.0 / 10.0, 0.8));
    }
}
