//! The PPO baselines' driver (`run.algorithm = "ppo_sparse"`, `"ppo_dense"`,
//! `"human_preferences"` or `"ddl"`): one process, episodes toward the task's goal, an update every
//! `ppo.steps_per_update` transitions, and the same evaluations, metrics and summary as a HUGE
//! run.
//!
//! ```text
//! until the budget is spent:
//!     an episode of up to `horizon` steps: act (sampled), step, reward, record
//!         (sparse: 1 on success, which ends the episode, else 0; dense: minus the oracle
//!          distance; human_preferences: the learned model's progress f(s', g) - f(s, g);
//!          ddl: the distance model's progress d(s, g) - d(s', g) toward the commanded goal)
//!         whenever the buffer is full: update (GAE, clipped surrogate, minibatch epochs)
//!     human_preferences, at the schedule's label rounds: HUGE's queries from recent episodes,
//!         the labeller's answers, Bradley-Terry training, the reward model takes the weights
//!     ddl, after each episode: regression steps of d on step gaps in recent trajectories;
//!         at the label rounds: a knockout of `labels.per_round` comparisons among recent
//!         states picks the one the labeller finds closest to the task's goal: the new goal
//!     at the schedule's evaluation points: the paper's and the robust evaluation, acting greedily
//! ```

use crate::record::{Progress, Recorder};
use crate::LockstepOutcome;
use anyhow::Result;
use huge_config::{Algorithm, DdlConfig, RunConfig, Schedule};
use huge_envs::EnvSpec;
use huge_labeller::SyntheticLabeller;
use huge_learn::ddl::DistanceModel;
use huge_learn::net::NetConfig;
use huge_learn::policy::ActionKind;
use huge_learn::ppo::Ppo;
use huge_learn::recent::draw_recent_state;
use huge_learn::selector::GoalSelector;
use huge_protocol::{EpisodeKind, Trajectory};
use huge_rollout::RolloutWorker;
use huge_runtime::{role_seed, RunDir, SeedRole};
use huge_selector::SelectorActor;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use std::collections::VecDeque;
use std::sync::atomic::{AtomicBool, Ordering};

pub fn run_ppo(
    config: &RunConfig,
    seed: u64,
    run_dir: &RunDir,
    stop: &AtomicBool,
    progress: &mut dyn Progress,
) -> Result<LockstepOutcome> {
    let reward = match config.run.algorithm {
        Algorithm::PpoSparse => Reward::Success,
        Algorithm::PpoDense => Reward::MinusDistance,
        Algorithm::HumanPreferences => Reward::Learned,
        Algorithm::Ddl => Reward::Distance,
        other => anyhow::bail!("run_ppo runs the PPO baselines, not {}", other.name()),
    };
    let sparse = reward == Reward::Success;
    let config = crate::record::resolve_config(config, seed, run_dir)?;
    let torch_seeded = huge_learn::init_torch(seed, config.runtime.torch_threads);
    let mut env = config.env.build();
    let spec = env.spec().clone();
    let kind = ActionKind::of(&spec.action_space);
    let goal = env.final_goal().to_vec();
    let mut ppo = Ppo::new(spec.obs_dim, spec.goal_dim(), &kind, &config.ppo);
    // The evaluator: the same episodes and starts as a HUGE run's (its own policy unused).
    let mut evaluator = RolloutWorker::new(0, &config, role_seed(seed, SeedRole::Rollout(0), 0));
    let mut preferences = (reward == Reward::Learned)
        .then(|| Preferences::new(&config, seed, &goal))
        .transpose()?;
    let mut ddl = (reward == Reward::Distance)
        .then(|| Ddl::new(&config, seed, &spec, &goal))
        .transpose()?;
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
    let labels = |p: &Option<Preferences>, d: &Option<Ddl>| {
        p.as_ref().map_or(0, |p| p.selector.counts.answered()) + d.as_ref().map_or(0, |d| d.labels)
    };

    let (mut timesteps, mut episodes, mut charged) = (0u64, 0u64, 0u64);
    let mut obs = vec![0.0f32; spec.obs_dim];
    let mut next = vec![0.0f32; spec.obs_dim];
    let mut action = vec![0.0f32; kind.stored_dim()];
    let mut acting_goal = goal.clone();
    let mut interrupted = false;
    let mut last_eval_episode = 0;
    while charged < budget {
        if stop.load(Ordering::Relaxed) {
            interrupted = true;
            break;
        }
        env.reset(&mut rng, &mut obs);
        // The goal this episode acts toward: DDL's pick, else the task's.
        acting_goal.copy_from_slice(ddl.as_ref().map_or(&goal, |d| &d.commanded));
        let goal = &acting_goal[..];
        let mut trajectory = (preferences.is_some() || ddl.is_some()).then(|| {
            let mut t = Trajectory::with_capacity(spec.obs_dim, action.len(), goal.len(), horizon);
            t.episode = episodes;
            t.kind = EpisodeKind::Explore;
            t.commanded_goal.copy_from_slice(goal);
            t.states.extend_from_slice(&obs);
            t
        });
        let mut steps = 0u64;
        for t in 0..horizon {
            let (log_p, value) = ppo.net.act(&obs, goal, false, &mut rng, &mut action);
            let taken = match kind {
                ActionKind::Discrete { .. } => huge_envs::Action::Discrete(action[0] as usize),
                ActionKind::Continuous { .. } => huge_envs::Action::Continuous(&action),
            };
            env.step(taken, &mut next);
            steps += 1;
            let success = env.success(&next, goal) >= 1.0;
            let reward = match (reward, &mut preferences, &mut ddl) {
                (Reward::Success, ..) => success as u8 as f32,
                (Reward::Learned, Some(p), _) => p.reward(&obs, &next, goal),
                (Reward::Distance, _, Some(d)) => d.reward(&obs, &next, goal),
                _ => -env.oracle_distance(&next, goal),
            };
            if let Some(t) = &mut trajectory {
                t.actions.extend_from_slice(&action);
                t.states.extend_from_slice(&next);
            }
            let done = (sparse && success) || t + 1 == horizon;
            ppo.record(&obs, goal, &action, log_p, value, reward, done);
            std::mem::swap(&mut obs, &mut next);
            if ppo.ready() {
                // The episode goes on past the buffer: its value bootstraps the last advantage.
                let last_value = if done {
                    0.0
                } else {
                    ppo.net.act(&obs, goal, true, &mut rng, &mut action).1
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
        let episode = episodes;
        episodes += 1;
        let label_round = schedule.label_round_after(episode);
        match (&mut preferences, &mut ddl, trajectory) {
            (Some(p), _, Some(t)) => {
                p.selector.on_trajectory(t);
                if label_round {
                    p.label_round(schedule.labels_per_round)?;
                }
            }
            (_, Some(d), Some(t)) => {
                d.after_episode(t, &mut rng);
                if label_round {
                    d.pick_goal(schedule.labels_per_round, &mut rng);
                }
            }
            _ => {}
        }
        progress.on_episode(timesteps, episodes);
        if schedule.evaluates_at(episodes) {
            last_eval_episode = episodes;
            let counts = (timesteps, episodes, labels(&preferences, &ddl));
            let solved = evaluate(&ppo, progress, counts)?;
            if config.run.stop_on_success && solved {
                break;
            }
        }
    }
    if last_eval_episode != episodes {
        evaluate(
            &ppo,
            progress,
            (timesteps, episodes, labels(&preferences, &ddl)),
        )?;
    }
    huge_learn::weights::save_checkpoint(&ppo.net.vs, &run_dir.checkpoint("ppo"))?;
    if let Some(p) = &preferences {
        p.selector
            .save_checkpoint(&run_dir.checkpoint("selector"))?;
    }
    let (summary, rows) =
        recorder.finish(run_dir, spec.name, config.run.algorithm.name(), seed, None)?;
    Ok(LockstepOutcome {
        summary,
        rows,
        interrupted,
    })
}

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Reward {
    Success,
    MinusDistance,
    /// The reward model's progress toward the goal.
    Learned,
    /// The distance model's progress toward the commanded goal.
    Distance,
}

/// The Human Preferences baseline's reward model and where its comparisons come from: HUGE's
/// selector trainer (queries from recent episodes, Bradley-Terry training) and labeller.
struct Preferences {
    selector: SelectorActor,
    labeller: SyntheticLabeller,
    /// The trainer's latest weights, scoring states one at a time as PPO steps.
    reward_model: GoalSelector,
    pair: Vec<f32>,
    scores: Vec<f32>,
}

impl Preferences {
    fn new(config: &RunConfig, seed: u64, goal: &[f32]) -> Result<Self> {
        let env = config.env.build();
        let spec = env.spec();
        let selector = SelectorActor::new(
            config,
            spec.obs_dim,
            goal.to_vec(),
            role_seed(seed, SeedRole::Selector, 0),
            0,
        )?;
        let labeller = SyntheticLabeller::for_run(config, role_seed(seed, SeedRole::Labeller, 0));
        let mut reward_model = GoalSelector::new(
            spec.obs_dim,
            spec.goal_dim(),
            &NetConfig {
                hidden: config.selector.hidden.clone(),
                fourier: config.selector.fourier,
            },
        );
        huge_learn::weights::load_flat(&mut reward_model.vs, &selector.snapshot().weights)?;
        Ok(Preferences {
            selector,
            labeller,
            reward_model,
            pair: Vec::with_capacity(2 * spec.obs_dim),
            scores: Vec::with_capacity(2),
        })
    }

    /// The step's progress by the model, f(s', g) - f(s, g): summed over an episode it is
    /// how much closer the model finds its end than its start, whatever the scores' offset.
    fn reward(&mut self, state: &[f32], next: &[f32], goal: &[f32]) -> f32 {
        self.pair.clear();
        self.pair.extend_from_slice(state);
        self.pair.extend_from_slice(next);
        self.reward_model
            .score_into(&self.pair, goal, &mut self.scores);
        self.scores[1] - self.scores[0]
    }

    fn label_round(&mut self, per_round: usize) -> Result<()> {
        for query in self.selector.make_queries(per_round) {
            let label = self.labeller.answer(&query);
            self.selector.on_label(&label);
        }
        let stats = self.selector.train_round();
        tracing::debug!(loss = stats.loss, accuracy = ?stats.validation_accuracy, "reward model round");
        huge_learn::weights::load_flat(&mut self.reward_model.vs, &self.selector.snapshot().weights)
    }
}

/// The DDL baseline: the distance model, the trajectories it learns from, and the goal PPO is
/// sent to, picked by the labeller from recent states.
struct Ddl {
    model: DistanceModel,
    config: DdlConfig,
    recent: VecDeque<Trajectory>,
    labeller: SyntheticLabeller,
    labels: u64,
    /// Goal space: the task's goal until the first pick.
    commanded: Vec<f32>,
    task_goal: Vec<f32>,
    goal_range: std::ops::Range<usize>,
    candidate_last_steps: usize,
    pair: Vec<f32>,
    distances: Vec<f32>,
}

impl Ddl {
    fn new(config: &RunConfig, seed: u64, spec: &EnvSpec, goal: &[f32]) -> Result<Self> {
        let d = &config.ddl;
        let model = DistanceModel::new(
            spec.obs_dim,
            spec.goal_range.clone(),
            &NetConfig {
                hidden: d.hidden.clone(),
                fourier: d.fourier,
            },
            d.learning_rate,
            d.max_grad_norm,
        )?;
        let labeller = SyntheticLabeller::for_run(config, role_seed(seed, SeedRole::Labeller, 0));
        Ok(Ddl {
            model,
            config: d.clone(),
            recent: VecDeque::with_capacity(d.trajectories),
            labeller,
            labels: 0,
            commanded: goal.to_vec(),
            task_goal: goal.to_vec(),
            goal_range: spec.goal_range.clone(),
            candidate_last_steps: config.rollout.candidate_last_steps,
            pair: Vec::with_capacity(2 * spec.obs_dim),
            distances: Vec::with_capacity(2),
        })
    }

    /// How many steps closer to `goal` the model finds `next` than `state`.
    fn reward(&mut self, state: &[f32], next: &[f32], goal: &[f32]) -> f32 {
        self.pair.clear();
        self.pair.extend_from_slice(state);
        self.pair.extend_from_slice(next);
        self.model
            .distances_into(&self.pair, goal, &mut self.distances);
        self.distances[0] - self.distances[1]
    }

    fn after_episode(&mut self, trajectory: Trajectory, rng: &mut ChaCha8Rng) {
        if self.recent.len() >= self.config.trajectories {
            self.recent.pop_front();
        }
        self.recent.push_back(trajectory);
        for _ in 0..self.config.steps_per_episode {
            self.model
                .train_step(&self.recent, self.config.batch_size, rng);
        }
    }

    /// A knockout among `comparisons + 1` recent states (from the last
    /// `rollout.candidate_last_steps` of each trajectory): each comparison the labeller
    /// answers keeps the one it finds closer to the task's goal; the last one standing is the
    /// new commanded goal.
    fn pick_goal(&mut self, comparisons: usize, rng: &mut ChaCha8Rng) {
        if self.recent.is_empty() {
            return;
        }
        let candidates: Vec<Vec<f32>> = (0..=comparisons)
            .map(|_| draw_recent_state(&self.recent, self.candidate_last_steps, rng).to_vec())
            .collect();
        let champion = &candidates[self.labeller.pick_closest(&candidates, &self.task_goal)];
        self.labels += comparisons as u64;
        self.commanded
            .copy_from_slice(&champion[self.goal_range.clone()]);
    }
}
