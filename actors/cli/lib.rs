//! The `huge` command line's library: the offline tools that read a run directory after (or
//! while) it runs, and the entry point of actor processes. `main.rs` parses and prints.
//!
//! - [`evaluate`]: `huge eval`, the saved policy toward the task's goal.
//! - [`inspect`]: `huge inspect`, the learner's saved replay buffer read with the oracle.
//! - [`status_view`]: `huge status`, the live actors of a pipeline run.
//! - [`actor`]: `huge actor ROLE`, what the supervisor starts.
//! - [`demos`]: `huge demos`, demonstrations for the BC baselines.
//! - [`heatmap`]: `huge heatmap`, the goal selector's scores over Four Rooms beside the oracle's.
//! - [`selector_accuracy`]: `huge selector-accuracy`, how well the selector orders close states
//!   against how many comparisons it learnt from (Appendix E.19).

pub mod actor;
pub mod demos;
pub mod evaluate;
pub mod heatmap;
pub mod inspect;
pub mod selector_accuracy;
pub mod status_view;
