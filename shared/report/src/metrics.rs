//! `metrics.csv`: the per-evaluation time series of a run.
//!
//! The CSV is written by hand: the columns are fixed and numeric, so a CSV crate would add a
//! dependency without removing any real difficulty.

use std::fs::{self, File, OpenOptions};
use std::io::{Read, Write};
use std::path::{Path, PathBuf};

use anyhow::{bail, Context, Result};
use serde::{Deserialize, Serialize};

/// The file name of the metrics inside a run directory.
pub const METRICS_FILE: &str = "metrics.csv";

/// The first line of every `metrics.csv`; the column order of [`MetricsRow`].
pub const METRICS_HEADER: &str =
    "timesteps,episodes,labels,eval_success,eval_distance,robust_success,robust_distance,wall_s";

/// One evaluation: where the run was (counters and wall time) and how well it did.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct MetricsRow {
    /// Environment steps taken so far.
    pub timesteps: u64,
    /// Episodes collected so far.
    pub episodes: u64,
    /// Human (or synthetic) comparison labels received so far.
    pub labels: u64,
    /// The paper's evaluation (the task's start): the fraction of its episodes that reached
    /// the goal, in 0..=1, and the mean oracle distance of their final states to it.
    pub eval_success: f32,
    pub eval_distance: f32,
    /// The same for the robust evaluation (drawn starts, `eval.robust_episodes`).
    pub robust_success: f32,
    pub robust_distance: f32,
    /// Seconds since the run started.
    pub wall_s: f64,
}

impl MetricsRow {
    /// The row as one CSV line, newline included. `Display` of floats is the shortest text that
    /// parses back to the same value, so a round trip through the file is exact.
    fn to_csv_line(self) -> String {
        format!(
            "{},{},{},{},{},{},{},{}\n",
            self.timesteps,
            self.episodes,
            self.labels,
            self.eval_success,
            self.eval_distance,
            self.robust_success,
            self.robust_distance,
            self.wall_s
        )
    }

    /// Parses one CSV line (without its newline); the error says which column was wrong.
    fn from_csv_line(line: &str) -> Result<Self> {
        let fields: Vec<&str> = line.split(',').map(str::trim).collect();
        let columns = METRICS_HEADER.split(',').count();
        if fields.len() != columns {
            bail!(
                "expected {columns} comma-separated fields, found {}",
                fields.len()
            );
        }
        fn field<T: std::str::FromStr>(fields: &[&str], i: usize) -> Result<T>
        where
            T::Err: std::error::Error + Send + Sync + 'static,
        {
            let name = METRICS_HEADER.split(',').nth(i).unwrap_or("?");
            fields[i]
                .parse()
                .with_context(|| format!("column {name}: cannot parse {:?}", fields[i]))
        }
        Ok(Self {
            timesteps: field(&fields, 0)?,
            episodes: field(&fields, 1)?,
            labels: field(&fields, 2)?,
            eval_success: field(&fields, 3)?,
            eval_distance: field(&fields, 4)?,
            robust_success: field(&fields, 5)?,
            robust_distance: field(&fields, 6)?,
            wall_s: field(&fields, 7)?,
        })
    }
}

/// Appends rows to a run's `metrics.csv`.
///
/// Each [`append`](Self::append) is a single unbuffered `write` of one whole line, so once it
/// returns the row is in the operating system's hands: a crash or Ctrl-C of the run afterwards
/// loses nothing already written. (It does not `fsync`: surviving a power cut is not the goal.)
#[derive(Debug)]
pub struct MetricsWriter {
    path: PathBuf,
    file: File,
}

impl MetricsWriter {
    /// Opens `run_dir/metrics.csv` for appending, creating the directory and the file (with its
    /// header) if needed. A resumed run appends to the existing file, which must start with the
    /// same header: mixing column layouts in one file would make it unreadable.
    pub fn create(run_dir: &Path) -> Result<Self> {
        fs::create_dir_all(run_dir)
            .with_context(|| format!("cannot create run directory {}", run_dir.display()))?;
        let path = run_dir.join(METRICS_FILE);
        let mut file = OpenOptions::new()
            .create(true)
            .append(true)
            .read(true)
            .open(&path)
            .with_context(|| format!("cannot open {} for appending", path.display()))?;
        let mut existing = String::new();
        file.read_to_string(&mut existing)
            .with_context(|| format!("cannot read {}", path.display()))?;
        if existing.is_empty() {
            file.write_all(format!("{METRICS_HEADER}\n").as_bytes())
                .with_context(|| format!("cannot write the header of {}", path.display()))?;
        } else {
            let first = existing.lines().next().unwrap_or("").trim();
            if first != METRICS_HEADER {
                bail!(
                    "{}: line 1 is {first:?}, not the expected header {METRICS_HEADER:?}",
                    path.display()
                );
            }
            if !existing.ends_with('\n') {
                // A torn last line (say, a full disk) must not swallow the next row.
                file.write_all(b"\n")
                    .with_context(|| format!("cannot write to {}", path.display()))?;
            }
        }
        Ok(Self { path, file })
    }

    /// Writes one row and flushes it.
    pub fn append(&mut self, row: &MetricsRow) -> Result<()> {
        self.file
            .write_all(row.to_csv_line().as_bytes())
            .and_then(|()| self.file.flush())
            .with_context(|| format!("cannot append a row to {}", self.path.display()))
    }

    /// Where the rows go.
    pub fn path(&self) -> &Path {
        &self.path
    }
}

/// Reads every row of a `metrics.csv`. Blank lines are skipped; anything else that is not a
/// row is an error naming the file and the 1-based line, so a damaged file is easy to fix.
pub fn read_metrics(path: &Path) -> Result<Vec<MetricsRow>> {
    let text =
        fs::read_to_string(path).with_context(|| format!("cannot read {}", path.display()))?;
    let mut lines = text
        .lines()
        .enumerate()
        .filter(|(_, l)| !l.trim().is_empty());
    match lines.next() {
        Some((_, header)) if header.trim() == METRICS_HEADER => {}
        Some((i, other)) => bail!(
            "{}:{}: expected the header {METRICS_HEADER:?}, found {other:?}",
            path.display(),
            i + 1
        ),
        None => bail!(
            "{}: empty file, expected the header {METRICS_HEADER:?}",
            path.display()
        ),
    }
    lines
        .map(|(i, line)| {
            MetricsRow::from_csv_line(line).with_context(|| {
                format!(
                    "{}:{}: malformed metrics line {line:?}",
                    path.display(),
                    i + 1
                )
            })
        })
        .collect()
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;

    pub(crate) fn rows() -> Vec<MetricsRow> {
        vec![
            MetricsRow {
                timesteps: 0,
                episodes: 0,
                labels: 0,
                eval_success: 0.0,
                eval_distance: 1.25,
                robust_success: 0.0,
                robust_distance: 1.5,
                wall_s: 0.5,
            },
            MetricsRow {
                timesteps: 5000,
                episodes: 50,
                labels: 20,
                eval_success: 0.1,
                eval_distance: 0.8,
                robust_success: 0.5,
                robust_distance: 0.6,
                wall_s: 12.125,
            },
            MetricsRow {
                timesteps: 10000,
                episodes: 100,
                labels: 40,
                eval_success: 2.0 / 3.0,
                eval_distance: 0.1,
                robust_success: 0.75,
                robust_distance: 0.2,
                wall_s: 1e-9,
            },
        ]
    }

    #[test]
    fn metrics_rows_survive_a_round_trip_through_csv() {
        let dir = tempfile::tempdir().unwrap();
        let mut writer = MetricsWriter::create(dir.path()).unwrap();
        for row in rows() {
            writer.append(&row).unwrap();
        }
        // Read while the writer is still open: rows must already be on disk.
        assert_eq!(read_metrics(writer.path()).unwrap(), rows());
    }

    #[test]
    fn appending_to_an_existing_metrics_file_keeps_one_header() {
        let dir = tempfile::tempdir().unwrap();
        let all = rows();
        MetricsWriter::create(dir.path())
            .unwrap()
            .append(&all[0])
            .unwrap();
        let mut resumed = MetricsWriter::create(dir.path()).unwrap();
        resumed.append(&all[1]).unwrap();
        resumed.append(&all[2]).unwrap();

        let text = fs::read_to_string(dir.path().join(METRICS_FILE)).unwrap();
        assert_eq!(text.matches(METRICS_HEADER).count(), 1);
        assert!(text.starts_with(METRICS_HEADER));
        assert_eq!(read_metrics(&dir.path().join(METRICS_FILE)).unwrap(), all);
    }

    #[test]
    fn a_malformed_metrics_line_is_reported_with_its_line_number() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join(METRICS_FILE);
        fs::write(
            &path,
            format!("{METRICS_HEADER}\n1,1,1,0.5,0.2,0.5,0.2,1.0\n2,2,two,0.5,0.2,0.5,0.2,2.0\n"),
        )
        .unwrap();
        let err = format!("{:#}", read_metrics(&path).unwrap_err());
        assert!(err.contains(&format!("{}:3:", path.display())), "{err}");
        assert!(err.contains("column labels"), "{err}");

        fs::write(&path, format!("{METRICS_HEADER}\n1,1,1,0.5\n")).unwrap();
        let err = format!("{:#}", read_metrics(&path).unwrap_err());
        assert!(err.contains(&format!("{}:2:", path.display())), "{err}");
    }
}
