//! The run directory: where everything a run leaves behind goes. Every path of it is named
//! here once; the other crates ask for them.

use anyhow::{bail, Context, Result};
use huge_ipc::RunId;
use std::path::{Path, PathBuf};

/// In `checkpoints/`: the policy of the latest evaluation that reached `run.success_threshold`,
/// saved by whoever evaluated (`policy.safetensors` is the learner's latest weights).
pub const SOLVED_POLICY: &str = "policy-solved.safetensors";

/// Beside [`SOLVED_POLICY`]: the evaluation that saved it ([`SolvedEvaluation`]).
pub const SOLVED_EVALUATION: &str = "policy-solved.json";

/// The evaluation whose weights are the run's solved policy: what it measured and the seed
/// all its draws came from, so that `huge eval --solved --replay` can repeat it exactly.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct SolvedEvaluation {
    /// The run's training episodes when it ran.
    pub episodes: u64,
    pub seed: u64,
    pub paper_episodes: usize,
    pub paper_success: f64,
    pub robust_episodes: usize,
    pub robust_success: f64,
}

/// The label database's file name (people's answers, through the web labeller).
pub const LABELS_DB: &str = "labels.sqlite";

/// The name of a kept selector checkpoint before its episode count.
const SELECTOR_HISTORY: &str = "selector-e";

/// An existing (or new) run directory and the paths in it.
#[derive(Clone, Debug)]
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
        Ok(RunDir::at(path))
    }

    /// The run directory at `path`, as it is (nothing is created or checked).
    pub fn at(path: &Path) -> RunDir {
        let name = path
            .file_name()
            .map(|n| n.to_string_lossy().into_owned())
            .unwrap_or_else(|| "run".into());
        RunDir {
            path: path.to_owned(),
            name,
        }
    }

    pub fn config_path(&self) -> PathBuf {
        self.path.join("config.toml")
    }
    pub fn curve_path(&self) -> PathBuf {
        self.path.join("curve.png")
    }
    /// The goal selector as it was after `episodes` episodes
    /// (`runtime.selector_history_every_episodes`).
    pub fn selector_history(&self, episodes: u64) -> PathBuf {
        self.checkpoint(&format!("{SELECTOR_HISTORY}{episodes:07}"))
    }

    /// The selector history the run kept ([`Self::selector_history`]), in episode order.
    pub fn selector_history_kept(&self) -> Vec<(u64, PathBuf)> {
        let mut kept: Vec<(u64, PathBuf)> = std::fs::read_dir(self.path.join("checkpoints"))
            .into_iter()
            .flatten()
            .flatten()
            .filter_map(|entry| {
                let name = entry.file_name().into_string().ok()?;
                let episodes = name
                    .strip_prefix(SELECTOR_HISTORY)?
                    .strip_suffix(".safetensors")?
                    .parse()
                    .ok()?;
                Some((episodes, entry.path()))
            })
            .collect();
        kept.sort();
        kept
    }

    /// `checkpoints/<model>.safetensors` (policy, selector, replay).
    pub fn checkpoint(&self, model: &str) -> PathBuf {
        self.path
            .join("checkpoints")
            .join(format!("{model}.safetensors"))
    }
    /// The weights of the latest evaluation that solved ([`SOLVED_POLICY`]).
    pub fn solved_policy(&self) -> PathBuf {
        self.path.join("checkpoints").join(SOLVED_POLICY)
    }
    /// The record of the evaluation that saved [`solved_policy`](Self::solved_policy).
    pub fn solved_evaluation(&self) -> PathBuf {
        self.path.join("checkpoints").join(SOLVED_EVALUATION)
    }
    pub fn read_solved_evaluation(&self) -> Result<SolvedEvaluation> {
        let path = self.solved_evaluation();
        let text = std::fs::read_to_string(&path)
            .with_context(|| format!("reading {}", path.display()))?;
        serde_json::from_str(&text).with_context(|| format!("parsing {}", path.display()))
    }
    pub fn log_path(&self, process: &str) -> PathBuf {
        self.path.join("logs").join(format!("{process}.log"))
    }
    pub fn labels_db(&self) -> PathBuf {
        self.path.join(LABELS_DB)
    }
    pub fn status_dir(&self) -> PathBuf {
        self.path.join("status")
    }
    /// `status/<actor>.json`.
    pub fn status_path(&self, actor: &str) -> PathBuf {
        self.status_dir().join(format!("{actor}.json"))
    }
    pub fn supervisor_status_path(&self) -> PathBuf {
        self.status_path("supervisor")
    }
    /// `control/stop`: written by the supervisor, "producers" first, then "all".
    pub fn stop_file(&self) -> PathBuf {
        self.path.join("control").join("stop")
    }
    pub fn run_id_path(&self) -> PathBuf {
        self.path.join("control").join("run_id")
    }

    /// The run's iceoryx2 namespace, kept in the run directory so that labellers attaching
    /// later (`huge label --run DIR`) find it.
    pub fn run_id(&self) -> Result<RunId> {
        let path = self.run_id_path();
        let text = std::fs::read_to_string(&path).with_context(|| {
            format!(
                "reading {}: is {} a multi-process run directory (huge run without --lockstep)?",
                path.display(),
                self.path.display()
            )
        })?;
        Ok(RunId::new(text.trim())?)
    }

    /// Creates the run id file: `r<pid>-<seconds>`, unique on this machine, iceoryx2-safe.
    pub fn create_run_id(&self) -> Result<RunId> {
        let secs = std::time::SystemTime::now()
            .duration_since(std::time::UNIX_EPOCH)
            .map(|d| d.as_secs())
            .unwrap_or(0);
        let id = RunId::new(&format!("r{}-{secs}", std::process::id()))?;
        let path = self.run_id_path();
        std::fs::create_dir_all(path.parent().expect("has a parent"))?;
        std::fs::write(&path, id.as_str())?;
        Ok(id)
    }

    /// The resolved config the run directory holds (`config.toml`) with `overrides`
    /// (`key=value`) applied, for the commands that read a run after the fact.
    pub fn read_config(&self, overrides: &[String]) -> Result<huge_config::RunConfig> {
        let path = self.config_path();
        if !path.exists() {
            bail!(
                "{}: not a run directory (no config.toml)",
                self.path.display()
            );
        }
        Ok(huge_config::RunConfig::load(&path, overrides)?)
    }
}

/// A default run name: `<env>-<algorithm>-s<seed>-<unix time>`.
pub fn default_run_name(env: &str, algorithm: &str, seed: u64) -> String {
    let now = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map(|d| d.as_secs())
        .unwrap_or(0);
    format!("{env}-{algorithm}-s{seed}-{now}")
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn an_existing_run_directory_is_never_overwritten() {
        let dir = tempfile::tempdir().unwrap();
        std::fs::write(dir.path().join("precious.txt"), "keep").unwrap();
        let err = RunDir::create(dir.path()).err().unwrap().to_string();
        assert!(err.contains("already exists"), "{err}");
        assert_eq!(
            std::fs::read_to_string(dir.path().join("precious.txt")).unwrap(),
            "keep"
        );
    }

    #[test]
    fn a_run_id_written_is_read_back() {
        let dir = tempfile::tempdir().unwrap();
        let run = RunDir::create(&dir.path().join("r")).unwrap();
        assert!(run.run_id().is_err(), "no id yet");
        let id = run.create_run_id().unwrap();
        assert_eq!(run.run_id().unwrap().as_str(), id.as_str());
    }
}
