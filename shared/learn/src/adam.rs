//! Adam with gradient-norm clipping, in one pass over the parameters.
//!
//! The same arithmetic as libtorch's `torch::optim::Adam` (what tch's `nn::Adam` wraps) after
//! tch's `clip_grad_norm`, but fused: libtorch runs about ten element-wise kernels per
//! parameter tensor (norm, clip, two for each moment, sqrt, div, add, addcdiv), each a pass
//! over memory and two of them allocating a fresh temporary, plus a dispatch each. A profile
//! of the paper's policy update put about a third of its time there (BENCHMARKS.md,
//! Learning). Here: one read of the gradients for their norm, then one pass that updates the
//! moments and the parameter of each element together, with no allocation.

use tch::nn::{self, OptimizerConfig};
use tch::{Device, Kind, Tensor};

/// Adam's defaults, as in libtorch and the paper's PyTorch code.
const BETA1: f64 = 0.9;
const BETA2: f64 = 0.999;
const EPS: f64 = 1e-8;

/// Adam over the trainable variables of a [`nn::VarStore`]; see the module doc.
pub struct Adam {
    learning_rate: f64,
    /// Where the moments live; on a GPU libtorch's own Adam does the step (the fused pass
    /// reads host memory).
    state: State,
}

enum State {
    Host(HostAdam),
    Device(nn::Optimizer),
}

struct HostAdam {
    params: Vec<Tensor>,
    /// First and second moments, one vector per parameter tensor.
    exp_avg: Vec<Vec<f32>>,
    exp_avg_sq: Vec<Vec<f32>>,
    step: i32,
    /// The current gradients' handles, refilled each step.
    grads: Vec<Tensor>,
    /// libtorch's own optimizer object, only to release the gradients before a backward
    /// (tch has no other way to set a gradient to none). Released gradients are taken over
    /// by the next backward instead of accumulated into: no zeroing pass, no add pass.
    releaser: tch::COptimizer,
}

impl Adam {
    pub fn new(vs: &nn::VarStore, learning_rate: f64) -> anyhow::Result<Self> {
        let state = if vs.device() == Device::Cpu {
            let params = vs.trainable_variables();
            let mut releaser = tch::COptimizer::sgd(0.0, 0.0, 0.0, 0.0, false)?;
            for p in &params {
                anyhow::ensure!(
                    p.kind() == Kind::Float,
                    "Adam: a parameter of {:?}",
                    p.kind()
                );
                releaser.add_parameters(p, 0)?;
            }
            let zeros = |p: &Tensor| vec![0f32; p.numel()];
            State::Host(HostAdam {
                exp_avg: params.iter().map(zeros).collect(),
                exp_avg_sq: params.iter().map(zeros).collect(),
                grads: Vec::with_capacity(params.len()),
                params,
                step: 0,
                releaser,
            })
        } else {
            State::Device(nn::Adam::default().build(vs, learning_rate)?)
        };
        Ok(Adam {
            learning_rate,
            state,
        })
    }

    /// Gradients of `loss`, clipped to a global L2 norm of at most `max_norm`, then one Adam
    /// step.
    pub fn backward_step_clip_norm(&mut self, loss: &Tensor, max_norm: f64) {
        match &mut self.state {
            State::Device(optimizer) => optimizer.backward_step_clip_norm(loss, max_norm),
            State::Host(adam) => {
                adam.releaser.zero_grad().expect("releasing the gradients");
                loss.backward();
                adam.step(self.learning_rate, max_norm);
            }
        }
    }
}

/// One parameter tensor's slices for the fused pass.
struct Slot<'a> {
    param: &'a mut [f32],
    grad: &'a [f32],
    exp_avg: &'a mut [f32],
    exp_avg_sq: &'a mut [f32],
}

/// The scalars of one step, the same for every element.
#[derive(Clone, Copy)]
struct StepScalars {
    clip: f32,
    beta1: f32,
    one_minus_beta1: f32,
    beta2: f32,
    one_minus_beta2: f32,
    bias_correction2_sqrt: f32,
    eps: f32,
    minus_step_size: f32,
}

impl HostAdam {
    fn step(&mut self, learning_rate: f64, max_norm: f64) {
        self.step += 1;
        // The gradients' handles, into a vector kept between steps (the backward made new
        // gradient tensors).
        self.grads.clear();
        self.grads.extend(self.params.iter().map(Tensor::grad));
        for (p, g) in self.params.iter().zip(&self.grads) {
            assert!(
                !g.defined() || (p.is_contiguous() && g.is_contiguous() && g.kind() == Kind::Float),
                "Adam: parameters and gradients must be contiguous f32"
            );
        }
        // tch's clip_grad_norm: the norm of all gradients as one vector, a factor only when
        // it exceeds the bound.
        let total_norm = self
            .grads
            .iter()
            .zip(&self.exp_avg)
            .filter(|(g, _)| g.defined())
            // SAFETY: a contiguous f32 gradient (checked above) of its parameter's length.
            .map(|(g, m)| sum_of_squares(unsafe { host_elements(g, m.len()) }))
            .sum::<f64>()
            .sqrt();
        let clip_coef = max_norm / (total_norm + 1e-6);
        let step = self.step;
        let bias_correction1 = 1.0 - BETA1.powi(step);
        let bias_correction2 = 1.0 - BETA2.powi(step);
        let scalars = StepScalars {
            clip: if clip_coef < 1.0 {
                clip_coef as f32
            } else {
                1.0
            },
            beta1: BETA1 as f32,
            one_minus_beta1: (1.0 - BETA1) as f32,
            beta2: BETA2 as f32,
            one_minus_beta2: (1.0 - BETA2) as f32,
            bias_correction2_sqrt: bias_correction2.sqrt() as f32,
            eps: EPS as f32,
            minus_step_size: (-learning_rate / bias_correction1) as f32,
        };
        // On the calling thread only (the actors run libtorch on one thread anyway): a thread
        // of our own would compete for a core with libtorch's OpenMP workers, which spin a
        // while after each parallel kernel, on a machine of 2 cores.
        for (((p, g), m), v) in self
            .params
            .iter()
            .zip(&self.grads)
            .zip(&mut self.exp_avg)
            .zip(&mut self.exp_avg_sq)
        {
            if !g.defined() {
                continue; // not in the loss's graph: libtorch's Adam skips it too
            }
            // SAFETY: contiguous f32 tensors (checked above) of `m.len()` elements (a gradient
            // has its parameter's layout); nothing else touches them while the slices live (no
            // graph is being built or run), and a gradient is never its own parameter.
            let slot = unsafe {
                Slot {
                    param: host_elements_mut(p, m.len()),
                    grad: host_elements(g, m.len()),
                    exp_avg: m,
                    exp_avg_sq: v,
                }
            };
            update(slot, scalars);
        }
    }
}

/// The elements of a contiguous f32 CPU tensor of `len` elements.
///
/// # Safety
/// `tensor` must be such a tensor, and nothing may write it while the slice lives.
unsafe fn host_elements(tensor: &Tensor, len: usize) -> &[f32] {
    std::slice::from_raw_parts(tensor.data_ptr() as *const f32, len)
}

/// As [`host_elements`], writable.
///
/// # Safety
/// As [`host_elements`], and nothing else may read it either while the slice lives.
#[allow(clippy::mut_from_ref)] // the tensor's memory is libtorch's, not the handle's
unsafe fn host_elements_mut(tensor: &Tensor, len: usize) -> &mut [f32] {
    std::slice::from_raw_parts_mut(tensor.data_ptr() as *mut f32, len)
}

/// Sum of `x^2` in f64, over independent lanes so that it vectorizes (one running sum would
/// wait on each addition).
fn sum_of_squares(values: &[f32]) -> f64 {
    #[cfg(target_arch = "x86_64")]
    if std::arch::is_x86_feature_detected!("avx2") {
        // SAFETY: this CPU has AVX2 (checked just above).
        return unsafe { sum_of_squares_avx2(values) };
    }
    sum_of_squares_portable(values)
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
unsafe fn sum_of_squares_avx2(values: &[f32]) -> f64 {
    sum_of_squares_portable(values)
}

#[inline(always)]
fn sum_of_squares_portable(values: &[f32]) -> f64 {
    const LANES: usize = 16;
    let mut lanes = [0f64; LANES];
    let chunks = values.chunks_exact(LANES);
    let rest = chunks.remainder();
    for chunk in chunks {
        for (lane, x) in lanes.iter_mut().zip(chunk) {
            *lane += (*x as f64) * (*x as f64);
        }
    }
    lanes.iter().sum::<f64>() + rest.iter().map(|x| (*x as f64) * (*x as f64)).sum::<f64>()
}

/// libtorch's Adam step for each element, in its order of operations (f32, as its kernels):
/// `m = m b1 + (1 - b1) g`, `v = v b2 + (1 - b2) g g`,
/// `p = p - step_size m / (sqrt(v) / sqrt(bias_correction2) + eps)`, with `g` clipped first.
/// Built for AVX2 where the CPU has it: twice the lanes of the baseline target's SSE2, the
/// same results (Rust fuses no multiply-add unless asked).
fn update(slot: Slot<'_>, s: StepScalars) {
    #[cfg(target_arch = "x86_64")]
    if std::arch::is_x86_feature_detected!("avx2") {
        // SAFETY: this CPU has AVX2 (checked just above).
        return unsafe { update_avx2(slot, s) };
    }
    update_portable(slot, s)
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
unsafe fn update_avx2(slot: Slot<'_>, s: StepScalars) {
    update_portable(slot, s)
}

#[inline(always)]
fn update_portable(slot: Slot<'_>, s: StepScalars) {
    let n = slot.param.len();
    // Equal lengths up front, so that the loop has no bounds checks and vectorizes.
    let (param, grad) = (slot.param, &slot.grad[..n]);
    let (exp_avg, exp_avg_sq) = (&mut slot.exp_avg[..n], &mut slot.exp_avg_sq[..n]);
    for i in 0..n {
        let g = grad[i] * s.clip;
        let m = exp_avg[i] * s.beta1 + s.one_minus_beta1 * g;
        let v = exp_avg_sq[i] * s.beta2 + s.one_minus_beta2 * g * g;
        exp_avg[i] = m;
        exp_avg_sq[i] = v;
        param[i] += s.minus_step_size * m / (v.sqrt() / s.bias_correction2_sqrt + s.eps);
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::net::{Mlp, NetConfig};
    use tch::nn::Module;

    /// Two copies of one network (same initial weights) and a fixed regression batch.
    fn twins(hidden: Vec<i64>) -> (nn::VarStore, Mlp, nn::VarStore, Mlp, Tensor, Tensor) {
        let config = net_config(hidden);
        let (vs_a, net_a) = crate::seeded_init(5, || {
            let vs = nn::VarStore::new(Device::Cpu);
            let net = Mlp::new(&vs.root(), 4, 3, &config);
            (vs, net)
        });
        let mut vs_b = nn::VarStore::new(Device::Cpu);
        let net_b = Mlp::new(&vs_b.root(), 4, 3, &config);
        vs_b.copy(&vs_a).unwrap();
        let (input, target) = crate::seeded_init(6, || {
            (
                Tensor::randn([64, 4], (Kind::Float, Device::Cpu)),
                Tensor::randn([64, 3], (Kind::Float, Device::Cpu)) * 3.0,
            )
        });
        (vs_a, net_a, vs_b, net_b, input, target)
    }

    fn largest_difference(a: &nn::VarStore, b: &nn::VarStore) -> f64 {
        let b = b.variables();
        a.variables()
            .iter()
            .map(|(name, x)| (x - &b[name]).abs().max().double_value(&[]))
            .fold(0.0, f64::max)
    }

    fn copy_of(vs: &nn::VarStore, hidden: Vec<i64>) -> nn::VarStore {
        let mut copy = nn::VarStore::new(Device::Cpu);
        let _net = Mlp::new(&copy.root(), 4, 3, &net_config(hidden));
        copy.copy(vs).unwrap();
        copy
    }

    fn net_config(hidden: Vec<i64>) -> NetConfig {
        NetConfig {
            hidden,
            fourier: true,
        }
    }

    fn fused_adam_matches_libtorch_adam(max_norm: f64, threads: i32) {
        // libtorch's thread count is global: a test that changes it while another computes
        // changes that one's rounding, which Adam's first steps (about lr * sign(g)) turn
        // into differences of the learning rate's size.
        static THREAD_COUNT: std::sync::Mutex<()> = std::sync::Mutex::new(());
        let _only_us = THREAD_COUNT
            .lock()
            .unwrap_or_else(|poisoned| poisoned.into_inner());
        // Some 340k parameters: every layer large enough for libtorch to split its kernels.
        let hidden = vec![600, 400];
        let (vs_a, net_a, mut vs_b, net_b, input, target) = twins(hidden.clone());
        let initial = copy_of(&vs_a, hidden);
        let mut reference = nn::Adam::default().build(&vs_a, 1e-3).unwrap();
        let mut fused = Adam::new(&vs_b, 1e-3).unwrap();
        let before = tch::get_num_threads();
        tch::set_num_threads(threads);
        // Each step from the same parameters: a free-running pair drifts apart by up to the
        // learning rate, whatever the implementation, once a last-bit difference flips the sign
        // of a near-zero gradient (Adam's step is about lr * sign(g) where |g| >> eps).
        let mut worst = 0f64;
        for _ in 0..50 {
            let loss_a = (net_a.forward(&input) - &target).square().mean(Kind::Float);
            reference.backward_step_clip_norm(&loss_a, max_norm);
            let loss_b = (net_b.forward(&input) - &target).square().mean(Kind::Float);
            fused.backward_step_clip_norm(&loss_b, max_norm);
            worst = worst.max(largest_difference(&vs_a, &vs_b));
            vs_b.copy(&vs_a).unwrap();
        }
        tch::set_num_threads(before);
        let moved = largest_difference(&vs_a, &initial);
        assert!(moved > 1e-2, "the steps moved the parameters by {moved}");
        assert!(worst < 1e-6, "a step's parameters differ by up to {worst}");
    }

    #[test]
    fn the_fused_adam_takes_the_same_steps_as_libtorch_adam() {
        fused_adam_matches_libtorch_adam(1e9, 1);
    }

    #[test]
    fn the_fused_adam_clips_the_gradient_norm_as_tch_does() {
        // The loss's gradient norm is far above 0.1 for every step: clipping is active.
        fused_adam_matches_libtorch_adam(0.1, 1);
    }

    #[test]
    fn the_fused_adam_takes_the_same_steps_when_libtorch_runs_on_two_threads() {
        fused_adam_matches_libtorch_adam(0.1, 2);
    }
}
