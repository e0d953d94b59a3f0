//! Markdown tables of finished runs, for docs/RESULTS.md (`huge report RUN_DIR...`).

use crate::Summary;
use std::fmt::Write;

/// Mean and sample standard deviation (0 for a single value).
pub fn mean_std(values: &[f64]) -> (f64, f64) {
    let n = values.len() as f64;
    if values.is_empty() {
        return (f64::NAN, f64::NAN);
    }
    let mean = values.iter().sum::<f64>() / n;
    let var = if values.len() > 1 {
        values.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / (n - 1.0)
    } else {
        0.0
    };
    (mean, var.sqrt())
}

/// One row per run (time to success, final numbers), then one line per algorithm with the
/// final eval distance as mean +- std over its runs (the form of the paper's Table D.10).
pub fn results_table(summaries: &[Summary]) -> String {
    let mut out = String::new();
    let dash = || "not reached".to_owned();
    out.push_str("| run | algorithm | seed | timesteps to solved | episodes to solved | labels to solved | wall time to solved | final eval success | final eval distance | timesteps run |\n");
    out.push_str("|---|---|---|---|---|---|---|---|---|---|\n");
    for s in summaries {
        let (t, e, l, w) = match &s.solved {
            Some(x) => (
                x.timesteps.to_string(),
                x.episodes.to_string(),
                x.labels.to_string(),
                format!("{:.0} s", x.wall_s),
            ),
            None => (dash(), dash(), dash(), dash()),
        };
        let _ = writeln!(
            out,
            "| {} | {} | {} | {t} | {e} | {l} | {w} | {:.2} | {:.3} | {} |",
            s.run_name,
            s.algorithm,
            s.seed,
            s.final_eval_success,
            s.final_eval_distance,
            s.timesteps
        );
    }
    out.push('\n');
    out.push_str("| algorithm | runs | solved (robust success >= threshold twice) | final eval distance, mean +- std |\n|---|---|---|---|\n");
    let mut algorithms: Vec<&str> = summaries.iter().map(|s| s.algorithm.as_str()).collect();
    algorithms.dedup();
    algorithms.sort();
    algorithms.dedup();
    for algorithm in algorithms {
        let runs: Vec<&Summary> = summaries
            .iter()
            .filter(|s| s.algorithm == algorithm)
            .collect();
        let distances: Vec<f64> = runs.iter().map(|s| s.final_eval_distance as f64).collect();
        let (mean, std) = mean_std(&distances);
        let solved = runs.iter().filter(|s| s.solved.is_some()).count();
        let _ = writeln!(
            out,
            "| {algorithm} | {} | {solved} of {} | {mean:.2} +- {std:.2} |",
            runs.len(),
            runs.len()
        );
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn mean_and_sample_std_match_hand_computed_values() {
        let (m, s) = mean_std(&[1.0, 2.0, 3.0, 4.0]);
        assert!((m - 2.5).abs() < 1e-12);
        assert!((s - 1.2909944).abs() < 1e-6);
        assert_eq!(mean_std(&[3.0]), (3.0, 0.0));
    }

    #[test]
    fn the_table_groups_runs_by_algorithm() {
        let rows = [crate::MetricsRow {
            timesteps: 10,
            episodes: 1,
            labels: 2,
            eval_success: 1.0,
            eval_distance: 0.01,
            robust_success: 1.0,
            robust_distance: 0.01,
            wall_s: 3.0,
        }; 2];
        let a = Summary::from_rows("a", "four_rooms", "huge", 0, &rows, 0.9);
        let mut b = Summary::from_rows("b", "four_rooms", "gcsl", 1, &rows, 0.9);
        b.solved = None;
        b.final_eval_distance = 1.2;
        let table = results_table(&[a, b]);
        assert!(
            table.contains("| huge | 1 | 1 of 1 | 0.01 +- 0.00 |"),
            "{table}"
        );
        assert!(
            table.contains("| gcsl | 1 | 0 of 1 | 1.20 +- 0.00 |"),
            "{table}"
        );
        assert!(table.contains("not reached"), "{table}");
    }
}
