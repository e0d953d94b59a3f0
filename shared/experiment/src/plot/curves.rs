//! Learning curves across seeds: per method, the mean eval success (top panel) and eval
//! distance (bottom panel) against timesteps, with a mean +- std band (plotters, as
//! `huge-report`'s single-run curve).

use std::path::Path;

use anyhow::{anyhow, Context, Result};
use huge_report::{compact, fonts_available, MetricsRow, FONT};
use plotters::prelude::*;

use super::PALETTE;

const SIZE: (u32, u32) = (900, 800);
/// At most this many points per curve: the union of every seed's evaluation timesteps, thinned.
const MAX_POINTS: usize = 400;

/// One point of a curve aggregated across seeds.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BandPoint {
    pub timesteps: u64,
    pub mean: f64,
    /// Sample standard deviation across the seeds that count here (0 for one).
    pub std: f64,
    /// How many seeds count here.
    pub seeds: usize,
}

/// A run's value at `t`: linear between its evaluations, its last value after its last one
/// (a run stopped at success, or one whose budget ended, stays where it ended), and nothing
/// before its first evaluation.
fn value_at(run: &[(u64, f64)], t: u64) -> Option<f64> {
    let first = run.first()?;
    if t < first.0 {
        return None;
    }
    let after = run.partition_point(|p| p.0 <= t);
    if after == run.len() {
        return Some(run[run.len() - 1].1);
    }
    let (a, b) = (run[after - 1], run[after]);
    let w = (t - a.0) as f64 / (b.0 - a.0) as f64;
    Some(a.1 + w * (b.1 - a.1))
}

/// Aggregates seeds' curves (each `(timesteps, value)` in time order) on the union of their
/// timesteps (thinned to at most `MAX_POINTS`): mean and sample std of the seeds' values.
pub fn band(runs: &[Vec<(u64, f64)>]) -> Vec<BandPoint> {
    let mut grid: Vec<u64> = runs.iter().flatten().map(|p| p.0).collect();
    grid.sort_unstable();
    grid.dedup();
    if grid.len() > MAX_POINTS {
        let step = grid.len().div_ceil(MAX_POINTS);
        let last = *grid.last().expect("not empty");
        grid = grid.iter().copied().step_by(step).collect();
        if grid.last() != Some(&last) {
            grid.push(last);
        }
    }
    grid.into_iter()
        .filter_map(|t| {
            let values: Vec<f64> = runs.iter().filter_map(|r| value_at(r, t)).collect();
            if values.is_empty() {
                return None;
            }
            let (mean, std) = huge_report::mean_std(&values);
            Some(BandPoint {
                timesteps: t,
                mean,
                std,
                seeds: values.len(),
            })
        })
        .collect()
}

fn curve(rows: &[MetricsRow], value: impl Fn(&MetricsRow) -> f32) -> Vec<(u64, f64)> {
    let mut points: Vec<(u64, f64)> = rows
        .iter()
        .map(|r| (r.timesteps, value(r) as f64))
        .filter(|p| p.1.is_finite())
        .collect();
    points.sort_by_key(|p| p.0);
    // One value per timestep (the later evaluation wins), so interpolation never divides by 0.
    points.dedup_by(|later, earlier| {
        if later.0 == earlier.0 {
            earlier.1 = later.1;
            true
        } else {
            false
        }
    });
    points
}

/// Draws `curve-<benchmark>.png`: for each `(method, runs)` the mean eval success (top) and
/// eval distance (bottom) against timesteps, with a band of +- one standard deviation across
/// its runs. Without a system font the curves are drawn without text.
pub fn plot_band_curves(
    series: &[(String, Vec<&[MetricsRow]>)],
    title: &str,
    path: &Path,
) -> Result<()> {
    draw(series, title, path, fonts_available())
        .with_context(|| format!("cannot draw the curves to {}", path.display()))
}

fn draw(
    series: &[(String, Vec<&[MetricsRow]>)],
    title: &str,
    path: &Path,
    text: bool,
) -> Result<()> {
    let fail = |e: &dyn std::fmt::Display| anyhow!("{e}");
    let bands: Vec<(&str, Vec<BandPoint>, Vec<BandPoint>)> = series
        .iter()
        .map(|(name, runs)| {
            let success: Vec<_> = runs.iter().map(|r| curve(r, |x| x.eval_success)).collect();
            let distance: Vec<_> = runs.iter().map(|r| curve(r, |x| x.eval_distance)).collect();
            (name.as_str(), band(&success), band(&distance))
        })
        .collect();
    let max_t = bands
        .iter()
        .flat_map(|(_, s, d)| s.iter().chain(d))
        .map(|p| p.timesteps)
        .max()
        .unwrap_or(0)
        .max(1);
    let max_d = bands
        .iter()
        .flat_map(|(_, _, d)| d)
        .map(|p| (p.mean + p.std) as f32)
        .filter(|d| d.is_finite())
        .fold(0.0f32, f32::max);
    let max_d = if max_d > 0.0 { max_d * 1.05 } else { 1.0 };

    let root = BitMapBackend::new(path, SIZE).into_drawing_area();
    root.fill(&WHITE).map_err(|e| fail(&e))?;
    let (top, bottom) = root.split_vertically(SIZE.1 / 2);

    for (panel, area) in [(0, &top), (1, &bottom)] {
        let (y_max, y_desc) = if panel == 0 {
            (1.0f32, "eval success ratio")
        } else {
            (max_d, "eval mean final distance")
        };
        let mut builder = ChartBuilder::on(area);
        builder.margin(15);
        if text {
            if panel == 0 {
                builder.caption(title, (FONT, 20));
            }
            builder.x_label_area_size(40).y_label_area_size(60);
        }
        let mut chart = builder
            .build_cartesian_2d(0u64..max_t, 0f32..y_max)
            .map_err(|e| fail(&e))?;
        chart
            .configure_mesh()
            .x_desc("timesteps")
            .y_desc(y_desc)
            .x_label_formatter(&|t| compact(*t))
            .label_style((FONT, 13))
            .axis_desc_style((FONT, 15))
            .light_line_style(WHITE.mix(0.0))
            .draw()
            .map_err(|e| fail(&e))?;
        for (i, (name, success, distance)) in bands.iter().enumerate() {
            let color = PALETTE[i % PALETTE.len()];
            let points = if panel == 0 { success } else { distance };
            if points.is_empty() {
                continue;
            }
            let clamp = |v: f64| (v as f32).clamp(0.0, y_max);
            let mut outline: Vec<(u64, f32)> = points
                .iter()
                .map(|p| (p.timesteps, clamp(p.mean + p.std)))
                .collect();
            outline.extend(
                points
                    .iter()
                    .rev()
                    .map(|p| (p.timesteps, clamp(p.mean - p.std))),
            );
            chart
                .draw_series(std::iter::once(Polygon::new(
                    outline,
                    color.mix(0.2).filled(),
                )))
                .map_err(|e| fail(&e))?;
            let seeds = points.iter().map(|p| p.seeds).max().unwrap_or(0);
            let line = color.stroke_width(2);
            chart
                .draw_series(LineSeries::new(
                    points.iter().map(|p| (p.timesteps, clamp(p.mean))),
                    line,
                ))
                .map_err(|e| fail(&e))?
                .label(format!("{name} ({seeds} seeds)"))
                .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], line));
        }
        if text {
            chart
                .configure_series_labels()
                .position(if panel == 0 {
                    SeriesLabelPosition::LowerRight
                } else {
                    SeriesLabelPosition::UpperRight
                })
                .label_font((FONT, 13))
                .background_style(WHITE.mix(0.85))
                .border_style(BLACK.mix(0.4))
                .draw()
                .map_err(|e| fail(&e))?;
        }
    }
    root.present().map_err(|e| fail(&e))?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn seeds_are_interpolated_onto_the_union_of_their_timesteps() {
        // Seed a evaluates at 0, 10, 20; seed b at 0 and 20 and stops there.
        let a = vec![(0, 0.0), (10, 1.0), (20, 1.0)];
        let b = vec![(0, 0.0), (20, 0.5)];
        let c = vec![(10, 2.0), (30, 4.0)];
        let points = band(&[a, b, c]);
        let at = |t: u64| *points.iter().find(|p| p.timesteps == t).unwrap();
        // t = 0: a and b at 0; c has not evaluated yet.
        assert_eq!((at(0).mean, at(0).std, at(0).seeds), (0.0, 0.0, 2));
        // t = 10: a 1.0, b halfway to 0.5 (0.25), c 2.0: mean 3.25 / 3.
        let p = at(10);
        assert_eq!(p.seeds, 3);
        assert!((p.mean - 3.25 / 3.0).abs() < 1e-12, "{p:?}");
        // t = 30: a and b hold their last values (1.0 and 0.5), c is at 4.0.
        let p = at(30);
        assert!((p.mean - 5.5 / 3.0).abs() < 1e-12, "{p:?}");
        let var = [1.0f64, 0.5, 4.0]
            .iter()
            .map(|v| (v - 5.5 / 3.0).powi(2))
            .sum::<f64>()
            / 2.0;
        assert!((p.std - var.sqrt()).abs() < 1e-12, "{p:?}");
        assert_eq!(points.len(), 4);
    }

    #[test]
    fn the_band_plot_is_drawn_with_and_without_text() {
        let dir = tempfile::tempdir().unwrap();
        let row = |t: u64, s: f32, d: f32| MetricsRow {
            timesteps: t,
            episodes: t / 10,
            labels: 0,
            eval_success: s,
            eval_distance: d,
            robust_success: s,
            robust_distance: d,
            wall_s: 1.0,
        };
        let a = [row(0, 0.0, 1.0), row(100, 0.5, 0.5), row(200, 1.0, 0.0)];
        let b = [row(0, 0.0, 1.2), row(150, 0.2, 0.9)];
        let series = vec![
            ("huge".to_owned(), vec![&a[..], &b[..]]),
            ("gcsl".to_owned(), vec![&b[..]]),
            ("oracle".to_owned(), vec![]),
        ];
        for text in [true, false] {
            let path = dir.path().join(format!("curve-{text}.png"));
            draw(&series, "test", &path, text && fonts_available()).unwrap();
            assert_eq!(crate::plot::png_size(&path), SIZE);
        }
    }
}
