//! What each seed needed to be solved, per method: labels (left panel) and env steps (right
//! panel), one dot per solved seed and a bar at their median; a seed not solved within its
//! budget is a cross at the top of the panel. The axes of the paper's ablation figures
//! (labels and timesteps to success against the setting studied).

use std::path::Path;

use anyhow::{anyhow, Context, Result};
use huge_report::{compact, fonts_available, FONT};
use plotters::prelude::*;
use plotters::style::text_anchor::{HPos, Pos, VPos};

use super::PALETTE;

const SIZE: (u32, u32) = (1000, 450);
/// The x axis counts hundredths of a column (plotters formats only integer axes with key
/// points of one's choosing): method `i` is centred at `i * COLUMN`.
const COLUMN: i32 = 100;
/// Seeds of one method are spread over this much of its column so that equal values stay
/// visible.
const SPREAD: i32 = 40;

/// One seed's outcome, in the order of the experiment's seeds (so a seed keeps its place in
/// its column whichever others have finished).
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum SeedOutcome {
    Solved {
        labels: u64,
        timesteps: u64,
    },
    /// Its budget ran out first.
    Unsolved,
    /// No finished cell yet: nothing is drawn.
    NotRun,
}

impl SeedOutcome {
    fn solved(&self) -> Option<(u64, u64)> {
        match *self {
            SeedOutcome::Solved { labels, timesteps } => Some((labels, timesteps)),
            _ => None,
        }
    }
}

/// Draws `path`: for each `(method, seeds)` in order, one column per panel. Without a system
/// font it is drawn without text.
pub fn plot_to_solved(
    series: &[(String, Vec<SeedOutcome>)],
    title: &str,
    path: &Path,
) -> Result<()> {
    draw(series, title, path, fonts_available())
        .with_context(|| format!("cannot draw what the seeds needed to {}", path.display()))
}

/// The methods' names under their columns; when one is wider than its column, every other
/// name goes a line lower so that neighbours do not overlap.
fn draw_names<DB: DrawingBackend>(
    area: &DrawingArea<DB, plotters::coord::Shift>,
    column_at: impl Fn(usize) -> (i32, i32),
    names: &[&str],
) -> Result<(), DrawingAreaErrorKind<DB::ErrorType>> {
    let style = (FONT, 13).into_font().color(&BLACK);
    let (base_x, base_y) = area.get_base_pixel();
    let column_px = column_at(1).0 - column_at(0).0;
    let mut widest = 0;
    for name in names {
        widest = widest.max(area.estimate_text_size(name, &style)?.0 as i32);
    }
    let stagger = widest + 6 > column_px;
    for (i, name) in names.iter().enumerate() {
        let (x, y) = column_at(i);
        let line = if stagger { (i % 2) as i32 * 16 } else { 0 };
        area.draw(&Text::new(
            name.to_string(),
            (x - base_x, y - base_y + 8 + line),
            style.pos(Pos::new(HPos::Center, VPos::Top)),
        ))?;
    }
    Ok(())
}

fn median(values: &mut [u64]) -> Option<f64> {
    values.sort_unstable();
    let n = values.len();
    match n {
        0 => None,
        _ if n % 2 == 1 => Some(values[n / 2] as f64),
        _ => Some((values[n / 2 - 1] + values[n / 2]) as f64 / 2.0),
    }
}

fn draw(series: &[(String, Vec<SeedOutcome>)], title: &str, path: &Path, text: bool) -> Result<()> {
    draw_on(BitMapBackend::new(path, SIZE), series, title, text)
}

fn draw_on<DB: DrawingBackend>(
    backend: DB,
    series: &[(String, Vec<SeedOutcome>)],
    title: &str,
    text: bool,
) -> Result<()>
where
    DB::ErrorType: 'static,
{
    let fail = |e: &dyn std::fmt::Display| anyhow!("{e}");
    let root = backend.into_drawing_area();
    root.fill(&WHITE).map_err(|e| fail(&e))?;
    let root = if text {
        root.titled(title, (FONT, 20)).map_err(|e| fail(&e))?
    } else {
        root
    };
    let (left, right) = root.split_horizontally(SIZE.0 / 2);
    let columns = series.len().max(1);
    let names: Vec<&str> = series.iter().map(|(name, _)| name.as_str()).collect();

    for (panel, area) in [(0, &left), (1, &right)] {
        let value = |&(labels, steps): &(u64, u64)| if panel == 0 { labels } else { steps };
        let top = series
            .iter()
            .flat_map(|(_, seeds)| seeds.iter().filter_map(SeedOutcome::solved))
            .map(|o| value(&o))
            .max()
            .unwrap_or(0)
            .max(1) as f64
            * 1.15;
        let x_range = (-COLUMN / 2..columns as i32 * COLUMN - COLUMN / 2)
            .with_key_points((0..columns as i32).map(|i| i * COLUMN).collect());
        let mut builder = ChartBuilder::on(area);
        builder.margin(15);
        if text {
            builder.x_label_area_size(48).y_label_area_size(60);
        }
        let mut chart = builder
            .build_cartesian_2d(x_range, 0f64..top)
            .map_err(|e| fail(&e))?;
        chart
            .configure_mesh()
            .y_desc(if panel == 0 {
                "labels to solved"
            } else {
                "env steps to solved"
            })
            .x_label_formatter(&|_| String::new())
            .y_label_formatter(&|y| compact(y.max(0.0) as u64))
            .label_style((FONT, 13))
            .axis_desc_style((FONT, 15))
            .disable_x_mesh()
            .light_line_style(WHITE.mix(0.0))
            .draw()
            .map_err(|e| fail(&e))?;
        if text {
            let column_at = |i: usize| chart.backend_coord(&(i as i32 * COLUMN, 0.0));
            draw_names(area, column_at, &names).map_err(|e| fail(&e))?;
        }
        for (i, (_, seeds)) in series.iter().enumerate() {
            let color = PALETTE[i % PALETTE.len()];
            let offset = |k: usize| match seeds.len() {
                0 | 1 => 0,
                n => SPREAD * k as i32 / (n as i32 - 1) - SPREAD / 2,
            };
            let x = i as i32 * COLUMN;
            let mut solved: Vec<u64> = seeds
                .iter()
                .filter_map(SeedOutcome::solved)
                .map(|o| value(&o))
                .collect();
            if let Some(m) = median(&mut solved) {
                chart
                    .draw_series(std::iter::once(PathElement::new(
                        vec![(x - SPREAD * 3 / 4, m), (x + SPREAD * 3 / 4, m)],
                        color.stroke_width(3),
                    )))
                    .map_err(|e| fail(&e))?;
            }
            for (k, outcome) in seeds.iter().enumerate() {
                let at = x + offset(k);
                match outcome {
                    SeedOutcome::NotRun => continue,
                    SeedOutcome::Solved { labels, timesteps } => chart
                        .draw_series(std::iter::once(Circle::new(
                            (at, value(&(*labels, *timesteps)) as f64),
                            5,
                            color.filled(),
                        )))
                        .map_err(|e| fail(&e))?,
                    SeedOutcome::Unsolved => chart
                        .draw_series(std::iter::once(Cross::new(
                            (at, top * 0.97),
                            6,
                            color.stroke_width(2),
                        )))
                        .map_err(|e| fail(&e))?,
                };
            }
        }
    }
    root.present().map_err(|e| fail(&e))?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn solved(labels: u64, timesteps: u64) -> SeedOutcome {
        SeedOutcome::Solved { labels, timesteps }
    }

    #[test]
    fn the_median_of_solved_seeds_ignores_their_order() {
        assert_eq!(median(&mut [30, 10, 20]), Some(20.0));
        assert_eq!(median(&mut [40, 10, 30, 20]), Some(25.0));
        assert_eq!(median(&mut []), None);
    }

    #[test]
    fn unsolved_seeds_are_drawn_and_a_method_without_cells_draws_nothing() {
        let series = vec![
            (
                "solved".to_owned(),
                vec![solved(100, 1_000), solved(120, 1_500)],
            ),
            (
                "unsolved".to_owned(),
                vec![SeedOutcome::Unsolved, SeedOutcome::NotRun],
            ),
            (
                "not-run".to_owned(),
                vec![SeedOutcome::NotRun, SeedOutcome::NotRun],
            ),
        ];
        let mut pixels = vec![0u8; (SIZE.0 * SIZE.1 * 3) as usize];
        draw_on(
            BitMapBackend::with_buffer(&mut pixels, SIZE),
            &series,
            "test",
            false,
        )
        .unwrap();
        let count = |c: RGBColor| {
            pixels
                .chunks_exact(3)
                .filter(|p| p == &[c.0, c.1, c.2])
                .count()
        };
        assert!(count(PALETTE[0]) > 0, "the solved seeds' dots and median");
        assert!(count(PALETTE[1]) > 0, "the unsolved seeds' crosses");
        assert_eq!(count(PALETTE[2]), 0, "a method with no finished cell");
    }

    #[test]
    fn the_figure_is_drawn_with_unsolved_seeds_and_methods_without_any() {
        let dir = tempfile::tempdir().unwrap();
        let series = vec![
            (
                "noise-0".to_owned(),
                vec![
                    solved(2_540, 28_220),
                    SeedOutcome::NotRun,
                    SeedOutcome::Unsolved,
                ],
            ),
            (
                "noise-1.0".to_owned(),
                vec![SeedOutcome::Unsolved, SeedOutcome::Unsolved],
            ),
            ("not-run".to_owned(), vec![]),
        ];
        for text in [true, false] {
            let path = dir.path().join(format!("solved-{text}.png"));
            draw(&series, "test", &path, text && fonts_available()).unwrap();
            assert_eq!(crate::plot::png_size(&path), SIZE);
        }
    }
}
