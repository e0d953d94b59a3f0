//! The goal-conditioned discrete policy pi(a | s, g) that GCSL trains.

use crate::net::{Mlp, NetConfig};
use rand::Rng;
use tch::nn::{self, Module};
use tch::Tensor;

/// Widest discrete action space among the benchmarks (the kitchen's 15 in the original code;
/// 27 in the paper's variant), so acting needs no heap buffer.
pub const MAX_DISCRETE_ACTIONS: usize = 32;

pub struct DiscretePolicy {
    pub vs: nn::VarStore,
    net: Mlp,
    pub obs_dim: usize,
    pub goal_dim: usize,
    pub n_actions: usize,
}

impl DiscretePolicy {
    pub fn new(obs_dim: usize, goal_dim: usize, n_actions: usize, config: &NetConfig) -> Self {
        assert!(
            n_actions <= MAX_DISCRETE_ACTIONS,
            "at most {MAX_DISCRETE_ACTIONS} actions"
        );
        let vs = nn::VarStore::new(crate::device());
        let net = Mlp::new(
            &vs.root(),
            (obs_dim + goal_dim) as i64,
            n_actions as i64,
            config,
        );
        DiscretePolicy {
            vs,
            net,
            obs_dim,
            goal_dim,
            n_actions,
        }
    }

    /// Logits `[batch, n_actions]` for an input built by [`crate::net::state_goal_input`].
    pub fn forward(&self, input: &Tensor) -> Tensor {
        self.net.forward(&input.to_device(self.vs.device()))
    }

    /// One action toward `goal`: the most likely one when `greedy`, else a sample.
    ///
    /// Sampling uses the caller's rng (not libtorch's) so seeded runs replay exactly.
    pub fn act(&self, obs: &[f32], goal: &[f32], greedy: bool, rng: &mut impl Rng) -> usize {
        let mut logits = [0f32; MAX_DISCRETE_ACTIONS];
        self.logits_into(obs, goal, &mut logits[..self.n_actions]);
        let logits = &logits[..self.n_actions];
        if greedy {
            argmax(logits)
        } else {
            sample_softmax(logits, rng)
        }
    }

    fn logits_into(&self, obs: &[f32], goal: &[f32], out: &mut [f32]) {
        let mut input = [0f32; 64];
        let d = self.obs_dim + self.goal_dim;
        input[..self.obs_dim].copy_from_slice(obs);
        input[self.obs_dim..d].copy_from_slice(goal);
        tch::no_grad(|| {
            let x = Tensor::from_slice(&input[..d]).view([1, d as i64]);
            let y = self.forward(&x).to_device(tch::Device::Cpu);
            y.copy_data(out, self.n_actions);
        });
    }
}

pub fn argmax(values: &[f32]) -> usize {
    let mut best = 0;
    for (i, v) in values.iter().enumerate() {
        if *v > values[best] {
            best = i;
        }
    }
    best
}

/// Draws an index with probability softmax(logits / temperature).
pub fn sample_softmax_t(logits: &[f32], temperature: f32, rng: &mut impl Rng) -> usize {
    let max = logits.iter().copied().fold(f32::NEG_INFINITY, f32::max);
    let total: f64 = logits
        .iter()
        .map(|l| (((l - max) / temperature) as f64).exp())
        .sum();
    let mut u = rng.gen::<f64>() * total;
    for (i, l) in logits.iter().enumerate() {
        u -= (((l - max) / temperature) as f64).exp();
        if u <= 0.0 {
            return i;
        }
    }
    logits.len() - 1
}

pub fn sample_softmax(logits: &[f32], rng: &mut impl Rng) -> usize {
    sample_softmax_t(logits, 1.0, rng)
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;

    #[test]
    fn softmax_sampling_follows_the_probabilities() {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(0);
        let logits = [0.0f32, (3.0f32).ln(), f32::NEG_INFINITY];
        let mut counts = [0usize; 3];
        for _ in 0..20_000 {
            counts[sample_softmax(&logits, &mut rng)] += 1;
        }
        assert_eq!(counts[2], 0);
        let ratio = counts[1] as f64 / counts[0] as f64;
        assert!((ratio - 3.0).abs() < 0.2, "ratio {ratio}");
    }

    #[test]
    fn the_greedy_action_is_the_argmax_of_the_logits() {
        let policy = DiscretePolicy::new(
            2,
            2,
            9,
            &NetConfig {
                hidden: vec![8],
                fourier: false,
            },
        );
        let mut logits = [0f32; 9];
        policy.logits_into(&[0.1, 0.2], &[0.3, 0.4], &mut logits);
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(0);
        assert_eq!(
            policy.act(&[0.1, 0.2], &[0.3, 0.4], true, &mut rng),
            argmax(&logits)
        );
    }
}
