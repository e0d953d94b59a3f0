//! The control plane: small JSON files in the run directory, written atomically, one serde
//! struct per role.
//!
//! Data (trajectories, weights, queries, labels, evaluations) travels over shared memory; the
//! slow, human-scale facts travel as files so that any tool, `huge status` included, can read
//! them without joining the run. Each actor writes `status/<actor>.json` every heartbeat: the
//! [`Header`] every actor has, the tag `role`, and its role's fields, flat:
//!
//! ```json
//! {"name": "learner", "pid": 7, "heartbeat_unix": 1.0, "started_unix": 0.5, "incarnation": 0,
//!  "memory": {"peak_bytes": 1, "resident_bytes": 1}, "role": "learner", "updates": 300, ...}
//! ```
//! A value that is not a number (an oracle distance before the first episode) is `null`.

use anyhow::{Context, Result};
use serde::{de::DeserializeOwned, Deserialize, Serialize};
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use crate::RunDir;

/// What every actor reports about itself, whatever its role.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Header {
    pub name: String,
    pub pid: u32,
    /// Seconds since the Unix epoch of this write (for people and rates; the supervisor
    /// judges hangs by `beats` on its own monotonic clock, not by this wall-clock time).
    pub heartbeat_unix: f64,
    /// Heartbeats this process has written, this one included: a new value is a sign of life.
    #[serde(default)]
    pub beats: u64,
    pub started_unix: f64,
    /// 0 for the first process of this actor, +1 per restart.
    pub incarnation: u64,
    /// Its own resident memory, so that readers need not read /proc of another process.
    pub memory: Option<Memory>,
}

#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Memory {
    /// Peak resident memory (VmHWM).
    pub peak_bytes: u64,
    /// Resident memory now (VmRSS).
    pub resident_bytes: u64,
}

/// The learner: GCSL updates owed and done, what it received, how stale the acting policy was.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct LearnerStatus {
    /// GCSL updates so far (the published policy's version), across incarnations.
    pub updates: u64,
    /// Trajectories received by this incarnation.
    pub trajectories: u64,
    /// Explore episodes received (what the schedule owes updates for), across incarnations.
    pub explore_episodes: u64,
    /// Env steps of training trajectories received, across incarnations.
    pub steps_received: u64,
    /// Trajectories this incarnation restored from the saved replay buffer.
    pub restored_trajectories: u64,
    /// Updates the schedule owes and the learner has not done yet.
    pub updates_due: u64,
    /// Policy lag (updates between the acting policy and the learner's), summed, and the
    /// number of trajectories summed: readers take the mean over any window.
    pub policy_lag_sum: u64,
    pub policy_lag_trajectories: u64,
    pub policy_lag: u64,
    /// Messages this incarnation refused and skipped (another protocol version, a header
    /// that disagrees with its payload): counted, never fatal.
    #[serde(default)]
    pub refused_messages: u64,
}

/// A rollout worker: the run's budget (env steps, episodes) and, for worker 0, evaluations.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct RolloutStatus {
    pub index: u32,
    /// Across incarnations: the totals are the run's budget.
    pub env_steps: u64,
    pub episodes: u64,
    pub evals: u64,
    pub policy_version: u64,
    pub selector_version: u64,
    pub eval_success: Option<f64>,
    pub eval_distance: Option<f64>,
    /// The robust evaluation's success at the latest evaluation.
    #[serde(default)]
    pub robust_success: Option<f64>,
    /// Diagnostics by the oracle (never shown to the algorithm).
    pub frontier_goal_distance: Option<f64>,
    pub best_explored_distance: Option<f64>,
    pub go_end_distance: Option<f64>,
    /// Goal-space cells its training states entered (`rollout.visit_cell` on a side).
    #[serde(default)]
    pub visited_cells: u64,
    pub sent_trajectories: u64,
    pub waited_sends: u64,
    pub dropped_trajectories: u64,
    /// Trajectories an outside reader (a tap, not the run's learner or selector) missed
    /// because it did not keep up; the run never waits for one.
    #[serde(default)]
    pub dropped_for_outside_readers: u64,
    /// Times it forgave a learner that stopped moving (a restarted learner).
    pub learner_resyncs: u64,
    /// Updates it waits for before its next episode (0 when not waiting).
    pub waiting_for_learner: u64,
    /// Waiting for the first policy and selector weights (a worker that just started).
    #[serde(default)]
    pub waiting_for_weights: bool,
    /// Messages this incarnation refused and skipped (another protocol version, a header
    /// that disagrees with its payload): counted, never fatal.
    #[serde(default)]
    pub refused_messages: u64,
}

/// The goal-selector trainer: queries, labels, rounds.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct SelectorStatus {
    /// Answers labellers gave (left, right, don't know), across incarnations.
    pub labels: u64,
    pub rounds: u64,
    pub queries: u64,
    pub timed_out: u64,
    /// Answers that came for a query this trainer no longer waits for (a slow labeller).
    pub unknown_labels: u64,
    /// Stored answers to an earlier incarnation's queries that came after this one started:
    /// trained on.
    pub late_labels: u64,
    /// Preferences this incarnation read from the label database at its start.
    pub recovered_labels: u64,
    /// Preferences replayed from another run (`labels.replay_from`).
    pub replayed_labels: u64,
    pub trajectories: u64,
    pub pending_queries: u64,
    pub comparisons: u64,
    pub validation_accuracy: Option<f64>,
    /// Messages this incarnation refused and skipped (another protocol version, a header
    /// that disagrees with its payload): counted, never fatal.
    #[serde(default)]
    pub refused_messages: u64,
}

/// A synthetic labeller (the run's own, or one attached by hand).
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct LabellerStatus {
    pub labels: u64,
    /// Messages this incarnation refused and skipped (another protocol version, a header
    /// that disagrees with its payload): counted, never fatal.
    #[serde(default)]
    pub refused_messages: u64,
}

/// The web labeller.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct WebLabellerStatus {
    /// Answers published to the selector trainer.
    pub labels: u64,
    /// Answers stored (a question with overlap stores several).
    pub answers: u64,
    pub timed_out: u64,
    pub queries: u64,
    pub published: u64,
    pub pending_queries: u64,
    pub leases: u64,
    pub port: u16,
}

/// One status file's role part, tagged by `role`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(tag = "role", rename_all = "snake_case")]
pub enum RoleStatus {
    Learner(LearnerStatus),
    Rollout(RolloutStatus),
    Selector(SelectorStatus),
    Labeller(LabellerStatus),
    WebLabeller(WebLabellerStatus),
}

/// A role's status type: what it writes each heartbeat.
pub trait Role: Serialize + DeserializeOwned + Default + Clone {
    /// The tag in the file (`role`).
    const ROLE: &'static str;
    /// The producers (rollout workers, labellers) stop first, so that consumers drain them.
    const PRODUCER: bool;
    fn from_status(status: RoleStatus) -> Option<Self>;
}

macro_rules! role {
    ($ty:ty, $variant:ident, $tag:literal, $producer:literal) => {
        impl Role for $ty {
            const ROLE: &'static str = $tag;
            const PRODUCER: bool = $producer;
            fn from_status(status: RoleStatus) -> Option<Self> {
                match status {
                    RoleStatus::$variant(s) => Some(s),
                    _ => None,
                }
            }
        }
    };
}
role!(LearnerStatus, Learner, "learner", false);
role!(RolloutStatus, Rollout, "rollout", true);
role!(SelectorStatus, Selector, "selector", false);
role!(LabellerStatus, Labeller, "labeller", true);
role!(WebLabellerStatus, WebLabeller, "web_labeller", true);

/// A status file as read back: the header and the role's fields.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ActorStatus {
    #[serde(flatten)]
    pub header: Header,
    #[serde(flatten)]
    pub role: RoleStatus,
}

impl ActorStatus {
    pub fn learner(&self) -> Option<&LearnerStatus> {
        match &self.role {
            RoleStatus::Learner(s) => Some(s),
            _ => None,
        }
    }
    pub fn rollout(&self) -> Option<&RolloutStatus> {
        match &self.role {
            RoleStatus::Rollout(s) => Some(s),
            _ => None,
        }
    }
    pub fn selector(&self) -> Option<&SelectorStatus> {
        match &self.role {
            RoleStatus::Selector(s) => Some(s),
            _ => None,
        }
    }
    pub fn role_name(&self) -> &'static str {
        match &self.role {
            RoleStatus::Learner(_) => LearnerStatus::ROLE,
            RoleStatus::Rollout(_) => RolloutStatus::ROLE,
            RoleStatus::Selector(_) => SelectorStatus::ROLE,
            RoleStatus::Labeller(_) => LabellerStatus::ROLE,
            RoleStatus::WebLabeller(_) => WebLabellerStatus::ROLE,
        }
    }
    /// Env steps taken (rollout workers), for rates.
    pub fn env_steps(&self) -> Option<u64> {
        self.rollout().map(|r| r.env_steps)
    }
    /// GCSL updates done (the learner), for rates.
    pub fn updates(&self) -> Option<u64> {
        self.learner().map(|l| l.updates)
    }
    /// Labels given (labellers) or received (the selector trainer), for rates.
    pub fn labels(&self) -> Option<u64> {
        match &self.role {
            RoleStatus::Selector(s) => Some(s.labels),
            RoleStatus::Labeller(s) => Some(s.labels),
            RoleStatus::WebLabeller(s) => Some(s.labels),
            _ => None,
        }
    }
    /// The policy version it acts with (rollout) or publishes (learner).
    pub fn policy_version(&self) -> Option<u64> {
        match &self.role {
            RoleStatus::Learner(s) => Some(s.updates),
            RoleStatus::Rollout(s) => Some(s.policy_version),
            _ => None,
        }
    }
    /// Messages it could not deliver.
    pub fn dropped(&self) -> u64 {
        self.rollout().map_or(0, |r| r.dropped_trajectories)
    }
    /// Messages this incarnation refused and skipped (malformed, another protocol version).
    pub fn refused(&self) -> u64 {
        match &self.role {
            RoleStatus::Learner(s) => s.refused_messages,
            RoleStatus::Rollout(s) => s.refused_messages,
            RoleStatus::Selector(s) => s.refused_messages,
            RoleStatus::Labeller(s) => s.refused_messages,
            RoleStatus::WebLabeller(_) => 0,
        }
    }
    /// What progress detection reads (see [`Progress`]); None for the roles that only answer
    /// others (the selector trainer, the labellers), whose idleness is not theirs to end.
    pub fn progress(&self) -> Option<Progress> {
        match &self.role {
            RoleStatus::Learner(s) => Some(Progress {
                done: s.updates,
                has_work: s.updates_due > 0,
            }),
            RoleStatus::Rollout(s) => Some(Progress {
                done: s.episodes + s.evals,
                has_work: s.waiting_for_learner == 0 && !s.waiting_for_weights,
            }),
            _ => None,
        }
    }
    /// What waits in front of it: (name, depth).
    pub fn queues(&self) -> Vec<(&'static str, u64)> {
        match &self.role {
            RoleStatus::Learner(s) => vec![("updates_due", s.updates_due)],
            RoleStatus::Rollout(s) => vec![("waiting_for_learner", s.waiting_for_learner)],
            RoleStatus::Selector(s) => vec![("pending_queries", s.pending_queries)],
            RoleStatus::WebLabeller(s) => vec![("pending_queries", s.pending_queries)],
            RoleStatus::Labeller(_) => vec![],
        }
    }
}

/// An actor's work as its status file tells it: a count that moves with every unit done
/// (updates, episodes, evaluations) and whether it has work it should be doing now. One that
/// has work and whose count stays put is stalled, however regularly it beats.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Progress {
    pub done: u64,
    pub has_work: bool,
}

/// Writes one actor's status file: its header and its role's fields, atomically.
pub struct StatusWriter {
    path: PathBuf,
    pub header: Header,
}

#[derive(Serialize)]
struct Out<'a, S> {
    #[serde(flatten)]
    header: &'a Header,
    role: &'static str,
    #[serde(flatten)]
    status: &'a S,
}

impl StatusWriter {
    /// For actor `name` of `run`; reads nothing and writes nothing yet.
    pub fn new(run: &RunDir, name: &str, incarnation: u64) -> StatusWriter {
        StatusWriter {
            path: run.status_path(name),
            header: Header {
                name: name.to_owned(),
                pid: std::process::id(),
                heartbeat_unix: now_unix(),
                beats: 0,
                started_unix: now_unix(),
                incarnation,
                memory: None,
            },
        }
    }

    pub fn write<S: Role>(&mut self, status: &S) -> Result<()> {
        self.header.heartbeat_unix = now_unix();
        self.header.beats += 1;
        self.header.memory = own_memory();
        write_json_atomic(
            &self.path,
            &Out {
                header: &self.header,
                role: S::ROLE,
                status,
            },
        )
    }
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

impl SupervisorStatus {
    pub fn read(run: &RunDir) -> Result<SupervisorStatus> {
        read_json(&run.supervisor_status_path())
    }

    pub fn write(&self, run: &RunDir) -> Result<()> {
        write_json_atomic(&run.supervisor_status_path(), self)
    }
}

/// True when the run's supervisor (the pid in `status/supervisor.json`) no longer exists: a
/// crashed or killed job, whose stop file will never come. Unknown (no status yet) is not gone.
pub fn supervisor_gone(run: &RunDir) -> bool {
    SupervisorStatus::read(run).is_ok_and(|s| s.pid != 0 && !huge_ipc::process_alive(s.pid))
}

/// What the stop file asks of an actor: producers stop at "producers", everyone at "all".
pub fn stop_requested(run: &RunDir, producer: bool) -> bool {
    match std::fs::read_to_string(run.stop_file()) {
        Ok(who) => producer || who.trim() != "producers",
        Err(_) => false,
    }
}

pub fn now_unix() -> f64 {
    std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map(|d| d.as_secs_f64())
        .unwrap_or(0.0)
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

pub fn read_json<T: DeserializeOwned>(path: &Path) -> Result<T> {
    let bytes = std::fs::read(path).with_context(|| format!("reading {}", path.display()))?;
    serde_json::from_slice(&bytes)
        .with_context(|| format!("{} is not valid status JSON", path.display()))
}

/// One actor's latest status file, if it exists and reads.
pub fn read_actor_status(run: &RunDir, name: &str) -> Option<ActorStatus> {
    read_json(&run.status_path(name)).ok()
}

/// All actors' latest status files, by name.
pub fn read_actor_statuses(run: &RunDir) -> BTreeMap<String, ActorStatus> {
    let mut out = BTreeMap::new();
    let Ok(entries) = std::fs::read_dir(run.status_dir()) else {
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

/// Peak and current resident memory of process `pid`, from `/proc/PID/status`; `None` where
/// there is no such file (another OS, a process that is gone).
pub fn process_memory(pid: u32) -> Option<Memory> {
    parse_memory(&std::fs::read_to_string(format!("/proc/{pid}/status")).ok()?)
}

/// [`process_memory`] of this process.
pub fn own_memory() -> Option<Memory> {
    parse_memory(&std::fs::read_to_string("/proc/self/status").ok()?)
}

fn parse_memory(status: &str) -> Option<Memory> {
    let kib = |key: &str| {
        status
            .lines()
            .find_map(|l| l.strip_prefix(key))
            .and_then(|v| v.trim().trim_end_matches("kB").trim().parse::<u64>().ok())
            .map(|k| k * 1024)
    };
    Some(Memory {
        peak_bytes: kib("VmHWM:")?,
        resident_bytes: kib("VmRSS:")?,
    })
}

/// Rate per second of a counter between two snapshots of the same actor.
pub fn rate(
    before: &ActorStatus,
    after: &ActorStatus,
    counter: impl Fn(&ActorStatus) -> Option<u64>,
) -> Option<f64> {
    let dt = after.header.heartbeat_unix - before.header.heartbeat_unix;
    let (a, b) = (counter(before)?, counter(after)?);
    (dt > 0.0 && b >= a).then(|| (b - a) as f64 / dt)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_status_written_by_a_role_reads_back_with_its_fields() {
        let dir = tempfile::tempdir().unwrap();
        let run = RunDir::create(&dir.path().join("r")).unwrap();
        let mut writer = StatusWriter::new(&run, "rollout-0", 2);
        let status = RolloutStatus {
            episodes: 12,
            eval_distance: Some(0.5),
            go_end_distance: None,
            ..Default::default()
        };
        writer.write(&status).unwrap();
        let read = read_actor_status(&run, "rollout-0").unwrap();
        assert_eq!(read.header.incarnation, 2);
        assert_eq!(read.rollout(), Some(&status));
        assert_eq!(read.role_name(), "rollout");
        assert!(read.learner().is_none());
    }

    /// Regression: a NaN value (written as null) made the whole status unreadable, so a
    /// restarted actor lost the counters it resumes from.
    #[test]
    fn a_status_with_a_null_value_still_reads_with_its_counters() {
        let text = r#"{"name": "rollout-0", "role": "rollout", "pid": 7, "heartbeat_unix": 1.0,
            "started_unix": 0.5, "incarnation": 0, "memory": null, "index": 0, "episodes": 12,
            "env_steps": 0, "evals": 0, "policy_version": 3, "selector_version": 0,
            "eval_success": null, "eval_distance": null, "frontier_goal_distance": null,
            "best_explored_distance": null, "go_end_distance": null, "sent_trajectories": 0,
            "waited_sends": 0, "dropped_trajectories": 0, "learner_resyncs": 0,
            "waiting_for_learner": 0}"#;
        let s: ActorStatus = serde_json::from_str(text).unwrap();
        let r = s.rollout().unwrap();
        assert_eq!(
            (r.episodes, r.policy_version, r.eval_success),
            (12, 3, None)
        );
    }

    #[test]
    fn memory_is_read_from_proc_status_in_bytes() {
        let text = "Name:\tx\nVmHWM:\t  2048 kB\nVmRSS:\t  1024 kB\n";
        assert_eq!(
            parse_memory(text),
            Some(Memory {
                peak_bytes: 2048 * 1024,
                resident_bytes: 1024 * 1024
            })
        );
        assert_eq!(parse_memory("Name:\tx\n"), None);
        #[cfg(target_os = "linux")]
        {
            let m = own_memory().expect("/proc/self/status");
            assert!(m.peak_bytes >= m.resident_bytes && m.resident_bytes > 0);
        }
    }

    #[test]
    fn producers_stop_at_the_first_stop_word_and_consumers_at_the_second() {
        let dir = tempfile::tempdir().unwrap();
        let run = RunDir::create(&dir.path().join("r")).unwrap();
        assert!(!stop_requested(&run, true));
        std::fs::create_dir_all(run.stop_file().parent().unwrap()).unwrap();
        std::fs::write(run.stop_file(), "producers\n").unwrap();
        assert!(stop_requested(&run, true) && !stop_requested(&run, false));
        std::fs::write(run.stop_file(), "all\n").unwrap();
        assert!(stop_requested(&run, false));
    }
}
