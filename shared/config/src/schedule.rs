//! HUGE's schedule: when each step of the loop happens, counted in episodes. Both drivers
//! follow this one type, so that a config means the same algorithm in one process and in
//! many: the lockstep driver asks it after each episode; in a pipeline the learner asks it
//! what it owes per trajectory, the selector trainer when a label round is due, rollout
//! worker 0 when to evaluate.
//!
//! Episodes are numbered from 0 in the order they were run (all rollout workers together).

use crate::RunConfig;

#[derive(Clone, Debug, PartialEq)]
pub struct Schedule {
    /// Episodes 0..random_episodes act uniformly at random.
    pub random_episodes: u64,
    /// GCSL updates owed after each explore (not random) episode, whatever its length.
    pub updates_per_episode: u64,
    /// A label round after episode e when e > random_episodes and e % label_every == 0;
    /// `None` when the algorithm asks for no labels.
    pub label_every: Option<u64>,
    pub labels_per_round: usize,
    /// Queries the whole run may ask (`labels.limit`); `None`: no limit.
    pub label_limit: Option<u64>,
    /// An evaluation after every `eval_every`-th episode (and one before the first).
    pub eval_every: u64,
    pub checkpoint_every: u64,
    /// A new frontier goal at episode e when e % goal_every == 0, and at the first explore one.
    pub goal_every: u64,
    frontier_start: usize,
    frontier_growth: usize,
    frontier_every: usize,
    horizon: usize,
}

impl Schedule {
    pub fn of(config: &RunConfig) -> Schedule {
        let r = &config.rollout;
        Schedule {
            random_episodes: r.random_episodes as u64,
            updates_per_episode: config.learner.updates_per_episode as u64,
            label_every: config
                .run
                .algorithm
                .learns_from_labels()
                .then_some(config.labels.every_episodes as u64),
            labels_per_round: config.labels.per_round,
            label_limit: config.labels.limit.map(|l| l as u64),
            eval_every: config.eval.every_episodes as u64,
            checkpoint_every: config.runtime.checkpoint_every_episodes as u64,
            goal_every: r.goal_every as u64,
            frontier_start: r.frontier_start,
            frontier_growth: r.frontier_growth,
            frontier_every: r.frontier_every,
            horizon: r.horizon,
        }
    }

    /// Episode `episode` acts at random (no policy, no goal).
    pub fn is_random(&self, episode: u64) -> bool {
        episode < self.random_episodes
    }

    /// Length of training episode `episode`: `min(start + growth * floor(episode / every),
    /// horizon)`.
    pub fn frontier(&self, episode: u64) -> usize {
        let grown = self.frontier_start
            + self.frontier_growth * (episode as usize / self.frontier_every.max(1));
        grown.min(self.horizon)
    }

    /// Episode `episode` commands a newly chosen frontier goal.
    pub fn new_goal_at(&self, episode: u64) -> bool {
        !self.is_random(episode)
            && (episode % self.goal_every.max(1) == 0 || episode == self.random_episodes)
    }

    /// GCSL updates owed once episode `episode` is in the replay buffer.
    pub fn updates_after(&self, episode: u64) -> u64 {
        if self.is_random(episode) {
            0
        } else {
            self.updates_per_episode
        }
    }

    /// GCSL updates owed once `episodes` episodes have been run.
    pub fn updates_owed(&self, episodes: u64) -> u64 {
        episodes.saturating_sub(self.random_episodes) * self.updates_per_episode
    }

    /// A label round follows episode `episode`.
    pub fn label_round_after(&self, episode: u64) -> bool {
        self.label_every
            .is_some_and(|every| episode > self.random_episodes && episode % every.max(1) == 0)
    }

    /// Queries a round asks once `asked` were asked in the run: `labels.per_round`, or what
    /// is left of `labels.limit` (0: no round).
    pub fn queries_in_round(&self, asked: u64) -> usize {
        let left = self
            .label_limit
            .map_or(u64::MAX, |limit| limit.saturating_sub(asked));
        self.labels_per_round
            .min(left.try_into().unwrap_or(usize::MAX))
    }

    /// An evaluation follows once `episodes` episodes have been run (0: before the first).
    pub fn evaluates_at(&self, episodes: u64) -> bool {
        episodes % self.eval_every.max(1) == 0
    }

    /// How many evaluations there are at or before `episodes` (the one at 0 included).
    pub fn evaluations_through(&self, episodes: u64) -> u64 {
        episodes / self.eval_every.max(1) + 1
    }

    /// Checkpoints are written once `episodes` episodes have been run.
    pub fn checkpoints_at(&self, episodes: u64) -> bool {
        episodes > 0 && episodes % self.checkpoint_every.max(1) == 0
    }
}
