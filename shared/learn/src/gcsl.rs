//! GCSL: goal-conditioned supervised learning with hindsight relabelling (Ghosh et al.).
//!
//! Any trajectory is a demonstration of how to reach the states it visited: for `t1 < t2` in
//! one trajectory, the action taken at `t1` is a good action in state `s_t1` for the goal
//! `g = goal_of(s_t2)`. The policy is fit by cross-entropy on such relabelled triples.

use crate::adam::Adam;
use crate::net::{state_goal_input, HostTensor};
use crate::policy::Policy;
use huge_protocol::Trajectory;
use rand::Rng;
use std::collections::VecDeque;
use std::ops::Range;
use tch::Tensor;

/// The most recent trajectories, oldest dropped first.
pub struct ReplayBuffer {
    trajectories: VecDeque<Trajectory>,
    capacity: usize,
    /// Steps across all stored trajectories.
    steps: usize,
}

impl ReplayBuffer {
    pub fn new(capacity: usize) -> Self {
        ReplayBuffer {
            trajectories: VecDeque::with_capacity(capacity),
            capacity: capacity.max(1),
            steps: 0,
        }
    }

    /// Stores a trajectory (empty ones teach nothing and are skipped).
    pub fn push(&mut self, trajectory: Trajectory) {
        if trajectory.is_empty() {
            return;
        }
        if self.trajectories.len() == self.capacity {
            if let Some(old) = self.trajectories.pop_front() {
                self.steps -= old.len();
            }
        }
        self.steps += trajectory.len();
        self.trajectories.push_back(trajectory);
    }

    pub fn len(&self) -> usize {
        self.trajectories.len()
    }

    pub fn is_empty(&self) -> bool {
        self.trajectories.is_empty()
    }

    pub fn steps(&self) -> usize {
        self.steps
    }

    /// The most trajectories it keeps.
    pub fn capacity(&self) -> usize {
        self.capacity
    }

    pub fn iter(&self) -> impl DoubleEndedIterator<Item = &Trajectory> + ExactSizeIterator {
        self.trajectories.iter()
    }

    /// Fills `batch` with `size` relabelled triples: a uniform trajectory, then a uniform pair
    /// `t1 < t2 <= len`, the goal being the goal-space part of state `t2`.
    pub fn sample_relabelled(
        &self,
        size: usize,
        goal_range: Range<usize>,
        rng: &mut impl Rng,
        batch: &mut RelabelledBatch,
    ) {
        batch.clear();
        if self.trajectories.is_empty() {
            return;
        }
        for _ in 0..size {
            let trajectory = &self.trajectories[rng.gen_range(0..self.trajectories.len())];
            let len = trajectory.len();
            let t1 = rng.gen_range(0..len);
            let t2 = rng.gen_range(t1 + 1..=len);
            batch.states.extend_from_slice(trajectory.state(t1));
            batch
                .goals
                .extend_from_slice(&trajectory.state(t2)[goal_range.clone()]);
            batch.actions.extend_from_slice(trajectory.action(t1));
            batch.rows += 1;
        }
    }
}

/// A reusable batch of relabelled triples (its buffers are kept between updates).
#[derive(Default, Debug)]
pub struct RelabelledBatch {
    pub states: Vec<f32>,
    pub goals: Vec<f32>,
    /// Stored actions, `action_dim` floats per row (a discrete index is one exact float).
    pub actions: Vec<f32>,
    pub rows: usize,
}

impl RelabelledBatch {
    pub fn clear(&mut self) {
        self.states.clear();
        self.goals.clear();
        self.actions.clear();
        self.rows = 0;
    }
    pub fn len(&self) -> usize {
        self.rows
    }
    pub fn is_empty(&self) -> bool {
        self.rows == 0
    }
}

/// Optimiser settings of the policy update.
#[derive(Clone, Debug)]
pub struct GcslSettings {
    pub learning_rate: f64,
    pub batch_size: usize,
    pub max_grad_norm: f64,
}

/// The policy and its optimiser: one call of [`GcslLearner::update`] is one Adam step.
pub struct GcslLearner {
    pub policy: Policy,
    optimizer: Adam,
    settings: GcslSettings,
    goal_range: Range<usize>,
    batch: RelabelledBatch,
    /// The batch's rows and actions as tensors, refilled in place each update.
    input: HostTensor,
    targets: HostTensor,
    pub updates: u64,
}

impl GcslLearner {
    pub fn new(
        policy: Policy,
        goal_range: Range<usize>,
        settings: GcslSettings,
    ) -> anyhow::Result<Self> {
        let optimizer = Adam::new(policy.vs(), settings.learning_rate)?;
        Ok(GcslLearner {
            policy,
            optimizer,
            settings,
            goal_range,
            batch: RelabelledBatch::default(),
            input: HostTensor::default(),
            targets: HostTensor::default(),
            updates: 0,
        })
    }

    /// One supervised step on a fresh relabelled batch; returns the cross-entropy loss, or
    /// `None` when the buffer is still empty.
    pub fn update(&mut self, buffer: &ReplayBuffer, rng: &mut impl Rng) -> Option<f32> {
        buffer.sample_relabelled(
            self.settings.batch_size,
            self.goal_range.clone(),
            rng,
            &mut self.batch,
        );
        if self.batch.is_empty() {
            return None;
        }
        let loss = relabelled_loss(
            &self.policy,
            &self.batch,
            &mut self.input,
            &mut self.targets,
        );
        self.optimizer
            .backward_step_clip_norm(&loss, self.settings.max_grad_norm);
        self.updates += 1;
        Some(loss.double_value(&[]) as f32)
    }

    /// Cross-entropy of the policy on a batch (no step taken; its tensors are the learner's
    /// own, so read the value before the next update).
    pub fn loss(&mut self, batch: &RelabelledBatch) -> Tensor {
        relabelled_loss(&self.policy, batch, &mut self.input, &mut self.targets)
    }
}

fn relabelled_loss(
    policy: &Policy,
    batch: &RelabelledBatch,
    input: &mut HostTensor,
    targets: &mut HostTensor,
) -> Tensor {
    let (obs_dim, goal_dim) = policy.dims();
    let input = state_goal_input(&batch.states, &batch.goals, obs_dim, goal_dim, input);
    policy.loss(input, &batch.actions, targets)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::net::NetConfig;
    use huge_protocol::EpisodeKind;
    use rand::SeedableRng;

    /// A 1D walk: state t is (t, 10 + t), action t is t mod 9, so every triple can be checked.
    fn walk(len: usize, offset: f32) -> Trajectory {
        let mut t = Trajectory::with_capacity(2, 1, 2, len);
        for i in 0..=len {
            t.states
                .extend_from_slice(&[offset + i as f32, offset + 10.0 + i as f32]);
        }
        for i in 0..len {
            t.actions.push((i % 9) as f32);
        }
        t.kind = EpisodeKind::Explore;
        t
    }

    #[test]
    fn relabelled_goals_are_later_states_of_the_same_trajectory() {
        let mut buffer = ReplayBuffer::new(10);
        buffer.push(walk(7, 0.0));
        buffer.push(walk(3, 100.0));
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(7);
        let mut batch = RelabelledBatch::default();
        buffer.sample_relabelled(2000, 0..2, &mut rng, &mut batch);
        assert_eq!(batch.len(), 2000);
        let mut saw_final_state_as_goal = false;
        for i in 0..batch.len() {
            let s = &batch.states[2 * i..2 * i + 2];
            let g = &batch.goals[2 * i..2 * i + 2];
            let same_trajectory = (s[0] >= 100.0) == (g[0] >= 100.0);
            assert!(
                same_trajectory,
                "state {s:?} relabelled with goal {g:?} of another trajectory"
            );
            let (t1, t2) = (s[0] % 100.0, g[0] % 100.0);
            assert!(
                t1 < t2,
                "goal must come strictly after the state: t1 {t1}, t2 {t2}"
            );
            assert_eq!(
                batch.actions[i] as i64,
                (t1 as i64) % 9,
                "the action is the one taken at t1"
            );
            saw_final_state_as_goal |= t2 == 7.0 || (s[0] >= 100.0 && t2 == 3.0);
        }
        assert!(
            saw_final_state_as_goal,
            "the final state must be a possible goal"
        );
    }

    #[test]
    fn relabelling_uses_only_the_goal_slice_of_the_later_state() {
        let mut buffer = ReplayBuffer::new(10);
        buffer.push(walk(5, 0.0));
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(1);
        let mut batch = RelabelledBatch::default();
        buffer.sample_relabelled(50, 1..2, &mut rng, &mut batch);
        assert_eq!(batch.goals.len(), 50);
        assert!(
            batch.goals.iter().all(|g| *g >= 11.0),
            "goals come from the second coordinate"
        );
    }

    #[test]
    fn the_buffer_forgets_the_oldest_trajectories_and_skips_empty_ones() {
        let mut buffer = ReplayBuffer::new(2);
        buffer.push(walk(0, 0.0));
        assert!(buffer.is_empty());
        buffer.push(walk(4, 0.0));
        buffer.push(walk(5, 100.0));
        buffer.push(walk(6, 200.0));
        assert_eq!(buffer.len(), 2);
        assert_eq!(buffer.steps(), 11);
        assert_eq!(buffer.iter().next().unwrap().state(0)[0], 100.0);
    }

    #[test]
    fn gcsl_updates_lower_the_loss_on_a_fixed_batch() {
        let mut buffer = ReplayBuffer::new(10);
        buffer.push(walk(8, 0.0));
        let policy = crate::seeded_init(0, || {
            Policy::Discrete(crate::policy::DiscretePolicy::new(
                2,
                2,
                9,
                &NetConfig {
                    hidden: vec![32, 32],
                    fourier: false,
                },
            ))
        });
        let settings = GcslSettings {
            learning_rate: 1e-2,
            batch_size: 32,
            max_grad_norm: 5.0,
        };
        let mut learner = GcslLearner::new(policy, 0..2, settings).unwrap();
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(3);
        let mut probe = RelabelledBatch::default();
        buffer.sample_relabelled(256, 0..2, &mut rng, &mut probe);
        let before = learner.loss(&probe).double_value(&[]);
        for _ in 0..200 {
            learner.update(&buffer, &mut rng).unwrap();
        }
        let after = learner.loss(&probe).double_value(&[]);
        assert!(after < 0.5 * before, "loss {before} -> {after}");
    }
}
