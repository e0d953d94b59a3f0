//! The control plane: small JSON files in the run directory, written atomically.
//!
//! Data (trajectories, weights, queries, labels) travels over shared memory; the slow,
//! human-scale facts travel as files so that any tool, `huge status` included, can read
//! them without joining the run:
//!
//! ```text
//! status/<actor>.json    each actor, every heartbeat: pid, counters, versions (the heartbeat)
//! status/supervisor.json restarts and state of every actor
//! control/stop           present = every actor finishes its current work and exits
//! ```

use anyhow::{Context, Result};
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

/// What an actor reports about itself each heartbeat.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct ActorStatus {
    pub name: String,
    pub role: String,
    pub pid: u32,
    /// Seconds since the Unix epoch of this write: a stale one means the actor hangs.
    pub heartbeat_unix: f64,
    pub started_unix: f64,
    /// Monotone counters (env_steps, episodes, updates, labels, dropped_*, ...).
    pub counters: BTreeMap<String, u64>,
    /// Last values (policy_version, eval_success, ...). A value that is not a number (JSON
    /// has no NaN: serde writes null) is left out when read, rather than failing the read.
    #[serde(deserialize_with = "finite_values")]
    pub values: BTreeMap<String, f64>,
}

fn finite_values<'de, D: serde::Deserializer<'de>>(
    d: D,
) -> Result<BTreeMap<String, f64>, D::Error> {
    let raw = BTreeMap::<String, Option<f64>>::deserialize(d)?;
    Ok(raw.into_iter().filter_map(|(k, v)| Some((k, v?))).collect())
}

/// The supervisor's view of one actor.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct SupervisedActor {
    pub name: String,
    pub pid: u32,
    pub restarts: u32,
    pub state: String,
}

#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct SupervisorStatus {
    pub pid: u32,
    pub heartbeat_unix: f64,
    pub actors: Vec<SupervisedActor>,
}

pub fn now_unix() -> f64 {
    std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map(|d| d.as_secs_f64())
        .unwrap_or(0.0)
}

pub fn status_dir(run_dir: &Path) -> PathBuf {
    run_dir.join("status")
}

pub fn stop_file(run_dir: &Path) -> PathBuf {
    run_dir.join("control").join("stop")
}

/// Writes `value` as JSON to `path` through a temporary file and a rename.
pub fn write_json_atomic<T: Serialize>(path: &Path, value: &T) -> Result<()> {
    let dir = path.parent().context("status path has no parent")?;
    std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
    let tmp = dir.join(format!(
        ".{}.tmp",
        path.file_name()
            .and_then(|n| n.to_str())
            .unwrap_or("status")
    ));
    std::fs::write(&tmp, serde_json::to_vec_pretty(value)?)
        .with_context(|| format!("writing {}", tmp.display()))?;
    std::fs::rename(&tmp, path).with_context(|| format!("renaming into {}", path.display()))?;
    Ok(())
}

pub fn read_json<T: for<'de> Deserialize<'de>>(path: &Path) -> Result<T> {
    let bytes = std::fs::read(path).with_context(|| format!("reading {}", path.display()))?;
    serde_json::from_slice(&bytes)
        .with_context(|| format!("{} is not valid status JSON", path.display()))
}

/// All actors' latest status files, by name.
pub fn read_actor_statuses(run_dir: &Path) -> BTreeMap<String, ActorStatus> {
    let mut out = BTreeMap::new();
    let Ok(entries) = std::fs::read_dir(status_dir(run_dir)) else {
        return out;
    };
    for entry in entries.flatten() {
        let path = entry.path();
        let name = path
            .file_stem()
            .and_then(|n| n.to_str())
            .unwrap_or_default()
            .to_owned();
        if path.extension().and_then(|e| e.to_str()) != Some("json") || name == "supervisor" {
            continue;
        }
        if let Ok(status) = read_json::<ActorStatus>(&path) {
            out.insert(name, status);
        }
    }
    out
}

/// Peak (VmHWM) and current (VmRSS) resident memory of process `pid`, in bytes, from
/// `/proc/PID/status`; `None` where there is no such file (another OS, a process that is gone).
pub fn process_memory(pid: u32) -> Option<(u64, u64)> {
    parse_memory(&std::fs::read_to_string(format!("/proc/{pid}/status")).ok()?)
}

/// [`process_memory`] of this process.
pub fn own_memory() -> Option<(u64, u64)> {
    parse_memory(&std::fs::read_to_string("/proc/self/status").ok()?)
}

fn parse_memory(status: &str) -> Option<(u64, u64)> {
    let kib = |key: &str| {
        status
            .lines()
            .find_map(|l| l.strip_prefix(key))
            .and_then(|v| v.trim().trim_end_matches("kB").trim().parse::<u64>().ok())
            .map(|k| k * 1024)
    };
    Some((kib("VmHWM:")?, kib("VmRSS:")?))
}

/// Rate of a counter between two snapshots of the same actor, per second.
pub fn rate(before: &ActorStatus, after: &ActorStatus, counter: &str) -> Option<f64> {
    let dt = after.heartbeat_unix - before.heartbeat_unix;
    let (a, b) = (before.counters.get(counter)?, after.counters.get(counter)?);
    (dt > 0.0 && b >= a).then(|| (b - a) as f64 / dt)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Regression: a NaN value (written as null) made the whole status unreadable, so a
    /// restarted actor lost the counters it resumes from.
    #[test]
    fn a_status_with_a_null_value_still_reads_with_its_counters() {
        let text = r#"{"name": "rollout-0", "role": "rollout", "pid": 7, "heartbeat_unix": 1.0,
            "started_unix": 0.5, "counters": {"incarnation": 0, "episodes": 12},
            "values": {"eval_success": null, "policy_version": 3.0}}"#;
        let s: ActorStatus = serde_json::from_str(text).unwrap();
        assert_eq!(s.counters["episodes"], 12);
        assert_eq!(s.values.get("policy_version"), Some(&3.0));
        assert!(!s.values.contains_key("eval_success"));
    }

    #[test]
    fn memory_is_read_from_proc_status_in_bytes() {
        let text = "Name:\tx\nVmHWM:\t  2048 kB\nVmRSS:\t  1024 kB\n";
        assert_eq!(parse_memory(text), Some((2048 * 1024, 1024 * 1024)));
        assert_eq!(parse_memory("Name:\tx\n"), None);
        #[cfg(target_os = "linux")]
        {
            let (hwm, rss) = own_memory().expect("/proc/self/status");
            assert!(hwm >= rss && rss > 0);
        }
    }
}
