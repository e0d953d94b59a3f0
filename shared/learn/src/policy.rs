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

/// The action space as the learner sees it (mirrors `huge_envs::ActionSpace` without the
/// dependency).
#[derive(Clone, Debug, PartialEq)]
pub enum ActionKind {
    Discrete { n: usize },
    Continuous { low: Vec<f32>, high: Vec<f32> },
}

impl ActionKind {
    /// Floats per stored action.
    pub fn stored_dim(&self) -> usize {
        match self {
            ActionKind::Discrete { .. } => 1,
            ActionKind::Continuous { low, .. } => low.len(),
        }
    }
}

/// Bounds of the Gaussian's log standard deviation, so that a collapsing or exploding
/// variance cannot make the likelihood infinite.
pub const LOG_STD_MIN: f64 = -5.0;
pub const LOG_STD_MAX: f64 = 2.0;
const TANH_EDGE: f64 = 1.0 - 1e-6;

/// The tanh-Gaussian policy for box actions (stacking, bandu): `u ~ N(mean(s, g), std(s, g))`,
/// the action is `low + (tanh(u) + 1) / 2 * (high - low)`. Greedy acting takes `u = mean`.
pub struct ContinuousPolicy {
    pub vs: nn::VarStore,
    net: Mlp,
    pub obs_dim: usize,
    pub goal_dim: usize,
    low: Vec<f32>,
    high: Vec<f32>,
}

impl ContinuousPolicy {
    pub fn new(
        obs_dim: usize,
        goal_dim: usize,
        low: Vec<f32>,
        high: Vec<f32>,
        config: &NetConfig,
    ) -> Self {
        assert_eq!(low.len(), high.len(), "action bounds of different lengths");
        let vs = nn::VarStore::new(crate::device());
        let net = Mlp::new(
            &vs.root(),
            (obs_dim + goal_dim) as i64,
            2 * low.len() as i64,
            config,
        );
        ContinuousPolicy {
            vs,
            net,
            obs_dim,
            goal_dim,
            low,
            high,
        }
    }

    pub fn action_dim(&self) -> usize {
        self.low.len()
    }

    /// `(mean, log_std)`, each `[batch, action_dim]`.
    pub fn forward(&self, input: &Tensor) -> (Tensor, Tensor) {
        let out = self.net.forward(&input.to_device(self.vs.device()));
        let parts = out.chunk(2, -1);
        (
            parts[0].shallow_clone(),
            parts[1].clamp(LOG_STD_MIN, LOG_STD_MAX),
        )
    }

    /// Writes one action toward `goal` into `out` (env units).
    pub fn act(
        &self,
        obs: &[f32],
        goal: &[f32],
        greedy: bool,
        rng: &mut impl Rng,
        out: &mut [f32],
    ) {
        let d = self.action_dim();
        let mut input = [0f32; 64];
        let n = self.obs_dim + self.goal_dim;
        input[..self.obs_dim].copy_from_slice(obs);
        input[self.obs_dim..n].copy_from_slice(goal);
        let mut params = [0f32; 2 * MAX_DISCRETE_ACTIONS];
        tch::no_grad(|| {
            let x = Tensor::from_slice(&input[..n]).view([1, n as i64]);
            let (mean, log_std) = self.forward(&x);
            let both = Tensor::cat(&[mean, log_std], -1).to_device(tch::Device::Cpu);
            both.copy_data(&mut params[..2 * d], 2 * d);
        });
        for i in 0..d {
            let (mean, log_std) = (params[i] as f64, params[d + i] as f64);
            let u = if greedy {
                mean
            } else {
                mean + log_std.exp() * standard_normal(rng)
            };
            out[i] = self.low[i] + ((u.tanh() + 1.0) / 2.0) as f32 * (self.high[i] - self.low[i]);
        }
    }

    /// Mean negative log-likelihood of stored actions `[batch, action_dim]` (env units) under
    /// the policy, up to the tanh Jacobian, which does not depend on the parameters.
    pub fn nll(&self, input: &Tensor, actions: &Tensor) -> Tensor {
        let device = self.vs.device();
        let low = Tensor::from_slice(&self.low).to_device(device);
        let high = Tensor::from_slice(&self.high).to_device(device);
        let y = ((actions.to_device(device) - &low) / (&high - &low) * 2.0 - 1.0)
            .clamp(-TANH_EDGE, TANH_EDGE);
        let u = y.atanh();
        let (mean, log_std) = self.forward(input);
        let z = (u - mean) / log_std.exp();
        let per_dim = z.square() * 0.5 + log_std + 0.5 * (2.0 * std::f64::consts::PI).ln();
        per_dim
            .sum_dim_intlist(-1, false, tch::Kind::Float)
            .mean(tch::Kind::Float)
    }
}

fn standard_normal(rng: &mut impl Rng) -> f64 {
    // Box-Muller; the caller's rng keeps seeded runs exact.
    let u1: f64 = rng.gen_range(f64::EPSILON..1.0);
    let u2: f64 = rng.gen();
    (-2.0 * u1.ln()).sqrt() * (2.0 * std::f64::consts::PI * u2).cos()
}

/// The goal-conditioned policy of either kind.
pub enum Policy {
    Discrete(DiscretePolicy),
    Continuous(ContinuousPolicy),
}

impl Policy {
    pub fn new(obs_dim: usize, goal_dim: usize, kind: &ActionKind, config: &NetConfig) -> Self {
        match kind {
            ActionKind::Discrete { n } => {
                Policy::Discrete(DiscretePolicy::new(obs_dim, goal_dim, *n, config))
            }
            ActionKind::Continuous { low, high } => Policy::Continuous(ContinuousPolicy::new(
                obs_dim,
                goal_dim,
                low.clone(),
                high.clone(),
                config,
            )),
        }
    }

    pub fn vs(&self) -> &nn::VarStore {
        match self {
            Policy::Discrete(p) => &p.vs,
            Policy::Continuous(p) => &p.vs,
        }
    }

    pub fn vs_mut(&mut self) -> &mut nn::VarStore {
        match self {
            Policy::Discrete(p) => &mut p.vs,
            Policy::Continuous(p) => &mut p.vs,
        }
    }

    pub fn dims(&self) -> (usize, usize) {
        match self {
            Policy::Discrete(p) => (p.obs_dim, p.goal_dim),
            Policy::Continuous(p) => (p.obs_dim, p.goal_dim),
        }
    }

    /// Writes the stored form of one action into `out` (a discrete index as one exact f32).
    pub fn act(
        &self,
        obs: &[f32],
        goal: &[f32],
        greedy: bool,
        rng: &mut impl Rng,
        out: &mut [f32],
    ) {
        match self {
            Policy::Discrete(p) => out[0] = p.act(obs, goal, greedy, rng) as f32,
            Policy::Continuous(p) => p.act(obs, goal, greedy, rng, out),
        }
    }

    /// The supervised GCSL loss on relabelled `(state, goal) -> action` rows: cross-entropy
    /// for discrete actions, the tanh-Gaussian negative log-likelihood for box actions.
    pub fn loss(&self, input: &Tensor, actions: &[f32]) -> Tensor {
        match self {
            Policy::Discrete(p) => {
                let targets: Vec<i64> = actions.iter().map(|a| *a as i64).collect();
                let targets = Tensor::from_slice(&targets).to_device(p.vs.device());
                p.forward(input)
                    .log_softmax(-1, tch::Kind::Float)
                    .nll_loss(&targets)
            }
            Policy::Continuous(p) => {
                let batch = actions.len() / p.action_dim();
                let a = Tensor::from_slice(actions).view([batch as i64, p.action_dim() as i64]);
                p.nll(input, &a)
            }
        }
    }
}

#[cfg(test)]
mod continuous_tests {
    use super::*;
    use rand::SeedableRng;
    use tch::nn::OptimizerConfig;

    #[test]
    fn continuous_actions_stay_inside_their_box() {
        let p = ContinuousPolicy::new(
            2,
            2,
            vec![0.3, -0.45],
            vec![0.7, 0.45],
            &NetConfig {
                hidden: vec![16],
                fourier: false,
            },
        );
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(0);
        let mut a = [0f32; 2];
        for _ in 0..500 {
            p.act(&[0.5, 0.1], &[0.6, 0.2], false, &mut rng, &mut a);
            assert!(
                (0.3..=0.7).contains(&a[0]) && (-0.45..=0.45).contains(&a[1]),
                "{a:?}"
            );
        }
    }

    #[test]
    fn maximising_the_likelihood_moves_the_greedy_action_to_the_demonstrated_one() {
        tch::manual_seed(0);
        let p = ContinuousPolicy::new(
            2,
            2,
            vec![0.3, -0.45],
            vec![0.7, 0.45],
            &NetConfig {
                hidden: vec![32],
                fourier: false,
            },
        );
        let mut opt = nn::Adam::default().build(&p.vs, 1e-2).unwrap();
        let input = Tensor::from_slice(&[0.5f32, 0.1, 0.6, 0.2]).view([1, 4]);
        let target = Tensor::from_slice(&[0.62f32, -0.3]).view([1, 2]);
        let before = p.nll(&input, &target).double_value(&[]);
        for _ in 0..300 {
            let loss = p.nll(&input, &target);
            opt.backward_step(&loss);
        }
        assert!(p.nll(&input, &target).double_value(&[]) < before);
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(0);
        let mut a = [0f32; 2];
        p.act(&[0.5, 0.1], &[0.6, 0.2], true, &mut rng, &mut a);
        assert!(
            (a[0] - 0.62).abs() < 0.01 && (a[1] + 0.3).abs() < 0.01,
            "greedy action {a:?}"
        );
    }
}
