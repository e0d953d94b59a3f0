//! Helpers the benches share: are we measuring or only checking (test mode), and the ratio of
//! a figure to its baseline, read back from criterion's own estimates of this run.
#![allow(dead_code)] // each bench uses its own part

use std::path::PathBuf;

/// True under `cargo bench` (criterion gets `--bench`); false under `cargo test --benches`,
/// where criterion runs every bench once and the comparisons must stay quick and offline.
pub fn measuring() -> bool {
    std::env::args().any(|a| a == "--bench")
}

/// Where criterion writes its estimates (its own rule: `CRITERION_HOME`, else the target dir).
pub fn criterion_dir() -> PathBuf {
    if let Some(home) = std::env::var_os("CRITERION_HOME") {
        return home.into();
    }
    let target = std::env::var_os("CARGO_TARGET_DIR")
        .map(PathBuf::from)
        .unwrap_or_else(|| PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("target"));
    target.join("criterion")
}

/// Median and median absolute deviation, in nanoseconds per iteration.
#[derive(Clone, Copy, Debug)]
pub struct Estimate {
    pub median_ns: f64,
    pub mad_ns: f64,
}

/// Criterion's estimate of `group/id` (as in `target/criterion/group/id/new/`) from this run.
pub fn estimate(group: &str, id: &str) -> Option<Estimate> {
    let path = criterion_dir()
        .join(group)
        .join(id)
        .join("new/estimates.json");
    let json: serde_json::Value = serde_json::from_slice(&std::fs::read(path).ok()?).ok()?;
    Some(Estimate {
        median_ns: json["median"]["point_estimate"].as_f64()?,
        mad_ns: json["median_abs_dev"]["point_estimate"].as_f64()?,
    })
}

/// A duration in the unit that reads best.
pub fn human(ns: f64) -> String {
    if ns >= 1e6 {
        format!("{:.2} ms", ns / 1e6)
    } else if ns >= 1e3 {
        format!("{:.2} us", ns / 1e3)
    } else {
        format!("{ns:.0} ns")
    }
}

/// Prints one line: the figure, its baseline, and how many times faster the figure is.
pub fn print_ratio(what: &str, ours: Estimate, baseline_name: &str, baseline: Estimate) {
    println!(
        "ratio {what}: {} +- {} against {baseline_name} {} +- {}: {:.2}x",
        human(ours.median_ns),
        human(ours.mad_ns),
        human(baseline.median_ns),
        human(baseline.mad_ns),
        baseline.median_ns / ours.median_ns
    );
}
