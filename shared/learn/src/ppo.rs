//! PPO (Schulman et al. 2017), the paper's model-free baseline, in the shape of CleanRL's
//! `ppo.py`: an actor and a critic, a rollout buffer of `steps_per_update` transitions,
//! generalised advantage estimation, and `epochs` passes of minibatch updates of the clipped
//! surrogate objective with a value loss and an entropy bonus.
//!
//! The reward is the caller's (success, or minus the oracle distance: [`crate`]'s users pick);
//! the goal is part of the input, as for every policy here, so one network serves any goal.
//!
//! Reading order: [`gae`] (advantages from rewards and values), [`clipped_surrogate`] (the
//! policy loss), [`ActorCritic`] (the two networks and the action distribution), [`Ppo`]
//! (collecting transitions and the update).

use crate::adam::Adam;
use crate::net::{Mlp, NetConfig};
use crate::policy::{sample_softmax, ActionKind};
use huge_config::PpoConfig;
use rand::Rng;
use tch::nn::{self, Module};
use tch::{Kind, Tensor};

/// Generalised advantage estimates and the value targets (returns) of one rollout.
///
/// `done[t]` is true when the episode ended after step `t` (then nothing after it is
/// bootstrapped); `last_value` is the critic's value of the state after the last step.
/// `A_t = delta_t + gamma * lambda * (1 - done_t) * A_{t+1}`, with
/// `delta_t = r_t + gamma * (1 - done_t) * V_{t+1} - V_t`; returns are `A_t + V_t`.
pub fn gae(
    rewards: &[f32],
    values: &[f32],
    done: &[bool],
    last_value: f32,
    gamma: f32,
    lambda: f32,
) -> (Vec<f32>, Vec<f32>) {
    let n = rewards.len();
    assert!(
        values.len() == n && done.len() == n,
        "one value and one done per reward"
    );
    let mut advantages = vec![0.0f32; n];
    let mut next_advantage = 0.0f32;
    for t in (0..n).rev() {
        let next_value = if t + 1 < n { values[t + 1] } else { last_value };
        let not_done = if done[t] { 0.0 } else { 1.0 };
        let delta = rewards[t] + gamma * not_done * next_value - values[t];
        next_advantage = delta + gamma * lambda * not_done * next_advantage;
        advantages[t] = next_advantage;
    }
    let returns = advantages.iter().zip(values).map(|(a, v)| a + v).collect();
    (advantages, returns)
}

/// PPO's clipped policy loss, to be minimised: the mean over the batch of
/// `max(-A * ratio, -A * clamp(ratio, 1 - clip, 1 + clip))`.
pub fn clipped_surrogate(ratio: &Tensor, advantages: &Tensor, clip: f64) -> Tensor {
    let unclipped = -advantages * ratio;
    let clipped = -advantages * ratio.clamp(1.0 - clip, 1.0 + clip);
    unclipped.maximum(&clipped).mean(Kind::Float)
}

/// The actor (a categorical over discrete actions, or a Gaussian inside the action box with a
/// learned, state-independent standard deviation) and the critic V(s, g).
pub struct ActorCritic {
    pub vs: nn::VarStore,
    actor: Mlp,
    critic: Mlp,
    /// Continuous actions only: log of the standard deviation, in units of the box's half-width.
    log_std: Option<Tensor>,
    kind: ActionKind,
    input_dim: usize,
}

const LOG_SQRT_2PI: f64 = 0.918_938_533_204_672_7;

impl ActorCritic {
    pub fn new(obs_dim: usize, goal_dim: usize, kind: &ActionKind, settings: &PpoConfig) -> Self {
        let vs = nn::VarStore::new(crate::device());
        let input = (obs_dim + goal_dim) as i64;
        let net = NetConfig {
            hidden: settings.hidden.clone(),
            fourier: settings.fourier,
        };
        let outputs = match kind {
            ActionKind::Discrete { n } => *n as i64,
            ActionKind::Continuous { low, .. } => low.len() as i64,
        };
        let actor = Mlp::new(&(vs.root() / "actor"), input, outputs, &net);
        let critic = Mlp::new(&(vs.root() / "critic"), input, 1, &net);
        let log_std = matches!(kind, ActionKind::Continuous { .. })
            .then(|| vs.root().zeros("log_std", &[outputs]));
        ActorCritic {
            vs,
            actor,
            critic,
            log_std,
            kind: kind.clone(),
            input_dim: obs_dim + goal_dim,
        }
    }

    /// The Gaussian's mean (a tanh into the box) and standard deviation, per row of `input`.
    fn gaussian(&self, input: &Tensor, low: &[f32], high: &[f32]) -> (Tensor, Tensor) {
        let low = Tensor::from_slice(low);
        let half = (Tensor::from_slice(high) - &low) / 2.0;
        let mean = &low + &half * (self.actor.forward(input).tanh() + 1.0);
        let std = self.log_std.as_ref().expect("continuous").exp() * half;
        (mean, std)
    }

    /// Log-probability of `actions` (stored form: an index per row, or the box action) and the
    /// distribution's entropy, per row.
    pub fn log_prob_entropy(&self, input: &Tensor, actions: &Tensor) -> (Tensor, Tensor) {
        match &self.kind {
            ActionKind::Discrete { .. } => {
                let log_p = self.actor.forward(input).log_softmax(-1, Kind::Float);
                let index = actions.to_kind(Kind::Int64).view([-1, 1]);
                let chosen = log_p.gather(1, &index, false).squeeze_dim(1);
                let entropy = -(log_p.exp() * &log_p).sum_dim_intlist(-1, false, Kind::Float);
                (chosen, entropy)
            }
            ActionKind::Continuous { low, high } => {
                let (mean, std) = self.gaussian(input, low, high);
                let z = (actions - &mean) / &std;
                let log_p = (-(&z * &z) / 2.0 - std.log() - LOG_SQRT_2PI).sum_dim_intlist(
                    -1,
                    false,
                    Kind::Float,
                );
                let entropy = (std.log() + 0.5 + LOG_SQRT_2PI)
                    .sum_dim_intlist(-1, false, Kind::Float)
                    .expand([mean.size()[0]], false);
                (log_p, entropy)
            }
        }
    }

    pub fn value(&self, input: &Tensor) -> Tensor {
        self.critic.forward(input).squeeze_dim(-1)
    }

    /// Acts in one state toward `goal`: writes the action's stored form into `action` and
    /// returns its log-probability and the critic's value. `greedy` takes the mode.
    pub fn act(
        &self,
        obs: &[f32],
        goal: &[f32],
        greedy: bool,
        rng: &mut impl Rng,
        action: &mut [f32],
    ) -> (f32, f32) {
        let _no_grad = tch::no_grad_guard();
        let input = Tensor::from_slice(obs)
            .cat_input(goal)
            .view([1, self.input_dim as i64]);
        let value = self.value(&input).double_value(&[0]) as f32;
        match &self.kind {
            ActionKind::Discrete { .. } => {
                let log_p = self.actor.forward(&input).log_softmax(-1, Kind::Float);
                let log_p: Vec<f32> = Vec::try_from(log_p.view([-1])).expect("logits");
                let index = if greedy {
                    crate::policy::argmax(&log_p)
                } else {
                    sample_softmax(&log_p, rng)
                };
                action[0] = index as f32;
                (log_p[index], value)
            }
            ActionKind::Continuous { low, high } => {
                let (mean, std) = self.gaussian(&input, low, high);
                let mean: Vec<f32> = Vec::try_from(mean.view([-1])).expect("mean");
                let std: Vec<f32> = Vec::try_from(std.view([-1])).expect("std");
                let mut log_p = 0.0f32;
                for i in 0..mean.len() {
                    let z = if greedy {
                        0.0
                    } else {
                        rng.sample::<f32, _>(rand_distr::StandardNormal)
                    };
                    action[i] = mean[i] + std[i] * z;
                    log_p += -z * z / 2.0 - std[i].ln() - LOG_SQRT_2PI as f32;
                }
                (log_p, value)
            }
        }
    }
}

/// `obs ++ goal` as one tensor.
trait CatInput {
    fn cat_input(self, goal: &[f32]) -> Tensor;
}

impl CatInput for Tensor {
    fn cat_input(self, goal: &[f32]) -> Tensor {
        Tensor::cat(&[self, Tensor::from_slice(goal)], 0)
    }
}

/// What one update did, for the logs.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct UpdateStats {
    pub policy_loss: f64,
    pub value_loss: f64,
    pub entropy: f64,
    /// Fraction of samples whose ratio was clipped in the last epoch.
    pub clip_fraction: f64,
}

/// The learner: an actor-critic, its optimizer, and the transitions collected since the last
/// update.
pub struct Ppo {
    pub net: ActorCritic,
    settings: PpoConfig,
    optimizer: Adam,
    action_dim: usize,
    inputs: Vec<f32>,
    actions: Vec<f32>,
    log_probs: Vec<f32>,
    values: Vec<f32>,
    rewards: Vec<f32>,
    done: Vec<bool>,
}

impl Ppo {
    pub fn new(obs_dim: usize, goal_dim: usize, kind: &ActionKind, settings: &PpoConfig) -> Self {
        let net = ActorCritic::new(obs_dim, goal_dim, kind, settings);
        // The project's one Adam (CleanRL's eps is 1e-5, libtorch's and this one's 1e-8).
        let optimizer =
            Adam::new(&net.vs, settings.learning_rate).expect("Adam over the actor-critic");
        let n = settings.steps_per_update;
        Ppo {
            net,
            settings: settings.clone(),
            optimizer,
            action_dim: kind.stored_dim(),
            inputs: Vec::with_capacity(n * (obs_dim + goal_dim)),
            actions: Vec::with_capacity(n * kind.stored_dim()),
            log_probs: Vec::with_capacity(n),
            values: Vec::with_capacity(n),
            rewards: Vec::with_capacity(n),
            done: Vec::with_capacity(n),
        }
    }

    /// Records one transition: the state and goal acted in, the action, what [`ActorCritic::act`]
    /// returned for it, the reward that followed, and whether the episode ended there.
    #[allow(clippy::too_many_arguments)]
    pub fn record(
        &mut self,
        obs: &[f32],
        goal: &[f32],
        action: &[f32],
        log_prob: f32,
        value: f32,
        reward: f32,
        done: bool,
    ) {
        self.inputs.extend_from_slice(obs);
        self.inputs.extend_from_slice(goal);
        self.actions.extend_from_slice(action);
        self.log_probs.push(log_prob);
        self.values.push(value);
        self.rewards.push(reward);
        self.done.push(done);
    }

    /// True once `steps_per_update` transitions are in.
    pub fn ready(&self) -> bool {
        self.rewards.len() >= self.settings.steps_per_update
    }

    /// The update: advantages by GAE (bootstrapping the unfinished episode with
    /// `last_value`), then `epochs` passes over shuffled minibatches; the buffer is emptied.
    pub fn update(&mut self, last_value: f32, rng: &mut impl Rng) -> UpdateStats {
        let s = &self.settings;
        let n = self.rewards.len();
        let (advantages, returns) = gae(
            &self.rewards,
            &self.values,
            &self.done,
            last_value,
            s.gamma as f32,
            s.gae_lambda as f32,
        );
        let width = self.inputs.len() / n.max(1);
        let inputs = Tensor::from_slice(&self.inputs).view([n as i64, width as i64]);
        let actions = Tensor::from_slice(&self.actions).view([n as i64, self.action_dim as i64]);
        let actions = if self.action_dim == 1 {
            actions.view([n as i64])
        } else {
            actions
        };
        let old_log_probs = Tensor::from_slice(&self.log_probs);
        let advantages = Tensor::from_slice(&advantages);
        let returns = Tensor::from_slice(&returns);
        let minibatch = (n / s.minibatches.max(1)).max(1);
        let mut order: Vec<i64> = (0..n as i64).collect();
        let mut stats = UpdateStats::default();
        for _ in 0..s.epochs {
            shuffle(&mut order, rng);
            let (mut clipped, mut seen) = (0.0, 0usize);
            for chunk in order.chunks(minibatch) {
                let index = Tensor::from_slice(chunk);
                let input = inputs.index_select(0, &index);
                let (log_p, entropy) = self
                    .net
                    .log_prob_entropy(&input, &actions.index_select(0, &index));
                let ratio = (log_p - old_log_probs.index_select(0, &index)).exp();
                let adv = advantages.index_select(0, &index);
                let adv = (&adv - adv.mean(Kind::Float)) / (adv.std(true) + 1e-8);
                let policy_loss = clipped_surrogate(&ratio, &adv, s.clip);
                let value = self.net.value(&input);
                let value_loss = (value - returns.index_select(0, &index))
                    .square()
                    .mean(Kind::Float)
                    * 0.5;
                let entropy = entropy.mean(Kind::Float);
                let loss = &policy_loss - &entropy * s.entropy_coef + &value_loss * s.value_coef;
                self.optimizer
                    .backward_step_clip_norm(&loss, s.max_grad_norm);
                stats.policy_loss = policy_loss.double_value(&[]);
                stats.value_loss = value_loss.double_value(&[]);
                stats.entropy = entropy.double_value(&[]);
                clipped += ((ratio - 1.0).abs().gt(s.clip))
                    .to_kind(Kind::Float)
                    .sum(Kind::Float)
                    .double_value(&[]);
                seen += chunk.len();
            }
            stats.clip_fraction = clipped / seen.max(1) as f64;
        }
        self.inputs.clear();
        self.actions.clear();
        self.log_probs.clear();
        self.values.clear();
        self.rewards.clear();
        self.done.clear();
        stats
    }
}

fn shuffle(order: &mut [i64], rng: &mut impl Rng) {
    for i in (1..order.len()).rev() {
        order.swap(i, rng.gen_range(0..=i));
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn gae_matches_a_hand_computed_sequence_and_stops_at_episode_ends() {
        // gamma 0.9, lambda 0.5. Steps 0-1 are one episode (it ends after step 1), step 2
        // starts the next, which goes on past the buffer (bootstrapped with V = 4).
        let rewards = [1.0, 2.0, 3.0];
        let values = [0.5, 1.0, 2.0];
        let done = [false, true, false];
        let (adv, ret) = gae(&rewards, &values, &done, 4.0, 0.9, 0.5);
        // delta_2 = 3 + 0.9 * 4 - 2 = 4.6; A_2 = 4.6.
        // delta_1 = 2 + 0 - 1 = 1; A_1 = 1 (the episode ended: nothing from step 2).
        // delta_0 = 1 + 0.9 * 1 - 0.5 = 1.4; A_0 = 1.4 + 0.9 * 0.5 * 1 = 1.85.
        let want = [1.85, 1.0, 4.6];
        for (a, w) in adv.iter().zip(want) {
            assert!((a - w).abs() < 1e-6, "{adv:?}");
        }
        assert!(
            ret.iter()
                .zip([2.35, 2.0, 6.6])
                .all(|(r, w)| (r - w).abs() < 1e-6),
            "{ret:?}"
        );
    }

    #[test]
    fn the_surrogate_is_clipped_only_where_clipping_lowers_the_objective() {
        let ratio = Tensor::from_slice(&[0.7f32, 1.1, 1.3, 1.3, 0.7]);
        let adv = Tensor::from_slice(&[1.0f32, 1.0, 1.0, -1.0, -1.0]);
        // Per sample, max(-A r, -A clamp(r, 0.8, 1.2)):
        // A = 1: r 0.7 -> max(-0.7, -0.8) = -0.7 (no gain from a ratio pushed down: unclipped);
        //        r 1.1 -> -1.1 (inside the range); r 1.3 -> max(-1.3, -1.2) = -1.2 (clipped).
        // A = -1: r 1.3 -> max(1.3, 1.2) = 1.3 (unclipped); r 0.7 -> max(0.7, 0.8) = 0.8.
        let loss = clipped_surrogate(&ratio, &adv, 0.2).double_value(&[]);
        let want = (-0.7 - 1.1 - 1.2 + 1.3 + 0.8) / 5.0;
        assert!((loss - want).abs() < 1e-6, "{loss} against {want}");
        // At the boundary itself the two branches agree.
        let edge = clipped_surrogate(
            &Tensor::from_slice(&[1.2f32]),
            &Tensor::from_slice(&[1.0f32]),
            0.2,
        );
        assert!((edge.double_value(&[]) + 1.2).abs() < 1e-6);
    }

    #[test]
    fn log_probabilities_of_acted_actions_match_the_batched_ones() {
        let mut rng = rand::rngs::mock::StepRng::new(7, 0x9e37_79b9_7f4a_7c15);
        for kind in [
            ActionKind::Discrete { n: 9 },
            ActionKind::Continuous {
                low: vec![0.3, -0.45],
                high: vec![0.7, 0.45],
            },
        ] {
            let net =
                crate::seeded_init(3, || ActorCritic::new(2, 2, &kind, &PpoConfig::default()));
            let (obs, goal) = ([0.1f32, -0.2], [0.3f32, 0.4]);
            let mut action = vec![0.0f32; kind.stored_dim()];
            let (log_p, value) = net.act(&obs, &goal, false, &mut rng, &mut action);
            let input = Tensor::from_slice(&[obs[0], obs[1], goal[0], goal[1]]).view([1, 4]);
            let actions = Tensor::from_slice(&action).view([1, kind.stored_dim() as i64]);
            let actions = if kind.stored_dim() == 1 {
                actions.view([1])
            } else {
                actions
            };
            let (batched, entropy) = net.log_prob_entropy(&input, &actions);
            assert!(
                (batched.double_value(&[0]) - log_p as f64).abs() < 1e-4,
                "{kind:?}"
            );
            assert!(entropy.double_value(&[0]) > 0.0);
            assert!((net.value(&input).double_value(&[0]) - value as f64).abs() < 1e-6);
        }
    }
}
