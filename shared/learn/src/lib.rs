//! The learning half of HUGE, on tch (libtorch):
//!
//! - [`net`]: the MLP both models share, with the optional trainable Fourier-feature first layer.
//! - [`policy`]: the goal-conditioned policy pi(a | s, g): categorical for discrete actions,
//!   a tanh-Gaussian (or a mixture of them) for box actions.
//! - [`selector`]: the goal selector f(s, g), trained from pairwise comparisons (Bradley-Terry).
//! - [`adam`]: Adam with gradient-norm clipping, fused into one pass over the parameters.
//! - [`gcsl`]: the replay buffer and the hindsight-relabelled supervised policy update.
//! - [`ppo`]: PPO, the model-free baseline (actor-critic, GAE, clipped surrogate).
//! - [`weights`]: flat f32 snapshots (what travels between actors) and safetensors checkpoints.
//! - [`replay_file`]: the replay buffer on disk, for a restarted learner.
//! - [`recent`]: states drawn from the recent trajectories (frontier candidates, queries).
//! - [`durable`]: files written crash-consistently (fsync, the previous one kept).
//!
//! Everything here runs on the CPU by default; [`device`] picks a GPU when one is linked in.

pub mod adam;
pub mod ddl;
pub mod durable;
pub mod gcsl;
pub mod net;
pub mod policy;
pub mod ppo;
pub mod recent;
pub mod replay_file;
pub mod selector;
pub mod weights;

pub use tch;

/// The device models are created on: CUDA when this build links it and a GPU is present.
pub fn device() -> tch::Device {
    tch::Device::cuda_if_available()
}

/// Seeds libtorch's generator (network initialisation) and caps its thread pool.
///
/// One intra-op thread by default: the actors already fill the cores, and a pool per process
/// on a 2-core machine only makes them fight.
///
/// libtorch's generator is process-wide: hold the returned guard while creating the networks
/// that the seed must fix, so that two runs in one process (tests) cannot interleave draws.
pub fn init_torch(seed: u64, threads: i32) -> std::sync::MutexGuard<'static, ()> {
    static INIT: std::sync::Mutex<()> = std::sync::Mutex::new(());
    static INTEROP: std::sync::Once = std::sync::Once::new();
    let guard = INIT.lock().unwrap_or_else(|poisoned| poisoned.into_inner());
    flush_denormals_to_zero();
    // Can only be set once per process, before any parallel work.
    INTEROP.call_once(|| tch::set_num_interop_threads(1));
    tch::set_num_threads(threads.max(1));
    tch::manual_seed(seed as i64);
    guard
}

/// Treats denormal floats as zero on this thread (libtorch with one intra-op thread computes
/// on the caller's thread). Adam's second-moment estimates decay into denormals over a long
/// run, and x86 handles those in microcode: in an ad-hoc probe here, a GCSL update of the paper's
/// network slowed from 7.6 ms to 18.6 ms within 1000 updates without this, and stayed at
/// 8.4-9.3 ms with it.
pub fn flush_denormals_to_zero() {
    #[cfg(target_arch = "x86_64")]
    // SAFETY: sets the FTZ (bit 15) and DAZ (bit 6) flags of this thread's MXCSR register;
    // it changes only how tiny floats round, which no code here relies on.
    #[allow(deprecated)]
    unsafe {
        use std::arch::x86_64::{_mm_getcsr, _mm_setcsr};
        _mm_setcsr(_mm_getcsr() | 0x8040);
    }
}

/// Runs `init` (building networks) right after seeding libtorch's generator, under a lock:
/// the generator is global and the test harness runs tests on parallel threads, so without
/// the lock one test's seed could initialise another's network.
#[cfg(test)]
pub(crate) fn seeded_init<T>(seed: i64, init: impl FnOnce() -> T) -> T {
    static GENERATOR: std::sync::Mutex<()> = std::sync::Mutex::new(());
    let _only_us = GENERATOR
        .lock()
        .unwrap_or_else(|poisoned| poisoned.into_inner());
    tch::manual_seed(seed);
    init()
}
