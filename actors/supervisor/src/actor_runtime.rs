//! What every actor process shares, whatever its role: dying with the supervisor, the stop
//! request, and the heartbeat (its status file).

use crate::status::{now_unix, stop_file, write_json_atomic, ActorStatus};
use anyhow::Result;
use std::path::PathBuf;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};

pub struct ActorRuntime {
    run_dir: PathBuf,
    status_path: PathBuf,
    pub status: ActorStatus,
    heartbeat: Duration,
    last_beat: Option<Instant>,
    terminate: Arc<AtomicBool>,
    stop_requested: bool,
    /// Attached labellers may leave after this many labels.
    max_labels: Option<u64>,
    /// The status an earlier incarnation of this actor left (default for the first one).
    previous: ActorStatus,
}

impl ActorRuntime {
    /// Sets up an actor process: exits with the supervisor, turns SIGTERM into a stop request.
    pub fn start(
        run_dir: PathBuf,
        name: &str,
        role: &str,
        parent_pid: u32,
        heartbeat_s: f64,
    ) -> Result<Self> {
        crate::processes::exit_with_parent(parent_pid);
        Self::attach(run_dir, name, role, heartbeat_s, None)
    }

    /// For a process a person started (an attached labeller): no supervisor to die with; it
    /// leaves on Ctrl-C, after `max_labels`, or when the job writes its stop file.
    pub fn attach(
        run_dir: PathBuf,
        name: &str,
        role: &str,
        heartbeat_s: f64,
        max_labels: Option<u64>,
    ) -> Result<Self> {
        let terminate = Arc::new(AtomicBool::new(false));
        let flag = terminate.clone();
        ctrlc::set_handler(move || flag.store(true, Ordering::Relaxed))?;
        let status = ActorStatus {
            name: name.into(),
            role: role.into(),
            pid: std::process::id(),
            started_unix: now_unix(),
            ..Default::default()
        };
        let status_path = crate::status::status_dir(&run_dir).join(format!("{name}.json"));
        // Read before the first heartbeat overwrites it: a restarted actor resumes its
        // counters and versions from there.
        let previous = crate::status::read_json(&status_path).unwrap_or_default();
        let mut rt = ActorRuntime {
            run_dir,
            status_path,
            status,
            heartbeat: Duration::from_secs_f64(heartbeat_s),
            last_beat: None,
            terminate,
            stop_requested: false,
            max_labels,
            previous,
        };
        rt.beat_now()?;
        Ok(rt)
    }

    /// What the earlier incarnation of this actor had written when it died or stopped.
    pub fn previous(&self) -> &ActorStatus {
        &self.previous
    }

    /// True once the supervisor asked to stop (stop file) or SIGTERM arrived.
    pub fn should_stop(&self) -> bool {
        let enough = self
            .max_labels
            .is_some_and(|max| self.status.counters.get("labels").copied().unwrap_or(0) >= max);
        self.stop_requested || enough || self.terminate.load(Ordering::Relaxed)
    }

    /// How long a blocking wait may last before the next heartbeat is due.
    pub fn until_next_beat(&self) -> Duration {
        match self.last_beat {
            Some(t) => self.heartbeat.saturating_sub(t.elapsed()),
            None => Duration::ZERO,
        }
    }

    /// Writes the status file if a heartbeat is due, and looks for the stop file.
    pub fn beat(&mut self) -> Result<()> {
        if self.last_beat.is_some_and(|t| t.elapsed() < self.heartbeat) {
            return Ok(());
        }
        self.beat_now()
    }

    pub fn beat_now(&mut self) -> Result<()> {
        self.status.heartbeat_unix = now_unix();
        // Peak and current resident memory, so `huge status` and the e2e bench can report
        // them without reading /proc of another process (which may have exited by then).
        if let Some((hwm, rss)) = crate::status::own_memory() {
            self.status.values.insert("vm_hwm_bytes".into(), hwm as f64);
            self.status.values.insert("vm_rss_bytes".into(), rss as f64);
        }
        write_json_atomic(&self.status_path, &self.status)?;
        self.last_beat = Some(Instant::now());
        // The stop file says who stops: "producers" (rollout workers, labellers) first, then "all".
        if let Ok(who) = std::fs::read_to_string(stop_file(&self.run_dir)) {
            let producer = self.status.role == "rollout" || self.status.role == "labeller";
            self.stop_requested |= producer || who.trim() != "producers";
        }
        Ok(())
    }

    pub fn add(&mut self, counter: &str, n: u64) {
        *self.status.counters.entry(counter.to_owned()).or_insert(0) += n;
    }

    pub fn set_counter(&mut self, counter: &str, n: u64) {
        self.status.counters.insert(counter.to_owned(), n);
    }

    /// Sets a value; a NaN or infinity removes it (JSON cannot carry them).
    pub fn set(&mut self, value: &str, v: f64) {
        if v.is_finite() {
            self.status.values.insert(value.to_owned(), v);
        } else {
            self.status.values.remove(value);
        }
    }
}
