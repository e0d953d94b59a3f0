//! The run directory: where everything a run leaves behind goes.

use anyhow::{bail, Context, Result};
use std::path::{Path, PathBuf};

/// In `checkpoints/`: the policy of the latest evaluation that reached `run.success_threshold`,
/// saved by whoever evaluated (`policy.safetensors` is the learner's latest weights).
pub const SOLVED_POLICY: &str = "policy-solved.safetensors";

/// Where a run directory keeps [`SOLVED_POLICY`].
pub fn solved_policy_path(run_dir: &Path) -> PathBuf {
    run_dir.join("checkpoints").join(SOLVED_POLICY)
}

pub struct RunDir {
    pub path: PathBuf,
    pub name: String,
}

impl RunDir {
    /// Creates a fresh run directory. An existing non-empty one is refused, never overwritten.
    pub fn create(path: &Path) -> Result<RunDir> {
        if path.exists()
            && std::fs::read_dir(path)
                .map(|mut d| d.next().is_some())
                .unwrap_or(true)
        {
            bail!("run directory {} already exists and is not empty; choose another --name or --run-dir", path.display());
        }
        for sub in ["checkpoints", "logs"] {
            std::fs::create_dir_all(path.join(sub))
                .with_context(|| format!("creating {}", path.join(sub).display()))?;
        }
        let name = path
            .file_name()
            .map(|n| n.to_string_lossy().into_owned())
            .unwrap_or_else(|| "run".into());
        Ok(RunDir {
            path: path.to_owned(),
            name,
        })
    }

    pub fn config_path(&self) -> PathBuf {
        self.path.join("config.toml")
    }
    pub fn curve_path(&self) -> PathBuf {
        self.path.join("curve.png")
    }
    pub fn checkpoint(&self, model: &str) -> PathBuf {
        self.path
            .join("checkpoints")
            .join(format!("{model}.safetensors"))
    }
    pub fn log_path(&self, process: &str) -> PathBuf {
        self.path.join("logs").join(format!("{process}.log"))
    }
}

/// The resolved config a run directory holds (`config.toml`) with `overrides` (`key=value`)
/// applied, for the commands that read a run after the fact (`huge inspect`, `huge eval`).
pub fn read_run_config(run_dir: &Path, overrides: &[String]) -> Result<huge_config::RunConfig> {
    let path = run_dir.join("config.toml");
    if !path.exists() {
        bail!(
            "{}: not a run directory (no config.toml)",
            run_dir.display()
        );
    }
    Ok(huge_config::RunConfig::load(&path, overrides)?)
}

/// A default run name: `<env>-<algorithm>-s<seed>-<unix time>`.
pub fn default_run_name(env: &str, algorithm: &str, seed: u64) -> String {
    let now = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map(|d| d.as_secs())
        .unwrap_or(0);
    format!("{env}-{algorithm}-s{seed}-{now}")
}
