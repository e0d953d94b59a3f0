//! The multilayer perceptron behind the policy and the goal selector.

use serde::{Deserialize, Serialize};
use tch::nn::{self, Module};
use tch::Tensor;

/// Shape of a network, as written in the config.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct NetConfig {
    /// Hidden layer widths; the paper uses (400, 600, 600, 300).
    pub hidden: Vec<i64>,
    /// A trainable Fourier-feature first layer of width `40 * input` (paper, Appendix F.1).
    pub fourier: bool,
}

/// Width multiplier of the Fourier-feature layer (paper F.1: "40 times the input dimension").
pub const FOURIER_WIDTH_PER_INPUT: i64 = 40;

/// `sin(pi * (W x + b))` with `W ~ N(0, (0.5 / in)^2)` and `b ~ U(-1, 1)`, trainable.
///
/// Fourier features let a small MLP fit the abrupt changes of these landscapes (the two sides
/// of a wall are close in space and far in distance-to-goal).
#[derive(Debug)]
pub struct FourierFeatures {
    pub weight: Tensor,
    pub bias: Tensor,
}

impl FourierFeatures {
    pub fn new(path: nn::Path, input: i64) -> Self {
        let out = FOURIER_WIDTH_PER_INPUT * input;
        let std = 0.5 / input as f64;
        let weight = path.var(
            "weight",
            &[out, input],
            nn::Init::Randn {
                mean: 0.0,
                stdev: std,
            },
        );
        let bias = path.var("bias", &[out], nn::Init::Uniform { lo: -1.0, up: 1.0 });
        FourierFeatures { weight, bias }
    }
}

impl Module for FourierFeatures {
    fn forward(&self, x: &Tensor) -> Tensor {
        (x.linear(&self.weight, Some(&self.bias)) * std::f64::consts::PI).sin()
    }
}

/// ReLU MLP with orthogonal initialisation, optionally after a Fourier-feature layer.
#[derive(Debug)]
pub struct Mlp {
    fourier: Option<FourierFeatures>,
    layers: Vec<nn::Linear>,
}

impl Mlp {
    pub fn new(path: &nn::Path, input: i64, output: i64, config: &NetConfig) -> Self {
        let fourier = config
            .fourier
            .then(|| FourierFeatures::new(path / "fourier", input));
        let mut width = if config.fourier {
            FOURIER_WIDTH_PER_INPUT * input
        } else {
            input
        };
        let mut layers = Vec::with_capacity(config.hidden.len() + 1);
        let sizes = config.hidden.iter().copied().chain(std::iter::once(output));
        for (i, next) in sizes.enumerate() {
            // Orthogonal, gain 1, zero bias: the original's init for every linear layer.
            let linear_config = nn::LinearConfig {
                ws_init: nn::Init::Orthogonal { gain: 1.0 },
                bs_init: Some(nn::Init::Const(0.0)),
                bias: true,
            };
            layers.push(nn::linear(
                path / format!("layer{i}"),
                width,
                next,
                linear_config,
            ));
            width = next;
        }
        Mlp { fourier, layers }
    }
}

impl Module for Mlp {
    fn forward(&self, x: &Tensor) -> Tensor {
        let mut h = match &self.fourier {
            Some(f) => f.forward(x),
            None => x.shallow_clone(),
        };
        let last = self.layers.len() - 1;
        for (i, layer) in self.layers.iter().enumerate() {
            h = layer.forward(&h);
            if i < last {
                h = h.relu();
            }
        }
        h
    }
}

/// A CPU tensor kept between steps and rewritten in place, so that a training step's inputs
/// cost no tensor allocation (a new tensor only when the shape or the element type changes).
///
/// Rewriting changes every handle to the tensor: a graph built on the old contents must be
/// finished (its backward run, or only its value read) before the next fill.
#[derive(Default)]
pub struct HostTensor {
    tensor: Option<Tensor>,
    shape: Vec<i64>,
}

impl HostTensor {
    /// Shapes the tensor as `shape` of `T` and lets `fill` write every element.
    pub fn fill<T: tch::kind::Element>(
        &mut self,
        shape: &[i64],
        fill: impl FnOnce(&mut [T]),
    ) -> &Tensor {
        let reusable = matches!(&self.tensor, Some(t) if t.kind() == T::KIND)
            && self.shape.as_slice() == shape;
        if !reusable {
            self.tensor = Some(Tensor::empty(shape, (T::KIND, tch::Device::Cpu)));
            self.shape.clear();
            self.shape.extend_from_slice(shape);
        }
        let tensor = self.tensor.as_ref().expect("shaped just above");
        // SAFETY: the tensor was created here, contiguous on the CPU, with elements of `T`
        // (T::KIND), `numel` of them; no other code writes it, and none reads it while
        // `fill` runs (see the type's doc).
        let data =
            unsafe { std::slice::from_raw_parts_mut(tensor.data_ptr() as *mut T, tensor.numel()) };
        fill(data);
        tensor
    }
}

/// State and goal rows side by side, `[batch, obs + goal]`, written into `into`.
pub fn state_goal_input<'a>(
    states: &[f32],
    goals: &[f32],
    obs_dim: usize,
    goal_dim: usize,
    into: &'a mut HostTensor,
) -> &'a Tensor {
    let batch = states.len() / obs_dim;
    debug_assert_eq!(goals.len(), batch * goal_dim);
    let width = obs_dim + goal_dim;
    into.fill::<f32>(&[batch as i64, width as i64], |rows| {
        for ((row, state), goal) in rows
            .chunks_exact_mut(width)
            .zip(states.chunks_exact(obs_dim))
            .zip(goals.chunks_exact(goal_dim))
        {
            row[..obs_dim].copy_from_slice(state);
            row[obs_dim..].copy_from_slice(goal);
        }
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use tch::{Device, Kind};

    #[test]
    fn fourier_weights_have_the_configured_spread_and_biases_lie_in_minus_one_to_one() {
        let vs = nn::VarStore::new(Device::Cpu);
        let input = 4;
        let f = crate::seeded_init(0, || FourierFeatures::new(vs.root() / "f", input));
        assert_eq!(
            f.weight.size(),
            vec![FOURIER_WIDTH_PER_INPUT * input, input]
        );
        let std = f.weight.std(true).double_value(&[]);
        let expected = 0.5 / input as f64;
        assert!(
            (std - expected).abs() < 0.15 * expected,
            "std {std}, expected {expected}"
        );
        let mean = f.weight.mean(Kind::Float).double_value(&[]);
        assert!(mean.abs() < 0.2 * expected, "mean {mean}");
        assert!(f.bias.min().double_value(&[]) >= -1.0);
        assert!(f.bias.max().double_value(&[]) <= 1.0);
        // Uniform(-1, 1) has std 1/sqrt(3) ~ 0.577.
        let bias_std = f.bias.std(true).double_value(&[]);
        assert!((bias_std - 0.577).abs() < 0.1, "bias std {bias_std}");
    }

    #[test]
    fn fourier_features_are_sines_of_the_affine_map() {
        let vs = nn::VarStore::new(Device::Cpu);
        let f = crate::seeded_init(1, || FourierFeatures::new(vs.root() / "f", 2));
        let x = Tensor::from_slice(&[0.3f32, -0.2]).view([1, 2]);
        let y = f.forward(&x);
        let manual = ((x.matmul(&f.weight.tr()) + &f.bias) * std::f64::consts::PI).sin();
        assert!(y.allclose(&manual, 1e-6, 1e-6, false));
        assert!(y.abs().max().double_value(&[]) <= 1.0);
    }

    #[test]
    fn a_state_goal_input_puts_each_state_beside_its_goal_and_reuses_its_tensor() {
        let mut buffer = HostTensor::default();
        let first = state_goal_input(&[1., 2., 3., 4.], &[5., 6.], 2, 1, &mut buffer);
        assert_eq!(first.size(), vec![2, 3]);
        let rows: Vec<f32> = Vec::try_from(first.view([-1])).unwrap();
        assert_eq!(rows, vec![1., 2., 5., 3., 4., 6.]);
        let address = first.data_ptr();
        let again = state_goal_input(&[7., 8., 9., 10.], &[11., 12.], 2, 1, &mut buffer);
        assert_eq!(
            again.data_ptr(),
            address,
            "the same shape reuses the tensor"
        );
        let rows: Vec<f32> = Vec::try_from(again.view([-1])).unwrap();
        assert_eq!(rows, vec![7., 8., 11., 9., 10., 12.]);
    }

    #[test]
    fn the_mlp_maps_inputs_to_the_requested_output_width() {
        let vs = nn::VarStore::new(Device::Cpu);
        let config = NetConfig {
            hidden: vec![16, 8],
            fourier: true,
        };
        let mlp = Mlp::new(&vs.root(), 3, 5, &config);
        let out = mlp.forward(&Tensor::zeros([7, 3], (Kind::Float, Device::Cpu)));
        assert_eq!(out.size(), vec![7, 5]);
    }
}
