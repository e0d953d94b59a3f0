//! How long a cell still to run will take, from the wall times of the finished ones: the mean
//! of the finished cells of its benchmark and method, else of its benchmark's other methods
//! (cells of one benchmark can differ severalfold between methods, so the listing says which).
//! `--dry-run` and the runner's ETA read the same estimates.

use crate::cell::CellState;
use crate::spec::Grid;

/// The wall times of finished cells, by benchmark and method.
#[derive(Debug, Default)]
pub(crate) struct WallTimes {
    finished: Vec<(String, String, f64)>,
}

/// An estimate and what it rests on.
#[derive(Debug, Clone, PartialEq)]
pub(crate) struct Estimate {
    pub seconds: f64,
    /// How many finished cells it is the mean of.
    pub of: usize,
    /// Whether those are of the cell's own method (else of its benchmark's other methods).
    pub same_method: bool,
}

/// Each cell's wall time if it is finished (its `summary.json`'s `wall_s`), in grid order.
pub(crate) fn finished_walls(grid: &Grid) -> Vec<Option<f64>> {
    grid.cells
        .iter()
        .map(|cell| {
            (cell.state() == CellState::Finished)
                .then(|| huge_report::Summary::read(&cell.dir.join(huge_report::SUMMARY_FILE)))
                .and_then(Result::ok)
                .map(|summary| summary.wall_s)
        })
        .collect()
}

impl WallTimes {
    /// The finished cells of `grid`.
    pub fn of_finished(grid: &Grid) -> Self {
        Self::of_walls(grid, &finished_walls(grid))
    }

    /// From [`finished_walls`] of `grid`, read once by a caller that shows them too.
    pub fn of_walls(grid: &Grid, walls: &[Option<f64>]) -> Self {
        let mut times = Self::default();
        for (cell, wall) in grid.cells.iter().zip(walls) {
            if let Some(seconds) = wall {
                times.add(&cell.benchmark, &cell.method, *seconds);
            }
        }
        times
    }

    pub fn add(&mut self, benchmark: &str, method: &str, seconds: f64) {
        if seconds.is_finite() && seconds >= 0.0 {
            self.finished
                .push((benchmark.to_owned(), method.to_owned(), seconds));
        }
    }

    /// The mean wall time of every finished cell, whatever its benchmark.
    pub fn mean_of_all(&self) -> Option<f64> {
        let n = self.finished.len();
        (n > 0).then(|| self.finished.iter().map(|(_, _, s)| s).sum::<f64>() / n as f64)
    }

    /// The wall time of a cell of `benchmark` and `method`, if any cell of that benchmark has
    /// finished.
    pub fn estimate(&self, benchmark: &str, method: &str) -> Option<Estimate> {
        let mean = |same_method: bool| {
            let times: Vec<f64> = self
                .finished
                .iter()
                .filter(|(b, m, _)| b == benchmark && (m == method) == same_method)
                .map(|(_, _, s)| *s)
                .collect();
            (!times.is_empty()).then(|| Estimate {
                seconds: times.iter().sum::<f64>() / times.len() as f64,
                of: times.len(),
                same_method,
            })
        };
        mean(true).or_else(|| mean(false))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_cell_is_estimated_from_its_own_method_first_then_its_benchmarks_others_then_not_at_all() {
        let mut times = WallTimes::default();
        times.add("four_rooms", "every-1", 2000.0);
        times.add("four_rooms", "every-1", 1000.0);
        times.add("four_rooms", "every-5", 300.0);
        let own = times.estimate("four_rooms", "every-1").unwrap();
        assert_eq!((own.seconds, own.of, own.same_method), (1500.0, 2, true));
        let others = times.estimate("four_rooms", "every-15").unwrap();
        assert_eq!(
            (others.seconds, others.of, others.same_method),
            (1100.0, 3, false)
        );
        assert_eq!(times.estimate("maze", "every-1"), None);
        assert_eq!(times.mean_of_all(), Some(1100.0));
    }
}
