//! A run's written record: what a HUGE run leaves behind in its run directory.
//!
//! - `metrics.csv`: one row per evaluation, appended and flushed as it happens, so an
//!   interrupted run keeps every row it already wrote ([`MetricsWriter`], [`read_metrics`]).
//! - `summary.json`: the run's headline numbers, replaced atomically so a reader never sees a
//!   half-written file ([`Summary`]).
//! - a learning-curve PNG: eval success and final distance against timesteps
//!   ([`plot_learning_curve`]).
//!
//! The crate has no torch dependency so that tools which only read or plot a run stay light.

mod metrics;
mod plot;
mod summary;
mod table;

pub use metrics::{read_metrics, MetricsRow, MetricsWriter, METRICS_FILE, METRICS_HEADER};
pub use plot::{compact, fonts_available, plot_learning_curve, FONT};
pub use summary::{
    code_version, first_success, set_code_version, solved_at, solved_now, Summary, ToSuccess,
    SUMMARY_FILE,
};
pub use table::{mean_std, results_table};
