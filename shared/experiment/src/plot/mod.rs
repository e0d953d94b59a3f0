//! The figures of a grid: learning curves across seeds (`curves`) and what each seed needed
//! to be solved (`to_solved`), both drawn with plotters as `huge-report`'s single-run curve.

mod curves;
mod to_solved;

pub use curves::{band, plot_band_curves, BandPoint};
pub use to_solved::{plot_to_solved, SeedOutcome};

use plotters::style::RGBColor;

/// One colour per method, in the order of the experiment file (then around again).
pub(crate) const PALETTE: [RGBColor; 8] = [
    RGBColor(31, 119, 180),
    RGBColor(214, 39, 40),
    RGBColor(44, 160, 44),
    RGBColor(255, 127, 14),
    RGBColor(148, 103, 189),
    RGBColor(140, 86, 75),
    RGBColor(227, 119, 194),
    RGBColor(127, 127, 127),
];
/// Timesteps as `950`, `12k`, `1.5M`.
pub(crate) fn compact(t: u64) -> String {
    let trim = |x: f64, unit: &str| {
        let s = format!("{x:.1}");
        format!("{}{unit}", s.strip_suffix(".0").unwrap_or(&s))
    };
    match t {
        0..1_000 => t.to_string(),
        1_000..1_000_000 => trim(t as f64 / 1e3, "k"),
        _ => trim(t as f64 / 1e6, "M"),
    }
}
