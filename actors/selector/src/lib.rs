//! The goal-selector trainer role: draws comparison queries from recent trajectories, turns
//! the labellers' answers into training data, trains f(s, g) and publishes snapshots.
//!
//! Queries are asked about the task's goal `g_final`: "which of these two visited states is
//! closer to it?". Answers without a preference (don't know, timed out) are counted, not trained on.
//!
//! A label travels one road: in a run it arrives as a message, once. People's answers are
//! also stored (the web labeller commits each before it sends it), and the store is read once,
//! when a trainer starts: up to its row R then ([`SelectorActor::add_stored`]). A message of a
//! row <= R is one the trainer already has; a later row comes only as a message. Answers to an
//! earlier incarnation's queries that were never stored (a synthetic labeller's) are counted
//! and not trained on, so that two labellers answering one query cannot train it twice.
//!
//! [`process`] is its process in a pipeline run.

pub mod process;

use anyhow::Result;
use huge_config::{QueryStrategy, RunConfig};
use huge_labels::{StoredAnswer, StoredComparison};
use huge_learn::net::NetConfig;
use huge_learn::recent::draw_recent_state;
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
    /// Labels for queries this actor never asked or already had an answer for (a second
    /// labeller's, or an answer to an earlier incarnation's query that is not trained on).
    pub unknown_query: u64,
    /// Answers to an earlier incarnation's queries, stored after this one started: trained on.
    pub late: u64,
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
    /// The last label-database row read at the start (0: none).
    stored_up_to: u64,
    incarnation: u64,
    next_query_id: u64,
    version: u64,
    pub counts: LabelCounts,
    rng: ChaCha8Rng,
    policy_version: u64,
    strategy: QueryStrategy,
    candidate_pairs: usize,
    /// Candidate pairs' states (left rows, then right rows) and their scores, kept between
    /// rounds.
    candidates: Vec<f32>,
    scores: Vec<f32>,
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
            stored_up_to: 0,
            incarnation,
            next_query_id: (incarnation << 32) + 1,
            version: 0,
            counts: LabelCounts::default(),
            rng: ChaCha8Rng::seed_from_u64(seed),
            policy_version: 0,
            strategy: config.labels.strategy,
            candidate_pairs: config.labels.candidate_pairs,
            candidates: Vec::new(),
            scores: Vec::new(),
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
    /// `from_last_steps` states of the recent trajectories (`labels.strategy = "random"`), or
    /// the pair the selector orders least surely of `labels.candidate_pairs` such pairs
    /// (`"uncertain"`).
    pub fn make_queries(&mut self, n: usize) -> Vec<Query> {
        if self.recent.is_empty() {
            return Vec::new();
        }
        (0..n)
            .map(|_| {
                let (left, right) = match self.strategy {
                    QueryStrategy::Random => (self.draw_state(), self.draw_state()),
                    // Lowest key wins: the score gap, or minus the higher score.
                    QueryStrategy::Uncertain => self.pick_pair(|a, b| (a - b).abs()),
                    QueryStrategy::Frontier => self.pick_pair(|a, b| -a.max(b)),
                };
                let query = Query {
                    id: self.next_query_id,
                    goal: self.goal.clone(),
                    left,
                    right,
                    policy_version: self.policy_version,
                    selector_version: self.version,
                };
                self.next_query_id += 1;
                self.pending.insert(query.id, query.clone());
                query
            })
            .collect()
    }

    /// Of `candidate_pairs` random pairs, the one whose scores (f(a), f(b)) have the lowest
    /// `key`: for the smallest gap |f(a) - f(b)|, Bradley-Terry's probability of either order
    /// closest to one half (`uncertain`); for the highest max(f(a), f(b)), the pair holding
    /// the best-scored state (`frontier`).
    fn pick_pair(&mut self, key: fn(f32, f32) -> f32) -> (Vec<f32>, Vec<f32>) {
        let k = self.candidate_pairs.max(1);
        let mut candidates = std::mem::take(&mut self.candidates);
        candidates.clear();
        for _ in 0..2 * k {
            candidates.extend_from_slice(&self.draw_state());
        }
        self.trainer
            .selector
            .score_into(&candidates, &self.goal, &mut self.scores);
        let best = (0..k)
            .min_by(|&a, &b| {
                let key = |i: usize| key(self.scores[i], self.scores[k + i]);
                key(a).total_cmp(&key(b))
            })
            .unwrap_or(0);
        let dim = candidates.len() / (2 * k);
        let pair = (
            candidates[best * dim..(best + 1) * dim].to_vec(),
            candidates[(k + best) * dim..(k + best + 1) * dim].to_vec(),
        );
        self.candidates = candidates;
        pair
    }

    fn draw_state(&mut self) -> Vec<f32> {
        draw_recent_state(&self.recent, self.from_last_steps, &mut self.rng).to_vec()
    }

    /// Records an answer; a preference becomes a training comparison. Each query is answered
    /// once: the first answer to a pending query counts, a second is counted as unknown.
    pub fn on_label(&mut self, label: &Label) {
        let id = label.query.id;
        if self.pending.remove(&id).is_none() {
            let earlier_incarnation = id >> 32 < self.incarnation;
            if earlier_incarnation && label.stored_row > self.stored_up_to {
                self.counts.late += 1;
                self.train_on(label);
            } else {
                self.counts.unknown_query += 1;
            }
            return;
        }
        self.count(label.answer);
        if label.stored_row == 0 || label.stored_row > self.stored_up_to {
            self.train_on(label);
        }
    }

    /// An answer to a pending query found in the label database, its message never having
    /// come (its labeller stored it and died before sending it): counted and trained on as
    /// if it had arrived. Call it before the query is counted as timed out.
    pub fn on_stored_answer(&mut self, stored: &StoredAnswer) {
        if self.pending.remove(&stored.query_id).is_none() {
            return;
        }
        self.count(stored.answer);
        if let Some(c) = &stored.comparison {
            self.add_comparison(&c.goal, &c.left, &c.right, c.left_closer);
        }
    }

    fn count(&mut self, answer: Answer) {
        match answer {
            Answer::Left => self.counts.left += 1,
            Answer::Right => self.counts.right += 1,
            Answer::DontKnow => self.counts.dont_know += 1,
            Answer::TimedOut => self.counts.timed_out += 1,
        }
    }

    /// A query nobody answered in time (or that could not be asked) is counted as timed out.
    pub fn on_timeout(&mut self, query_id: u64) {
        if self.pending.remove(&query_id).is_some() {
            self.counts.timed_out += 1;
        }
    }

    fn train_on(&mut self, label: &Label) {
        let Some(left_closer) = label.answer.left_is_closer() else {
            return;
        };
        let q = &label.query;
        self.add_comparison(&q.goal, &q.left, &q.right, left_closer);
    }

    /// Adds one comparison; one of another goal space, or with states of two sizes, is
    /// skipped (false).
    fn add_comparison(
        &mut self,
        goal: &[f32],
        left: &[f32],
        right: &[f32],
        left_closer: bool,
    ) -> bool {
        if goal.len() != self.goal.len() || left.len() != right.len() {
            return false;
        }
        let comparison = Comparison {
            left: left.to_vec(),
            right: right.to_vec(),
            goal: goal.to_vec(),
            left_closer,
        };
        self.trainer.add(comparison, &mut self.rng);
        true
    }

    /// Adds preferences read from a label database when the trainer starts (this run's, after
    /// a restart), or replayed from another run's (`replayed`: their rows are not this run's
    /// and do not move the mark); returns how many were added.
    pub fn add_stored(&mut self, stored: &[StoredComparison], replayed: bool) -> usize {
        let mut added = 0;
        for c in stored {
            if !replayed {
                self.stored_up_to = self.stored_up_to.max(c.row.max(0) as u64);
            }
            if self.add_comparison(&c.goal, &c.left, &c.right, c.left_closer) {
                added += 1;
            }
        }
        added
    }

    /// BC + HUGE's warm start: `pairs` comparisons drawn from `demos`, two states of one
    /// demonstration each, the later one taken as closer to the goal; returns how many were
    /// added.
    pub fn warm_start_from_demos(&mut self, demos: &[Trajectory], pairs: usize) -> usize {
        if demos.is_empty() {
            return 0;
        }
        let goal = self.goal.clone();
        let mut added = 0;
        for _ in 0..pairs {
            let t = &demos[self.rng.gen_range(0..demos.len())];
            if t.is_empty() {
                continue;
            }
            let earlier = self.rng.gen_range(0..t.len());
            let later = self.rng.gen_range(earlier + 1..=t.len());
            let (left, right) = (t.state(later).to_vec(), t.state(earlier).to_vec());
            added += self.add_comparison(&goal, &left, &right, true) as usize;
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

    fn stored(query_id: u64, row: i64) -> StoredComparison {
        StoredComparison {
            row,
            query_id,
            goal: vec![0.5, 0.5],
            left: vec![0.1, 0.1],
            right: vec![0.0, 0.0],
            left_closer: true,
        }
    }

    /// A selector asking by `strategy` from the last `from_last_steps` states of one diagonal
    /// walk of 41 states from (-0.5, -0.5) to (0.5, 0.5), first trained on 60 comparisons
    /// "closer to (0.5, 0.5)" from that pool.
    fn trained_on_a_walk(strategy: QueryStrategy, from_last_steps: usize) -> SelectorActor {
        let mut config = config();
        config.labels.strategy = strategy;
        config.selector.hidden = vec![32, 32];
        config.labels.from_last_steps = from_last_steps;
        let torch_seeded = huge_learn::init_torch(0, 1);
        let mut a = SelectorActor::new(&config, 2, vec![0.5, 0.5], 1, 0).unwrap();
        drop(torch_seeded);
        let mut t = Trajectory::with_capacity(2, 1, 2, 40);
        t.kind = EpisodeKind::Explore;
        for i in 0..=40 {
            let x = -0.5 + i as f32 / 40.0;
            t.states.extend_from_slice(&[x, x]);
            if i < 40 {
                t.actions.push(8.0);
            }
        }
        a.on_trajectory(t);
        let goal = [0.5f32, 0.5];
        for q in a.make_queries(60) {
            let d = |s: &[f32]| (s[0] - goal[0]).hypot(s[1] - goal[1]);
            let answer = if d(&q.left) < d(&q.right) {
                Answer::Left
            } else {
                Answer::Right
            };
            a.on_label(&Label::new(q, answer));
        }
        a.train_round();
        a
    }

    /// The mean over 30 queries `a` asks of `of(f(left), f(right))`, scored by `a`'s selector.
    fn mean_over_queries(a: &mut SelectorActor, of: fn(f32, f32) -> f32) -> f32 {
        let goal = [0.5f32, 0.5];
        let queries = a.make_queries(30);
        let mut scores = Vec::new();
        let mut sum = 0.0;
        for q in &queries {
            let pair = [q.left.clone(), q.right.clone()].concat();
            a.trainer.selector.score_into(&pair, &goal, &mut scores);
            sum += of(scores[0], scores[1]);
        }
        sum / queries.len() as f32
    }

    /// The mean score gap |f(left) - f(right)| of 30 queries of `strategy` from the whole walk.
    fn mean_gap_of_queries(strategy: QueryStrategy) -> f32 {
        mean_over_queries(&mut trained_on_a_walk(strategy, 41), |l, r| (l - r).abs())
    }

    #[test]
    fn uncertain_queries_ask_about_pairs_the_selector_orders_least_surely() {
        let random = mean_gap_of_queries(QueryStrategy::Random);
        let uncertain = mean_gap_of_queries(QueryStrategy::Uncertain);
        // Of 10 candidate pairs the closest-scored: far below a random pair's gap.
        assert!(
            uncertain < 0.3 * random,
            "uncertain {uncertain}, random {random}"
        );
    }

    #[test]
    fn frontier_queries_hold_a_state_the_selector_scores_higher_than_random_pairs_do() {
        // One selector trained on random pairs asks both ways, so the scores compare.
        let mut a = trained_on_a_walk(QueryStrategy::Random, 41);
        let best = |l: f32, r: f32| l.max(r);
        let random = mean_over_queries(&mut a, best);
        a.strategy = QueryStrategy::Frontier;
        let frontier = mean_over_queries(&mut a, best);
        // The best of 10 pairs' best states against one pair's: on a walk the selector
        // orders by distance to its end, the frontier pair's is nearer the top of the range.
        let mut scores = Vec::new();
        a.trainer
            .selector
            .score_into(&[-0.5, -0.5, 0.5, 0.5], &[0.5, 0.5], &mut scores);
        let (lowest, highest) = (scores[0], scores[1]);
        assert!(
            frontier - random > 0.25 * (highest - lowest),
            "frontier {frontier}, random {random}, walk's scores {lowest}..{highest}"
        );
    }

    #[test]
    fn uncertain_and_frontier_queries_are_other_pairs_than_random_ones_from_the_same_recent_states()
    {
        // The pool is the walk's last 11 states: x = y from 0.25 to 0.5 in steps of 0.025.
        let in_pool = |s: &[f32]| s[0] == s[1] && (0.25..=0.5).contains(&s[0]);
        let pairs = |strategy| {
            let mut a = trained_on_a_walk(strategy, 11);
            let queries = a.make_queries(30);
            for q in &queries {
                assert!(
                    in_pool(&q.left) && in_pool(&q.right),
                    "{strategy:?} asked about {:?} and {:?}, outside the recent states",
                    q.left,
                    q.right
                );
            }
            queries
                .into_iter()
                .map(|q| (q.left[0], q.right[0]))
                .collect::<Vec<_>>()
        };
        let (random, uncertain, frontier) = (
            pairs(QueryStrategy::Random),
            pairs(QueryStrategy::Uncertain),
            pairs(QueryStrategy::Frontier),
        );
        assert_ne!(random, uncertain, "the same 30 pairs by both strategies");
        assert_ne!(random, frontier, "the same 30 pairs by random and frontier");
        assert_ne!(
            uncertain, frontier,
            "the same 30 pairs by uncertain and frontier"
        );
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
    fn an_answer_read_from_the_store_at_the_start_and_then_received_trains_once() {
        let mut a = actor(0);
        let q = a.make_queries(1).remove(0);
        // The web labeller commits the row (row 7) before it publishes the message.
        assert_eq!(a.add_stored(&[stored(q.id, 7)], false), 1);
        a.on_label(&Label {
            query: q.clone(),
            answer: Answer::Left,
            stored_row: 7,
        });
        assert_eq!(
            a.comparisons(),
            1,
            "the message of a row already read adds nothing"
        );
        assert_eq!(a.counts.answered(), 1);
        let later = a.make_queries(1).remove(0);
        a.on_label(&Label {
            query: later,
            answer: Answer::Right,
            stored_row: 8,
        });
        assert_eq!(
            a.comparisons(),
            2,
            "a row stored after the start comes as its message"
        );
    }

    #[test]
    fn a_second_answer_to_one_query_is_counted_and_not_trained() {
        let mut a = actor(0);
        let q = a.make_queries(1).remove(0);
        a.on_label(&Label::new(q.clone(), Answer::Left));
        a.on_label(&Label::new(q, Answer::Right));
        assert_eq!(a.comparisons(), 1);
        assert_eq!((a.counts.answered(), a.counts.unknown_query), (1, 1));
    }

    #[test]
    fn a_stored_answer_to_an_earlier_incarnations_query_trains_the_restarted_trainer() {
        let mut old = actor(0);
        let q = old.make_queries(1).remove(0);
        let mut restarted = actor(1);
        restarted.add_stored(&[stored(999, 3)], false);
        restarted.on_label(&Label {
            query: q.clone(),
            answer: Answer::Left,
            stored_row: 4,
        });
        assert_eq!((restarted.comparisons(), restarted.counts.late), (2, 1));
        // Not stored (a synthetic labeller's): counted, not trained.
        restarted.on_label(&Label::new(q, Answer::Left));
        assert_eq!(
            (restarted.comparisons(), restarted.counts.unknown_query),
            (2, 1)
        );
    }

    #[test]
    fn an_answer_stored_whose_message_never_came_counts_and_trains_before_its_query_times_out() {
        let mut a = actor(0);
        let q = a.make_queries(1).remove(0);
        let found = StoredAnswer {
            query_id: q.id,
            answer: Answer::Left,
            comparison: Some(stored(q.id, 5)),
        };
        a.on_stored_answer(&found);
        a.on_timeout(q.id);
        assert_eq!((a.counts.answered(), a.counts.timed_out), (1, 0));
        assert_eq!(a.comparisons(), 1);
        // Found once more (or for a query not pending): nothing twice.
        a.on_stored_answer(&found);
        assert_eq!((a.counts.answered(), a.comparisons()), (1, 1));
    }

    #[test]
    fn a_timed_out_query_is_counted_once() {
        let mut a = actor(0);
        let q = a.make_queries(1).remove(0);
        a.on_timeout(q.id);
        a.on_timeout(q.id);
        assert_eq!((a.counts.timed_out, a.pending_queries()), (1, 0));
    }

    #[test]
    fn replayed_labels_of_another_run_are_all_added() {
        let mut a = actor(0);
        let n = a.add_stored(&[stored(1, 1), stored(1, 1), stored(2, 2)], true);
        assert_eq!((n, a.comparisons()), (3, 3));
    }

    #[test]
    fn stored_comparisons_of_another_goal_space_are_skipped() {
        let mut a = actor(0);
        let mut wrong = stored(9, 9);
        wrong.goal = vec![0.0; 5];
        assert_eq!(a.add_stored(&[wrong], true), 0);
    }
}
