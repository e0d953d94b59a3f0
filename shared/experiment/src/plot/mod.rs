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

/// Reads a PNG's header: the file is a PNG of this width and height.
#[cfg(test)]
pub(crate) fn png_size(path: &std::path::Path) -> (u32, u32) {
    let bytes = std::fs::read(path).unwrap();
    assert_eq!(&bytes[1..4], b"PNG", "{}", path.display());
    let width = u32::from_be_bytes(bytes[16..20].try_into().unwrap());
    let height = u32::from_be_bytes(bytes[20..24].try_into().unwrap());
    (width, height)
}
