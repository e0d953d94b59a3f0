//! The goal-selector trainer role: draws comparison queries from recent trajectories, turns
//! the labellers' answers into training data, trains f(s, g) and publishes snapshots.
//!
//! Queries are asked about the task's goal `g_final`: "which of these two visited states is
//! closer to it?". Answers without a preference (don't know, timed out) are counted, not trained on.

use anyhow::Result;
use huge_config::RunConfig;
use huge_learn::net::NetConfig;
use huge_learn::selector::{
    Comparison, GoalSelector, RoundStats, SelectorSettings, SelectorTrainer,
};
use huge_learn::weights::{flatten_into, load_checkpoint, save_checkpoint};
use huge_protocol::{Answer, EpisodeKind, Label, Model, Query, Trajectory, WeightSnapshot};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use std::collections::{HashMap, VecDeque};
use std::path::Path;

/// What happened to the labels this actor received.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct LabelCounts {
    pub left: u64,
    pub right: u64,
    pub dont_know: u64,
    pub timed_out: u64,
    /// Labels for queries this actor never asked or already had an answer for.
    pub unknown_query: u64,
}

impl LabelCounts {
    /// Answers a labeller actually gave (what "labels used" counts).
    pub fn answered(&self) -> u64 {
        self.left + self.right + self.dont_know
    }
}

pub struct SelectorActor {
    trainer: SelectorTrainer,
    goal: Vec<f32>,
    recent: VecDeque<Trajectory>,
    from_last_trajectories: usize,
    from_last_steps: usize,
    pending: HashMap<u64, Query>,
    next_query_id: u64,
    version: u64,
    pub counts: LabelCounts,
    rng: ChaCha8Rng,
    policy_version: u64,
}

impl SelectorActor {
    pub fn new(config: &RunConfig, obs_dim: usize, goal: Vec<f32>, seed: u64) -> Result<Self> {
        let s = &config.selector;
        let selector = GoalSelector::new(
            obs_dim,
            goal.len(),
            &NetConfig {
                hidden: s.hidden.clone(),
                fourier: s.fourier,
            },
        );
        let settings = SelectorSettings {
            learning_rate: s.learning_rate,
            batch_size: s.batch_size,
            steps_per_round: s.steps_per_round,
            max_grad_norm: s.max_grad_norm,
            capacity: s.comparisons,
            validation_fraction: s.validation_fraction,
        };
        Ok(SelectorActor {
            trainer: SelectorTrainer::new(selector, settings)?,
            goal,
            recent: VecDeque::new(),
            from_last_trajectories: config.labels.from_last_trajectories,
            from_last_steps: config.labels.from_last_steps,
            pending: HashMap::new(),
            next_query_id: 1,
            version: 0,
            counts: LabelCounts::default(),
            rng: ChaCha8Rng::seed_from_u64(seed),
            policy_version: 0,
        })
    }

    /// Keeps the most recent training trajectories to draw query states from.
    pub fn on_trajectory(&mut self, trajectory: &Trajectory) {
        if trajectory.kind == EpisodeKind::Eval || trajectory.is_empty() {
            return;
        }
        self.policy_version = self.policy_version.max(trajectory.policy_version);
        if self.recent.len() >= self.from_last_trajectories {
            self.recent.pop_front();
        }
        self.recent.push_back(trajectory.clone());
    }

    /// Up to `n` new queries, each a pair of states drawn independently from the last
    /// `from_last_steps` states of the recent trajectories.
    pub fn make_queries(&mut self, n: usize) -> Vec<Query> {
        if self.recent.is_empty() {
            return Vec::new();
        }
        (0..n)
            .map(|_| {
                let query = Query {
                    id: self.next_query_id,
                    goal: self.goal.clone(),
                    left: self.draw_state(),
                    right: self.draw_state(),
                    policy_version: self.policy_version,
                    selector_version: self.version,
                };
                self.next_query_id += 1;
                self.pending.insert(query.id, query.clone());
                query
            })
            .collect()
    }

    fn draw_state(&mut self) -> Vec<f32> {
        let t = &self.recent[self.rng.gen_range(0..self.recent.len())];
        let states = t.len() + 1;
        let i = self
            .rng
            .gen_range(states.saturating_sub(self.from_last_steps)..states);
        t.state(i).to_vec()
    }

    /// Records an answer; a preference becomes a training comparison. Each query is answered once.
    pub fn on_label(&mut self, label: &Label) {
        let Some(query) = self.pending.remove(&label.query_id) else {
            self.counts.unknown_query += 1;
            return;
        };
        match label.answer {
            Answer::Left => self.counts.left += 1,
            Answer::Right => self.counts.right += 1,
            Answer::DontKnow => self.counts.dont_know += 1,
            Answer::TimedOut => self.counts.timed_out += 1,
        }
        if let Some(left_closer) = label.answer.left_is_closer() {
            let comparison = Comparison {
                left: query.left,
                right: query.right,
                goal: query.goal,
                left_closer,
            };
            self.trainer.add(comparison, &mut self.rng);
        }
    }

    /// Trains on the stored comparisons and bumps the published version.
    pub fn train_round(&mut self) -> RoundStats {
        let stats = self.trainer.train_round(&mut self.rng);
        if !stats.loss.is_nan() {
            self.version += 1;
        }
        stats
    }

    pub fn version(&self) -> u64 {
        self.version
    }

    pub fn pending_queries(&self) -> usize {
        self.pending.len()
    }

    pub fn snapshot(&self) -> WeightSnapshot {
        let mut weights = Vec::new();
        flatten_into(&self.trainer.selector.vs, &mut weights);
        WeightSnapshot {
            model: Model::Selector,
            version: self.version,
            weights,
        }
    }

    pub fn save_checkpoint(&self, path: &Path) -> Result<()> {
        save_checkpoint(&self.trainer.selector.vs, path)
    }

    /// Resumes from a checkpoint (a restarted trainer; its comparisons start empty).
    pub fn load_checkpoint(&mut self, path: &Path) -> Result<()> {
        load_checkpoint(&mut self.trainer.selector.vs, path)
    }
}
