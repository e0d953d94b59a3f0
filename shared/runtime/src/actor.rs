//! What every actor process shares, whatever its role: dying with the supervisor, the stop
//! request, and the heartbeat (its status file).

use crate::status::{read_json, stop_requested, supervisor_gone, Role, StatusWriter};
use crate::{ActorStatus, RunDir};
use anyhow::Result;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};

/// An actor's side of the control plane. `status` is the role's typed status; it starts as
/// the earlier incarnation left it (a restart resumes its counters, and a second restart
/// before the first heartbeat resumes them too), and the role resets what is its own.
pub struct ActorRuntime<S: Role> {
    run: RunDir,
    writer: StatusWriter,
    pub status: S,
    /// What the earlier incarnation left; None for the first one.
    previous: Option<S>,
    heartbeat: Duration,
    last_beat: Option<Instant>,
    terminate: Arc<AtomicBool>,
    stop_requested: bool,
    /// Attached by a person: no supervisor to die with, so it watches for the supervisor's end.
    attached: bool,
}

impl<S: Role> ActorRuntime<S> {
    /// Sets up an actor process the supervisor started: exits with the supervisor, turns
    /// SIGTERM into a stop request.
    pub fn start(run: &RunDir, name: &str, parent_pid: u32, heartbeat_s: f64) -> Result<Self> {
        exit_with_parent(parent_pid);
        Self::new(run, name, heartbeat_s, Some(parent_pid))
    }

    /// For a process a person started (an attached labeller): it leaves on Ctrl-C, when the
    /// job writes its stop file, or when the job's supervisor is gone.
    pub fn attach(run: &RunDir, name: &str, heartbeat_s: f64) -> Result<Self> {
        Self::new(run, name, heartbeat_s, None)
    }

    /// `supervisor`: the pid of the supervisor that started this process (None: attached).
    fn new(run: &RunDir, name: &str, heartbeat_s: f64, supervisor: Option<u32>) -> Result<Self> {
        let terminate = Arc::new(AtomicBool::new(false));
        let flag = terminate.clone();
        // ctrlc runs this on its own thread, not in the signal handler: it may sleep.
        ctrlc::set_handler(move || {
            flag.store(true, Ordering::Relaxed);
            if supervisor.is_some_and(|pid| std::os::unix::process::parent_id() != pid) {
                exit_after_orphan_grace();
            }
        })?;
        // Read before the first heartbeat overwrites it.
        let before: Option<ActorStatus> = read_json(&run.status_path(name)).ok();
        let incarnation = before.as_ref().map_or(0, |s| s.header.incarnation + 1);
        let previous = before.and_then(|s| S::from_status(s.role));
        let mut rt = ActorRuntime {
            run: run.clone(),
            writer: StatusWriter::new(run, name, incarnation),
            status: previous.clone().unwrap_or_default(),
            previous,
            heartbeat: Duration::from_secs_f64(heartbeat_s),
            last_beat: None,
            terminate,
            stop_requested: false,
            attached: supervisor.is_none(),
        };
        rt.beat_now()?;
        Ok(rt)
    }

    pub fn run_dir(&self) -> &RunDir {
        &self.run
    }

    /// 0 for the first process of this actor, +1 per restart.
    pub fn incarnation(&self) -> u64 {
        self.writer.header.incarnation
    }

    /// What the earlier incarnation of this actor had written when it died or stopped.
    pub fn previous(&self) -> Option<&S> {
        self.previous.as_ref()
    }

    /// True once the supervisor asked to stop (stop file), SIGTERM or Ctrl-C arrived, or (for
    /// an attached process) the job's supervisor is gone.
    pub fn should_stop(&self) -> bool {
        self.stop_requested || self.terminate.load(Ordering::Relaxed)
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

    /// The [`huge_ipc::Heartbeat`] of a send blocked on a full queue: beats if one is due and
    /// says how long the send may wait before the next. A heartbeat that cannot be written is
    /// logged, not raised: the loop's own next `beat` meets the same error and ends the actor.
    pub fn beat_while_blocked(&mut self) -> Duration {
        if let Err(e) = self.beat() {
            tracing::warn!("writing a heartbeat while blocked on a full queue: {e:#}");
        }
        self.until_next_beat()
    }

    pub fn beat_now(&mut self) -> Result<()> {
        self.writer.write(&self.status)?;
        self.last_beat = Some(Instant::now());
        self.stop_requested |=
            stop_requested(&self.run, S::PRODUCER) || (self.attached && supervisor_gone(&self.run));
        Ok(())
    }
}

/// How long an actor whose supervisor died may take to stop cleanly before it exits anyway:
/// with nobody left to escalate, a graceful stop (the end of an episode, a chunk of updates,
/// a checkpoint) could otherwise take many seconds on a loaded machine. Its files are written
/// atomically, so an exit in the middle of one leaves the previous one whole.
pub const ORPHAN_GRACE: Duration = Duration::from_millis(1000);

/// Exit status of an actor that left because its supervisor was gone.
const ORPHANED: i32 = 3;

fn exit_after_orphan_grace() {
    std::thread::sleep(ORPHAN_GRACE);
    eprintln!("the supervisor is gone and a clean stop took over {ORPHAN_GRACE:?}; exiting");
    // SAFETY: _exit(2) ends the process at once, without running destructors or atexit
    // handlers (libtorch's could block); the kernel releases its memory and files.
    unsafe { libc::_exit(ORPHANED) }
}

/// The parent-death guard, called first thing in an actor: the kernel sends SIGTERM when
/// the supervisor dies (the actor then stops cleanly, within [`ORPHAN_GRACE`]), and an actor
/// whose supervisor already died (the race before prctl) exits at once.
pub fn exit_with_parent(parent_pid: u32) {
    // SAFETY: prctl(PR_SET_PDEATHSIG) only sets a flag of this process.
    unsafe {
        libc::prctl(libc::PR_SET_PDEATHSIG, libc::SIGTERM);
    }
    if std::os::unix::process::parent_id() != parent_pid {
        eprintln!("the supervisor (pid {parent_pid}) is gone; exiting");
        std::process::exit(ORPHANED);
    }
}
