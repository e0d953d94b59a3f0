//! A cell on disk: whether it is finished, and the `huge run` command that makes it.

use std::borrow::Cow;
use std::collections::{BTreeMap, BTreeSet};
use std::path::{Path, PathBuf};

use huge_config::RunConfig;

use crate::spec::Cell;

/// The marker the runner writes into a cell's run directory once its `huge run` exited 0
/// (the printed commands `touch` it). With `summary.json` it makes the cell finished.
pub const CELL_DONE: &str = "cell.done";

/// Where a cell stands on disk.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum CellState {
    /// `summary.json` and `cell.done` are both there: never run again.
    Finished,
    /// The run directory exists without being finished (killed halfway, failed): deleted and
    /// started again from scratch.
    Partial,
    /// No run directory yet.
    Absent,
}

impl Cell {
    pub fn state(&self) -> CellState {
        if self.dir.join(huge_report::SUMMARY_FILE).is_file() && self.dir.join(CELL_DONE).is_file()
        {
            CellState::Finished
        } else if self.dir.exists() {
            CellState::Partial
        } else {
            CellState::Absent
        }
    }

    /// Why a finished cell's result is not this experiment's: it ran with another config than
    /// the experiment resolves to now (a shipped config or an override changed since), named
    /// by the keys that differ. Keys added since with the value the cell ran with do not count.
    pub fn ran_with_another_config(&self) -> Option<String> {
        let path = self.dir.join(CONFIG_FILE);
        if !path.exists() {
            // Nothing to check against (`huge run` always writes one).
            return None;
        }
        let ran = match RunConfig::load(&path, &[]) {
            Ok(ran) if ran == self.resolved => return None,
            Ok(ran) => ran,
            Err(e) => return Some(format!("its {CONFIG_FILE} does not load any more: {e}")),
        };
        let differences = config_differences(&ran, &self.resolved);
        let shown: Vec<&str> = differences.iter().take(4).map(String::as_str).collect();
        let more = differences.len().saturating_sub(shown.len());
        Some(format!(
            "it ran with {}{}",
            shown.join(", "),
            if more > 0 {
                format!(" and {more} more")
            } else {
                String::new()
            }
        ))
    }

    /// The arguments of `huge` for this cell, paths shown relative to `cwd` when under it.
    pub fn args(&self, cwd: &Path) -> Vec<String> {
        let mut args = vec![
            "run".to_owned(),
            shown(&self.config, cwd).display().to_string(),
            "--seed".to_owned(),
            self.seed.to_string(),
            "--run-dir".to_owned(),
            shown(&self.dir, cwd).display().to_string(),
        ];
        if self.lockstep {
            args.push("--lockstep".to_owned());
        }
        for o in &self.overrides {
            args.push("--set".to_owned());
            args.push(o.clone());
        }
        args
    }

    /// The cell's `huge run` as one shell command line.
    pub fn command_line(&self, huge: &Path, cwd: &Path) -> String {
        std::iter::once(huge.display().to_string())
            .chain(self.args(cwd))
            .map(|a| shell_quote(&a).into_owned())
            .collect::<Vec<_>>()
            .join(" ")
    }

    /// A self-contained shell command for GNU parallel or a job array, with the runner's
    /// semantics: a finished cell is skipped, a partial one is removed and run again, and
    /// the marker is written only when `huge run` exits 0.
    pub fn resumable_command_line(&self, huge: &Path, cwd: &Path) -> String {
        let dir = shown(&self.dir, cwd);
        let q = |p: PathBuf| shell_quote(&p.display().to_string()).into_owned();
        format!(
            "test -e {done} || {{ rm -rf {dir} && {run} && touch {done}; }}",
            done = q(dir.join(CELL_DONE)),
            dir = q(dir.clone()),
            run = self.command_line(huge, cwd),
        )
    }
}

/// The resolved config `huge run` writes into its run directory.
const CONFIG_FILE: &str = "config.toml";

/// `key = what it ran with (now: what it would be)` for each key where `ran` and `now` differ.
fn config_differences(ran: &RunConfig, now: &RunConfig) -> Vec<String> {
    fn flatten(prefix: &str, value: &toml::Value, out: &mut BTreeMap<String, String>) {
        match value {
            toml::Value::Table(table) => {
                for (key, v) in table {
                    let path = if prefix.is_empty() {
                        key.clone()
                    } else {
                        format!("{prefix}.{key}")
                    };
                    flatten(&path, v, out);
                }
            }
            other => {
                out.insert(prefix.to_owned(), other.to_string());
            }
        }
    }
    let table = |c: &RunConfig| {
        let mut out = BTreeMap::new();
        let value = toml::Value::try_from(c).expect("a validated config always serialises");
        flatten("", &value, &mut out);
        out
    };
    let (ran, now) = (table(ran), table(now));
    let keys: BTreeSet<&String> = ran.keys().chain(now.keys()).collect();
    let absent = "(absent)".to_owned();
    keys.into_iter()
        .filter(|k| ran.get(*k) != now.get(*k))
        .map(|k| {
            format!(
                "{k} = {} (now: {})",
                ran.get(k).unwrap_or(&absent),
                now.get(k).unwrap_or(&absent)
            )
        })
        .collect()
}

/// `path` relative to `cwd` when it lies under it (shorter commands), else as is.
pub fn shown(path: &Path, cwd: &Path) -> PathBuf {
    match path.strip_prefix(cwd) {
        Ok(rel) if !rel.as_os_str().is_empty() => rel.to_owned(),
        _ => path.to_owned(),
    }
}

/// Quotes a word for a POSIX shell: as is when it has only safe characters, else in single
/// quotes (a `'` inside becomes `'\''`).
pub fn shell_quote(word: &str) -> Cow<'_, str> {
    let safe = !word.is_empty()
        && word
            .chars()
            .all(|c| c.is_ascii_alphanumeric() || "_-+=:,./@%".contains(c));
    if safe {
        Cow::Borrowed(word)
    } else {
        Cow::Owned(format!("'{}'", word.replace('\'', r"'\''")))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn shell_quoting_leaves_plain_words_and_quotes_the_rest() {
        assert_eq!(shell_quote("run.timesteps=3000"), "run.timesteps=3000");
        assert_eq!(
            shell_quote("configs/four_rooms.toml"),
            "configs/four_rooms.toml"
        );
        assert_eq!(
            shell_quote("learner.hidden=[64, 64]"),
            "'learner.hidden=[64, 64]'"
        );
        assert_eq!(shell_quote("it's"), r"'it'\''s'");
        assert_eq!(shell_quote(""), "''");
        assert_eq!(shell_quote("$HOME"), "'$HOME'");
    }

    #[test]
    fn paths_under_the_current_directory_are_shown_relative() {
        let cwd = Path::new("/repo");
        assert_eq!(
            shown(Path::new("/repo/configs/a.toml"), cwd),
            Path::new("configs/a.toml")
        );
        assert_eq!(
            shown(Path::new("/elsewhere/a.toml"), cwd),
            Path::new("/elsewhere/a.toml")
        );
        assert_eq!(shown(Path::new("/repo"), cwd), Path::new("/repo"));
    }
}
