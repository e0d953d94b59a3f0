//! The goal-selector trainer role: draws comparison queries from recent trajectories, turns
//! the labellers' answers into training data, trains f(s, g) and publishes snapshots.
//!
//! Queries are asked about the task's goal `g_final`: "which of these two visited states is
//! closer to it?". Answers without a preference (don't know, timed out) are counted, not trained on.

use anyhow::Result;
use huge_config::RunConfig;
use huge_labels::StoredComparison;
use huge_learn::net::NetConfig;
use huge_learn::selector::{
    Comparison, GoalSelector, RoundStats, SelectorSettings, SelectorTrainer,
};
use huge_learn::weights::{flatten_into, load_checkpoint, save_checkpoint};
use huge_protocol::{Answer, EpisodeKind, Label, Model, Query, Trajectory, WeightSnapshot};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use std::collections::{HashMap, HashSet, VecDeque};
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
    /// Queries whose preference is already a training comparison (from a message or from the
    /// label database), so that neither path adds one twice.
    trained_queries: HashSet<u64>,
    next_query_id: u64,
    version: u64,
    pub counts: LabelCounts,
    rng: ChaCha8Rng,
    policy_version: u64,
}

impl SelectorActor {
    /// `incarnation` counts restarts of this role in a run: query ids start at
    /// `incarnation << 32`, so a restarted trainer never reuses an id that labellers (and the
    /// label database) already know.
    pub fn new(
        config: &RunConfig,
        obs_dim: usize,
        goal: Vec<f32>,
        seed: u64,
        incarnation: u64,
    ) -> Result<Self> {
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
            trained_queries: HashSet::new(),
            next_query_id: (incarnation << 32) + 1,
            version: 0,
            counts: LabelCounts::default(),
            rng: ChaCha8Rng::seed_from_u64(seed),
            policy_version: 0,
        })
    }

    /// Keeps the most recent training trajectories to draw query states from (by value: the
    /// caller's copy is the one kept).
    pub fn on_trajectory(&mut self, trajectory: Trajectory) {
        if trajectory.kind == EpisodeKind::Eval || trajectory.is_empty() {
            return;
        }
        self.policy_version = self.policy_version.max(trajectory.policy_version);
        if self.recent.len() >= self.from_last_trajectories {
            self.recent.pop_front();
        }
        self.recent.push_back(trajectory);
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
            if self.trained_queries.insert(query.id) {
                let comparison = Comparison {
                    left: query.left,
                    right: query.right,
                    goal: query.goal,
                    left_closer,
                };
                self.trainer.add(comparison, &mut self.rng);
            }
        }
    }

    /// Adds preferences read back from a label database (a restart, a late answer to a query of
    /// an earlier incarnation, or a replay of another run's labels); returns how many were new.
    /// With `replayed`, query ids are another run's and are not checked against this one's.
    pub fn add_stored(&mut self, stored: &[StoredComparison], replayed: bool) -> usize {
        let mut added = 0;
        for c in stored {
            if c.goal.len() != self.goal.len() || c.left.len() != c.right.len() {
                continue;
            }
            // A stored answer to a query still pending keeps it pending: its message, on its
            // way, is counted when it arrives (and adds no second comparison).
            if !replayed && !self.trained_queries.insert(c.query_id) {
                continue;
            }
            let comparison = Comparison {
                left: c.left.clone(),
                right: c.right.clone(),
                goal: c.goal.clone(),
                left_closer: c.left_closer,
            };
            self.trainer.add(comparison, &mut self.rng);
            added += 1;
        }
        added
    }

    /// Comparisons the trainer holds now.
    pub fn comparisons(&self) -> usize {
        self.trainer.len()
    }

    /// Trains on the stored comparisons and bumps the published version.
    pub fn train_round(&mut self) -> RoundStats {
        self.train_round_with(|| {})
    }

    /// As [`SelectorActor::train_round`], calling `between` after every Adam step.
    pub fn train_round_with(&mut self, between: impl FnMut()) -> RoundStats {
        let stats = self.trainer.train_round_with(&mut self.rng, between);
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

#[cfg(test)]
mod tests {
    use super::*;
    use huge_protocol::Trajectory;

    fn config() -> RunConfig {
        let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../configs/four_rooms.toml");
        RunConfig::load(&path, &[]).unwrap()
    }

    fn actor(incarnation: u64) -> SelectorActor {
        let mut a = SelectorActor::new(&config(), 2, vec![0.5, 0.5], 1, incarnation).unwrap();
        let mut t = Trajectory::with_capacity(2, 1, 2, 4);
        t.kind = EpisodeKind::Explore;
        t.states.extend_from_slice(&[0.0, 0.0, 0.1, 0.1, 0.2, 0.2]);
        t.actions.extend_from_slice(&[1.0, 1.0]);
        a.on_trajectory(t);
        a
    }

    fn stored(query_id: u64) -> StoredComparison {
        StoredComparison {
            row: query_id as i64,
            query_id,
            goal: vec![0.5, 0.5],
            left: vec![0.1, 0.1],
            right: vec![0.0, 0.0],
            left_closer: true,
        }
    }

    #[test]
    fn a_restarted_trainer_never_reuses_a_query_id() {
        let first: Vec<u64> = actor(0).make_queries(3).iter().map(|q| q.id).collect();
        let second: Vec<u64> = actor(1).make_queries(3).iter().map(|q| q.id).collect();
        assert!(
            first.iter().all(|id| !second.contains(id)),
            "{first:?} {second:?}"
        );
    }

    #[test]
    fn a_stored_answer_and_its_message_make_one_comparison_and_one_label() {
        let mut a = actor(0);
        let q = a.make_queries(1).remove(0);
        // The web labeller commits the row before it publishes the message.
        assert_eq!(a.add_stored(&[stored(q.id)], false), 1);
        a.on_label(&Label {
            query_id: q.id,
            answer: Answer::Left,
        });
        assert_eq!(a.comparisons(), 1);
        assert_eq!(a.counts.answered(), 1);
        assert_eq!(a.counts.unknown_query, 0);
        assert_eq!(
            a.add_stored(&[stored(q.id)], false),
            0,
            "read again: not added again"
        );
    }

    #[test]
    fn replayed_labels_of_another_run_are_all_added() {
        let mut a = actor(0);
        let n = a.add_stored(&[stored(1), stored(1), stored(2)], true);
        assert_eq!((n, a.comparisons()), (3, 3));
    }

    #[test]
    fn stored_comparisons_of_another_goal_space_are_skipped() {
        let mut a = actor(0);
        let mut wrong = stored(9);
        wrong.goal = vec![0.0; 5];
        assert_eq!(a.add_stored(&[wrong], true), 0);
    }
}
