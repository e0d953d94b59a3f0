//! DDL's dynamical distance d(s, g) (Hartikainen et al., 2020): how many steps the agent
//! needs from state `s` to goal `g`, regressed on the step gaps between two states of one
//! trajectory. The DDL baseline rewards progress under it toward the goal it commands.

use crate::adam::Adam;
use crate::net::{state_goal_input, HostTensor, Mlp, NetConfig};
use huge_protocol::Trajectory;
use rand::Rng;
use std::collections::VecDeque;
use std::ops::Range;
use tch::nn::{self, Module};
use tch::Kind;

pub struct DistanceModel {
    pub vs: nn::VarStore,
    net: Mlp,
    adam: Adam,
    obs_dim: usize,
    /// Where a state's goal-space coordinates are (`EnvSpec::goal_range`).
    goal_range: Range<usize>,
    max_grad_norm: f64,
    // Batch rows and scoring inputs, kept between calls.
    states: Vec<f32>,
    goals: Vec<f32>,
    targets: Vec<f32>,
    input: HostTensor,
    target: HostTensor,
}

impl DistanceModel {
    pub fn new(
        obs_dim: usize,
        goal_range: Range<usize>,
        config: &NetConfig,
        learning_rate: f64,
        max_grad_norm: f64,
    ) -> anyhow::Result<Self> {
        let vs = nn::VarStore::new(crate::device());
        let input = (obs_dim + goal_range.len()) as i64;
        let net = Mlp::new(&vs.root(), input, 1, config);
        let adam = Adam::new(&vs, learning_rate)?;
        Ok(DistanceModel {
            vs,
            net,
            adam,
            obs_dim,
            goal_range,
            max_grad_norm,
            states: Vec::new(),
            goals: Vec::new(),
            targets: Vec::new(),
            input: HostTensor::default(),
            target: HostTensor::default(),
        })
    }

    /// The distance, in steps, from each of `states` (row-major) to `goal`, into `out`.
    pub fn distances_into(&mut self, states: &[f32], goal: &[f32], out: &mut Vec<f32>) {
        let n = states.len() / self.obs_dim;
        self.goals.clear();
        for _ in 0..n {
            self.goals.extend_from_slice(goal);
        }
        out.resize(n, 0.0);
        let goal_dim = self.goal_range.len();
        let input = state_goal_input(states, &self.goals, self.obs_dim, goal_dim, &mut self.input);
        tch::no_grad(|| {
            let d = self.net.forward(input).squeeze_dim(-1);
            d.to_device(tch::Device::Cpu).copy_data(out, n);
        });
    }

    /// One regression step on `batch` pairs (s_i, goal of s_j), i <= j, drawn uniformly from
    /// one trajectory each of `trajectories`, toward the gap j - i; returns the mean squared
    /// error before the step. `None` without a trajectory to learn from.
    pub fn train_step(
        &mut self,
        trajectories: &VecDeque<Trajectory>,
        batch: usize,
        rng: &mut impl Rng,
    ) -> Option<f32> {
        if trajectories.is_empty() {
            return None;
        }
        self.states.clear();
        self.goals.clear();
        self.targets.clear();
        for _ in 0..batch {
            let t = &trajectories[rng.gen_range(0..trajectories.len())];
            let i = rng.gen_range(0..=t.len());
            let j = rng.gen_range(i..=t.len());
            self.states.extend_from_slice(t.state(i));
            self.goals
                .extend_from_slice(&t.state(j)[self.goal_range.clone()]);
            self.targets.push((j - i) as f32);
        }
        let goal_dim = self.goal_range.len();
        let input = state_goal_input(
            &self.states,
            &self.goals,
            self.obs_dim,
            goal_dim,
            &mut self.input,
        );
        let targets = &self.targets;
        let target = self
            .target
            .fill::<f32>(&[batch as i64], |v| v.copy_from_slice(targets));
        let predicted = self.net.forward(input).squeeze_dim(-1);
        let loss = (predicted - target).square().mean(Kind::Float);
        let value = loss.double_value(&[]) as f32;
        self.adam.backward_step_clip_norm(&loss, self.max_grad_norm);
        Some(value)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use huge_protocol::Trajectory;
    use rand::SeedableRng;
    use rand_chacha::ChaCha8Rng;

    /// A walk along a line, one unit per step: the distance between two of its states is
    /// their gap in steps.
    fn line(len: usize) -> Trajectory {
        let mut t = Trajectory::with_capacity(1, 1, 1, len);
        for x in 0..=len {
            t.states.push(x as f32 / len as f32);
            if x < len {
                t.actions.push(0.0);
            }
        }
        t
    }

    #[test]
    fn the_distance_learned_from_step_gaps_grows_with_the_gap() {
        tch::manual_seed(0);
        let config = NetConfig {
            hidden: vec![32, 32],
            fourier: false,
        };
        let mut model = DistanceModel::new(1, 0..1, &config, 1e-3, 5.0).unwrap();
        let trajectories: VecDeque<_> = std::iter::repeat_with(|| line(10)).take(4).collect();
        let mut rng = ChaCha8Rng::seed_from_u64(0);
        let first = model.train_step(&trajectories, 64, &mut rng).unwrap();
        let mut last = first;
        for _ in 0..1500 {
            last = model.train_step(&trajectories, 64, &mut rng).unwrap();
        }
        assert!(last < first / 10.0, "mse {first} -> {last}");
        // From the line's start: 2, 5 and 9 steps to goals at 0.2, 0.5, 0.9.
        let mut d = Vec::new();
        let mut at = |g: f32| {
            model.distances_into(&[0.0], &[g], &mut d);
            d[0]
        };
        let (near, mid, far) = (at(0.2), at(0.5), at(0.9));
        assert!(near < mid && mid < far, "{near} {mid} {far}");
        assert!((mid - 5.0).abs() < 1.5, "{mid}");
    }
}
