//! `summary.json`: the headline numbers of a run, for people and for comparing runs.

use std::fs;
use std::io::Write;
use std::path::{Path, PathBuf};

use anyhow::{Context, Result};
use serde::{Deserialize, Deserializer, Serialize};

use crate::MetricsRow;

/// The file name of the summary inside a run directory.
pub const SUMMARY_FILE: &str = "summary.json";

/// How much a run had spent when it reached a success criterion: the sample-efficiency
/// numbers HUGE is about (steps, episodes and, above all, human labels).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct ToSuccess {
    /// The success ratio that counted as solved.
    pub threshold: f32,
    pub timesteps: u64,
    pub episodes: u64,
    pub labels: u64,
    pub wall_s: f64,
}

/// The headline numbers of one run.
///
/// Evaluation numbers are NaN when there was no evaluation; JSON has no NaN, so they are
/// written as `null` and read back as NaN.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Summary {
    pub run_name: String,
    pub env_name: String,
    pub algorithm: String,
    pub seed: u64,
    pub timesteps: u64,
    pub episodes: u64,
    pub labels: u64,
    /// The paper's evaluation at the run's last evaluation (the end of its budget, unless it
    /// stopped once solved) and at its best.
    #[serde(deserialize_with = "null_as_nan")]
    pub final_eval_success: f32,
    #[serde(deserialize_with = "null_as_nan")]
    pub final_eval_distance: f32,
    #[serde(deserialize_with = "null_as_nan")]
    pub best_eval_success: f32,
    #[serde(deserialize_with = "null_as_nan")]
    pub best_eval_distance: f32,
    /// The robust evaluation, likewise.
    #[serde(deserialize_with = "null_as_nan")]
    pub final_robust_success: f32,
    #[serde(deserialize_with = "null_as_nan")]
    pub final_robust_distance: f32,
    #[serde(deserialize_with = "null_as_nan")]
    pub best_robust_success: f32,
    pub wall_s: f64,
    /// The success ratio that counts as solved; kept here too so that "not reached" says what.
    pub success_threshold: f32,
    /// Where the run was solved ([`solved_at`]); `None` when it never was.
    pub solved: Option<ToSuccess>,
    /// Where the paper's evaluation first reached `success_threshold` ([`first_success`]).
    pub paper_success: Option<ToSuccess>,
    /// Why the run ended early, when it failed (an actor failed more often than its restart
    /// policy allows); absent for a run that ended by its budget, its target or Ctrl-C.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub failure: Option<String>,
    /// Goal-space cells of side `rollout.visit_cell` that training states entered (in a
    /// pipeline run, the most any one rollout worker saw); absent where not counted (PPO).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub visited_cells: Option<u64>,
    /// The code the run's binary was built from ([`code_version`]); absent in runs of a
    /// binary that did not say, and in runs made before it was recorded.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub code_version: Option<String>,
}

static CODE_VERSION: std::sync::OnceLock<String> = std::sync::OnceLock::new();

/// Called once by the `huge` binary at its start with the version its build recorded (the
/// git commit, `+modified` when the code differed from it); every summary then carries it.
pub fn set_code_version(version: &str) {
    let _ = CODE_VERSION.set(version.to_owned());
}

/// The version [`set_code_version`] was given, if any.
pub fn code_version() -> Option<String> {
    CODE_VERSION.get().cloned()
}

/// serde_json writes a NaN float as `null`; this reads it back.
fn null_as_nan<'de, D: Deserializer<'de>>(d: D) -> Result<f32, D::Error> {
    Ok(Option::<f32>::deserialize(d)?.unwrap_or(f32::NAN))
}

impl ToSuccess {
    fn at(row: &MetricsRow, threshold: f32) -> ToSuccess {
        ToSuccess {
            threshold,
            timesteps: row.timesteps,
            episodes: row.episodes,
            labels: row.labels,
            wall_s: row.wall_s,
        }
    }
}

/// The first evaluation with the paper's `eval_success >= threshold`, in file order (which is
/// time order).
pub fn first_success(rows: &[MetricsRow], threshold: f32) -> Option<ToSuccess> {
    rows.iter()
        .find(|r| r.eval_success >= threshold)
        .map(|r| ToSuccess::at(r, threshold))
}

/// Where a run counts as solved: the second of the first two consecutive evaluations whose
/// robust success is at or above `threshold` (one lucky evaluation is not enough).
pub fn solved_at(rows: &[MetricsRow], threshold: f32) -> Option<ToSuccess> {
    rows.windows(2)
        .find(|w| w.iter().all(|r| r.robust_success >= threshold))
        .map(|w| ToSuccess::at(&w[1], threshold))
}

/// Whether the last two evaluations solve the run (the drivers stop there with
/// `run.stop_on_success`).
pub fn solved_now(rows: &[MetricsRow], threshold: f32) -> bool {
    rows.len() >= 2 && solved_at(&rows[rows.len() - 2..], threshold).is_some()
}

impl Summary {
    /// A summary whose totals are those of the last row. A run that goes on after its last
    /// evaluation should overwrite `timesteps`, `episodes`, `labels` and `wall_s` itself.
    pub fn from_rows(
        run_name: &str,
        env_name: &str,
        algorithm: &str,
        seed: u64,
        rows: &[MetricsRow],
        success_threshold: f32,
    ) -> Self {
        let last = rows.last();
        Self {
            run_name: run_name.to_owned(),
            env_name: env_name.to_owned(),
            algorithm: algorithm.to_owned(),
            seed,
            timesteps: last.map_or(0, |r| r.timesteps),
            episodes: last.map_or(0, |r| r.episodes),
            labels: last.map_or(0, |r| r.labels),
            final_eval_success: last.map_or(f32::NAN, |r| r.eval_success),
            final_eval_distance: last.map_or(f32::NAN, |r| r.eval_distance),
            // f32::max and min ignore NaN, so one broken evaluation does not hide the best one.
            best_eval_success: rows.iter().map(|r| r.eval_success).fold(f32::NAN, f32::max),
            best_eval_distance: rows
                .iter()
                .map(|r| r.eval_distance)
                .fold(f32::NAN, f32::min),
            final_robust_success: last.map_or(f32::NAN, |r| r.robust_success),
            final_robust_distance: last.map_or(f32::NAN, |r| r.robust_distance),
            best_robust_success: rows
                .iter()
                .map(|r| r.robust_success)
                .fold(f32::NAN, f32::max),
            wall_s: last.map_or(0.0, |r| r.wall_s),
            success_threshold,
            solved: solved_at(rows, success_threshold),
            paper_success: first_success(rows, success_threshold),
            failure: None,
            visited_cells: None,
            code_version: code_version(),
        }
    }

    /// Writes `run_dir/summary.json` atomically: the JSON goes to a temporary file in the same
    /// directory (so the rename cannot cross file systems), is synced, then renamed over the
    /// old summary. A reader sees the old summary or the new one, never a torn one.
    pub fn write(&self, run_dir: &Path) -> Result<PathBuf> {
        let path = run_dir.join(SUMMARY_FILE);
        let tmp = run_dir.join(format!(".{SUMMARY_FILE}.tmp-{}", std::process::id()));
        let json = serde_json::to_string_pretty(self).context("cannot serialise the summary")?;
        let write_tmp = || -> std::io::Result<()> {
            let mut file = fs::File::create(&tmp)?;
            file.write_all(json.as_bytes())?;
            file.write_all(b"\n")?;
            file.sync_all()
        };
        if let Err(e) = write_tmp() {
            let _ = fs::remove_file(&tmp);
            return Err(e).with_context(|| format!("cannot write {}", tmp.display()));
        }
        fs::rename(&tmp, &path).with_context(|| {
            let _ = fs::remove_file(&tmp);
            format!("cannot rename {} to {}", tmp.display(), path.display())
        })?;
        Ok(path)
    }

    /// Reads a `summary.json` written by [`write`](Self::write).
    pub fn read(path: &Path) -> Result<Self> {
        let text =
            fs::read_to_string(path).with_context(|| format!("cannot read {}", path.display()))?;
        serde_json::from_str(&text)
            .with_context(|| format!("{} is not a valid summary", path.display()))
    }

    /// A one-screen summary for a terminal: one `key: value` per line, values aligned.
    pub fn render_text(&self) -> String {
        let percent = |x: f32| {
            if x.is_nan() {
                "n/a".to_owned()
            } else {
                format!("{:.1}%", 100.0 * x)
            }
        };
        let distance = |x: f32| {
            if x.is_nan() {
                "n/a".to_owned()
            } else {
                format!("{x:.4}")
            }
        };
        let reached = |to: &Option<ToSuccess>| match to {
            Some(t) => format!(
                "{} timesteps, {} episodes, {} labels, {}",
                t.timesteps,
                t.episodes,
                t.labels,
                duration(t.wall_s)
            ),
            None => "not reached".to_owned(),
        };
        let lines = [
            ("run", self.run_name.clone()),
            ("env", self.env_name.clone()),
            ("algorithm", self.algorithm.clone()),
            ("seed", self.seed.to_string()),
            ("timesteps", self.timesteps.to_string()),
            ("episodes", self.episodes.to_string()),
            ("labels", self.labels.to_string()),
            ("wall time", duration(self.wall_s)),
            ("final eval success", percent(self.final_eval_success)),
            ("final eval distance", distance(self.final_eval_distance)),
            ("best eval success", percent(self.best_eval_success)),
            ("best eval distance", distance(self.best_eval_distance)),
            ("final robust success", percent(self.final_robust_success)),
            (
                "final robust distance",
                distance(self.final_robust_distance),
            ),
            (
                &*format!("eval success >= {}", percent(self.success_threshold)),
                reached(&self.paper_success),
            ),
            (
                &*format!(
                    "solved (robust >= {}, twice)",
                    percent(self.success_threshold)
                ),
                reached(&self.solved),
            ),
        ]
        .map(|(k, v)| (k.to_owned(), v));
        let width = lines.iter().map(|(k, _)| k.len() + 1).max().unwrap_or(0);
        lines
            .iter()
            .map(|(k, v)| format!("{:<width$} {v}\n", format!("{k}:")))
            .collect()
    }
}

/// Seconds as `1h 02m 03s` / `2m 03s` / `3.2s`: raw seconds are hard to read past a minute.
fn duration(s: f64) -> String {
    if !s.is_finite() || s < 60.0 {
        return format!("{s:.1}s");
    }
    let total = s.round() as u64;
    let (h, m, sec) = (total / 3600, total / 60 % 60, total % 60);
    if h > 0 {
        format!("{h}h {m:02}m {sec:02}s")
    } else {
        format!("{m}m {sec:02}s")
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::metrics::tests::rows;

    #[test]
    fn first_success_is_the_first_eval_at_or_above_the_threshold() {
        let mut rows = rows();
        rows.push(MetricsRow {
            timesteps: 15000,
            eval_success: 0.9,
            ..rows[2]
        });
        // Exactly at the threshold counts; later, better evaluations do not move it.
        let hit = first_success(&rows, 0.1).unwrap();
        assert_eq!(
            (hit.timesteps, hit.episodes, hit.labels, hit.threshold),
            (5000, 50, 20, 0.1)
        );
        assert_eq!(hit.wall_s, 12.125);
        assert_eq!(first_success(&rows, 0.5).unwrap().timesteps, 10000);
        assert_eq!(first_success(&rows, 0.95), None);
        assert_eq!(first_success(&[], 0.0), None);
    }

    #[test]
    fn a_run_is_solved_at_the_second_of_two_consecutive_robust_successes() {
        let rows = rows();
        let robust = |values: &[f32]| -> Vec<MetricsRow> {
            values
                .iter()
                .zip(rows.iter().cycle())
                .enumerate()
                .map(|(i, (&r, row))| MetricsRow {
                    episodes: 50 * i as u64,
                    robust_success: r,
                    ..*row
                })
                .collect()
        };
        // One lucky evaluation between failures does not count.
        assert_eq!(
            solved_at(&robust(&[0.0, 0.95, 0.5, 0.9, 1.0]), 0.9)
                .unwrap()
                .episodes,
            200
        );
        assert_eq!(solved_at(&robust(&[0.95, 0.0, 0.95]), 0.9), None);
        assert!(solved_now(&robust(&[0.0, 0.9, 0.9]), 0.9));
        assert!(!solved_now(&robust(&[0.9, 0.9, 0.0]), 0.9));
        assert!(!solved_now(&robust(&[1.0]), 0.9));
    }

    #[test]
    fn the_summary_is_written_atomically_as_json() {
        let dir = tempfile::tempdir().unwrap();
        let summary = Summary::from_rows("pm-1", "pointmass_rooms", "huge", 7, &rows(), 0.5);
        assert_eq!(summary.best_eval_success, 2.0 / 3.0);
        assert_eq!(summary.solved.unwrap().labels, 40);
        assert_eq!(summary.paper_success.unwrap().labels, 40);
        assert_eq!(summary.best_eval_distance, 0.1);

        let path = summary.write(dir.path()).unwrap();
        assert_eq!(path, dir.path().join(SUMMARY_FILE));
        // Overwriting goes through a rename too, and leaves no temporary file behind.
        let path = summary.write(dir.path()).unwrap();
        let names: Vec<_> = fs::read_dir(dir.path())
            .unwrap()
            .map(|e| e.unwrap().file_name())
            .collect();
        assert_eq!(names, [SUMMARY_FILE]);

        let text = fs::read_to_string(&path).unwrap();
        assert!(
            text.contains("\n  \"run_name\": \"pm-1\""),
            "not pretty JSON: {text}"
        );
        assert_eq!(Summary::read(&path).unwrap(), summary);

        // A run with no evaluation: NaN goes out as null and comes back as NaN.
        let empty = Summary::from_rows("pm-2", "pointmass_rooms", "huge", 8, &[], 0.5);
        let back = Summary::read(&empty.write(dir.path()).unwrap()).unwrap();
        assert!(back.final_eval_success.is_nan() && back.best_eval_success.is_nan());
        assert_eq!(back.solved, None);
    }

    #[test]
    fn the_text_summary_aligns_its_values() {
        let text =
            Summary::from_rows("pm-1", "pointmass_rooms", "huge", 7, &rows(), 0.5).render_text();
        let columns: Vec<usize> = text.lines().map(|l| l.find(": ").unwrap() + 2).collect();
        let value_starts: Vec<usize> = text
            .lines()
            .zip(&columns)
            .map(|(l, &c)| c + l[c..].len() - l[c..].trim_start().len())
            .collect();
        assert!(value_starts.windows(2).all(|w| w[0] == w[1]), "{text}");
        assert!(text.contains("success >= 50.0%:"), "{text}");
        assert!(
            text.contains("10000 timesteps, 100 episodes, 40 labels"),
            "{text}"
        );
    }
}
