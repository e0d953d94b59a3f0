//! The run configuration: one TOML file per benchmark (configs/), every key checked before
//! anything starts.
//!
//! Errors name the file, the key, the value and what is allowed, and a bad file changes
//! nothing. Every key is bounded: `nan` and `inf` nowhere, sizes and times by the `MAX_*` and
//! `MIN_*` constants below (each says what it protects), counts by what the ipc topics hold.
//! `--set key=value` overrides go through the same checks as the file.

use huge_envs::four_rooms::FourRoomsParams;
use huge_envs::kitchen::KitchenParams;
use huge_envs::maze::MazeParams;
use huge_envs::pick_place::{BanduParams, PickPlace, StackingParams};
use huge_envs::pusher::PusherParams;
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};

pub mod schedule;
pub use schedule::Schedule;

/// Why a configuration was refused.
#[derive(Debug, thiserror::Error)]
pub enum ConfigError {
    #[error("cannot read config {file}: {source}")]
    Read {
        file: PathBuf,
        source: std::io::Error,
    },
    #[error("{file}: not valid TOML: {message}")]
    Syntax { file: PathBuf, message: String },
    #[error("{file}: key `{key}`: {message}")]
    Key {
        file: PathBuf,
        key: String,
        message: String,
    },
    #[error("override `{text}`: {message}")]
    Override { text: String, message: String },
}

/// Everything a run needs to know. Sections follow the roles that read them.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RunConfig {
    /// Seed of the run when `--seed` is not given.
    #[serde(default)]
    pub seed: u64,
    pub env: EnvConfig,
    pub run: RunSection,
    pub rollout: RolloutConfig,
    pub learner: LearnerConfig,
    pub selector: SelectorConfig,
    pub labels: LabelConfig,
    pub eval: EvalConfig,
    #[serde(default)]
    pub runtime: RuntimeConfig,
    /// The multi-process pipeline (ignored by `--lockstep`).
    #[serde(default)]
    pub pipeline: PipelineConfig,
    /// PPO's hyperparameters (`run.algorithm = "ppo_sparse"` or `"ppo_dense"` only).
    #[serde(default)]
    pub ppo: PpoConfig,
    /// Training on `run.demos` (BC, and BC + HUGE).
    #[serde(default)]
    pub bc: BcConfig,
    /// The DDL baseline's distance model (`run.algorithm = "ddl"` only; PPO acts, `[ppo]`).
    #[serde(default)]
    pub ddl: DdlConfig,
}

/// Training on demonstrations before the run's first episode.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct BcConfig {
    /// GCSL updates on the demonstrations alone (hindsight-relabelled, as every update).
    pub updates: usize,
    /// Comparisons drawn from the demonstrations to warm-start the goal selector (HUGE only).
    pub selector_pairs: usize,
}

impl Default for BcConfig {
    fn default() -> Self {
        BcConfig {
            updates: 2000,
            selector_pairs: 1000,
        }
    }
}

/// DDL's distance model d(s, g), regressed on step gaps within recent trajectories.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct DdlConfig {
    pub hidden: Vec<i64>,
    pub fourier: bool,
    pub learning_rate: f64,
    pub batch_size: usize,
    /// Regression steps after each episode.
    pub steps_per_episode: usize,
    /// The most recent trajectories it learns from, and draws goal candidates from.
    pub trajectories: usize,
    pub max_grad_norm: f64,
}

impl Default for DdlConfig {
    fn default() -> Self {
        DdlConfig {
            // The reward model's size in the paper's Table F.3.
            hidden: vec![256, 256],
            fourier: false,
            learning_rate: 1e-3,
            batch_size: 64,
            steps_per_episode: 50,
            trajectories: 100,
            max_grad_norm: 5.0,
        }
    }
}

/// PPO's hyperparameters; the defaults are CleanRL's `ppo.py` (classic control), with this
/// project's MLPs.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct PpoConfig {
    /// Hidden widths of the actor and of the critic (each its own MLP).
    pub hidden: Vec<i64>,
    pub fourier: bool,
    pub learning_rate: f64,
    /// Transitions collected between updates.
    pub steps_per_update: usize,
    pub epochs: usize,
    pub minibatches: usize,
    pub gamma: f64,
    pub gae_lambda: f64,
    /// The surrogate's clip range: the ratio of new to old action probability counts only
    /// within `[1 - clip, 1 + clip]` where leaving it would raise the objective.
    pub clip: f64,
    pub entropy_coef: f64,
    pub value_coef: f64,
    pub max_grad_norm: f64,
}

impl Default for PpoConfig {
    fn default() -> Self {
        PpoConfig {
            hidden: vec![64, 64],
            fourier: false,
            learning_rate: 3e-4,
            steps_per_update: 2048,
            epochs: 10,
            minibatches: 32,
            gamma: 0.99,
            gae_lambda: 0.95,
            clip: 0.2,
            entropy_coef: 0.0,
            value_coef: 0.5,
            max_grad_norm: 0.5,
        }
    }
}

/// Which benchmark, and its parameters (the paper's when left out).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(tag = "name", rename_all = "snake_case")]
pub enum EnvConfig {
    FourRooms(FourRoomsParams),
    Maze(MazeParams),
    Pusher(PusherParams),
    Kitchen(KitchenParams),
    BlockStacking(StackingParams),
    Bandu(BanduParams),
}

impl EnvConfig {
    pub fn name(&self) -> &'static str {
        match self {
            EnvConfig::FourRooms(_) => "four_rooms",
            EnvConfig::Maze(_) => "maze",
            EnvConfig::Pusher(_) => "pusher",
            EnvConfig::Kitchen(_) => "kitchen",
            EnvConfig::BlockStacking(_) => "block_stacking",
            EnvConfig::Bandu(_) => "bandu",
        }
    }

    /// Half-width of the box its training episodes' starts are drawn from (0: the task's start).
    pub fn start_noise(&self) -> f32 {
        match self {
            EnvConfig::FourRooms(p) => p.start_noise,
            EnvConfig::Maze(p) => p.start_noise,
            EnvConfig::Pusher(p) => p.start_noise,
            EnvConfig::Kitchen(p) => p.start_noise,
            EnvConfig::BlockStacking(p) => p.start_noise,
            EnvConfig::Bandu(p) => p.start_noise,
        }
    }

    /// The same env with its start noise set to `noise` (the robust evaluation's starts).
    pub fn with_start_noise(&self, noise: f32) -> EnvConfig {
        let mut c = self.clone();
        match &mut c {
            EnvConfig::FourRooms(p) => p.start_noise = noise,
            EnvConfig::Maze(p) => p.start_noise = noise,
            EnvConfig::Pusher(p) => p.start_noise = noise,
            EnvConfig::Kitchen(p) => p.start_noise = noise,
            EnvConfig::BlockStacking(p) => p.start_noise = noise,
            EnvConfig::Bandu(p) => p.start_noise = noise,
        }
        c
    }

    /// Checks the env's parameters; the error is `field: message`.
    pub fn validate_params(&self) -> Result<(), String> {
        match self {
            EnvConfig::FourRooms(p) => p.validate(),
            EnvConfig::Maze(p) => p.validate(),
            EnvConfig::Pusher(p) => p.validate(),
            EnvConfig::Kitchen(p) => p.validate(),
            EnvConfig::BlockStacking(p) => p.validate(),
            EnvConfig::Bandu(p) => p.validate(),
        }
    }

    pub fn build(&self) -> Box<dyn huge_envs::Env> {
        match self {
            EnvConfig::FourRooms(p) => Box::new(
                huge_envs::four_rooms::FourRooms::new(p.clone()).expect("validated params"),
            ),
            EnvConfig::Maze(p) => {
                Box::new(huge_envs::maze::Maze::new(p.clone()).expect("validated params"))
            }
            EnvConfig::Pusher(p) => {
                Box::new(huge_envs::pusher::Pusher::new(p.clone()).expect("validated params"))
            }
            EnvConfig::Kitchen(p) => {
                Box::new(huge_envs::kitchen::Kitchen::new(p.clone()).expect("validated params"))
            }
            EnvConfig::BlockStacking(p) => {
                Box::new(PickPlace::stacking(p.clone()).expect("validated params"))
            }
            EnvConfig::Bandu(p) => Box::new(PickPlace::bandu(p.clone()).expect("validated params")),
        }
    }
}

/// How goals are commanded; the paper's method and its baselines differ only here.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Algorithm {
    /// Goal selector learned from comparisons picks frontier goals (the paper's method).
    Huge,
    /// No goal selector: always command the task's goal (plain GCSL with HUGE's exploration).
    Gcsl,
    /// The true oracle distance picks frontier goals (the upper bound).
    Oracle,
    /// PPO toward the task's goal, reward 1 on success (the episode then ends), else 0.
    PpoSparse,
    /// PPO toward the task's goal, reward minus the oracle distance after each step.
    PpoDense,
    /// "Human Preferences": PPO toward the task's goal, rewarded by the Bradley-Terry model
    /// HUGE's goal selector is, learned from the same labeller on the same schedule.
    HumanPreferences,
    /// DDL: PPO toward the recent state the labeller picks as closest to the task's goal (a
    /// knockout of pairwise comparisons), rewarded by progress under a distance model learned
    /// from step gaps within trajectories (`[ddl]`).
    Ddl,
    /// HUGE without its selector (Appendix E.18's non-parametric choice): at each label
    /// round a knockout of `labels.per_round` comparisons among recent states picks the one
    /// the labeller finds closest, and it is the frontier goal until the next round.
    LabelledGoal,
    /// Behaviour cloning: the policy trained on `run.demos` (`bc.updates` GCSL updates), no
    /// episodes of its own. BC + HUGE is `huge` with `run.demos` set.
    Bc,
    /// LEXA / Go-Explore style: command the least-visited recent state (visit counts on a
    /// grid of `rollout.visit_cell` over the goal space), explore from there, learn by GCSL;
    /// no labels, no oracle.
    GoExplore,
}

impl Algorithm {
    /// The name as configs spell it (`run.algorithm`), and as run names and reports show it.
    pub fn name(self) -> &'static str {
        match self {
            Algorithm::Huge => "huge",
            Algorithm::Gcsl => "gcsl",
            Algorithm::Oracle => "oracle",
            Algorithm::PpoSparse => "ppo_sparse",
            Algorithm::PpoDense => "ppo_dense",
            Algorithm::HumanPreferences => "human_preferences",
            Algorithm::Ddl => "ddl",
            Algorithm::Bc => "bc",
            Algorithm::LabelledGoal => "labelled_goal",
            Algorithm::GoExplore => "go_explore",
        }
    }

    /// What the method learns from beyond the env's own transitions and task goal, as
    /// `huge check` says it.
    pub fn uses(self) -> &'static str {
        match self {
            Algorithm::Huge => "comparisons from the labeller, to choose frontier goals",
            Algorithm::Gcsl => "nothing else: it always commands the task's goal",
            Algorithm::Oracle => "the oracle distance, to choose frontier goals (an upper bound)",
            Algorithm::PpoSparse => "the oracle's success as reward",
            Algorithm::PpoDense => "minus the oracle distance as reward",
            Algorithm::HumanPreferences => {
                "comparisons from the labeller, as a learned reward for PPO"
            }
            Algorithm::Ddl => "comparisons from the labeller, to pick the goal PPO is sent to",
            Algorithm::Bc => "the demonstrations of run.demos, and nothing else",
            Algorithm::LabelledGoal => {
                "comparisons from the labeller, to pick the frontier goal itself (no selector)"
            }
            Algorithm::GoExplore => "nothing else: visit counts choose frontier goals",
        }
    }

    /// PPO: a policy-gradient baseline with its own loop (`[ppo]`), not HUGE's.
    pub fn is_ppo(self) -> bool {
        matches!(
            self,
            Algorithm::PpoSparse
                | Algorithm::PpoDense
                | Algorithm::HumanPreferences
                | Algorithm::Ddl
        )
    }

    /// Asks the labeller for comparisons (`[labels]` applies) and trains a goal selector.
    pub fn learns_from_labels(self) -> bool {
        matches!(
            self,
            Algorithm::Huge
                | Algorithm::HumanPreferences
                | Algorithm::Ddl
                | Algorithm::LabelledGoal
        )
    }
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RunSection {
    pub algorithm: Algorithm,
    /// Budget in environment steps of training episodes (evaluation steps are not counted).
    pub timesteps: u64,
    /// Eval success ratio at which the run counts as solved (for "time to success").
    pub success_threshold: f32,
    /// End the run at the first evaluation that reaches `success_threshold`.
    #[serde(default)]
    pub stop_on_success: bool,
    /// How an episode counts against `timesteps`.
    #[serde(default)]
    pub timestep_accounting: TimestepAccounting,
    /// Demonstrations (a file `huge demos` writes, the replay buffer's format): the policy is
    /// first trained on them (`[bc]`), and HUGE's goal selector warm-started with their
    /// comparisons (a later state of a demonstration is closer to the goal).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub demos: Option<std::path::PathBuf>,
}

/// How episodes are charged against the budget. metrics.csv always records real env steps.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum TimestepAccounting {
    /// The steps the episode actually took.
    #[default]
    EnvSteps,
    /// `rollout.horizon` per episode whatever its length: how the paper's code counted
    /// (`total_timesteps += max_path_length`), so 4e5 means about 5715 Four Rooms episodes.
    Horizon,
}

impl TimestepAccounting {
    /// What `episodes` episodes of `env_steps` steps in all cost the budget.
    pub fn charged(self, env_steps: u64, episodes: u64, horizon: usize) -> u64 {
        match self {
            TimestepAccounting::EnvSteps => env_steps,
            TimestepAccounting::Horizon => episodes * horizon as u64,
        }
    }
}

/// The distribution of random continuous actions.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum RandomActions {
    /// Uniform over the action box.
    #[default]
    Uniform,
    /// Normal around the box's centre with half its width as standard deviation, clipped to
    /// the box (the original's for the pick-and-place benchmarks).
    Normal,
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RolloutConfig {
    pub horizon: usize,
    pub frontier_start: usize,
    pub frontier_growth: usize,
    pub frontier_every: usize,
    pub explore_length: usize,
    pub repeat_action_prob: f64,
    /// How a random continuous action is drawn (discrete ones are always uniform).
    #[serde(default)]
    pub random_actions: RandomActions,
    pub remove_redundant_steps: bool,
    /// End the go phase when the commanded goal is reached (`Env::reached`) and explore at
    /// once, instead of acting toward a goal already there until the frontier's step.
    #[serde(default)]
    pub explore_at_goal: bool,
    pub stop_window: usize,
    pub stop_radius: f32,
    pub random_episodes: usize,
    pub goal_every: usize,
    pub goal_candidates: usize,
    pub candidate_last_steps: usize,
    pub candidate_last_trajectories: usize,
    pub greedy_prob: f64,
    pub final_goal_prob: f64,
    pub temperature: f32,
    /// Side of a visit-count cell in goal-space units (only `run.algorithm = "go_explore"`
    /// counts visits).
    #[serde(default = "visit_cell_default")]
    pub visit_cell: f32,
}

fn visit_cell_default() -> f32 {
    0.05
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LearnerConfig {
    pub hidden: Vec<i64>,
    pub fourier: bool,
    pub learning_rate: f64,
    pub batch_size: usize,
    pub updates_per_episode: usize,
    pub max_grad_norm: f64,
    pub replay_trajectories: usize,
    /// Gaussians in a continuous policy's mixture (1: the paper's tanh-Gaussian); discrete
    /// policies ignore it.
    #[serde(default = "one_component")]
    pub action_mixture: usize,
}

fn one_component() -> usize {
    1
}

/// Most Gaussians of a continuous policy (mirrors `huge_learn::policy::MAX_MIXTURE_COMPONENTS`).
pub const MAX_ACTION_MIXTURE: usize = 8;

// The largest values `validate` accepts. Each is far above anything a shipped config uses (the
// number in brackets) and below what would break a run later: an allocation that aborts, a
// counter that overflows, a `Duration` that panics, a topic that cannot hold the processes.

/// Most rollout workers (`pipeline.rollout_workers`; shipped: 1). Each worker publishes on the
/// trajectory topic and subscribes to both weight topics. This mirrors huge-ipc's private topic
/// settings (`Topic::settings` in shared/ipc/src/run.rs): `Topic::Trajectories` has
/// `max_publishers: 16` and `Topic::Weights(_)` has `max_subscribers: 16`, and their event
/// services have `MAX_EVENT_PORTS = 16` notifiers and listeners (shared/ipc/src/port.rs).
/// Change them together.
pub const MAX_ROLLOUT_WORKERS: usize = 16;
/// Most annotators one question goes to (`pipeline.web.overlap`).
pub const MAX_WEB_OVERLAP: usize = 16;

/// Most queries asked in one label round (`labels.per_round`; shipped: 20). The query topic
/// holds 128 unanswered queries per labeller and refuses the rest at once (mirrors
/// `Topic::Queries`' `subscriber_buffer: 128` in shared/ipc/src/run.rs; the labels topic holds
/// 256, more than a round can answer). Change them together.
pub const MAX_QUERIES_PER_ROUND: usize = 128;

/// Most environment steps in a budget (`run.timesteps`; shipped: up to 2e7; benches use 1e9 as
/// "until stopped").
pub const MAX_TIMESTEPS: u64 = 1_000_000_000_000;

/// Longest episode (`rollout.horizon`; shipped: up to 250). Also the most for
/// `rollout.frontier_start` and `rollout.frontier_growth` (a larger value means the horizon).
pub const MAX_HORIZON: usize = 10_000;

/// Largest minibatch (`learner.batch_size`, `selector.batch_size`; shipped: 100 and 64).
pub const MAX_BATCH_SIZE: usize = 65_536;

/// Widest hidden layer (`learner.hidden`, `selector.hidden`; shipped: 600).
pub const MAX_HIDDEN_WIDTH: i64 = 4_096;

/// Most hidden layers (`learner.hidden`, `selector.hidden`; shipped: 4).
pub const MAX_HIDDEN_LAYERS: usize = 16;

/// Most trajectories kept in memory (`learner.replay_trajectories`, which is allocated up
/// front, `rollout.candidate_last_trajectories`, `labels.from_last_trajectories`; shipped: 1000
/// and 20).
pub const MAX_TRAJECTORIES_KEPT: usize = 1_000_000;

/// Most steps the replay buffer may hold: `learner.replay_trajectories` x `rollout.horizon`
/// (shipped: 250 000). About 8 GB at 20 floats a step.
pub const MAX_REPLAY_STEPS: usize = 100_000_000;

/// Most comparisons the goal selector keeps (`selector.comparisons`; shipped: 1000).
pub const MAX_COMPARISONS: usize = 1_000_000;

/// Most candidate goals scored per choice (`rollout.goal_candidates`; shipped: up to 1000).
pub const MAX_GOAL_CANDIDATES: usize = 100_000;

/// Most optimiser steps in one go (`learner.updates_per_episode`, `selector.steps_per_round`;
/// shipped: up to 400).
pub const MAX_STEPS_PER_ROUND: usize = 100_000;

/// Most updates between two policy snapshots (`pipeline.snapshot_every_updates`; shipped: 100).
/// The learner's heartbeat waits for a whole chunk: a long one would count it as hung.
pub const MAX_SNAPSHOT_EVERY_UPDATES: u64 = 10_000;
/// Most episodes a rollout worker may act ahead of the learner's schedule.
pub const MAX_POLICY_LAG_EPISODES: u64 = 100;

/// Largest learning rate (`learner.learning_rate`, `selector.learning_rate`; shipped: 1e-3).
pub const MAX_LEARNING_RATE: f64 = 1.0;

/// Most evaluation episodes per evaluation (`eval.episodes`; shipped: 5).
pub const MAX_EVAL_EPISODES: usize = 10_000;

/// Most libtorch threads per process (`runtime.torch_threads`; shipped: 1).
pub const MAX_TORCH_THREADS: i32 = 256;

/// Longest time any `*_s` or `*_seconds` key may give, one week (shipped: up to 60 s). Also the
/// longest restart back-off, `backoff_s x 2^(max_restarts - 1)`. Beyond about 1.8e19 s a
/// `Duration` cannot hold it at all.
pub const MAX_SECONDS: f64 = 7.0 * 24.0 * 3600.0;

/// Shortest heartbeat (`pipeline.heartbeat_s`; shipped: 0.5): every beat writes a status file.
pub const MIN_HEARTBEAT_S: f64 = 0.01;

/// Most restarts per window (`pipeline.*_restart.max_restarts`; shipped: 5).
pub const MAX_RESTARTS: u32 = 1_000;

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SelectorConfig {
    pub hidden: Vec<i64>,
    pub fourier: bool,
    pub learning_rate: f64,
    pub batch_size: usize,
    pub steps_per_round: usize,
    pub max_grad_norm: f64,
    pub comparisons: usize,
    pub validation_fraction: f64,
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LabelConfig {
    pub every_episodes: usize,
    pub per_round: usize,
    pub from_last_trajectories: usize,
    pub from_last_steps: usize,
    pub noise_std: f32,
    pub min_difference: f32,
    /// Multi-process runs: a new round every this many seconds of wall time instead of every
    /// `every_episodes` episodes (0: by episodes). `per_round / every_seconds` is then the
    /// query rate per second of annotator time (the paper's Figs E.11, E.12 trade-off).
    #[serde(default)]
    pub every_seconds: f64,
    /// A label database (`labels.sqlite` of an earlier run) whose published preferences the
    /// goal-selector trainer starts with: recorded human labels replayed into a new run.
    #[serde(default)]
    pub replay_from: Option<PathBuf>,
    /// Which pairs are asked.
    #[serde(default)]
    pub strategy: QueryStrategy,
    /// An ablation (Appendix E.16), lockstep only: no label round once a training state came
    /// within this oracle distance of the task's goal (the selector keeps the weights it
    /// has). Four Rooms: 1.10, 0.67 and 0.25 are the first steps into rooms 1, 2 and 3 (past
    /// the doors at 1.104, 0.679 and 0.255 from the goal).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub freeze_below_distance: Option<f32>,
    /// At most this many queries in the whole run (a budget of people's answers): a round
    /// asks what is left of it, and once it is spent no round comes (the selector keeps the
    /// weights it has). Absent: no limit.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub limit: Option<usize>,
    /// `strategy = "uncertain"` or `"frontier"`: candidate pairs drawn per query asked.
    #[serde(default = "candidate_pairs_default")]
    pub candidate_pairs: usize,
}

fn candidate_pairs_default() -> usize {
    10
}

/// How a label round chooses the pairs it asks about.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum QueryStrategy {
    /// Both states drawn at random from recent trajectories (the paper's).
    #[default]
    Random,
    /// Of `candidate_pairs` random pairs, the one whose order the goal selector is least sure
    /// of (scores closest): the answer most likely to change it.
    Uncertain,
    /// Of `candidate_pairs` random pairs, the one holding the state the goal selector scores
    /// highest: a frontier candidate against a random recent state, so the answer checks the
    /// states the softmax is about to choose from.
    Frontier,
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct EvalConfig {
    pub every_episodes: usize,
    pub episodes: usize,
    /// End an evaluation episode as soon as its state is close to the goal
    /// (`Env::close_to_goal`) and read success there, as the original's evaluation does;
    /// false runs every evaluation episode for the whole horizon.
    #[serde(default = "stop_at_goal_default")]
    pub stop_at_goal: bool,
    /// Probability that an evaluation step acts greedily (else it samples the policy). The
    /// original samples continuous policies in evaluation too: 0 for stacking and Bandu.
    #[serde(default = "greedy_default")]
    pub greedy_prob: f64,
    /// The robust evaluation beside the paper's: this many episodes, each from a start drawn
    /// with the env's `start_noise` set to `robust_start_noise` (half-width of a uniform box
    /// of start offsets, in the env's units), acting as the paper's evaluation does. "Solved"
    /// is its success at or above `run.success_threshold` at two consecutive evaluations.
    #[serde(default = "robust_episodes_default")]
    pub robust_episodes: usize,
    #[serde(default)]
    pub robust_start_noise: f32,
}

fn stop_at_goal_default() -> bool {
    true
}

fn greedy_default() -> f64 {
    1.0
}

fn robust_episodes_default() -> usize {
    20
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct RuntimeConfig {
    /// libtorch intra-op threads per process.
    pub torch_threads: i32,
    /// Write policy and selector checkpoints every this many episodes (and at the end).
    pub checkpoint_every_episodes: usize,
    /// Lockstep runs: also keep the goal selector as it is every this many episodes
    /// (`checkpoints/selector-e<episodes>.safetensors`), for `huge heatmap`'s series over a
    /// run (Appendix E.20). 0: keep none.
    pub selector_history_every_episodes: usize,
}

impl Default for RuntimeConfig {
    fn default() -> Self {
        RuntimeConfig {
            torch_threads: 1,
            checkpoint_every_episodes: 1000,
            selector_history_every_episodes: 0,
        }
    }
}

/// Where labels come from in the multi-process pipeline.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum LabelSource {
    /// The supervisor starts the synthetic labeller.
    #[default]
    Synthetic,
    /// People: labellers attach with `huge label --run DIR` when they want.
    People,
    /// People, on the page of a web labeller the supervisor starts (`pipeline.web`) and
    /// restarts by `pipeline.labeller_restart`.
    Web,
}

/// The web labeller the supervisor starts with `pipeline.labels = "web"` (as `huge label
/// --web` takes them). Its access token, a secret, is not a config key (the config is copied
/// into the run directory): it comes from `HUGE_LABEL_TOKEN`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct WebLabellerConfig {
    /// The address to listen on; any but loopback needs `HUGE_LABEL_TOKEN`.
    pub bind: std::net::SocketAddr,
    /// Annotators per question (more than 1 measures agreement).
    pub overlap: usize,
    /// Seconds an annotator has for each question (the page's countdown).
    pub answer_s: f64,
    /// Host names browsers may use besides the labeller's own addresses (behind a proxy).
    pub allow_hosts: Vec<String>,
}

impl Default for WebLabellerConfig {
    fn default() -> Self {
        WebLabellerConfig {
            bind: std::net::SocketAddr::from(([127, 0, 0, 1], 8080)),
            overlap: 1,
            answer_s: 30.0,
            allow_hosts: Vec::new(),
        }
    }
}

/// When a dead or hung actor is started again.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum RestartWhen {
    Never,
    /// After a crash or a hang, not after a clean exit.
    #[default]
    OnFailure,
    Always,
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct RestartPolicy {
    pub when: RestartWhen,
    /// At most this many restarts within `window_s`; one more fails the run.
    pub max_restarts: u32,
    pub window_s: f64,
    /// Back-off before the first restart; doubled for each further one in the window.
    pub backoff_s: f64,
}

impl Default for RestartPolicy {
    fn default() -> Self {
        RestartPolicy {
            when: RestartWhen::OnFailure,
            max_restarts: 5,
            window_s: 60.0,
            backoff_s: 0.2,
        }
    }
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct PipelineConfig {
    pub rollout_workers: usize,
    pub labels: LabelSource,
    /// The learner publishes a policy snapshot every this many updates.
    pub snapshot_every_updates: u64,
    /// A rollout worker starts an episode only once the learner has done the updates the
    /// schedule owes for all but this many of the episodes before it. 0 (the default): every
    /// episode is acted by the policy trained on all earlier ones, as in lockstep; 1: the
    /// rollout worker runs an episode while the learner trains on the last one (no faster
    /// where the learner sets the pace, as on every shipped benchmark).
    pub policy_lag_episodes: u64,
    /// A query not answered within this time expires; training goes on without it.
    pub query_timeout_s: f64,
    /// Actors write a heartbeat this often; one silent for `hung_after_s` counts as hung.
    pub heartbeat_s: f64,
    pub hung_after_s: f64,
    /// An actor that beats but makes no progress while it has work (the learner owing
    /// updates, a rollout worker not waiting for the learner) this long is restarted as
    /// stalled. Longer than the slowest single unit of work (an evaluation of a slow env).
    pub stalled_after_s: f64,
    /// After a stop message, wait this long before SIGTERM, and as long again before SIGKILL.
    pub grace_s: f64,
    /// The learner writes its weights and its replay buffer this often, so that a restarted
    /// learner loses at most this much of either.
    pub checkpoint_every_s: f64,
    pub rollout_restart: RestartPolicy,
    pub learner_restart: RestartPolicy,
    pub selector_restart: RestartPolicy,
    /// The synthetic labeller's, or the web labeller's with `labels = "web"`.
    pub labeller_restart: RestartPolicy,
    pub web: WebLabellerConfig,
}

impl Default for PipelineConfig {
    fn default() -> Self {
        PipelineConfig {
            rollout_workers: 1,
            labels: LabelSource::Synthetic,
            snapshot_every_updates: 100,
            policy_lag_episodes: 0,
            query_timeout_s: 30.0,
            heartbeat_s: 0.5,
            hung_after_s: 10.0,
            stalled_after_s: 300.0,
            grace_s: 2.0,
            checkpoint_every_s: 30.0,
            rollout_restart: RestartPolicy::default(),
            learner_restart: RestartPolicy::default(),
            selector_restart: RestartPolicy::default(),
            labeller_restart: RestartPolicy::default(),
            web: WebLabellerConfig::default(),
        }
    }
}

impl RunConfig {
    /// Reads, overrides and validates a config file.
    pub fn load(path: &Path, overrides: &[String]) -> Result<RunConfig, ConfigError> {
        let text = std::fs::read_to_string(path).map_err(|source| ConfigError::Read {
            file: path.to_owned(),
            source,
        })?;
        Self::parse(&text, path, overrides)
    }

    /// As [`RunConfig::load`] for text already in memory; `file` is only used in messages.
    pub fn parse(text: &str, file: &Path, overrides: &[String]) -> Result<RunConfig, ConfigError> {
        let mut table: toml::Table = toml::from_str(text).map_err(|e| ConfigError::Syntax {
            file: file.to_owned(),
            message: e.to_string(),
        })?;
        for text in overrides {
            apply_override(&mut table, text)?;
        }
        // `nan` and `inf` are TOML: refuse them wherever they are, env parameters included.
        validate::finite_floats(&table).map_err(|(key, message)| ConfigError::Key {
            file: file.to_owned(),
            key,
            message,
        })?;
        let config: RunConfig = serde_path_to_error::deserialize(toml::Value::Table(table))
            .map_err(|e| {
                let key = e.path().to_string();
                let message = e.into_inner().to_string();
                // toml names the key again on a line of its own; the error names it first.
                let message = message
                    .trim_end()
                    .strip_suffix(&format!("in `{key}`"))
                    .unwrap_or(&message)
                    .trim_end()
                    .to_owned();
                ConfigError::Key {
                    file: file.to_owned(),
                    key: if key == "." {
                        "(top level)".into()
                    } else {
                        key
                    },
                    message,
                }
            })?;
        config
            .validate()
            .map_err(|(key, message)| ConfigError::Key {
                file: file.to_owned(),
                key,
                message,
            })?;
        Ok(config)
    }

    /// The resolved config as TOML (written into the run directory).
    pub fn to_toml(&self) -> String {
        toml::to_string_pretty(self).expect("a validated config always serialises")
    }
}

/// Applies `a.b.c=value`; the value is parsed as TOML (`3`, `1e-3`, `true`, `"gcsl"`, `[64, 64]`),
/// and a bare word that is not TOML is taken as a string (`run.algorithm=gcsl`).
fn apply_override(table: &mut toml::Table, text: &str) -> Result<(), ConfigError> {
    let err = |message: &str| ConfigError::Override {
        text: text.to_owned(),
        message: message.to_owned(),
    };
    let (key, raw) = text
        .split_once('=')
        .ok_or_else(|| err("expected KEY=VALUE, e.g. run.timesteps=20000"))?;
    let (key, raw) = (key.trim(), raw.trim());
    let value = match toml::from_str::<toml::Table>(&format!("v = {raw}")) {
        Ok(mut t) => t.remove("v").expect("just parsed"),
        Err(_)
            if !raw.is_empty()
                && raw
                    .chars()
                    .all(|c| c.is_ascii_alphanumeric() || c == '_' || c == '-') =>
        {
            toml::Value::String(raw.to_owned())
        }
        Err(_) => return Err(err("the value is not valid TOML (quote strings: \"...\")")),
    };
    let parts: Vec<&str> = key.split('.').collect();
    if parts.iter().any(|p| p.is_empty()) {
        return Err(err("the key is empty or has an empty part"));
    }
    let mut node = table;
    for part in &parts[..parts.len() - 1] {
        node = node
            .entry(part.to_string())
            .or_insert_with(|| toml::Value::Table(toml::Table::new()))
            .as_table_mut()
            .ok_or_else(|| err(&format!("`{part}` is not a table")))?;
    }
    node.insert(parts[parts.len() - 1].to_owned(), value);
    Ok(())
}

mod validate;

#[cfg(test)]
mod tests;
