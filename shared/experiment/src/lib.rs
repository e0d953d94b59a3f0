//! `huge experiment FILE.toml`: a grid of runs (benchmarks x methods x seeds) from one file,
//! run resumably, `--jobs N` at a time, and summed up as a results table and learning curves.
//!
//! # The experiment file
//!
//! It lives in `configs/experiments/`; config paths in it are relative to the repository root
//! (the file's `../../`). Unknown keys are refused.
//!
//! ```toml
//! name = "d10"                          # results in runs/experiments/<name>/ unless --out
//! description = "Table D.10: ..."       # optional, the first paragraph of results.md
//! seeds = [100, 101, 102, 103]          # every (benchmark, method) runs each seed
//! lockstep = true                       # optional (default true): huge run --lockstep
//! set = ["run.stop_on_success=false"]   # optional: overrides for every cell
//!
//! [[benchmark]]
//! config = "configs/four_rooms.toml"
//! budget = 400_000                      # optional: run.timesteps for every method here
//! set = ["eval.episodes=10"]            # optional: overrides for this benchmark
//! # name = "four_rooms_small"           # optional (default: the config's file stem)
//!
//! [[method]]
//! name = "huge"
//! set = ["run.algorithm=huge"]          # optional: overrides for this method
//! # lockstep = false                    # optional: this method's own choice
//! ```
//!
//! A cell is (benchmark, method, seed) and is one command,
//! `huge run CONFIG --seed S --run-dir <out>/<benchmark>/<method>/s<S>/ [--lockstep] --set ...`,
//! with the overrides in this order (a later one wins): the experiment's `set`, the
//! benchmark's `set`, `run.timesteps=<budget>`, the method's `set`. Override values parse as
//! `huge run --set` does (TOML, or a bare word as a string): `"learner.hidden=[64, 64]"`.
//!
//! Before anything runs, the file is checked (unknown keys, missing configs, repeated or
//! unusable names, an empty seed list) and every (benchmark, method) config is loaded with
//! its overrides through [`huge_config::RunConfig::load`], as `huge check` does; any refusal
//! stops everything, naming the experiment file, the config and the key.
//!
//! A cell is finished when its run directory has `summary.json` and `cell.done`, which the
//! runner writes once `huge run` exits 0. Finished cells are never run again; a directory
//! without the marker (a run killed halfway, or one that failed) is deleted and run again
//! from scratch. Ctrl-C or a kill of the runner stops its children too (they get SIGTERM, stop
//! cleanly, and get no marker).
//!

mod cell;
mod plot;
mod results;
mod spec;

pub use cell::{shell_quote, CellState, CELL_DONE};
pub use plot::{band, plot_band_curves, BandPoint};
pub use results::{
    collect, median, results_csv, results_markdown, write_outputs, CellResult, Collected, Missing,
    RESULTS_CSV, RESULTS_HEADER, RESULTS_MD,
};
pub use spec::{Benchmark, Cell, Grid};
