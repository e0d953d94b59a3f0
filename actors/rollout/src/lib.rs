//! The rollout role: HUGE's go-then-explore episodes, and evaluation episodes.
//!
//! A training episode (paper, Algorithm 1):
//! 1. every `goal_every` episodes choose a commanded goal: sample up to `goal_candidates`
//!    states from the tails of the most recent trajectories, score them with the goal selector
//!    f(s, g_final) and draw one from softmax(f / temperature);
//! 2. act with the policy toward it for `frontier - explore_length` steps (the frontier grows
//!    with the episode count);
//! 3. explore at random for `explore_length` steps.
//!
//! When the agent stops moving during step 2 (it reached the goal, or pushes into a wall) the
//! stopped steps are redundant: they are dropped and exploration starts at once (paper E.4).
//! With `rollout.explore_at_goal` the go phase also ends as soon as the commanded goal is
//! reached (`Env::reached`): a pick-and-place policy at its goal keeps picking up and putting
//! back what it placed, steps that never look stopped.
//!
//! The worker holds inference copies of the policy and the selector; it never trains them, it
//! loads the weight snapshots the learner and the selector trainer publish.
//!
//! [`process`] is its process in a pipeline run.

pub mod process;

use anyhow::Result;
use huge_config::{Algorithm, RandomActions, RunConfig, Schedule};
use huge_envs::{Action, Env, EnvSpec};
use huge_learn::net::NetConfig;
use huge_learn::policy::{argmax, sample_softmax_t, ActionKind, Policy};
use huge_learn::recent::draw_recent_state;
use huge_learn::selector::GoalSelector;
use huge_learn::weights::load_flat;
use huge_protocol::{EpisodeKind, Model, Trajectory, WeightSnapshot};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use std::collections::VecDeque;

/// Mixed into the worker's seed for its evaluation stream.
const EVAL_STREAM: u64 = 0x6576_616c_7561_7465;

/// Weight of the past in the moving average of `go_end_distance` (about 20 episodes).
const GO_END_DECAY: f32 = 0.95;

/// The rollout part of the config, resolved.
#[derive(Clone, Debug)]
pub struct RolloutSettings {
    pub algorithm: Algorithm,
    pub rollout: huge_config::RolloutConfig,
    /// Random episodes, frontier growth and goal choice points.
    pub schedule: Schedule,
    /// Evaluation episodes end once close to the goal (`eval.stop_at_goal`).
    pub stop_at_goal: bool,
    /// Probability that an evaluation step acts greedily (`eval.greedy_prob`).
    pub eval_greedy_prob: f64,
}

impl RolloutSettings {
    pub fn from_config(config: &RunConfig) -> Self {
        RolloutSettings {
            algorithm: config.run.algorithm,
            rollout: config.rollout.clone(),
            schedule: Schedule::of(config),
            stop_at_goal: config.eval.stop_at_goal,
            eval_greedy_prob: config.eval.greedy_prob,
        }
    }
}

/// Success and oracle distance of an episode's final state, or their means over episodes.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct EpisodeScore {
    pub success: f64,
    pub distance: f64,
}

/// One evaluation of the run: the paper's (its start, `eval.episodes` episodes) and the
/// robust one (`eval.robust_episodes` episodes from drawn starts).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Evaluation {
    pub paper: EpisodeScore,
    pub robust: EpisodeScore,
    /// Every draw of this evaluation came from this seed: with the same weights,
    /// [`RolloutWorker::evaluate_seeded`] repeats it exactly.
    pub seed: u64,
}

/// Where an evaluation episode starts.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum EvalStart {
    /// The task's start, as the paper evaluates (whatever start noise training uses).
    Task,
    /// A start drawn with `eval.robust_start_noise`.
    Drawn,
}

pub struct RolloutWorker {
    pub id: u32,
    env: Box<dyn Env>,
    /// The same env with the robust evaluation's start noise.
    robust_env: Box<dyn Env>,
    /// The same env without start noise, where training draws its starts (`env.start_noise`).
    task_env: Option<Box<dyn Env>>,
    spec: EnvSpec,
    settings: RolloutSettings,
    policy: Policy,
    action_kind: ActionKind,
    /// The action being taken, in its stored form (reused: acting allocates nothing).
    action: Vec<f32>,
    policy_version: u64,
    /// Present for HUGE only; the oracle baseline scores with the true distance instead.
    selector: Option<GoalSelector>,
    selector_version: u64,
    /// The tails of recent training trajectories: where frontier goals come from.
    recent: VecDeque<Trajectory>,
    commanded_goal: Vec<f32>,
    /// Diagnostics by the benchmark's oracle (the algorithm never sees them): how far the
    /// commanded goal's state is from the task's goal, and the closest any training state came.
    frontier_goal_distance: f32,
    best_explored_distance: f32,
    /// Where the go phase of frontier-commanded episodes ends, by the same oracle (a moving
    /// average): beside `frontier_goal_distance` it says whether the policy reaches the goals
    /// it is commanded toward; beside the evaluations, whether it generalises to the task's.
    go_end_distance: f32,
    /// Training episodes run so far (drives the frontier and the goal schedule).
    pub episodes: u64,
    rng: ChaCha8Rng,
    /// Every draw of an evaluation (starts, sampled actions) comes from here, so evaluating
    /// never changes what training does; it is reseeded at each evaluation from `eval_seeds`.
    eval_rng: ChaCha8Rng,
    eval_seeds: ChaCha8Rng,
    obs: Vec<f32>,
    candidates: Vec<f32>,
    scores: Vec<f32>,
    /// `labelled_goal` only: the state the labeller last picked.
    labelled_goal: Option<Vec<f32>>,
    /// How often training states fell in each goal-space cell: Go-Explore's goal choice, and
    /// every run's coverage ([`visited_cells`](Self::visited_cells)).
    visits: VisitCounts,
}

impl RolloutWorker {
    pub fn new(id: u32, config: &RunConfig, seed: u64) -> Self {
        let env = config.env.build();
        let robust_env = config
            .env
            .with_start_noise(config.eval.robust_start_noise)
            .build();
        let task_env =
            (config.env.start_noise() > 0.0).then(|| config.env.with_start_noise(0.0).build());
        let spec = env.spec().clone();
        let action_kind = ActionKind::of(&spec.action_space);
        let l = &config.learner;
        let policy = Policy::new(
            spec.obs_dim,
            spec.goal_dim(),
            &action_kind,
            l.action_mixture,
            &NetConfig {
                hidden: l.hidden.clone(),
                fourier: l.fourier,
            },
        );
        let settings = RolloutSettings::from_config(config);
        let selector = (settings.algorithm == Algorithm::Huge).then(|| {
            let s = &config.selector;
            GoalSelector::new(
                spec.obs_dim,
                spec.goal_dim(),
                &NetConfig {
                    hidden: s.hidden.clone(),
                    fourier: s.fourier,
                },
            )
        });
        let commanded_goal = env.final_goal().to_vec();
        RolloutWorker {
            id,
            obs: vec![0.0; spec.obs_dim],
            env,
            robust_env,
            task_env,
            spec,
            settings,
            policy,
            action: vec![0.0; action_kind.stored_dim()],
            action_kind,
            policy_version: 0,
            selector,
            selector_version: 0,
            recent: VecDeque::new(),
            commanded_goal,
            frontier_goal_distance: f32::NAN,
            best_explored_distance: f32::INFINITY,
            go_end_distance: f32::NAN,
            episodes: 0,
            rng: ChaCha8Rng::seed_from_u64(seed),
            eval_rng: ChaCha8Rng::seed_from_u64(seed ^ EVAL_STREAM),
            eval_seeds: ChaCha8Rng::seed_from_u64(seed ^ EVAL_STREAM ^ 1),
            candidates: Vec::new(),
            scores: Vec::new(),
            visits: VisitCounts::new(config.rollout.visit_cell),
            labelled_goal: None,
        }
    }

    /// Goal-space cells of side `rollout.visit_cell` that this worker's training states
    /// entered: how much of the space exploration has covered.
    pub fn visited_cells(&self) -> usize {
        self.visits.cells()
    }

    pub fn spec(&self) -> &EnvSpec {
        &self.spec
    }

    pub fn env(&self) -> &dyn Env {
        self.env.as_ref()
    }

    pub fn commanded_goal(&self) -> &[f32] {
        &self.commanded_goal
    }

    /// The oracle distance to the task's goal of the state the commanded goal came from (NaN
    /// while the task's goal itself is commanded).
    pub fn frontier_goal_distance(&self) -> f32 {
        self.frontier_goal_distance
    }

    /// The smallest oracle distance to the task's goal of any training state so far.
    pub fn best_explored_distance(&self) -> f32 {
        self.best_explored_distance
    }

    /// The oracle distance to the task's goal where the go phase of the recent episodes that
    /// commanded a frontier goal ended (a moving average over about 20 of them; NaN before).
    pub fn go_end_distance(&self) -> f32 {
        self.go_end_distance
    }

    pub fn versions(&self) -> (u64, u64) {
        (self.policy_version, self.selector_version)
    }

    /// Loads newer weights; older or equal versions are ignored (snapshots may arrive late).
    pub fn on_snapshot(&mut self, snapshot: &WeightSnapshot) -> Result<()> {
        self.load_weights(snapshot.model, snapshot.version, &snapshot.weights)
    }

    /// Loads `weights` of `model` at `version` if newer than the ones it acts with; takes a
    /// slice so that the pipeline loads straight from the shared-memory sample, uncopied.
    pub fn load_weights(&mut self, model: Model, version: u64, weights: &[f32]) -> Result<()> {
        match model {
            Model::Policy if version > self.policy_version || self.policy_version == 0 => {
                load_flat(self.policy.vs_mut(), weights)?;
                self.policy_version = version;
            }
            Model::Selector if version > self.selector_version || self.selector_version == 0 => {
                if let Some(selector) = &mut self.selector {
                    load_flat(&mut selector.vs, weights)?;
                    self.selector_version = version;
                }
            }
            _ => {}
        }
        Ok(())
    }

    /// One training episode, following the schedule of the run's `episodes` so far.
    pub fn explore_episode(&mut self) -> Trajectory {
        let r = self.settings.rollout.clone();
        let episode = self.episodes;
        let frontier = self.settings.schedule.frontier(episode);
        let random_only = self.settings.schedule.is_random(episode);
        if self.settings.schedule.new_goal_at(episode) {
            self.choose_goal();
        }
        let policy_steps = if random_only {
            0
        } else {
            frontier.saturating_sub(r.explore_length)
        };
        let kind = if random_only {
            EpisodeKind::Random
        } else {
            EpisodeKind::Explore
        };
        let mut trajectory = self.start_trajectory(kind, frontier);

        // Go: the policy acts toward the commanded goal.
        let goal = self.commanded_goal.clone();
        for _ in 0..policy_steps {
            if r.explore_at_goal && self.env.reached(&self.obs, &goal) {
                break;
            }
            let greedy = self.rng.gen_bool(r.greedy_prob);
            self.policy
                .act(&self.obs, &goal, greedy, &mut self.rng, &mut self.action);
            self.step(&mut trajectory);
            if r.remove_redundant_steps && self.has_stopped(&trajectory) {
                trajectory.truncate_steps(r.stop_window);
                break;
            }
        }
        if !random_only && !self.frontier_goal_distance.is_nan() {
            let d = self.env.oracle_distance(&self.obs, self.env.final_goal());
            self.go_end_distance = if self.go_end_distance.is_nan() {
                d
            } else {
                GO_END_DECAY * self.go_end_distance + (1.0 - GO_END_DECAY) * d
            };
        }
        // Explore: random actions, each repeating the previous one with some probability.
        let explore_steps = if random_only {
            frontier
        } else {
            r.explore_length
        };
        for step in 0..explore_steps {
            // The first random action is always new; later ones repeat `self.action`.
            if step == 0 || !self.rng.gen_bool(r.repeat_action_prob) {
                random_action(
                    &self.action_kind,
                    r.random_actions,
                    &mut self.rng,
                    &mut self.action,
                );
            }
            self.step(&mut trajectory);
        }
        self.episodes += 1;
        let final_goal = self.env.final_goal();
        for t in 0..=trajectory.len() {
            let state = trajectory.state(t);
            let d = self.env.oracle_distance(state, final_goal);
            self.best_explored_distance = self.best_explored_distance.min(d);
            self.visits.add(self.spec.goal_of(state));
        }
        self.remember(&trajectory);
        trajectory
    }

    /// The run's evaluation: `paper_episodes` from the task's start and `robust_episodes`
    /// from drawn starts, toward the task's goal, acting as `eval.greedy_prob` says.
    pub fn evaluate(&mut self, paper_episodes: usize, robust_episodes: usize) -> Evaluation {
        let seed = self.eval_seeds.gen::<u64>();
        self.evaluate_seeded(seed, paper_episodes, robust_episodes)
    }

    /// [`evaluate`](Self::evaluate) drawing from `seed`: the same weights and seed give the
    /// same starts, actions and scores (how `huge eval --solved --replay` repeats the
    /// evaluation that saved a run's solved policy).
    pub fn evaluate_seeded(
        &mut self,
        seed: u64,
        paper_episodes: usize,
        robust_episodes: usize,
    ) -> Evaluation {
        let greedy_prob = self.settings.eval_greedy_prob;
        self.evaluate_acting(seed, paper_episodes, robust_episodes, |w, goal| {
            w.act_for_eval(goal, greedy_prob)
        })
    }

    /// [`evaluate`](Self::evaluate) with the actions of `script(obs, goal, action)`: how the
    /// baselines with a policy of their own (PPO) are evaluated, the same way.
    pub fn evaluate_scripted(
        &mut self,
        paper_episodes: usize,
        robust_episodes: usize,
        mut script: impl FnMut(&[f32], &[f32], &mut [f32]),
    ) -> Evaluation {
        let seed = self.eval_seeds.gen::<u64>();
        self.evaluate_acting(seed, paper_episodes, robust_episodes, |w, goal| {
            script(&w.obs, goal, &mut w.action)
        })
    }

    fn evaluate_acting(
        &mut self,
        seed: u64,
        paper_episodes: usize,
        robust_episodes: usize,
        mut act: impl FnMut(&mut Self, &[f32]),
    ) -> Evaluation {
        self.eval_rng = ChaCha8Rng::seed_from_u64(seed);
        Evaluation {
            paper: self.mean_score(EvalStart::Task, paper_episodes, &mut act),
            robust: self.mean_score(EvalStart::Drawn, robust_episodes, &mut act),
            seed,
        }
    }

    /// Mean success and mean oracle distance of `episodes` evaluation episodes.
    fn mean_score(
        &mut self,
        start: EvalStart,
        episodes: usize,
        act: &mut impl FnMut(&mut Self, &[f32]),
    ) -> EpisodeScore {
        let (mut success, mut distance) = (0.0f64, 0.0f64);
        for _ in 0..episodes {
            let t = self.run_eval_episode(start, &mut *act);
            let score = self.score(&t);
            success += score.success;
            distance += score.distance;
        }
        let n = episodes.max(1) as f64;
        EpisodeScore {
            success: success / n,
            distance: distance / n,
        }
    }

    /// How an episode ended: the success and oracle distance of its final state toward the
    /// goal it was commanded toward.
    pub fn score(&self, t: &Trajectory) -> EpisodeScore {
        EpisodeScore {
            success: self.env.success(t.final_state(), &t.commanded_goal) as f64,
            distance: self.env.oracle_distance(t.final_state(), &t.commanded_goal) as f64,
        }
    }

    /// An episode of up to `horizon` steps toward the task's goal, without exploration, in
    /// which each step acts greedily with probability `greedy_prob` and else samples the
    /// policy. With `eval.stop_at_goal` it ends at the first state close to the goal, as the
    /// original's evaluation does.
    pub fn eval_episode(&mut self, start: EvalStart, greedy_prob: f64) -> Trajectory {
        self.run_eval_episode(start, |w, goal| w.act_for_eval(goal, greedy_prob))
    }

    /// One evaluation step's action from the policy, greedy with probability `greedy_prob`.
    fn act_for_eval(&mut self, goal: &[f32], greedy_prob: f64) {
        // Greedy without drawing a number, so that greedy evaluations draw nothing.
        let greedy = greedy_prob >= 1.0 || self.rng.gen_bool(greedy_prob.max(0.0));
        self.policy
            .act(&self.obs, goal, greedy, &mut self.rng, &mut self.action);
    }

    /// [`eval_episode`](Self::eval_episode) with the actions of `script(obs, goal, action)`
    /// instead of the policy's (a demonstrator, or a test's hand-written walk).
    pub fn eval_episode_scripted(
        &mut self,
        start: EvalStart,
        mut script: impl FnMut(&[f32], &[f32], &mut [f32]),
    ) -> Trajectory {
        self.run_eval_episode(start, |w, goal| script(&w.obs, goal, &mut w.action))
    }

    /// The evaluation episode's loop; `act(worker, goal)` writes `worker.action`.
    fn run_eval_episode(
        &mut self,
        start: EvalStart,
        mut act: impl FnMut(&mut Self, &[f32]),
    ) -> Trajectory {
        // The evaluation's env and random stream take the training ones' places for the
        // episode (pointer swaps), so that stepping and recording have one code path.
        self.swap_eval_env(start);
        std::mem::swap(&mut self.rng, &mut self.eval_rng);
        let horizon = self.settings.rollout.horizon;
        let goal = self.env.final_goal().to_vec();
        let mut trajectory = self.start_trajectory(EpisodeKind::Eval, horizon);
        trajectory.commanded_goal.copy_from_slice(&goal);
        for _ in 0..horizon {
            if self.settings.stop_at_goal && self.env.close_to_goal(&self.obs, &goal) {
                break;
            }
            act(self, &goal);
            self.step(&mut trajectory);
        }
        std::mem::swap(&mut self.rng, &mut self.eval_rng);
        self.swap_eval_env(start);
        trajectory
    }

    /// Puts the env of an evaluation from `start` in the training env's place, or back.
    fn swap_eval_env(&mut self, start: EvalStart) {
        let other = match start {
            EvalStart::Drawn => Some(&mut self.robust_env),
            EvalStart::Task => self.task_env.as_mut(),
        };
        if let Some(other) = other {
            std::mem::swap(&mut self.env, other);
        }
    }

    /// Acts with the weights of a learner's checkpoint (`checkpoints/policy.safetensors`).
    pub fn load_policy_checkpoint(&mut self, path: &std::path::Path) -> Result<()> {
        huge_learn::weights::load_checkpoint(self.policy.vs_mut(), path)
    }

    /// Saves the weights it acts with, in the learner's checkpoint format.
    pub fn save_policy_checkpoint(&self, path: &std::path::Path) -> Result<()> {
        huge_learn::weights::save_checkpoint(self.policy.vs(), path)
    }

    fn start_trajectory(&mut self, kind: EpisodeKind, capacity: usize) -> Trajectory {
        let mut t = Trajectory::with_capacity(
            self.spec.obs_dim,
            self.action.len(),
            self.spec.goal_dim(),
            capacity,
        );
        t.worker = self.id;
        t.episode = self.episodes;
        t.kind = kind;
        t.policy_version = self.policy_version;
        t.selector_version = self.selector_version;
        t.commanded_goal.copy_from_slice(&self.commanded_goal);
        self.env.reset(&mut self.rng, &mut self.obs);
        t.states.extend_from_slice(&self.obs);
        t
    }

    /// Applies `self.action` and records it with the state it led to.
    fn step(&mut self, trajectory: &mut Trajectory) {
        let action = match self.action_kind {
            ActionKind::Discrete { .. } => Action::Discrete(self.action[0] as usize),
            ActionKind::Continuous { .. } => Action::Continuous(&self.action),
        };
        self.env.step(action, &mut self.obs);
        trajectory.actions.extend_from_slice(&self.action);
        trajectory.states.extend_from_slice(&self.obs);
    }

    /// The agent has stopped when the last `stop_window` states all lie within `stop_radius`
    /// of the current one (distances in goal space).
    fn has_stopped(&self, trajectory: &Trajectory) -> bool {
        let (window, radius) = (
            self.settings.rollout.stop_window,
            self.settings.rollout.stop_radius,
        );
        let len = trajectory.len();
        if len < window {
            return false;
        }
        let goal_of = |t: usize| self.spec.goal_of(trajectory.state(t));
        let now = goal_of(len);
        (len - window..len).all(|t| squared_distance(goal_of(t), now) < radius * radius)
    }

    fn remember(&mut self, trajectory: &Trajectory) {
        let keep = self.settings.rollout.candidate_last_trajectories;
        if self.recent.len() >= keep {
            self.recent.pop_front();
        }
        self.recent.push_back(trajectory.clone());
    }

    /// `n` states drawn as frontier candidates are (from the recent trajectories' last
    /// states), for a labeller to choose among (`labelled_goal`); none before any episode.
    pub fn draw_candidate_states(&mut self, n: usize) -> Vec<Vec<f32>> {
        if self.recent.is_empty() {
            return Vec::new();
        }
        let last = self.settings.rollout.candidate_last_steps;
        (0..n)
            .map(|_| draw_recent_state(&self.recent, last, &mut self.rng).to_vec())
            .collect()
    }

    /// The frontier goal `labelled_goal` commands from now on: the goal-space part of `state`.
    pub fn set_labelled_goal(&mut self, state: &[f32]) {
        self.labelled_goal = Some(state.to_vec());
    }

    /// Picks the commanded goal for the next episodes.
    fn choose_goal(&mut self) {
        let r = &self.settings.rollout;
        let final_goal = self.env.final_goal().to_vec();
        let command_final = self.settings.algorithm == Algorithm::Gcsl
            || self.recent.is_empty()
            || self.rng.gen_bool(r.final_goal_prob);
        if command_final {
            self.commanded_goal = final_goal;
            self.frontier_goal_distance = f32::NAN;
            return;
        }
        if self.settings.algorithm == Algorithm::LabelledGoal {
            // The labeller's latest pick; the task's goal until the first.
            match &self.labelled_goal {
                Some(state) => {
                    self.frontier_goal_distance = self.env.oracle_distance(state, &final_goal);
                    self.commanded_goal = self.spec.goal_of(state).to_vec();
                }
                None => {
                    self.commanded_goal = final_goal;
                    self.frontier_goal_distance = f32::NAN;
                }
            }
            return;
        }
        // Candidates: uniform over the recent trajectories, then over the last states of each.
        self.candidates.clear();
        let obs_dim = self.spec.obs_dim;
        for _ in 0..r.goal_candidates {
            self.candidates.extend_from_slice(draw_recent_state(
                &self.recent,
                r.candidate_last_steps,
                &mut self.rng,
            ));
        }
        let chosen = match (&mut self.selector, self.settings.algorithm) {
            (Some(selector), Algorithm::Huge) => {
                selector.score_into(&self.candidates, &final_goal, &mut self.scores);
                sample_softmax_t(&self.scores, r.temperature, &mut self.rng)
            }
            (_, Algorithm::GoExplore) => {
                // The least-visited candidate (the draw's order breaks ties at random).
                self.scores.clear();
                for c in self.candidates.chunks(obs_dim) {
                    self.scores
                        .push(-(self.visits.count(self.spec.goal_of(c)) as f32));
                }
                argmax(&self.scores)
            }
            _ => {
                // Oracle: the candidate truly closest to the goal.
                self.scores.clear();
                for c in self.candidates.chunks(obs_dim) {
                    self.scores.push(-self.env.oracle_distance(c, &final_goal));
                }
                argmax(&self.scores)
            }
        };
        let state = &self.candidates[chosen * obs_dim..(chosen + 1) * obs_dim];
        self.frontier_goal_distance = self.env.oracle_distance(state, &final_goal);
        self.commanded_goal = self.spec.goal_of(state).to_vec();
    }
}

/// A random action, in its stored form: a uniform index, or a continuous action drawn as
/// `rollout.random_actions` says.
fn random_action(
    kind: &ActionKind,
    distribution: RandomActions,
    rng: &mut impl Rng,
    out: &mut [f32],
) {
    match kind {
        ActionKind::Discrete { n } => out[0] = rng.gen_range(0..*n) as f32,
        ActionKind::Continuous { low, high } => {
            for ((o, &l), &h) in out.iter_mut().zip(low).zip(high) {
                *o = match distribution {
                    RandomActions::Uniform => rng.gen_range(l..=h),
                    RandomActions::Normal => {
                        let z: f32 = rng.sample(rand_distr::StandardNormal);
                        ((l + h) / 2.0 + z * (h - l) / 2.0).clamp(l, h)
                    }
                };
            }
        }
    }
}

/// Visit counts on a grid over the goal space, cells of side `cell`, kept sparse: a cell's
/// key is a hash of its integer coordinates (collisions are negligible at the cells a run
/// visits), so counting allocates only when a new cell is first entered.
#[derive(Clone, Debug)]
pub struct VisitCounts {
    cell: f32,
    counts: std::collections::HashMap<u64, u32>,
}

impl VisitCounts {
    pub fn new(cell: f32) -> Self {
        VisitCounts {
            cell,
            counts: Default::default(),
        }
    }

    fn key(&self, goal: &[f32]) -> u64 {
        goal.iter().fold(0xcbf2_9ce4_8422_2325u64, |h, &x| {
            let i = (x / self.cell).floor() as i64 as u64;
            (h ^ i).wrapping_mul(0x1000_0000_01b3).rotate_left(29)
        })
    }

    pub fn add(&mut self, goal: &[f32]) {
        *self.counts.entry(self.key(goal)).or_insert(0) += 1;
    }

    pub fn count(&self, goal: &[f32]) -> u32 {
        self.counts.get(&self.key(goal)).copied().unwrap_or(0)
    }

    /// Cells visited at least once.
    pub fn cells(&self) -> usize {
        self.counts.len()
    }
}

fn squared_distance(a: &[f32], b: &[f32]) -> f32 {
    a.iter().zip(b).map(|(x, y)| (x - y) * (x - y)).sum()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn visit_counts_count_states_per_cell_and_tell_neighbouring_cells_apart() {
        let mut v = VisitCounts::new(0.1);
        v.add(&[0.01, 0.02]);
        v.add(&[0.09, 0.0]);
        v.add(&[-0.01, 0.0]); // the cell left of the first
        v.add(&[0.01, 0.11]); // the cell above it
        assert_eq!(v.count(&[0.05, 0.05]), 2);
        assert_eq!(v.count(&[-0.05, 0.05]), 1);
        assert_eq!(v.count(&[0.05, 0.15]), 1);
        assert_eq!(v.count(&[0.15, 0.05]), 0);
        assert_eq!(v.cells(), 3);
    }

    #[test]
    fn normal_random_actions_stay_in_the_box_and_gather_around_its_centre() {
        let kind = ActionKind::Continuous {
            low: vec![0.3, -0.45],
            high: vec![0.7, 0.45],
        };
        let mut rng = ChaCha8Rng::seed_from_u64(1);
        let mut a = [0.0f32; 2];
        let (mut inner, mut clipped, n) = (0, 0, 10_000);
        for _ in 0..n {
            random_action(&kind, RandomActions::Normal, &mut rng, &mut a);
            assert!(
                (0.3..=0.7).contains(&a[0]) && (-0.45..=0.45).contains(&a[1]),
                "{a:?}"
            );
            // The standard deviation in x is the half-width, 0.2: |z| < 0.5 within 0.1.
            inner += ((a[0] - 0.5).abs() < 0.1) as usize;
            clipped += (a[0] == 0.3 || a[0] == 0.7) as usize;
        }
        // A normal puts 38.3 % within half a standard deviation of its mean ...
        let inner = inner as f64 / n as f64;
        assert!((0.35..0.42).contains(&inner), "{inner}");
        // ... and 31.7 % beyond one, which the box (one standard deviation each side) clips.
        let clipped = clipped as f64 / n as f64;
        assert!((0.29..0.345).contains(&clipped), "{clipped}");
    }
}
