//! The PPO baselines' driver (`run.algorithm = "ppo_sparse"` or `"ppo_dense"`): one process,
//! episodes toward the task's goal, an update every `ppo.steps_per_update` transitions, and
//! the same evaluations, metrics and summary as a HUGE run.
//!
//! ```text
//! until the budget is spent:
//!     an episode of up to `horizon` steps: act (sampled), step, reward, record
//!         (sparse: 1 on success, which ends the episode, else 0; dense: minus the oracle distance)
//!         whenever the buffer is full: update (GAE, clipped surrogate, minibatch epochs)
//!     at the schedule's evaluation points: the paper's and the robust evaluation, acting greedily
//! ```

use crate::record::{Progress, Recorder};
use crate::LockstepOutcome;
use anyhow::Result;
use huge_config::{Algorithm, RunConfig, Schedule};
use huge_learn::policy::ActionKind;
use huge_learn::ppo::Ppo;
use huge_rollout::RolloutWorker;
use huge_runtime::{role_seed, RunDir, SeedRole};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use std::sync::atomic::{AtomicBool, Ordering};

pub fn run_ppo(
    config: &RunConfig,
    seed: u64,
    run_dir: &RunDir,
    stop: &AtomicBool,
    progress: &mut dyn Progress,
) -> Result<LockstepOutcome> {
    let sparse = match config.run.algorithm {
        Algorithm::PpoSparse => true,
        Algorithm::PpoDense => false,
        other => anyhow::bail!("run_ppo runs the PPO baselines, not {}", other.name()),
    };
    let config = crate::record::resolve_config(config, seed, run_dir)?;
    let torch_seeded = huge_learn::init_torch(seed, config.runtime.torch_threads);
    let mut env = config.env.build();
    let spec = env.spec().clone();
    let kind = ActionKind::of(&spec.action_space);
    let goal = env.final_goal().to_vec();
    let mut ppo = Ppo::new(spec.obs_dim, spec.goal_dim(), &kind, &config.ppo);
    // The evaluator: the same episodes and starts as a HUGE run's (its own policy unused).
    let mut evaluator = RolloutWorker::new(0, &config, role_seed(seed, SeedRole::Rollout(0), 0));
    drop(torch_seeded);
    let mut rng = ChaCha8Rng::seed_from_u64(role_seed(seed, SeedRole::Learner, 0));

    let schedule = Schedule::of(&config);
    let (budget, horizon) = (config.run.timesteps, config.rollout.horizon);
    let mut recorder = Recorder::new(run_dir, budget, config.run.success_threshold)?;
    let mut evaluate = |ppo: &Ppo, progress: &mut dyn Progress, counts| -> Result<bool> {
        let mut rng = rand::rngs::mock::StepRng::new(0, 0); // greedy: nothing is drawn
        let evaluation = evaluator.evaluate_scripted(
            config.eval.episodes,
            config.eval.robust_episodes,
            |obs, goal, action| {
                ppo.net.act(obs, goal, true, &mut rng, action);
            },
        );
        recorder.record(&evaluation, counts, progress)
    };
    evaluate(&ppo, progress, (0, 0, 0))?;

    let (mut timesteps, mut episodes, mut charged) = (0u64, 0u64, 0u64);
    let mut obs = vec![0.0f32; spec.obs_dim];
    let mut next = vec![0.0f32; spec.obs_dim];
    let mut action = vec![0.0f32; kind.stored_dim()];
    let mut interrupted = false;
    let mut last_eval_episode = 0;
    while charged < budget {
        if stop.load(Ordering::Relaxed) {
            interrupted = true;
            break;
        }
        env.reset(&mut rng, &mut obs);
        let mut steps = 0u64;
        for t in 0..horizon {
            let (log_p, value) = ppo.net.act(&obs, &goal, false, &mut rng, &mut action);
            let taken = match kind {
                ActionKind::Discrete { .. } => huge_envs::Action::Discrete(action[0] as usize),
                ActionKind::Continuous { .. } => huge_envs::Action::Continuous(&action),
            };
            env.step(taken, &mut next);
            steps += 1;
            let success = env.success(&next, &goal) >= 1.0;
            let reward = if sparse {
                success as u8 as f32
            } else {
                -env.oracle_distance(&next, &goal)
            };
            let done = (sparse && success) || t + 1 == horizon;
            ppo.record(&obs, &goal, &action, log_p, value, reward, done);
            std::mem::swap(&mut obs, &mut next);
            if ppo.ready() {
                // The episode goes on past the buffer: its value bootstraps the last advantage.
                let last_value = if done {
                    0.0
                } else {
                    ppo.net.act(&obs, &goal, true, &mut rng, &mut action).1
                };
                let stats = ppo.update(last_value, &mut rng);
                tracing::debug!(?stats, "ppo update");
            }
            if done {
                break;
            }
        }
        timesteps += steps;
        charged += config.run.timestep_accounting.charged(steps, 1, horizon);
        episodes += 1;
        progress.on_episode(timesteps, episodes);
        if schedule.evaluates_at(episodes) {
            last_eval_episode = episodes;
            let solved = evaluate(&ppo, progress, (timesteps, episodes, 0))?;
            if config.run.stop_on_success && solved {
                break;
            }
        }
    }
    if last_eval_episode != episodes {
        evaluate(&ppo, progress, (timesteps, episodes, 0))?;
    }
    huge_learn::weights::save_checkpoint(&ppo.net.vs, &run_dir.checkpoint("ppo"))?;
    let (summary, rows) =
        recorder.finish(run_dir, spec.name, config.run.algorithm.name(), seed, None)?;
    Ok(LockstepOutcome {
        summary,
        rows,
        interrupted,
    })
}
