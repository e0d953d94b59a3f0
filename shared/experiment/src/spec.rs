//! The experiment file (`configs/experiments/*.toml`): its schema, its validation, and the grid
//! of cells it names.
//!
//! Everything is checked before anything runs: the file's own keys (unknown ones are refused),
//! the configs it names (they must exist), its names (unique, usable as directory names), and
//! every (benchmark, method) pair's overrides, by loading the config through
//! [`huge_config::RunConfig::load`] exactly as `huge run` will.

use std::collections::BTreeSet;
use std::path::{Path, PathBuf};

use anyhow::{anyhow, bail, Context, Result};
use huge_config::RunConfig;
use serde::Deserialize;

/// The schema of an experiment file. See the crate documentation for an example.
#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct ExperimentFile {
    /// Results go to `runs/experiments/<name>/` under the repository root unless `--out`.
    name: String,
    #[serde(default)]
    description: String,
    /// The seeds every (benchmark, method) pair runs with.
    seeds: Vec<u64>,
    /// `huge run --lockstep` (one process, deterministic) or the multi-process pipeline.
    #[serde(default = "yes")]
    lockstep: bool,
    /// Overrides for every cell, applied first.
    #[serde(default)]
    set: Vec<String>,
    #[serde(default, rename = "benchmark")]
    benchmarks: Vec<BenchmarkEntry>,
    #[serde(default, rename = "method")]
    methods: Vec<MethodEntry>,
}

fn yes() -> bool {
    true
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct BenchmarkEntry {
    /// A config file, relative to the repository root (the experiment file's `../../`).
    config: PathBuf,
    /// The benchmark's name in directories and tables (default: the config's file stem).
    #[serde(default)]
    name: Option<String>,
    /// `run.timesteps` for every method on this benchmark (default: the config's own).
    #[serde(default)]
    budget: Option<u64>,
    /// Overrides for this benchmark, applied after the experiment's.
    #[serde(default)]
    set: Vec<String>,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct MethodEntry {
    name: String,
    /// Overrides for this method, applied last (after the benchmark's and the budget);
    /// `{benchmark}` in one stands for the benchmark's name (per-benchmark demonstrations:
    /// `run.demos="configs/demos/{benchmark}.safetensors"`).
    #[serde(default)]
    set: Vec<String>,
    /// Overrides the experiment's `lockstep` for this method.
    #[serde(default)]
    lockstep: Option<bool>,
}

/// One benchmark of the grid.
#[derive(Debug, Clone, PartialEq)]
pub struct Benchmark {
    /// The name in directories, file names and tables.
    pub name: String,
    /// The config file (absolute).
    pub config: PathBuf,
}

/// One run of the grid: a benchmark, a method and a seed.
#[derive(Debug, Clone, PartialEq)]
pub struct Cell {
    pub benchmark: String,
    pub method: String,
    pub seed: u64,
    /// The benchmark's config file (absolute).
    pub config: PathBuf,
    /// `--set` overrides in the order they are applied: the experiment's, the benchmark's,
    /// `run.timesteps=<budget>`, the method's.
    pub overrides: Vec<String>,
    pub lockstep: bool,
    /// The run directory, `<out>/<benchmark>/<method>/s<seed>/` (absolute).
    pub dir: PathBuf,
    /// The config the cell's `huge run` resolves to (its seed included): what a finished
    /// cell's `config.toml` must equal to count as this experiment's.
    pub resolved: RunConfig,
}

impl Cell {
    /// `run.timesteps` of the cell's config once every override is applied.
    pub fn budget(&self) -> u64 {
        self.resolved.run.timesteps
    }

    /// `rollout.horizon` of the cell's config: what the original charges per episode.
    pub fn horizon(&self) -> usize {
        self.resolved.rollout.horizon
    }

    /// `benchmark/method/s<seed>`, as progress lines and messages show a cell.
    pub fn id(&self) -> String {
        format!("{}/{}/s{}", self.benchmark, self.method, self.seed)
    }
}

/// A validated experiment: its names and every cell, in the order they run and are listed
/// (benchmark by benchmark, then method by method, then seed by seed).
#[derive(Debug, Clone)]
pub struct Grid {
    pub name: String,
    pub description: String,
    /// The experiment file as given.
    pub file: PathBuf,
    /// The repository root the file's paths are relative to (absolute).
    pub root: PathBuf,
    /// Where cells and results go (absolute).
    pub out: PathBuf,
    pub benchmarks: Vec<Benchmark>,
    pub methods: Vec<String>,
    pub seeds: Vec<u64>,
    pub cells: Vec<Cell>,
}

/// A name that becomes a directory or a file name: letters, digits, `_`, `-` and `.`, not
/// starting with a dot.
fn check_name(what: &str, name: &str) -> Result<(), String> {
    if !name.is_empty()
        && !name.starts_with('.')
        && name
            .chars()
            .all(|c| c.is_ascii_alphanumeric() || matches!(c, '_' | '-' | '.'))
    {
        Ok(())
    } else {
        Err(format!(
            "{what} {name:?}: expected letters, digits, `_`, `-` or `.` (it names a directory), not starting with `.`"
        ))
    }
}

impl Grid {
    /// Reads and validates an experiment file. `out` replaces the default output directory
    /// (`runs/experiments/<name>/` under the repository root); a relative `out` is taken
    /// from the current directory.
    pub fn load(file: &Path, out: Option<&Path>) -> Result<Grid> {
        let shown = file.display();
        let text = std::fs::read_to_string(file)
            .with_context(|| format!("cannot read the experiment file {shown}"))?;
        let table: toml::Table =
            toml::from_str(&text).map_err(|e| anyhow!("{shown}: not valid TOML: {e}"))?;
        let spec: ExperimentFile = serde_path_to_error::deserialize(toml::Value::Table(table))
            .map_err(|e| {
                let key = e.path().to_string();
                let key = if key == "." {
                    "(top level)".into()
                } else {
                    key
                };
                anyhow!("{shown}: key `{key}`: {}", e.into_inner().message())
            })?;
        let fail = |key: &str, message: String| anyhow!("{shown}: key `{key}`: {message}");

        check_name("the experiment name", &spec.name).map_err(|m| fail("name", m))?;
        if spec.seeds.is_empty() {
            return Err(fail(
                "seeds",
                "the list of seeds is empty: expected at least one, e.g. seeds = [0, 1]".into(),
            ));
        }
        let mut seen = BTreeSet::new();
        if let Some(s) = spec.seeds.iter().find(|s| !seen.insert(**s)) {
            return Err(fail("seeds", format!("seed {s} is listed twice")));
        }
        if spec.benchmarks.is_empty() {
            return Err(fail(
                "benchmark",
                "no [[benchmark]]: expected at least one".into(),
            ));
        }
        if spec.methods.is_empty() {
            return Err(fail(
                "method",
                "no [[method]]: expected at least one".into(),
            ));
        }
        let mut seen = BTreeSet::new();
        for (i, m) in spec.methods.iter().enumerate() {
            check_name("the method name", &m.name)
                .map_err(|msg| fail(&format!("method[{i}].name"), msg))?;
            if !seen.insert(m.name.as_str()) {
                return Err(fail(
                    &format!("method[{i}].name"),
                    format!("the method name {:?} is used twice", m.name),
                ));
            }
        }

        // The repository root: the experiment file lives in <root>/configs/experiments/.
        let absolute = std::fs::canonicalize(file)
            .with_context(|| format!("cannot resolve the experiment file {shown}"))?;
        let root = absolute
            .parent()
            .and_then(Path::parent)
            .and_then(Path::parent)
            .map(Path::to_owned)
            .ok_or_else(|| {
                anyhow!("{shown}: expected it in <repository>/configs/experiments/, whose paths it is relative to")
            })?;

        let mut benchmarks = Vec::new();
        let mut seen = BTreeSet::new();
        for (i, b) in spec.benchmarks.iter().enumerate() {
            let config = root.join(&b.config);
            if !config.is_file() {
                return Err(fail(
                    &format!("benchmark[{i}].config"),
                    format!(
                        "no config file {} (paths are relative to the repository root {})",
                        config.display(),
                        root.display()
                    ),
                ));
            }
            let name = match &b.name {
                Some(n) => n.clone(),
                None => b
                    .config
                    .file_stem()
                    .map(|s| s.to_string_lossy().into_owned())
                    .unwrap_or_default(),
            };
            check_name("the benchmark name", &name)
                .map_err(|m| fail(&format!("benchmark[{i}].name"), m))?;
            if name == "logs" {
                return Err(fail(
                    &format!("benchmark[{i}].name"),
                    "`logs` is where the cells' logs go: give the benchmark another `name`".into(),
                ));
            }
            if !seen.insert(name.clone()) {
                return Err(fail(
                    &format!("benchmark[{i}]"),
                    format!("the benchmark name {name:?} is used twice (give one a `name`)"),
                ));
            }
            benchmarks.push(Benchmark { name, config });
        }

        let cwd = std::env::current_dir().context("cannot read the current directory")?;
        let out = match out {
            Some(o) => cwd.join(o),
            None => root.join("runs").join("experiments").join(&spec.name),
        };

        // Every (benchmark, method) pair through the config loader `huge run` uses; all the
        // refusals at once, so that a grid is fixed in one go.
        let mut cells = Vec::new();
        let mut refusals = Vec::new();
        for (entry, bench) in spec.benchmarks.iter().zip(&benchmarks) {
            for method in &spec.methods {
                let mut overrides = spec.set.clone();
                overrides.extend(entry.set.iter().cloned());
                if let Some(budget) = entry.budget {
                    overrides.push(format!("run.timesteps={budget}"));
                }
                overrides.extend(
                    method
                        .set
                        .iter()
                        .map(|s| s.replace("{benchmark}", &bench.name)),
                );
                let config = match RunConfig::load(&bench.config, &overrides) {
                    Ok(c) => c,
                    Err(e) => {
                        // A message may span lines: one line per refusal.
                        let message = e.to_string();
                        let message = message.split_whitespace().collect::<Vec<_>>().join(" ");
                        refusals.push(format!(
                            "benchmark `{}`, method `{}`: {message}",
                            bench.name, method.name
                        ));
                        continue;
                    }
                };
                for &seed in &spec.seeds {
                    cells.push(Cell {
                        benchmark: bench.name.clone(),
                        method: method.name.clone(),
                        seed,
                        config: bench.config.clone(),
                        overrides: overrides.clone(),
                        lockstep: method.lockstep.unwrap_or(spec.lockstep),
                        dir: out
                            .join(&bench.name)
                            .join(&method.name)
                            .join(format!("s{seed}")),
                        resolved: RunConfig {
                            seed,
                            ..config.clone()
                        },
                    });
                }
            }
        }
        if !refusals.is_empty() {
            bail!(
                "{shown}: {} refused; nothing was run:\n  {}",
                if refusals.len() == 1 {
                    "a cell's config is".to_owned()
                } else {
                    format!("{} (benchmark, method) configs are", refusals.len())
                },
                refusals.join("\n  ")
            );
        }

        Ok(Grid {
            name: spec.name,
            description: spec.description,
            file: file.to_owned(),
            root,
            out,
            benchmarks,
            methods: spec.methods.into_iter().map(|m| m.name).collect(),
            seeds: spec.seeds,
            cells,
        })
    }
}
