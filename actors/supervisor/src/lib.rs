//! Supervision and the two drivers.
//!
//! - [`lockstep`] runs the roles in one process in the paper's order: deterministic for a
//!   seed, used by the tests and to reproduce the paper's sample counts.
//! - [`pipeline`] starts one process per actor ([`processes`]), watches them, restarts them by
//!   their policy, turns the evaluator's records into metrics rows and ends the run.
//! - [`ppo`] runs the PPO baselines, in one process (their loop is not HUGE's).
//! - [`record`]: what the one-process drivers write at each evaluation and at the end.
//! - [`cleanup`] removes what crashed runs left in shared memory.
//!
//! The roles' own loops live in their crates (`huge_learner::process`, ...); the run
//! directory, status files and heartbeat in `huge_runtime`.

pub mod cleanup;
pub mod lockstep;
pub mod pipeline;
pub mod ppo;
pub mod processes;
pub mod record;

pub use lockstep::{run_lockstep, LockstepOutcome};
