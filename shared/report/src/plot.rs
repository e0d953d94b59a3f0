//! The learning curve: eval success ratio (left axis) and eval mean final distance (right
//! axis) against timesteps, as a PNG.

use std::path::Path;
use std::sync::OnceLock;

use anyhow::{anyhow, Context, Result};
use plotters::prelude::*;
use plotters::style::FontStyle;

use crate::MetricsRow;

const SIZE: (u32, u32) = (800, 500);
/// The font family every plot of the project draws its text in (see [`fonts_available`]).
pub const FONT: &str = "sans-serif";
const SUCCESS_COLOR: RGBColor = RGBColor(31, 119, 180);
const DISTANCE_COLOR: RGBColor = RGBColor(214, 39, 40);

/// Where common systems keep a plain sans-serif font, tried in order.
const FONT_PATHS: &[&str] = &[
    "/usr/share/fonts/truetype/dejavu/DejaVuSans.ttf",
    "/usr/share/fonts/TTF/DejaVuSans.ttf",
    "/usr/share/fonts/dejavu/DejaVuSans.ttf",
    "/System/Library/Fonts/Helvetica.ttc",
];

/// Registers a system font with plotters once per process; `true` if text can be drawn.
///
/// plotters' `ab_glyph` backend draws no text until a font is registered, and we read the font
/// at run time rather than linking fontconfig (`ttf` feature) or embedding one in the binary.
/// `register_font` wants `'static` bytes, hence the deliberate, one-off leak.
pub fn fonts_available() -> bool {
    static REGISTERED: OnceLock<bool> = OnceLock::new();
    *REGISTERED.get_or_init(|| {
        FONT_PATHS.iter().any(|path| {
            let Ok(bytes) = std::fs::read(path) else {
                return false;
            };
            let bytes: &'static [u8] = Box::leak(bytes.into_boxed_slice());
            plotters::style::register_font(FONT, FontStyle::Normal, bytes).is_ok()
        })
    })
}

/// Draws the learning curve of `rows` to the PNG at `path` (800x500).
///
/// Without a usable system font the curves, axes and grid are still drawn, only without any
/// text: plotters fails the whole drawing on the first text it cannot lay out, and a plot with
/// no labels is more useful than no plot.
pub fn plot_learning_curve(rows: &[MetricsRow], title: &str, path: &Path) -> Result<()> {
    draw(rows, title, path, fonts_available())
        .with_context(|| format!("cannot draw the learning curve to {}", path.display()))
}

fn draw(rows: &[MetricsRow], title: &str, path: &Path, text: bool) -> Result<()> {
    // plotters' errors borrow nothing but are not always `Send + Sync`; keep their message.
    let fail = |e: &dyn std::fmt::Display| anyhow!("{e}");

    let max_t = rows.iter().map(|r| r.timesteps).max().unwrap_or(0).max(1);
    let max_d = rows
        .iter()
        .map(|r| r.eval_distance)
        .filter(|d| d.is_finite())
        .fold(0.0f32, f32::max);
    let max_d = if max_d > 0.0 { max_d * 1.05 } else { 1.0 };

    let root = BitMapBackend::new(path, SIZE).into_drawing_area();
    root.fill(&WHITE).map_err(|e| fail(&e))?;

    let mut builder = ChartBuilder::on(&root);
    builder.margin(15);
    if text {
        builder
            .caption(title, (FONT, 22))
            .x_label_area_size(45)
            .y_label_area_size(60)
            .right_y_label_area_size(60);
    }
    let mut chart = builder
        .build_cartesian_2d(0u64..max_t, 0f32..1f32)
        .map_err(|e| fail(&e))?
        .set_secondary_coord(0u64..max_t, 0f32..max_d);

    // With no label areas plotters draws no labels, so the same calls work without a font.
    chart
        .configure_mesh()
        .x_desc("timesteps")
        .y_desc("eval success ratio")
        .x_label_formatter(&|t| compact(*t))
        .label_style((FONT, 14))
        .axis_desc_style((FONT, 16))
        .light_line_style(WHITE.mix(0.0))
        .draw()
        .map_err(|e| fail(&e))?;
    chart
        .configure_secondary_axes()
        .y_desc("eval mean final distance")
        .label_style((FONT, 14))
        .axis_desc_style((FONT, 16))
        .draw()
        .map_err(|e| fail(&e))?;

    let success: Vec<(u64, f32)> = rows
        .iter()
        .filter(|r| r.eval_success.is_finite())
        .map(|r| (r.timesteps, r.eval_success))
        .collect();
    let distance: Vec<(u64, f32)> = rows
        .iter()
        .filter(|r| r.eval_distance.is_finite())
        .map(|r| (r.timesteps, r.eval_distance))
        .collect();

    let line = |c: RGBColor| c.stroke_width(2);
    chart
        .draw_series(LineSeries::new(
            success.iter().copied(),
            line(SUCCESS_COLOR),
        ))
        .map_err(|e| fail(&e))?
        .label("eval success ratio (left)")
        .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], line(SUCCESS_COLOR)));
    chart
        .draw_series(
            success
                .iter()
                .map(|&p| Circle::new(p, 3, SUCCESS_COLOR.filled())),
        )
        .map_err(|e| fail(&e))?;
    chart
        .draw_secondary_series(LineSeries::new(
            distance.iter().copied(),
            line(DISTANCE_COLOR),
        ))
        .map_err(|e| fail(&e))?
        .label("eval mean final distance (right)")
        .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], line(DISTANCE_COLOR)));
    chart
        .draw_secondary_series(
            distance
                .iter()
                .map(|&p| Circle::new(p, 3, DISTANCE_COLOR.filled())),
        )
        .map_err(|e| fail(&e))?;

    if text {
        chart
            .configure_series_labels()
            .position(SeriesLabelPosition::MiddleRight)
            .label_font((FONT, 14))
            .background_style(WHITE.mix(0.85))
            .border_style(BLACK.mix(0.4))
            .draw()
            .map_err(|e| fail(&e))?;
    }
    root.present().map_err(|e| fail(&e))?;
    Ok(())
}

/// Timesteps as `950`, `12k`, `1.5M`: full numbers crowd the x axis.
pub fn compact(t: u64) -> String {
    match t {
        0..1_000 => t.to_string(),
        1_000..1_000_000 => trim(t as f64 / 1e3, "k"),
        _ => trim(t as f64 / 1e6, "M"),
    }
}

fn trim(x: f64, unit: &str) -> String {
    let s = format!("{x:.1}");
    format!("{}{unit}", s.strip_suffix(".0").unwrap_or(&s))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::metrics::tests::rows;

    fn png_size(path: &Path) -> (u32, u32) {
        let decoder = png::Decoder::new(std::fs::File::open(path).unwrap());
        let reader = decoder.read_info().unwrap();
        let info = reader.info();
        (info.width, info.height)
    }

    #[test]
    fn the_learning_curve_png_is_written() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("curve.png");
        plot_learning_curve(&rows(), "pointmass_rooms / huge / seed 7", &path).unwrap();
        assert_eq!(png_size(&path), SIZE);
    }

    #[test]
    fn the_learning_curve_is_drawn_without_text_when_there_is_no_font() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("curve.png");
        draw(&rows(), "no font", &path, false).unwrap();
        assert_eq!(png_size(&path), SIZE);
        // An empty run still gets a (blank) plot rather than an error.
        draw(&[], "empty", &path, false).unwrap();
        assert_eq!(png_size(&path), SIZE);
    }

    #[test]
    fn timesteps_are_labelled_compactly() {
        assert_eq!(compact(950), "950");
        assert_eq!(compact(12_000), "12k");
        assert_eq!(compact(1_500_000), "1.5M");
    }
}
