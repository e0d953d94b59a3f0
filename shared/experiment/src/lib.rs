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
//! from scratch. A finished cell counts only while its `config.toml` (the resolved config its
//! `huge run` wrote) equals what the file resolves to now: one that ran with another config
//! (a shipped config changed since) stops `huge experiment` before anything runs or is written
//! (`--collect` and `--print-commands` too), naming the cell and the keys that differ;
//! `--dry-run` marks it. Ctrl-C or a kill of the runner stops its children too (they get
//! SIGTERM, stop cleanly, and get no marker); a `huge run` that exits 0 but says it was
//! interrupted before its budget gets no marker either. `--jobs N` runs N cells at once, except
//! that a multi-process cell (`lockstep = false`) runs alone: its actors use every core and its
//! results depend on their timing;
//! `<out>/.lock` (held by the runner and its children) refuses a second runner on the same
//! grid, also while the cells of a killed one are still stopping.
//!
//! `--dry-run` lists every cell in order: its state, budget, estimated wall time (the mean of
//! the finished cells of the same benchmark and method, else of that benchmark's other
//! methods, saying which; the runner's ETA sums the same estimates) and command. `--print-commands` prints the
//! same cells in the same order as self-contained shell lines with the runner's semantics
//! (`test -e DIR/cell.done || { rm -rf DIR && huge run ... && touch DIR/cell.done; }`), for
//! GNU parallel or a job array; paths are relative to the current directory when under it,
//! so run them from there. `--collect` afterwards reads what they left.
//!
//! Outputs, in the output directory (also after `--collect`): `results.csv` (one row per
//! finished cell), `results.md` (a table per benchmark: per method, final and best eval
//! distance as mean +- std across seeds, the paper's and the robust success, solved k of n,
//! the median horizon-charged steps run, median timesteps, labels and wall time to solved), `curve-<benchmark>.png` (mean eval
//! success and distance against timesteps with a +- std band, one colour per method),
//! `solved-<benchmark>.png` (the labels and env steps each seed needed to be solved, per
//! method, with their median), `logs/` (each cell's `huge run` output) and
//! `experiment.toml` (the file as last run).
//!
//! # Wiring it into the `huge` CLI (`actors/main.rs`; `actors/cli/main.rs` after the reorganisation)
//!
//! Add `huge-experiment.workspace = true` to the root package's `[dependencies]`, this
//! variant to `enum Command`:
//!
//! ```ignore
//! /// Run a grid of runs (benchmarks x methods x seeds) from an experiment file, resumably.
//! Experiment {
//!     /// An experiment file, e.g. configs/experiments/d10.toml.
//!     file: PathBuf,
//!     /// Where the cells and the results go (default: runs/experiments/<name>/ under the
//!     /// repository root).
//!     #[arg(long)]
//!     out: Option<PathBuf>,
//!     /// How many cells run at once.
//!     #[arg(long, default_value_t = 1)]
//!     jobs: usize,
//!     /// List the cells, their commands and their estimated cost; run nothing.
//!     #[arg(long, conflicts_with_all = ["print_commands", "collect"])]
//!     dry_run: bool,
//!     /// Print one shell command per cell (for GNU parallel or a job array); run nothing.
//!     #[arg(long, conflicts_with = "collect")]
//!     print_commands: bool,
//!     /// Only read the cells' run directories and write the results.
//!     #[arg(long)]
//!     collect: bool,
//! },
//! ```
//!
//! and this arm to the `match` in `real_main`:
//!
//! ```ignore
//! Command::Experiment { file, out, jobs, dry_run, print_commands, collect } => {
//!     let options = huge_experiment::ExperimentOptions {
//!         file,
//!         out,
//!         jobs,
//!         mode: huge_experiment::Mode::from_flags(dry_run, print_commands, collect)?,
//!         huge: std::env::current_exe().context("finding the huge binary")?,
//!     };
//!     huge_experiment::run_experiment(&options, &mut std::io::stdout().lock())?;
//!     Ok(())
//! }
//! ```
//!
//! The listing (`--dry-run`) and the commands (`--print-commands`) go to the writer given
//! (stdout); progress and the paths written go to stderr. The function returns an error when
//! the file is refused or when a cell failed (after writing the results of the others).

mod cell;
mod estimate;
mod plot;
mod results;
mod runner;
mod spec;

use std::io::Write;
use std::path::PathBuf;

use anyhow::{bail, Context, Result};

pub use cell::{shell_quote, CellState, CELL_DONE};
pub use plot::{band, plot_band_curves, plot_to_solved, BandPoint, SeedOutcome};
pub use results::{
    collect, median, results_csv, results_markdown, write_outputs, CellResult, Collected, Missing,
    RESULTS_CSV, RESULTS_HEADER, RESULTS_MD,
};
pub use runner::{run_grid, RunReport};
pub use spec::{Benchmark, Cell, Grid};

/// What `huge experiment` does with the grid.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Mode {
    /// Run the unfinished cells, then write the results.
    Run,
    /// List the cells with their command and estimated cost; run nothing.
    DryRun,
    /// Print one resumable shell command per cell; run nothing.
    PrintCommands,
    /// Write the results from the cells' run directories; run nothing.
    Collect,
}

impl Mode {
    /// The mode from the CLI's flags; at most one may be set.
    pub fn from_flags(dry_run: bool, print_commands: bool, collect: bool) -> Result<Mode> {
        match (dry_run, print_commands, collect) {
            (false, false, false) => Ok(Mode::Run),
            (true, false, false) => Ok(Mode::DryRun),
            (false, true, false) => Ok(Mode::PrintCommands),
            (false, false, true) => Ok(Mode::Collect),
            _ => bail!("--dry-run, --print-commands and --collect exclude one another"),
        }
    }
}

/// The parsed options of `huge experiment`.
#[derive(Debug, Clone)]
pub struct ExperimentOptions {
    /// The experiment file.
    pub file: PathBuf,
    /// The output directory (default: `runs/experiments/<name>/` under the repository root).
    pub out: Option<PathBuf>,
    /// Cells at once (at least 1).
    pub jobs: usize,
    pub mode: Mode,
    /// The `huge` binary each cell runs (the CLI passes `std::env::current_exe()`).
    pub huge: PathBuf,
}

/// What an invocation did.
#[derive(Debug, Clone)]
pub struct Outcome {
    /// Cells in the grid.
    pub cells: usize,
    /// For [`Mode::Run`]: what the runner did.
    pub run: Option<RunReport>,
    /// Cells with a result (for `Run` and `Collect`).
    pub results: usize,
    /// Cells without one, as `benchmark/method/s<seed>: why`.
    pub missing: Vec<String>,
    /// Files written.
    pub written: Vec<PathBuf>,
}

/// `huge experiment`: loads and validates the experiment file, then does what `mode` says.
/// Listings and commands go to `stdout`; progress to stderr.
pub fn run_experiment(options: &ExperimentOptions, stdout: &mut dyn Write) -> Result<Outcome> {
    if options.jobs == 0 {
        bail!("--jobs 0: expected at least one cell at a time");
    }
    let grid = Grid::load(&options.file, options.out.as_deref())?;
    let cwd = std::env::current_dir().context("cannot read the current directory")?;
    if options.mode != Mode::DryRun {
        refuse_cells_of_another_config(&grid, &cwd)?;
    }
    let mut outcome = Outcome {
        cells: grid.cells.len(),
        run: None,
        results: 0,
        missing: Vec::new(),
        written: Vec::new(),
    };
    match options.mode {
        Mode::DryRun => {
            dry_run(&grid, &options.huge, &cwd, stdout)?;
            return Ok(outcome);
        }
        Mode::PrintCommands => {
            for cell in &grid.cells {
                writeln!(
                    stdout,
                    "{}",
                    cell.resumable_command_line(&options.huge, &cwd)
                )?;
            }
            return Ok(outcome);
        }
        Mode::Run => outcome.run = Some(run_grid(&grid, &options.huge, options.jobs)?),
        Mode::Collect => {}
    }
    let collected = collect(&grid);
    outcome.results = collected.results.len();
    outcome.missing = collected
        .missing
        .iter()
        .map(|m| format!("{}: {}", grid.cells[m.cell].id(), m.reason))
        .collect();
    outcome.written = write_outputs(&grid, &collected)?;
    eprintln!(
        "experiment {}: {} of {} cells have results",
        grid.name, outcome.results, outcome.cells
    );
    if !outcome.missing.is_empty() {
        eprintln!("missing:\n  {}", outcome.missing.join("\n  "));
    }
    for path in &outcome.written {
        eprintln!("wrote {}", cell::shown(path, &cwd).display());
    }
    if let Some(report) = &outcome.run {
        if !report.failed.is_empty() {
            bail!(
                "{} of {} cells failed (run the same command again to retry them):\n  {}",
                report.failed.len(),
                outcome.cells,
                report
                    .failed
                    .iter()
                    .map(|(id, why)| format!("{id}: {why}"))
                    .collect::<Vec<_>>()
                    .join("\n  ")
            );
        }
    }
    Ok(outcome)
}

/// Finished cells are kept only while they are this experiment's: one that ran with another
/// config than the file resolves to now stops everything before anything runs or is written,
/// so that a table never mixes two settings.
fn refuse_cells_of_another_config(grid: &Grid, cwd: &std::path::Path) -> Result<()> {
    let stale: Vec<String> = grid
        .cells
        .iter()
        .filter(|c| c.state() == CellState::Finished)
        .filter_map(|c| {
            c.ran_with_another_config()
                .map(|why| format!("{}: {why}", cell::shown(&c.dir, cwd).display()))
        })
        .collect();
    if stale.is_empty() {
        return Ok(());
    }
    let (results, them, they) = if stale.len() == 1 {
        ("its result is", "it", "it")
    } else {
        ("their results are", "them", "they")
    };
    bail!(
        "{}: {} ran with another config than this file gives now, so {results} not this \
         experiment's; nothing was run or written. Move {them} away to run {them} again, or \
         restore the config {they} ran with:\n  {}",
        cell::shown(&grid.file, cwd).display(),
        plural(stale.len(), "finished cell"),
        stale.join("\n  ")
    )
}

/// `1 cell`, `4 cells`.
pub(crate) fn plural(n: usize, what: &str) -> String {
    format!("{n} {what}{}", if n == 1 { "" } else { "s" })
}

/// `--dry-run`: every cell in order with its state, budget, estimated cost and command.
fn dry_run(
    grid: &Grid,
    huge: &std::path::Path,
    cwd: &std::path::Path,
    out: &mut dyn Write,
) -> Result<()> {
    let walls = estimate::finished_walls(grid);
    let times = estimate::WallTimes::of_walls(grid, &walls);
    writeln!(
        out,
        "experiment {}: {} cells = {} x {} x {}; output {}",
        grid.name,
        grid.cells.len(),
        plural(grid.benchmarks.len(), "benchmark"),
        plural(grid.methods.len(), "method"),
        plural(grid.seeds.len(), "seed"),
        cell::shown(&grid.out, cwd).display()
    )?;
    let (mut todo, mut steps, mut known, mut known_s) = (0usize, 0u64, 0usize, 0.0f64);
    for (i, c) in grid.cells.iter().enumerate() {
        let state = c.state();
        let another_config = (state == CellState::Finished)
            .then(|| c.ran_with_another_config())
            .flatten();
        let estimate = match (state, walls[i], another_config) {
            (CellState::Finished, _, Some(why)) => {
                format!("finished, but {why} (move it away to run it again)")
            }
            (CellState::Finished, Some(w), None) => {
                format!("finished, took {}", runner::duration(w))
            }
            (CellState::Finished, None, None) => "finished".to_owned(),
            _ => {
                todo += 1;
                steps += c.budget();
                let left = if state == CellState::Partial {
                    "to run again (unfinished directory)"
                } else {
                    "to run"
                };
                match times.estimate(&c.benchmark, &c.method) {
                    None => format!("{left}, wall time unknown"),
                    Some(e) => {
                        known += 1;
                        known_s += e.seconds;
                        let of = if e.same_method {
                            format!("{}/{}", c.benchmark, c.method)
                        } else {
                            format!("{} cells of other methods", c.benchmark)
                        };
                        format!(
                            "{left}, ~{} (mean of {} finished {of})",
                            runner::duration(e.seconds),
                            e.of
                        )
                    }
                }
            }
        };
        writeln!(
            out,
            "[{}/{}] {} {} seed {}: budget {} env steps, {estimate}",
            i + 1,
            grid.cells.len(),
            c.benchmark,
            c.method,
            c.seed,
            c.budget()
        )?;
        writeln!(out, "    {}", c.command_line(huge, cwd))?;
    }
    if todo == 0 {
        writeln!(out, "nothing to run: every cell is finished")?;
        return Ok(());
    }
    let known = if known == 0 {
        "wall time unknown (no finished cell of the same benchmark)".to_owned()
    } else {
        format!(
            "wall time known for {known} of them: {} one at a time",
            runner::duration(known_s)
        )
    };
    writeln!(
        out,
        "to run: {todo} cells, {steps} env steps in all; {known}"
    )?;
    Ok(())
}
