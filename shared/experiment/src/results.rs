//! What a grid's finished cells say: `results.csv` (one row per cell) and `results.md` (one
//! table per benchmark, one row per method, aggregated across seeds).

use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use anyhow::{Context, Result};
use huge_report::{mean_std, read_metrics, MetricsRow, Summary, METRICS_FILE, SUMMARY_FILE};

use crate::cell::CellState;
use crate::plot::SeedOutcome;
use crate::spec::{Cell, Grid};

pub const RESULTS_CSV: &str = "results.csv";
pub const RESULTS_MD: &str = "results.md";

/// The columns of `results.csv`, in order.
/// `solved` and `*_to_solved`: robust success at or above the threshold twice in a row;
/// distances and `final_success` are the paper's evaluation's, `final_robust_success` the
/// robust one's.
/// `horizon_charged_steps` is the run's episodes times the horizon: its budget as the original
/// counted it. `visited_cells`: goal-space cells of side `rollout.visit_cell` its training
/// states entered (empty where not counted). `code_version`: the commit its binary was built
/// from (empty where the run did not record it).
pub const RESULTS_HEADER: &str = "benchmark,method,seed,solved,timesteps_to_solved,labels_to_solved,wall_s_to_solved,final_distance,best_distance,final_success,final_robust_success,env_steps,horizon_charged_steps,episodes,labels,wall_s,visited_cells,code_version";

/// A finished cell, read back from its run directory.
#[derive(Debug, Clone)]
pub struct CellResult {
    /// Index of the cell in [`Grid::cells`].
    pub cell: usize,
    pub summary: Summary,
    pub rows: Vec<MetricsRow>,
}

impl CellResult {
    pub fn solved(&self) -> bool {
        self.summary.solved.is_some()
    }
}

/// A cell with no result, and why.
#[derive(Debug, Clone, PartialEq)]
pub struct Missing {
    pub cell: usize,
    pub reason: String,
}

/// Every cell's result, in grid order, and the cells without one.
#[derive(Debug, Clone)]
pub struct Collected {
    pub results: Vec<CellResult>,
    pub missing: Vec<Missing>,
}

/// Reads every finished cell's `summary.json` and `metrics.csv`. A cell not finished, or
/// whose files cannot be read, is listed as missing with the reason.
pub fn collect(grid: &Grid) -> Collected {
    let mut results = Vec::new();
    let mut missing = Vec::new();
    for (i, cell) in grid.cells.iter().enumerate() {
        let reason = match cell.state() {
            CellState::Absent => "not run".to_owned(),
            CellState::Partial => format!("not finished (no {})", crate::CELL_DONE),
            CellState::Finished => match read_cell(cell) {
                Ok((summary, rows)) => {
                    results.push(CellResult {
                        cell: i,
                        summary,
                        rows,
                    });
                    continue;
                }
                Err(e) => format!("{e:#}"),
            },
        };
        missing.push(Missing { cell: i, reason });
    }
    Collected { results, missing }
}

fn read_cell(cell: &Cell) -> Result<(Summary, Vec<MetricsRow>)> {
    let summary = Summary::read(&cell.dir.join(SUMMARY_FILE))?;
    let rows = read_metrics(&cell.dir.join(METRICS_FILE))?;
    Ok((summary, rows))
}

/// A float for the CSV: the shortest text that reads back as the same value; empty for NaN.
fn num<T: Into<f64> + std::fmt::Display + Copy>(x: T) -> String {
    if x.into().is_finite() {
        x.to_string()
    } else {
        String::new()
    }
}

/// `results.csv`: one row per finished cell, in grid order.
pub fn results_csv(grid: &Grid, collected: &Collected) -> String {
    let mut out = format!("{RESULTS_HEADER}\n");
    for r in &collected.results {
        let cell = &grid.cells[r.cell];
        let s = &r.summary;
        let (t, l, w) = match &s.solved {
            Some(x) => (x.timesteps.to_string(), x.labels.to_string(), num(x.wall_s)),
            None => Default::default(),
        };
        let _ = writeln!(
            out,
            "{},{},{},{},{t},{l},{w},{},{},{},{},{},{},{},{},{},{},{}",
            cell.benchmark,
            cell.method,
            cell.seed,
            r.solved(),
            num(s.final_eval_distance),
            num(s.best_eval_distance),
            num(s.final_eval_success),
            num(s.final_robust_success),
            s.timesteps,
            s.episodes * cell.horizon() as u64,
            s.episodes,
            s.labels,
            num(s.wall_s),
            s.visited_cells.map_or(String::new(), |c| c.to_string()),
            s.code_version.as_deref().unwrap_or(""),
        );
    }
    out
}

/// "`a1b2c3` (12 cells), not recorded (4 cells)": the code the finished cells ran, in the
/// order first met.
fn code_versions(collected: &Collected) -> String {
    let mut counts: Vec<(String, usize)> = Vec::new();
    for r in &collected.results {
        let version = r
            .summary
            .code_version
            .as_deref()
            .map_or("not recorded".to_owned(), |v| format!("`{v}`"));
        match counts.iter_mut().find(|(v, _)| *v == version) {
            Some((_, n)) => *n += 1,
            None => counts.push((version, 1)),
        }
    }
    counts
        .iter()
        .map(|(v, n)| format!("{v} ({})", crate::plural(*n, "cell")))
        .collect::<Vec<_>>()
        .join(", ")
}

/// The median (the mean of the two middle values for an even count); `None` when empty.
pub fn median(values: &[f64]) -> Option<f64> {
    let mut v: Vec<f64> = values.iter().copied().filter(|x| !x.is_nan()).collect();
    if v.is_empty() {
        return None;
    }
    v.sort_by(f64::total_cmp);
    let n = v.len();
    Some(if n % 2 == 1 {
        v[n / 2]
    } else {
        (v[n / 2 - 1] + v[n / 2]) / 2.0
    })
}

fn mean_pm_std(values: &[f64]) -> String {
    let finite: Vec<f64> = values.iter().copied().filter(|x| x.is_finite()).collect();
    if finite.is_empty() {
        return "-".to_owned();
    }
    let (m, s) = mean_std(&finite);
    format!("{m:.2} +- {s:.2}")
}

/// A median count of seconds with its unit ("-" stays as it is).
fn seconds(median: String) -> String {
    if median == "-" {
        median
    } else {
        format!("{median} s")
    }
}

fn count(x: f64) -> String {
    if x.fract() == 0.0 {
        format!("{x:.0}")
    } else {
        format!("{x:.1}")
    }
}

/// `results.md`: per benchmark, one row per method with the final and best eval distance
/// (mean +- sample std across seeds), how many seeds were solved, and the median timesteps,
/// labels and wall time to solved over the solved seeds; then the cells with no result.
pub fn results_markdown(grid: &Grid, collected: &Collected) -> String {
    let mut out = format!("# Experiment `{}`\n\n", grid.name);
    if !grid.description.trim().is_empty() {
        let _ = writeln!(out, "{}\n", grid.description.trim());
    }
    let _ = writeln!(
        out,
        "From `{}` by `huge experiment`. Distances are the evaluations' mean final distance to the \
         goal: *final* is the last evaluation (at the end of the budget unless \
         `run.stop_on_success`), *best* the smallest; mean +- sample standard deviation across \
         seeds. *Success* is the paper's evaluation (the task's start), *robust* the evaluation \
         from drawn starts; a seed is *solved* once its robust success reaches the threshold at \
         two consecutive evaluations. Medians to solved are over the solved seeds.\n",
        shown_from_root(&grid.file, &grid.root).display()
    );
    if !collected.results.is_empty() {
        let _ = writeln!(
            out,
            "Code of the finished cells: {}.\n",
            code_versions(collected)
        );
    }
    for bench in &grid.benchmarks {
        let _ = writeln!(
            out,
            "## {}\n\n`{}`\n",
            bench.name,
            shown_from_root(&bench.config, &grid.root).display()
        );
        out.push_str("| method | budget (env steps) | horizon-charged steps run | seeds | solved | final distance | best distance | final success | final robust success | median timesteps to solved | median labels to solved | median wall time to solved | cells visited |\n");
        out.push_str("|---|---|---|---|---|---|---|---|---|---|---|---|---|\n");
        for method in &grid.methods {
            let cells: Vec<usize> = grid
                .cells
                .iter()
                .enumerate()
                .filter(|(_, c)| c.benchmark == bench.name && c.method == *method)
                .map(|(i, _)| i)
                .collect();
            let runs: Vec<&CellResult> = collected
                .results
                .iter()
                .filter(|r| cells.contains(&r.cell))
                .collect();
            let n = runs.len();
            let absent = cells.len() - n;
            let mut budgets: Vec<u64> = cells.iter().map(|&i| grid.cells[i].budget()).collect();
            budgets.dedup();
            let budget = budgets
                .iter()
                .map(u64::to_string)
                .collect::<Vec<_>>()
                .join(", ");
            let seeds = if absent == 0 {
                n.to_string()
            } else {
                format!("{n} ({absent} missing)")
            };
            let solved: Vec<&&CellResult> = runs.iter().filter(|r| r.solved()).collect();
            // What the runs spent as the original counted it: a full horizon per episode.
            let charged: Vec<f64> = runs
                .iter()
                .map(|r| (r.summary.episodes * grid.cells[r.cell].horizon() as u64) as f64)
                .collect();
            let charged = median(&charged).map_or("-".to_owned(), |m| format!("{m:.0} (median)"));
            let final_d: Vec<f64> = runs
                .iter()
                .map(|r| r.summary.final_eval_distance as f64)
                .collect();
            let best_d: Vec<f64> = runs
                .iter()
                .map(|r| r.summary.best_eval_distance as f64)
                .collect();
            let final_s: Vec<f64> = runs
                .iter()
                .map(|r| r.summary.final_eval_success as f64)
                .collect();
            let final_robust: Vec<f64> = runs
                .iter()
                .map(|r| r.summary.final_robust_success as f64)
                .collect();
            let visited: Vec<f64> = runs
                .iter()
                .map(|r| r.summary.visited_cells.map_or(f64::NAN, |c| c as f64))
                .collect();
            let to = |f: &dyn Fn(&huge_report::ToSuccess) -> f64| {
                let v: Vec<f64> = solved
                    .iter()
                    .filter_map(|r| r.summary.solved.as_ref().map(f))
                    .collect();
                median(&v).map_or("-".to_owned(), count)
            };
            let _ = writeln!(
                out,
                "| {method} | {budget} | {charged} | {seeds} | {} of {n} | {} | {} | {} | {} | {} | {} | {} | {} |",
                solved.len(),
                mean_pm_std(&final_d),
                mean_pm_std(&best_d),
                mean_pm_std(&final_s),
                mean_pm_std(&final_robust),
                to(&|t| t.timesteps as f64),
                to(&|t| t.labels as f64),
                seconds(to(&|t| t.wall_s.round())),
                mean_pm_std(&visited),
            );
        }
        out.push('\n');
    }
    if !collected.missing.is_empty() {
        let _ = writeln!(out, "Missing ({} cells):\n", collected.missing.len());
        for m in &collected.missing {
            let _ = writeln!(out, "- {}: {}", grid.cells[m.cell].id(), m.reason);
        }
        out.push('\n');
    }
    out
}

fn shown_from_root(path: &Path, root: &Path) -> PathBuf {
    let abs = std::fs::canonicalize(path).unwrap_or_else(|_| path.to_owned());
    abs.strip_prefix(root).map_or(abs.clone(), Path::to_owned)
}

/// Writes `results.csv`, `results.md` and, per benchmark with at least one finished cell,
/// `curve-<benchmark>.png` (learning curves) and `solved-<benchmark>.png` (labels and env steps
/// each seed needed) into the grid's output directory; returns the paths written.
pub fn write_outputs(grid: &Grid, collected: &Collected) -> Result<Vec<PathBuf>> {
    std::fs::create_dir_all(&grid.out)
        .with_context(|| format!("cannot create {}", grid.out.display()))?;
    let mut written = Vec::new();
    for (name, text) in [
        (RESULTS_CSV, results_csv(grid, collected)),
        (RESULTS_MD, results_markdown(grid, collected)),
    ] {
        let path = grid.out.join(name);
        write_atomically(&path, &text)?;
        written.push(path);
    }
    for bench in &grid.benchmarks {
        let series: Vec<(String, Vec<&[MetricsRow]>)> = grid
            .methods
            .iter()
            .map(|m| {
                let runs = collected
                    .results
                    .iter()
                    .filter(|r| {
                        let c = &grid.cells[r.cell];
                        c.benchmark == bench.name && &c.method == m
                    })
                    .map(|r| r.rows.as_slice())
                    .collect();
                (m.clone(), runs)
            })
            .collect();
        if series.iter().all(|(_, runs)| runs.is_empty()) {
            continue;
        }
        let path = grid.out.join(format!("curve-{}.png", bench.name));
        let title = format!("{}: {} (mean +- std across seeds)", grid.name, bench.name);
        crate::plot::plot_band_curves(&series, &title, &path)?;
        written.push(path);

        let outcomes: Vec<(String, Vec<SeedOutcome>)> = grid
            .methods
            .iter()
            .map(|m| {
                let seeds = grid
                    .seeds
                    .iter()
                    .map(|&seed| {
                        let result = collected.results.iter().find(|r| {
                            let c = &grid.cells[r.cell];
                            c.benchmark == bench.name && &c.method == m && c.seed == seed
                        });
                        match result.map(|r| r.summary.solved.as_ref()) {
                            None => SeedOutcome::NotRun,
                            Some(None) => SeedOutcome::Unsolved,
                            Some(Some(s)) => SeedOutcome::Solved {
                                labels: s.labels,
                                timesteps: s.timesteps,
                            },
                        }
                    })
                    .collect();
                (m.clone(), seeds)
            })
            .collect();
        let path = grid.out.join(format!("solved-{}.png", bench.name));
        let title = format!(
            "{}: {}, each seed to solved (bar: median; x: not solved)",
            grid.name, bench.name
        );
        crate::plot::plot_to_solved(&outcomes, &title, &path)?;
        written.push(path);
    }
    Ok(written)
}

/// Writes through a temporary file and a rename, so a reader never sees half a table.
fn write_atomically(path: &Path, text: &str) -> Result<()> {
    let tmp = path.with_extension(format!("tmp-{}", std::process::id()));
    std::fs::write(&tmp, text).with_context(|| format!("cannot write {}", tmp.display()))?;
    std::fs::rename(&tmp, path).with_context(|| format!("cannot write {}", path.display()))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_median_of_an_even_count_is_the_mean_of_the_middle_two() {
        assert_eq!(median(&[3.0, 1.0, 2.0]), Some(2.0));
        assert_eq!(median(&[4.0, 1.0, 3.0, 2.0]), Some(2.5));
        assert_eq!(median(&[]), None);
    }

    #[test]
    fn counts_are_written_without_decimals_unless_they_have_some() {
        assert_eq!(count(17600.0), "17600");
        assert_eq!(count(17600.5), "17600.5");
    }
}
