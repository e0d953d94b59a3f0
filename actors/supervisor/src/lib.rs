//! Drives HUGE's roles and owns the run directory.
//!
//! [`lockstep`] runs the four roles in one process in the paper's order: deterministic for
//! a seed, used by the tests and to reproduce the paper's sample counts.
//!
//! A run directory holds:
//! ```text
//! config.toml      the resolved config (seed included): rerun with `huge run config.toml`
//! metrics.csv      one row per evaluation, flushed as written
//! summary.json     headline numbers, replaced atomically
//! curve.png        eval success and final distance against timesteps
//! checkpoints/     policy.safetensors, selector.safetensors, replay.safetensors (the learner's),
//!                  policy-solved.safetensors (the weights of the latest evaluation that solved)
//! logs/            one log file per process
//! ```

pub mod actor_runtime;
pub mod attach;
pub mod cleanup;
pub mod evaluate;
pub mod inspect;
pub mod lockstep;
pub mod pipeline;
pub mod processes;
pub mod roles;
pub mod run_dir;
pub mod status;
pub mod status_view;

pub use lockstep::{run_lockstep, LockstepOutcome};
pub use run_dir::RunDir;
