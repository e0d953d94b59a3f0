//! The goal-conditioned policy pi(a | s, g) that GCSL trains: a categorical over discrete
//! actions, a tanh-Gaussian (or a mixture of them) over box actions.

use crate::net::{HostTensor, Mlp, NetConfig};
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

/// The action space as the policy sees it.
#[derive(Clone, Debug, PartialEq)]
pub enum ActionKind {
    Discrete { n: usize },
    Continuous { low: Vec<f32>, high: Vec<f32> },
}

impl ActionKind {
    /// The policy's view of an environment's action space.
    pub fn of(space: &huge_envs::ActionSpace) -> ActionKind {
        match space {
            huge_envs::ActionSpace::Discrete { n } => ActionKind::Discrete { n: *n },
            huge_envs::ActionSpace::Continuous { low, high } => ActionKind::Continuous {
                low: low.clone(),
                high: high.clone(),
            },
        }
    }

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
/// The floor for a mixture's components, higher: with [`LOG_STD_MIN`] a weak component can
/// collapse onto a single hindsight target (one missed pick) before any component covers the
/// repeated one. It also keeps sampled actions spread by about e^-3 of the box's half-width
/// (1 to 2 cm on the pick-and-place table), the scale of its 2 cm goal threshold.
pub const MIXTURE_LOG_STD_MIN: f64 = -3.0;
const TANH_EDGE: f64 = 1.0 - 1e-6;

/// Most mixture components a continuous policy may have (`learner.action_mixture`).
pub const MAX_MIXTURE_COMPONENTS: usize = 8;
/// Most network outputs of a continuous policy (`K * (1 + 2 * action_dim)`), so acting needs
/// no heap buffer.
const MAX_CONTINUOUS_OUTPUTS: usize = 128;

/// The tanh-Gaussian policy for box actions (stacking, bandu): `u ~ N(mean(s, g), std(s, g))`,
/// the action is `low + (tanh(u) + 1) / 2 * (high - low)`. Greedy acting takes `u = mean`.
///
/// With `components = K > 1` the Gaussian over `u` is a mixture of `K` diagonal Gaussians
/// with state-dependent weights. Why: hindsight relabelling makes the pick-and-place targets
/// multi-modal (toward a goal where two blocks moved, picking either is right; a missed pick
/// anywhere on the table is relabelled too), and a single Gaussian's mean sits between the
/// modes, a pick over bare table. Greedy acting then takes the component mean where the
/// mixture's density is highest (an approximate mode), sampling draws a component by its
/// weight. `K = 1` is exactly the paper's single tanh-Gaussian.
pub struct ContinuousPolicy {
    pub vs: nn::VarStore,
    net: Mlp,
    pub obs_dim: usize,
    pub goal_dim: usize,
    components: usize,
    low: Vec<f32>,
    high: Vec<f32>,
    /// The bounds again, as tensors on the policy's device, for the likelihood.
    low_tensor: Tensor,
    high_tensor: Tensor,
}

impl ContinuousPolicy {
    pub fn new(
        obs_dim: usize,
        goal_dim: usize,
        low: Vec<f32>,
        high: Vec<f32>,
        components: usize,
        config: &NetConfig,
    ) -> Self {
        assert_eq!(low.len(), high.len(), "action bounds of different lengths");
        assert!(
            (1..=MAX_MIXTURE_COMPONENTS).contains(&components),
            "1 to {MAX_MIXTURE_COMPONENTS} mixture components"
        );
        let outputs = Self::outputs(components, low.len());
        assert!(
            outputs <= MAX_CONTINUOUS_OUTPUTS,
            "{components} components of {} dimensions need {outputs} outputs, at most {MAX_CONTINUOUS_OUTPUTS}",
            low.len()
        );
        let vs = nn::VarStore::new(crate::device());
        let net = Mlp::new(
            &vs.root(),
            (obs_dim + goal_dim) as i64,
            outputs as i64,
            config,
        );
        let device = vs.device();
        ContinuousPolicy {
            low_tensor: Tensor::from_slice(&low).to_device(device),
            high_tensor: Tensor::from_slice(&high).to_device(device),
            vs,
            net,
            obs_dim,
            goal_dim,
            components,
            low,
            high,
        }
    }

    /// Network outputs: `[mean, log_std]` for one component (the paper's layout), else
    /// `[logits (K), means (K * d), log_stds (K * d)]`.
    fn outputs(components: usize, action_dim: usize) -> usize {
        if components == 1 {
            2 * action_dim
        } else {
            components * (1 + 2 * action_dim)
        }
    }

    pub fn action_dim(&self) -> usize {
        self.low.len()
    }

    fn log_std_floor(&self) -> f64 {
        if self.components == 1 {
            LOG_STD_MIN
        } else {
            MIXTURE_LOG_STD_MIN
        }
    }

    /// `(log_weights [batch, K], mean [batch, K, d], log_std [batch, K, d])`.
    pub fn forward(&self, input: &Tensor) -> (Tensor, Tensor, Tensor) {
        let out = self.net.forward(&input.to_device(self.vs.device()));
        let (k, d) = (self.components as i64, self.action_dim() as i64);
        let batch = out.size()[0];
        let (logits, params) = if self.components == 1 {
            (Tensor::zeros([batch, 1], (out.kind(), out.device())), out)
        } else {
            (out.narrow(-1, 0, k), out.narrow(-1, k, 2 * k * d))
        };
        let mean = params.narrow(-1, 0, k * d).reshape([batch, k, d]);
        let log_std = params
            .narrow(-1, k * d, k * d)
            .reshape([batch, k, d])
            .clamp(self.log_std_floor(), LOG_STD_MAX);
        (logits.log_softmax(-1, tch::Kind::Float), mean, log_std)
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
        let (k, d) = (self.components, self.action_dim());
        let mut input = [0f32; 64];
        let n = self.obs_dim + self.goal_dim;
        input[..self.obs_dim].copy_from_slice(obs);
        input[self.obs_dim..n].copy_from_slice(goal);
        // [log_w (K), means (K * d), log_stds (K * d)]
        let mut params = [0f32; MAX_CONTINUOUS_OUTPUTS];
        let used = k * (1 + 2 * d);
        tch::no_grad(|| {
            let x = Tensor::from_slice(&input[..n]).view([1, n as i64]);
            let (log_w, mean, log_std) = self.forward(&x);
            let all = Tensor::cat(&[log_w, mean.view([1, -1]), log_std.view([1, -1])], -1)
                .to_device(tch::Device::Cpu);
            all.copy_data(&mut params[..used], used);
        });
        let (log_w, rest) = params[..used].split_at(k);
        let (means, log_stds) = rest.split_at(k * d);
        let c = if k == 1 {
            0
        } else if greedy {
            mixture_mode_component(log_w, means, log_stds, d)
        } else {
            sample_softmax(log_w, rng)
        };
        for i in 0..d {
            let (mean, log_std) = (means[c * d + i] as f64, log_stds[c * d + i] as f64);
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
        let (low, high) = (&self.low_tensor, &self.high_tensor);
        let y = ((actions.to_device(self.vs.device()) - low) / (high - low) * 2.0 - 1.0)
            .clamp(-TANH_EDGE, TANH_EDGE);
        let u = y.atanh().unsqueeze(1);
        let (log_w, mean, log_std) = self.forward(input);
        let z = (u - mean) / log_std.exp();
        let per_dim = z.square() * 0.5 + log_std + 0.5 * (2.0 * std::f64::consts::PI).ln();
        let log_component = -per_dim.sum_dim_intlist(-1, false, tch::Kind::Float);
        -(log_w + log_component)
            .logsumexp(-1, false)
            .mean(tch::Kind::Float)
    }
}

/// The component whose mean has the highest mixture density: an approximate mode of the
/// mixture (a wide component of misses can outweigh a narrow one of good picks, yet its
/// mean is no action anyone took).
fn mixture_mode_component(log_w: &[f32], means: &[f32], log_stds: &[f32], d: usize) -> usize {
    let k = log_w.len();
    let mut best = (0, f64::NEG_INFINITY);
    for c in 0..k {
        let point = &means[c * d..(c + 1) * d];
        // log sum_j w_j N(point; mean_j, std_j), by log-sum-exp over at most K terms.
        let mut terms = [0f64; MAX_MIXTURE_COMPONENTS];
        for (j, term) in terms[..k].iter_mut().enumerate() {
            let mut log_p = log_w[j] as f64;
            for i in 0..d {
                let log_std = log_stds[j * d + i] as f64;
                let z = (point[i] as f64 - means[j * d + i] as f64) / log_std.exp();
                log_p -= 0.5 * z * z + log_std;
            }
            *term = log_p;
        }
        let max = terms[..k].iter().copied().fold(f64::NEG_INFINITY, f64::max);
        let density = max + terms[..k].iter().map(|t| (t - max).exp()).sum::<f64>().ln();
        if density > best.1 {
            best = (c, density);
        }
    }
    best.0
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
    /// `mixture_components` is the number of Gaussians of a continuous policy (1: the
    /// paper's tanh-Gaussian); a discrete policy ignores it (a categorical is multi-modal
    /// already).
    pub fn new(
        obs_dim: usize,
        goal_dim: usize,
        kind: &ActionKind,
        mixture_components: usize,
        config: &NetConfig,
    ) -> Self {
        match kind {
            ActionKind::Discrete { n } => {
                Policy::Discrete(DiscretePolicy::new(obs_dim, goal_dim, *n, config))
            }
            ActionKind::Continuous { low, high } => Policy::Continuous(ContinuousPolicy::new(
                obs_dim,
                goal_dim,
                low.clone(),
                high.clone(),
                mixture_components,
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
    /// for discrete actions, the tanh-Gaussian (mixture) negative log-likelihood for box actions.
    /// The stored actions go through `targets`, a tensor kept by the caller between steps.
    pub fn loss(&self, input: &Tensor, actions: &[f32], targets: &mut HostTensor) -> Tensor {
        match self {
            Policy::Discrete(p) => {
                let batch = actions.len() as i64;
                let targets = targets.fill::<i64>(&[batch], |t| {
                    for (t, a) in t.iter_mut().zip(actions) {
                        *t = *a as i64;
                    }
                });
                p.forward(input)
                    .log_softmax(-1, tch::Kind::Float)
                    .nll_loss(&targets.to_device(p.vs.device()))
            }
            Policy::Continuous(p) => {
                let (batch, dim) = (
                    (actions.len() / p.action_dim()) as i64,
                    p.action_dim() as i64,
                );
                let a = targets.fill::<f32>(&[batch, dim], |a| a.copy_from_slice(actions));
                p.nll(input, a)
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
        for components in [1, 4] {
            actions_stay_inside_their_box(components);
        }
    }

    /// A policy over the pick-and-place box from a 2D state toward a 2D goal.
    fn box_policy(components: usize, hidden: i64) -> ContinuousPolicy {
        ContinuousPolicy::new(
            2,
            2,
            vec![0.3, -0.45],
            vec![0.7, 0.45],
            components,
            &NetConfig {
                hidden: vec![hidden],
                fourier: false,
            },
        )
    }

    fn actions_stay_inside_their_box(components: usize) {
        let p = box_policy(components, 16);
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
        let p = crate::seeded_init(0, || box_policy(1, 32));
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

    #[test]
    fn a_mixture_keeps_its_spread_above_a_higher_floor_than_one_gaussian() {
        // One demonstrated action, repeated: the likelihood drives the spread to its floor.
        let narrowest_log_std = |components| {
            let p = fitted(components, 0, &[[0.62, -0.3]], 500);
            let (_, _, log_std) = tch::no_grad(|| p.forward(&one_input(1)));
            log_std.min().double_value(&[])
        };
        let single = narrowest_log_std(1);
        let mixture = narrowest_log_std(4);
        assert!(single < MIXTURE_LOG_STD_MIN, "one Gaussian: {single}");
        assert!(single >= LOG_STD_MIN - 1e-6, "one Gaussian: {single}");
        assert!(mixture >= MIXTURE_LOG_STD_MIN - 1e-6, "mixture: {mixture}");
    }

    /// `n` rows of the one (state, goal) input the fitting tests use.
    fn one_input(n: i64) -> Tensor {
        Tensor::from_slice(&[0.5f32, 0.1, 0.6, 0.2])
            .view([1, 4])
            .repeat([n, 1])
    }

    /// A policy fitted by `steps` Adam steps to `targets` (env units), all from one input.
    fn fitted(
        components: usize,
        seed: i64,
        targets: &[[f32; 2]],
        steps: usize,
    ) -> ContinuousPolicy {
        let p = crate::seeded_init(seed, || box_policy(components, 32));
        let mut opt = nn::Adam::default().build(&p.vs, 1e-2).unwrap();
        let n = targets.len() as i64;
        let input = one_input(n);
        let flat: Vec<f32> = targets.iter().flatten().copied().collect();
        let actions = Tensor::from_slice(&flat).view([n, 2]);
        for _ in 0..steps {
            let loss = p.nll(&input, &actions);
            opt.backward_step(&loss);
        }
        p
    }

    /// The greedy action, at that input, of a policy fitted to `targets`.
    fn greedy_after_fitting(components: usize, seed: i64, targets: &[[f32; 2]]) -> [f32; 2] {
        let p = fitted(components, seed, targets, 600);
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(0);
        let mut a = [0f32; 2];
        p.act(&[0.5, 0.1], &[0.6, 0.2], true, &mut rng, &mut a);
        a
    }

    fn near(a: [f32; 2], b: [f32; 2], tolerance: f32) -> bool {
        ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2)).sqrt() < tolerance
    }

    const BLOCK_A: [f32; 2] = [0.4, -0.3];
    const BLOCK_B: [f32; 2] = [0.6, 0.3];

    /// Relabelled rows from one (state, goal) toward which picking A or B is equally right.
    fn picks_of_a_and_b() -> Vec<[f32; 2]> {
        (0..100)
            .map(|i| if i % 2 == 0 { BLOCK_A } else { BLOCK_B })
            .collect()
    }

    #[test]
    fn a_single_gaussian_puts_its_greedy_action_between_two_demonstrated_picks() {
        let targets = picks_of_a_and_b();
        let a = greedy_after_fitting(1, 0, &targets);
        assert!(
            !near(a, BLOCK_A, 0.1) && !near(a, BLOCK_B, 0.1),
            "greedy action {a:?}"
        );
    }

    #[test]
    fn a_mixture_puts_its_greedy_action_on_one_of_two_demonstrated_picks() {
        let targets = picks_of_a_and_b();
        let a = greedy_after_fitting(4, 0, &targets);
        assert!(
            near(a, BLOCK_A, 0.02) || near(a, BLOCK_B, 0.02),
            "greedy action {a:?}"
        );
    }

    #[test]
    fn a_mixture_prefers_a_repeated_pick_over_misses_spread_across_the_table() {
        // 30 % of the relabelled rows pick block A, the rest are picks that missed, anywhere.
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(1);
        let targets: Vec<[f32; 2]> = (0..200)
            .map(|i| {
                if i % 10 < 3 {
                    BLOCK_A
                } else {
                    [rng.gen_range(0.3..0.7), rng.gen_range(-0.45..0.45)]
                }
            })
            .collect();
        // Regression: with the single Gaussian's floor on the standard deviation (LOG_STD_MIN)
        // the weak components collapsed onto single misses before any covered A, from 5 of 31
        // initialisations; with MIXTURE_LOG_STD_MIN none of 31 did.
        let on_a = (0..10)
            .filter(|seed| near(greedy_after_fitting(4, *seed, &targets), BLOCK_A, 0.02))
            .count();
        assert_eq!(
            on_a, 10,
            "the mixture picked A from {on_a} of 10 initialisations"
        );
        for seed in 0..3 {
            let single = greedy_after_fitting(1, seed, &targets);
            assert!(!near(single, BLOCK_A, 0.05), "single Gaussian {single:?}");
        }
    }
}
