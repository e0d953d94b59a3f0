//! What both one-process drivers do at each evaluation and at the end: a metrics row, the
//! progress bar, the log line, whether the run is now solved, and the summary and curve.

use anyhow::{Context, Result};
use huge_config::RunConfig;
use huge_report::{plot_learning_curve, solved_now, MetricsRow, MetricsWriter, Summary};
use huge_rollout::Evaluation;
use huge_runtime::RunDir;
use std::time::Instant;

/// The run's config with its seed, written into the run directory as `config.toml` (a run
/// is rerun from its directory as it was).
pub fn resolve_config(config: &RunConfig, seed: u64, run_dir: &RunDir) -> Result<RunConfig> {
    let mut config = config.clone();
    config.seed = seed;
    std::fs::write(run_dir.config_path(), config.to_toml())
        .with_context(|| format!("writing {}", run_dir.config_path().display()))?;
    Ok(config)
}

/// Called after every evaluation (the CLI draws its progress bar from it).
pub trait Progress {
    fn on_eval(&mut self, row: &MetricsRow, budget: u64);
    fn on_episode(&mut self, _timesteps: u64, _episodes: u64) {}
}

/// No progress output (tests).
pub struct Silent;
impl Progress for Silent {
    fn on_eval(&mut self, _: &MetricsRow, _: u64) {}
}

/// The run's evaluations so far, kept in `metrics.csv` and in memory.
pub struct Recorder {
    metrics: MetricsWriter,
    pub rows: Vec<MetricsRow>,
    started: Instant,
    budget: u64,
    threshold: f32,
}

impl Recorder {
    pub fn new(run_dir: &RunDir, budget: u64, threshold: f32) -> Result<Recorder> {
        Ok(Recorder {
            metrics: MetricsWriter::create(&run_dir.path)?,
            rows: Vec::new(),
            started: Instant::now(),
            budget,
            threshold,
        })
    }

    /// Writes the row of one evaluation; true when the run is solved with it.
    pub fn record(
        &mut self,
        evaluation: &Evaluation,
        (timesteps, episodes, labels): (u64, u64, u64),
        progress: &mut dyn Progress,
    ) -> Result<bool> {
        let row = MetricsRow {
            timesteps,
            episodes,
            labels,
            eval_success: evaluation.paper.success as f32,
            eval_distance: evaluation.paper.distance as f32,
            robust_success: evaluation.robust.success as f32,
            robust_distance: evaluation.robust.distance as f32,
            wall_s: self.started.elapsed().as_secs_f64(),
        };
        self.metrics.append(&row)?;
        self.rows.push(row);
        progress.on_eval(&row, self.budget);
        tracing::info!(
            timesteps,
            episodes,
            labels,
            success = row.eval_success,
            distance = row.eval_distance,
            robust_success = row.robust_success,
            "eval"
        );
        Ok(solved_now(&self.rows, self.threshold))
    }

    /// Writes `summary.json` and `curve.png`.
    pub fn finish(
        self,
        run_dir: &RunDir,
        env: &str,
        algorithm: &str,
        seed: u64,
        visited_cells: Option<u64>,
    ) -> Result<(Summary, Vec<MetricsRow>)> {
        let mut summary = Summary::from_rows(
            &run_dir.name,
            env,
            algorithm,
            seed,
            &self.rows,
            self.threshold,
        );
        summary.visited_cells = visited_cells;
        summary.write(&run_dir.path)?;
        let title = format!("{algorithm} on {env} (seed {seed})");
        plot_learning_curve(&self.rows, &title, &run_dir.curve_path())?;
        Ok((summary, self.rows))
    }
}
