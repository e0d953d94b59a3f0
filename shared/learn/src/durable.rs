//! The files a restarted actor resumes from (weight checkpoints, the replay buffer): written so
//! that a crash or a power loss at any point leaves a whole file to resume from, and read so
//! that a damaged one costs one checkpoint interval, not the run.
//!
//! A write goes to `NAME.partial.EXT`, is synced to disk, the current file becomes
//! `NAME.prev.EXT` (a hard link, so `NAME.EXT` never goes missing), the new one is renamed over
//! `NAME.EXT`, and the directory is synced (the renames themselves are durable). A read that
//! fails on `NAME.EXT` (truncated, corrupt, unreadable) warns and reads `NAME.prev.EXT`.

use anyhow::{Context, Result};
use std::fs::File;
use std::path::{Path, PathBuf};

/// `dir/NAME.EXT` -> `dir/NAME.WORD.EXT`.
fn sibling(path: &Path, word: &str) -> PathBuf {
    let stem = path.file_stem().unwrap_or_default().to_string_lossy();
    match path.extension() {
        Some(ext) => path.with_file_name(format!("{stem}.{word}.{}", ext.to_string_lossy())),
        None => path.with_file_name(format!("{stem}.{word}")),
    }
}

/// Where the file before the latest write of `path` is kept.
pub fn previous_of(path: &Path) -> PathBuf {
    sibling(path, "prev")
}

/// Writes `path` through `write` (given the temporary path to write), durably: see the module.
pub fn write_durably(path: &Path, write: impl FnOnce(&Path) -> Result<()>) -> Result<()> {
    let tmp = sibling(path, "partial");
    write(&tmp)?;
    File::open(&tmp)
        .and_then(|f| f.sync_all())
        .with_context(|| format!("syncing {}", tmp.display()))?;
    let prev = previous_of(path);
    if path.exists() {
        match std::fs::remove_file(&prev) {
            Err(e) if e.kind() != std::io::ErrorKind::NotFound => {
                return Err(e).with_context(|| format!("removing {}", prev.display()))
            }
            _ => {}
        }
        std::fs::hard_link(path, &prev)
            .with_context(|| format!("keeping {} as {}", path.display(), prev.display()))?;
    }
    std::fs::rename(&tmp, path)
        .with_context(|| format!("moving {} into {}", tmp.display(), path.display()))?;
    let dir = path.parent().filter(|d| !d.as_os_str().is_empty());
    File::open(dir.unwrap_or(Path::new(".")))
        .and_then(|d| d.sync_all())
        .with_context(|| format!("syncing the directory of {}", path.display()))
}

/// Reads `path` with `read`; if that fails and the previous file exists, warns and reads that.
/// The error, when both fail, is the newer file's.
pub fn read_with_fallback<T>(path: &Path, mut read: impl FnMut(&Path) -> Result<T>) -> Result<T> {
    let error = match read(path) {
        Ok(value) => return Ok(value),
        Err(e) => e,
    };
    let prev = previous_of(path);
    if !prev.exists() {
        return Err(error);
    }
    tracing::warn!(
        "{:#}; falling back to the previous one, {}",
        error,
        prev.display()
    );
    read(&prev).map_err(|_| error)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn write_text(path: &Path, text: &str) -> Result<()> {
        write_durably(path, |tmp| Ok(std::fs::write(tmp, text)?))
    }

    fn read_text(path: &Path) -> Result<String> {
        read_with_fallback(path, |p| {
            let text = std::fs::read_to_string(p)?;
            anyhow::ensure!(text.starts_with("ok"), "{} is corrupt", p.display());
            Ok(text)
        })
    }

    #[test]
    fn a_write_keeps_the_previous_file_and_leaves_no_partial_one() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("policy.safetensors");
        write_text(&path, "ok 1").unwrap();
        assert!(!previous_of(&path).exists());
        write_text(&path, "ok 2").unwrap();
        assert_eq!(std::fs::read_to_string(&path).unwrap(), "ok 2");
        assert_eq!(
            previous_of(&path),
            dir.path().join("policy.prev.safetensors")
        );
        assert_eq!(std::fs::read_to_string(previous_of(&path)).unwrap(), "ok 1");
        assert!(!dir.path().join("policy.partial.safetensors").exists());
    }

    #[test]
    fn a_corrupt_file_falls_back_to_the_previous_one() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("replay.safetensors");
        write_text(&path, "ok 1").unwrap();
        write_text(&path, "ok 2").unwrap();
        std::fs::write(&path, "garbage").unwrap();
        assert_eq!(read_text(&path).unwrap(), "ok 1");
        // With no previous file the newer file's error is the answer.
        std::fs::remove_file(previous_of(&path)).unwrap();
        let err = read_text(&path).unwrap_err().to_string();
        assert!(err.contains("replay.safetensors is corrupt"), "{err}");
    }
}
