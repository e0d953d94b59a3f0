//! The goal selector f(s, g): a score that is higher the closer state `s` is to goal `g`,
//! learned only from comparisons "which of these two states is closer?" (Bradley-Terry).
//!
//! It never needs to be a calibrated distance: HUGE only uses it to rank frontier states and
//! samples the commanded goal from softmax(f).

use crate::adam::Adam;
use crate::net::{state_goal_input, HostTensor, Mlp, NetConfig};
use rand::Rng;
use std::collections::VecDeque;
use tch::nn::{self, Module};
use tch::{Kind, Tensor};

pub struct GoalSelector {
    pub vs: nn::VarStore,
    net: Mlp,
    pub obs_dim: usize,
    pub goal_dim: usize,
    /// Scoring's goal rows and input, kept between calls.
    goals: Vec<f32>,
    input: HostTensor,
}

impl GoalSelector {
    pub fn new(obs_dim: usize, goal_dim: usize, config: &NetConfig) -> Self {
        let vs = nn::VarStore::new(crate::device());
        let net = Mlp::new(&vs.root(), (obs_dim + goal_dim) as i64, 1, config);
        GoalSelector {
            vs,
            net,
            obs_dim,
            goal_dim,
            goals: Vec::new(),
            input: HostTensor::default(),
        }
    }

    /// Scores `[batch]` of a state-goal input.
    pub fn forward(&self, input: &Tensor) -> Tensor {
        self.net
            .forward(&input.to_device(self.vs.device()))
            .squeeze_dim(-1)
    }

    /// Scores each of `states` (row-major, `n x obs_dim`) against one goal, into `out`.
    pub fn score_into(&mut self, states: &[f32], goal: &[f32], out: &mut Vec<f32>) {
        let n = states.len() / self.obs_dim;
        self.goals.clear();
        for _ in 0..n {
            self.goals.extend_from_slice(goal);
        }
        out.resize(n, 0.0);
        let input = state_goal_input(
            states,
            &self.goals,
            self.obs_dim,
            self.goal_dim,
            &mut self.input,
        );
        tch::no_grad(|| {
            let scores = self
                .net
                .forward(&input.to_device(self.vs.device()))
                .squeeze_dim(-1);
            scores.to_device(tch::Device::Cpu).copy_data(out, n);
        });
    }
}

/// The Bradley-Terry loss: `P(left closer) = sigmoid(f_left - f_right)`, written as the
/// two-way cross-entropy over the scores `[f_left, f_right]` (as in the paper).
pub fn bradley_terry_loss(
    score_left: &Tensor,
    score_right: &Tensor,
    left_closer: &Tensor,
) -> Tensor {
    let logits = Tensor::stack(&[score_left, score_right], 1);
    // Class 0 = left is closer, class 1 = right is closer.
    let target = (left_closer.to_kind(Kind::Int64) * -1 + 1).to_device(logits.device());
    logits.log_softmax(-1, Kind::Float).nll_loss(&target)
}

/// One answered comparison, in the shape the trainer stores.
#[derive(Clone, Debug, PartialEq)]
pub struct Comparison {
    pub left: Vec<f32>,
    pub right: Vec<f32>,
    pub goal: Vec<f32>,
    pub left_closer: bool,
}

#[derive(Clone, Debug)]
pub struct SelectorSettings {
    pub learning_rate: f64,
    pub batch_size: usize,
    pub steps_per_round: usize,
    pub max_grad_norm: f64,
    /// Ring-buffer size of stored comparisons (paper: 1000).
    pub capacity: usize,
    /// Share of comparisons held out to measure accuracy (paper: 0.2).
    pub validation_fraction: f64,
}

/// Result of one training round.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct RoundStats {
    pub loss: f32,
    /// Accuracy on held-out comparisons; `None` until there are some.
    pub validation_accuracy: Option<f32>,
}

/// The goal selector, its optimiser and the comparisons it learns from.
pub struct SelectorTrainer {
    pub selector: GoalSelector,
    optimizer: Adam,
    settings: SelectorSettings,
    train: VecDeque<Comparison>,
    validation: VecDeque<Comparison>,
    /// A step's minibatch, kept between steps: left rows then right rows, their goals, and
    /// whether the left one is closer.
    pairs: PairBatch,
    picks: Vec<usize>,
    pub rounds: u64,
}

/// Comparisons as one network input: the left states' rows, then the right states' rows
/// (one forward for both sides), each beside its goal.
#[derive(Default)]
struct PairBatch {
    states: Vec<f32>,
    goals: Vec<f32>,
    input: HostTensor,
    left_closer: HostTensor,
}

impl PairBatch {
    /// Scores `[2 n]` of the `n` comparisons (left ones first) and the labels `[n]`.
    fn scores<'a>(
        &mut self,
        selector: &GoalSelector,
        comparisons: impl Iterator<Item = &'a Comparison> + Clone,
    ) -> (Tensor, &Tensor) {
        self.states.clear();
        self.goals.clear();
        for side in [Side::Left, Side::Right] {
            for c in comparisons.clone() {
                self.states.extend_from_slice(match side {
                    Side::Left => &c.left,
                    Side::Right => &c.right,
                });
                self.goals.extend_from_slice(&c.goal);
            }
        }
        let s = selector;
        let input = state_goal_input(
            &self.states,
            &self.goals,
            s.obs_dim,
            s.goal_dim,
            &mut self.input,
        );
        let n = (self.states.len() / s.obs_dim / 2) as i64;
        let labels = self.left_closer.fill::<i64>(&[n], |labels| {
            for (label, c) in labels.iter_mut().zip(comparisons) {
                *label = c.left_closer as i64;
            }
        });
        (s.forward(input), labels)
    }
}

#[derive(Clone, Copy)]
enum Side {
    Left,
    Right,
}

impl SelectorTrainer {
    pub fn new(selector: GoalSelector, settings: SelectorSettings) -> anyhow::Result<Self> {
        let optimizer = Adam::new(&selector.vs, settings.learning_rate)?;
        Ok(SelectorTrainer {
            selector,
            optimizer,
            settings,
            train: VecDeque::new(),
            validation: VecDeque::new(),
            pairs: PairBatch::default(),
            picks: Vec::new(),
            rounds: 0,
        })
    }

    /// Stores a comparison in the training or the validation set (chosen at random, once).
    /// Comparisons held (training and validation).
    pub fn len(&self) -> usize {
        self.train.len() + self.validation.len()
    }

    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    pub fn add(&mut self, comparison: Comparison, rng: &mut impl Rng) {
        let held_out = rng.gen_bool(self.settings.validation_fraction.clamp(0.0, 1.0));
        let (set, cap) = if held_out {
            (
                &mut self.validation,
                ((self.settings.capacity as f64 * self.settings.validation_fraction).ceil()
                    as usize)
                    .max(1),
            )
        } else {
            (&mut self.train, self.settings.capacity)
        };
        if set.len() >= cap {
            set.pop_front();
        }
        set.push_back(comparison);
    }

    pub fn comparisons(&self) -> usize {
        self.train.len() + self.validation.len()
    }

    /// `steps_per_round` Adam steps on random minibatches of the training comparisons.
    pub fn train_round(&mut self, rng: &mut impl Rng) -> RoundStats {
        self.train_round_with(rng, || {})
    }

    /// As [`SelectorTrainer::train_round`], calling `between` after every step (an actor
    /// keeps its heartbeat going through a long round).
    pub fn train_round_with(
        &mut self,
        rng: &mut impl Rng,
        mut between: impl FnMut(),
    ) -> RoundStats {
        if self.train.is_empty() {
            return RoundStats {
                loss: f32::NAN,
                validation_accuracy: self.validation_accuracy(),
            };
        }
        let mut loss_sum = 0.0;
        for _ in 0..self.settings.steps_per_round {
            let train = &self.train;
            self.picks.clear();
            self.picks
                .extend((0..self.settings.batch_size).map(|_| rng.gen_range(0..train.len())));
            let minibatch = self.picks.iter().map(|&i| &train[i]);
            let (scores, left_closer) = self.pairs.scores(&self.selector, minibatch);
            let loss = pair_loss(&scores, left_closer, self.picks.len() as i64);
            self.optimizer
                .backward_step_clip_norm(&loss, self.settings.max_grad_norm);
            loss_sum += loss.double_value(&[]);
            between();
        }
        self.rounds += 1;
        RoundStats {
            loss: (loss_sum / self.settings.steps_per_round.max(1) as f64) as f32,
            validation_accuracy: self.validation_accuracy(),
        }
    }

    /// Share of held-out comparisons the selector orders the same way as the labeller.
    pub fn validation_accuracy(&self) -> Option<f32> {
        if self.validation.is_empty() {
            return None;
        }
        let correct = tch::no_grad(|| {
            let mut pairs = PairBatch::default();
            let (scores, _) = pairs.scores(&self.selector, self.validation.iter());
            let n = self.validation.len() as i64;
            let says_left = scores.narrow(0, 0, n).gt_tensor(&scores.narrow(0, n, n));
            let says_left: Vec<bool> =
                Vec::try_from(says_left.to_device(tch::Device::Cpu)).unwrap_or_default();
            says_left
                .iter()
                .zip(&self.validation)
                .filter(|(l, c)| **l == c.left_closer)
                .count()
        });
        Some(correct as f32 / self.validation.len() as f32)
    }
}

/// The Bradley-Terry loss of scores `[2 n]` (left ones first) against `[n]` labels.
fn pair_loss(scores: &Tensor, left_closer: &Tensor, n: i64) -> Tensor {
    bradley_terry_loss(
        &scores.narrow(0, 0, n),
        &scores.narrow(0, n, n),
        left_closer,
    )
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;
    use tch::Device;

    #[test]
    fn the_bradley_terry_gradient_raises_the_preferred_score_and_lowers_the_other() {
        let left = Tensor::from_slice(&[0.3f32]).set_requires_grad(true);
        let right = Tensor::from_slice(&[0.5f32]).set_requires_grad(true);
        let loss = bradley_terry_loss(&left, &right, &Tensor::from_slice(&[1i64]));
        loss.backward();
        // Gradient descent moves against the gradient: the preferred (left) score must go up.
        assert!(left.grad().double_value(&[0]) < 0.0);
        assert!(right.grad().double_value(&[0]) > 0.0);
        // And the loss is -log sigmoid(f_left - f_right).
        let expected = -(1.0 / (1.0 + (0.2f64).exp())).ln();
        assert!((loss.double_value(&[]) - expected).abs() < 1e-5);
        let _ = Device::Cpu;
    }

    #[test]
    fn the_selector_learns_to_rank_points_by_distance_from_comparisons() {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(0);
        let selector = crate::seeded_init(0, || {
            GoalSelector::new(
                2,
                2,
                &NetConfig {
                    hidden: vec![64, 64],
                    fourier: false,
                },
            )
        });
        let settings = SelectorSettings {
            learning_rate: 1e-3,
            batch_size: 64,
            steps_per_round: 300,
            max_grad_norm: 5.0,
            capacity: 1000,
            validation_fraction: 0.2,
        };
        let mut trainer = SelectorTrainer::new(selector, settings).unwrap();
        let goal = vec![0.5f32, 0.5];
        let dist = |p: &[f32]| ((p[0] - goal[0]).powi(2) + (p[1] - goal[1]).powi(2)).sqrt();
        for _ in 0..400 {
            let left = vec![rng.gen_range(-1.0..1.0), rng.gen_range(-1.0..1.0)];
            let right = vec![rng.gen_range(-1.0..1.0), rng.gen_range(-1.0..1.0)];
            let left_closer = dist(&left) < dist(&right);
            trainer.add(
                Comparison {
                    left,
                    right,
                    goal: goal.clone(),
                    left_closer,
                },
                &mut rng,
            );
        }
        let before = trainer.validation_accuracy().unwrap();
        let stats = trainer.train_round(&mut rng);
        let after = stats.validation_accuracy.unwrap();
        assert!(after > 0.85, "held-out accuracy {before} -> {after}");
        let mut scores = Vec::new();
        trainer
            .selector
            .score_into(&[0.5, 0.5, -0.9, -0.9], &goal, &mut scores);
        assert!(
            scores[0] > scores[1],
            "the goal itself must outscore a far corner: {scores:?}"
        );
    }
}
