//! The lockstep driver: HUGE's roles in one process, in the paper's order.
//!
//! ```text
//! for each episode e:
//!     trajectory = rollout.explore_episode()            (go to a frontier goal, then explore)
//!     learner and selector trainer receive the trajectory
//!     learner.train(schedule.updates_after(e)), rollout loads the policy
//!     if schedule.label_round_after(e): selector asks queries, labeller answers, selector
//!                                       trains, rollout loads the selector
//!     if schedule.evaluates_at(e + 1): the paper's and the robust evaluation -> metrics.csv
//!     (with run.stop_on_success, the run ends once solved: robust success twice in a row)
//! ```
//! The roles exchange the same messages they exchange between processes, and both drivers
//! follow the same [`Schedule`], so a config means one algorithm. For a given seed the run
//! is deterministic.

use crate::record::{Progress, Recorder};
use anyhow::Result;
use huge_config::{Algorithm, RunConfig, Schedule};
use huge_labeller::SyntheticLabeller;
use huge_learn::policy::ActionKind;
use huge_learner::Learner;
use huge_report::{MetricsRow, Summary};
use huge_rollout::process::evaluate_keeping_solved;
use huge_rollout::RolloutWorker;
use huge_runtime::{role_seed, RunDir, SeedRole};
use huge_selector::SelectorActor;
use std::sync::atomic::{AtomicBool, Ordering};

/// What a finished (or interrupted) lockstep run reports.
#[derive(Debug)]
pub struct LockstepOutcome {
    pub summary: Summary,
    pub rows: Vec<MetricsRow>,
    /// True when Ctrl-C (or the caller's stop flag) ended the run before its budget.
    pub interrupted: bool,
}

pub fn run_lockstep(
    config: &RunConfig,
    seed: u64,
    run_dir: &RunDir,
    stop: &AtomicBool,
    progress: &mut dyn Progress,
) -> Result<LockstepOutcome> {
    let config = crate::record::resolve_config(config, seed, run_dir)?;
    let torch_seeded = huge_learn::init_torch(seed, config.runtime.torch_threads);

    // The roles. Networks are created in a fixed order so the seed fixes every weight.
    let env = config.env.build();
    let spec = env.spec().clone();
    let actions = ActionKind::of(&spec.action_space);
    let final_goal = env.final_goal().to_vec();
    let mut learner = Learner::new(
        &config,
        spec.obs_dim,
        spec.goal_range.clone(),
        &actions,
        role_seed(seed, SeedRole::Learner, 0),
    )?;
    let mut selector = SelectorActor::new(
        &config,
        spec.obs_dim,
        final_goal.clone(),
        role_seed(seed, SeedRole::Selector, 0),
        0,
    )?;
    let mut rollout = RolloutWorker::new(0, &config, role_seed(seed, SeedRole::Rollout(0), 0));
    let mut labeller = SyntheticLabeller::for_run(&config, role_seed(seed, SeedRole::Labeller, 0));
    // Every answer is kept as the pipeline's labeller keeps it (`huge inspect` reads them).
    let label_store = huge_labels::Store::open(&run_dir.labels_db())?;
    let mut policy_snapshot = learner.snapshot();
    rollout.on_snapshot(&policy_snapshot)?;
    rollout.on_snapshot(&selector.snapshot())?;
    drop(torch_seeded);

    let schedule = Schedule::of(&config);
    let (budget, horizon, uses_selector) = (
        config.run.timesteps,
        config.rollout.horizon,
        schedule.label_every.is_some(),
    );
    let mut recorder = Recorder::new(run_dir, budget, config.run.success_threshold)?;
    // Demonstrations first (BC, BC + HUGE): the policy trained on them, the selector
    // warm-started from their comparisons.
    if let Some(path) = &config.run.demos {
        let demos = huge_learn::replay_file::load_demos(
            path,
            spec.obs_dim,
            actions.stored_dim(),
            spec.goal_dim(),
        )?;
        let updates = config.bc.updates as u64;
        learner.learn_demonstrations(demos.clone(), updates, updates, |_| Ok(()))?;
        learner.snapshot_into(&mut policy_snapshot);
        rollout.on_snapshot(&policy_snapshot)?;
        if uses_selector && config.bc.selector_pairs > 0 {
            selector.warm_start_from_demos(&demos, config.bc.selector_pairs);
            selector.train_round();
            rollout.on_snapshot(&selector.snapshot())?;
        }
        tracing::info!(demos = demos.len(), "trained on the demonstrations");
    }
    // BC has no episodes of its own: the demonstrations were all it learns from.
    let episodes_budget = if config.run.algorithm == Algorithm::Bc {
        0
    } else {
        budget
    };
    // `timesteps` counts real env steps; `charged` is what the budget sees (see TimestepAccounting).
    let (mut timesteps, mut episodes, mut charged) = (0u64, 0u64, 0u64);
    let mut evaluate = |rollout: &mut RolloutWorker,
                        progress: &mut dyn Progress,
                        counts: (u64, u64, u64)|
     -> Result<bool> {
        let evaluation = evaluate_keeping_solved(rollout, &config, run_dir)?;
        recorder.record(&evaluation, counts, progress)
    };
    evaluate(&mut rollout, progress, (0, 0, 0))?;

    let labelled_goal = config.run.algorithm == Algorithm::LabelledGoal;
    // Comparisons spent on labelled_goal's picks (HUGE's are the selector's counts).
    let mut picked_labels = 0u64;
    // Queries asked so far, against `labels.limit`.
    let mut asked = 0u64;
    let mut interrupted = false;
    let mut last_eval_episode = 0;
    while charged < episodes_budget {
        if stop.load(Ordering::Relaxed) {
            interrupted = true;
            break;
        }
        // 1. An episode: go to the commanded goal, then explore.
        let episode = episodes;
        let trajectory = rollout.explore_episode();
        timesteps += trajectory.len() as u64;
        charged += config
            .run
            .timestep_accounting
            .charged(trajectory.len() as u64, 1, horizon);
        episodes += 1;
        selector.on_trajectory(trajectory.clone());
        learner.on_trajectory(trajectory);

        // 2. GCSL updates on relabelled replay; the rollout acts with the new policy.
        let updates = schedule.updates_after(episode);
        if updates > 0 {
            learner.train(updates as usize);
            learner.snapshot_into(&mut policy_snapshot);
            rollout.on_snapshot(&policy_snapshot)?;
        }

        // 3. A label round: queries, answers, Bradley-Terry training, new selector weights
        //    (none once frozen, for the E.16 ablation, or once `labels.limit` is spent).
        let frozen = config
            .labels
            .freeze_below_distance
            .is_some_and(|d| rollout.best_explored_distance() < d);
        let queries = schedule.queries_in_round(asked);
        let round = schedule.label_round_after(episode) && !frozen && queries > 0;
        if round && labelled_goal {
            // labelled_goal: the round's comparisons pick the next frontier goal itself.
            let candidates = rollout.draw_candidate_states(queries + 1);
            if !candidates.is_empty() {
                let pick = labeller.pick_closest(&candidates, &final_goal);
                picked_labels += candidates.len() as u64 - 1;
                asked += candidates.len() as u64 - 1;
                rollout.set_labelled_goal(&candidates[pick]);
            }
        } else if round {
            for query in selector.make_queries(queries) {
                let label = labeller.answer(&query);
                if let Err(e) =
                    label_store.insert(&labeller.record(&query, &label, "labeller", "lockstep"))
                {
                    tracing::warn!(query = query.id, "label not stored: {e:#}");
                }
                selector.on_label(&label);
                asked += 1;
            }
            let stats = selector.train_round();
            tracing::debug!(episode, loss = stats.loss, accuracy = ?stats.validation_accuracy, "selector round");
            rollout.on_snapshot(&selector.snapshot())?;
        }

        // 4. Evaluation and checkpoints.
        progress.on_episode(timesteps, episodes);
        if schedule.evaluates_at(episodes) {
            last_eval_episode = episodes;
            let solved = evaluate(
                &mut rollout,
                progress,
                (
                    timesteps,
                    episodes,
                    selector.counts.answered() + picked_labels,
                ),
            )?;
            if config.run.stop_on_success && solved {
                break;
            }
        }
        if schedule.checkpoints_at(episodes) {
            save_checkpoints(run_dir, &learner, &selector, uses_selector)?;
        }
        let history = config.runtime.selector_history_every_episodes as u64;
        if uses_selector && history > 0 && episodes % history == 0 {
            selector.save_checkpoint(&run_dir.selector_history(episodes))?;
        }
    }
    if last_eval_episode != episodes {
        evaluate(
            &mut rollout,
            progress,
            (
                timesteps,
                episodes,
                selector.counts.answered() + picked_labels,
            ),
        )?;
    }
    save_checkpoints(run_dir, &learner, &selector, uses_selector)?;

    let visited = Some(rollout.visited_cells() as u64);
    let (summary, rows) = recorder.finish(
        run_dir,
        spec.name,
        config.run.algorithm.name(),
        seed,
        visited,
    )?;
    Ok(LockstepOutcome {
        summary,
        rows,
        interrupted,
    })
}

fn save_checkpoints(
    run_dir: &RunDir,
    learner: &Learner,
    selector: &SelectorActor,
    uses_selector: bool,
) -> Result<()> {
    learner.save_checkpoint(&run_dir.checkpoint("policy"))?;
    // For `huge inspect`: what the policy learnt from.
    learner.save_replay(&run_dir.checkpoint("replay"))?;
    if uses_selector {
        selector.save_checkpoint(&run_dir.checkpoint("selector"))?;
    }
    Ok(())
}
