//! Child processes: start, watch, stop and restart the actors.
//!
//! Each actor is the `huge` binary itself (`huge actor <role> ...`, the file the supervisor
//! was started from, held open: [`ActorProgram`]) in its own process group, so that a stop
//! reaches everything it started. Stopping escalates: the stop file (a polite
//! request every actor checks at each heartbeat), then SIGTERM after `grace`, then SIGKILL
//! after another `grace`. Actors ask the kernel to send them SIGTERM when the supervisor dies
//! (`huge_runtime::exit_with_parent`) and to exit within `huge_runtime::actor::ORPHAN_GRACE`
//! of it, so even a `kill -9` of the supervisor leaves no orphan behind.

use huge_config::{RestartPolicy, RestartWhen};
use huge_runtime::ActorStatus;
use std::collections::VecDeque;
use std::ffi::OsString;
use std::fs::File;
use std::os::fd::AsRawFd;
use std::path::PathBuf;
use std::process::{Child, Command, ExitStatus, Stdio};
use std::sync::Arc;
use std::time::{Duration, Instant};

/// The program the actors run: the supervisor's own executable, held open since the
/// supervisor started. A rebuild (`cargo build`) replaces the file under a running job and
/// `current_exe()` then names a deleted file, so a restart execs the open file instead
/// (`/proc/self/fd/N`): every incarnation runs the binary the run started with.
#[derive(Debug)]
pub struct ActorProgram {
    executable: File,
    /// What the actors see as their `argv[0]`: the path the supervisor was started from.
    name: OsString,
}

impl ActorProgram {
    /// This process's executable, opened now: call it when the supervisor starts.
    pub fn this_process() -> std::io::Result<Arc<ActorProgram>> {
        Ok(Arc::new(ActorProgram {
            executable: File::open("/proc/self/exe")?,
            name: std::env::current_exe()?.into_os_string(),
        }))
    }

    fn command(&self) -> Command {
        use std::os::unix::process::CommandExt;
        // The child inherits the descriptor (close-on-exec closes it only once the exec has
        // opened the file), so in the child this path is the same open file.
        let mut command = Command::new(format!("/proc/self/fd/{}", self.executable.as_raw_fd()));
        command.arg0(&self.name);
        command
    }
}

/// How to start one actor.
#[derive(Clone, Debug)]
pub struct ActorSpec {
    /// Unique within the run: `rollout-0`, `learner`, `selector`, `labeller`, `web`.
    pub name: String,
    pub program: Arc<ActorProgram>,
    pub args: Vec<String>,
    /// Set in its environment (secrets that must not be on its command line).
    pub env: Vec<(String, String)>,
    pub restart: RestartPolicy,
    /// Where its stdout and stderr go (appended, so restarts keep the earlier log).
    pub log: PathBuf,
}

/// What became of an actor at the last check.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum ActorState {
    Running,
    /// Waiting for its back-off to pass before a restart.
    Restarting,
    /// Ended cleanly (exit status 0) and is not to be restarted.
    Done,
    /// Failed more often than its policy allows, or failed with `when = never`.
    Failed,
}

/// When a process last showed a sign of life, on the supervisor's monotonic clock: a new
/// heartbeat count in its status file, or, before its first one, its start (so a process
/// that never beats is hung after the same time: its start-up deadline). Wall-clock times,
/// the file's or the ones it carries, can be stepped and are not compared.
///
/// And when it last made progress: its work count moved, or it had no work (waiting on
/// another actor is not its stall). A process that beats but whose count stays put while it
/// has work is stalled.
#[derive(Clone, Copy, Debug)]
pub struct Liveness {
    pid: u32,
    last_sign: Instant,
    beats: Option<u64>,
    last_progress: Instant,
    done: Option<u64>,
}

/// Why the supervisor kills an actor that is still running.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Fault {
    /// No new heartbeat for longer than `pipeline.hung_after_s` (or none since its start).
    Hung,
    /// Heartbeats, but no progress with work to do for longer than `pipeline.stalled_after_s`.
    Stalled,
}

impl Liveness {
    pub fn started(pid: u32, at: Instant) -> Liveness {
        Liveness {
            pid,
            last_sign: at,
            beats: None,
            last_progress: at,
            done: None,
        }
    }

    /// Takes note of the process's latest status file, read at `now` (a status of another
    /// process, the earlier incarnation's, is no sign of this one's life).
    pub fn observe(&mut self, status: Option<&ActorStatus>, now: Instant) {
        let Some(status) = status.filter(|s| s.header.pid == self.pid) else {
            return;
        };
        if self.beats != Some(status.header.beats) {
            self.beats = Some(status.header.beats);
            self.last_sign = now;
        }
        match status.progress() {
            Some(p) if p.has_work && self.done == Some(p.done) => {}
            progress => {
                self.done = progress.map(|p| p.done);
                self.last_progress = now;
            }
        }
    }

    pub fn silent_for(&self, now: Instant) -> Duration {
        now.saturating_duration_since(self.last_sign)
    }

    /// How long it has had work and done none of it (zero for a role never judged so).
    pub fn stalled_for(&self, now: Instant) -> Duration {
        now.saturating_duration_since(self.last_progress)
    }
}

pub struct SupervisedChild {
    pub spec: ActorSpec,
    child: Option<Child>,
    liveness: Option<Liveness>,
    pub state: ActorState,
    pub restarts: u32,
    recent_failures: VecDeque<Instant>,
    restart_at: Option<Instant>,
    pub last_exit: Option<ExitStatus>,
}

impl SupervisedChild {
    pub fn start(spec: ActorSpec) -> std::io::Result<Self> {
        let mut s = SupervisedChild {
            spec,
            child: None,
            liveness: None,
            state: ActorState::Running,
            restarts: 0,
            recent_failures: VecDeque::new(),
            restart_at: None,
            last_exit: None,
        };
        s.spawn()?;
        Ok(s)
    }

    fn spawn(&mut self) -> std::io::Result<()> {
        use std::os::unix::process::CommandExt;
        let log = std::fs::OpenOptions::new()
            .create(true)
            .append(true)
            .open(&self.spec.log)?;
        let child = self
            .spec
            .program
            .command()
            .args(&self.spec.args)
            .envs(self.spec.env.iter().map(|(k, v)| (k, v)))
            .process_group(0)
            .stdin(Stdio::null())
            .stdout(log.try_clone()?)
            .stderr(log)
            .spawn()?;
        self.liveness = Some(Liveness::started(child.id(), Instant::now()));
        self.child = Some(child);
        self.state = ActorState::Running;
        Ok(())
    }

    pub fn pid(&self) -> Option<u32> {
        self.child.as_ref().map(|c| c.id())
    }

    /// Whether a running actor is to be killed: hung (silent for longer than `hung_after`)
    /// or stalled (beating, with work and no progress for longer than `stalled_after`).
    /// `status`: its latest status file.
    pub fn fault(
        &mut self,
        status: Option<&ActorStatus>,
        (hung_after, stalled_after): (Duration, Duration),
        now: Instant,
    ) -> Option<Fault> {
        let (Some(liveness), true) = (self.liveness.as_mut(), self.child.is_some()) else {
            return None;
        };
        liveness.observe(status, now);
        if liveness.silent_for(now) > hung_after {
            Some(Fault::Hung)
        } else if liveness.stalled_for(now) > stalled_after {
            Some(Fault::Stalled)
        } else {
            None
        }
    }

    /// Reaps the child if it ended, applies the restart policy, restarts after the back-off.
    /// Returns true when the actor changed state.
    pub fn poll(&mut self) -> std::io::Result<bool> {
        let now = Instant::now();
        if self.state == ActorState::Restarting && self.restart_at.is_some_and(|t| now >= t) {
            self.restart_at = None;
            self.restarts += 1;
            // A restart that cannot start (fork refused under load, a log file it cannot open)
            // is one more failure for the restart policy, not the end of the supervisor.
            if let Err(e) = self.spawn() {
                tracing::warn!(actor = self.spec.name, "restart failed: {e}");
                self.after_exit(false, now);
            }
            return Ok(true);
        }
        let Some(child) = self.child.as_mut() else {
            return Ok(false);
        };
        let Some(status) = child.try_wait()? else {
            return Ok(false);
        };
        self.child = None;
        self.last_exit = Some(status);
        self.after_exit(status.success(), now);
        Ok(true)
    }

    /// Kills a hung or stalled actor (its whole group) and handles it as a failure.
    pub fn kill_as_failed(&mut self) {
        if let Some(mut child) = self.child.take() {
            signal_group(child.id(), libc::SIGKILL);
            self.last_exit = child.wait().ok();
        }
        self.after_exit(false, Instant::now());
    }

    fn after_exit(&mut self, clean: bool, now: Instant) {
        let policy = &self.spec.restart;
        let restart = match policy.when {
            RestartWhen::Never => false,
            RestartWhen::OnFailure => !clean,
            RestartWhen::Always => true,
        };
        if !restart {
            self.state = if clean {
                ActorState::Done
            } else {
                ActorState::Failed
            };
            return;
        }
        let window = Duration::from_secs_f64(policy.window_s);
        while self
            .recent_failures
            .front()
            .is_some_and(|t| now.duration_since(*t) > window)
        {
            self.recent_failures.pop_front();
        }
        if self.recent_failures.len() as u32 >= policy.max_restarts {
            self.state = ActorState::Failed;
            return;
        }
        // Growing back-off: backoff_s, 2x, 4x, ... for repeated failures within the window.
        let backoff = policy.backoff_s * 2f64.powi(self.recent_failures.len() as i32);
        self.recent_failures.push_back(now);
        self.restart_at = Some(now + Duration::from_secs_f64(backoff));
        self.state = ActorState::Restarting;
    }

    /// Sends `signal` to the actor's process group.
    pub fn signal(&self, signal: i32) {
        if let Some(pid) = self.pid() {
            signal_group(pid, signal);
        }
    }

    /// Waits up to `timeout` for the child to end; true if it has.
    pub fn wait_for_exit(&mut self, timeout: Duration) -> bool {
        let deadline = Instant::now() + timeout;
        loop {
            match self.child.as_mut().map(|c| c.try_wait()) {
                None => return true,
                Some(Ok(Some(status))) => {
                    self.last_exit = Some(status);
                    self.child = None;
                    return true;
                }
                Some(_) if Instant::now() >= deadline => return false,
                Some(_) => std::thread::sleep(Duration::from_millis(20)),
            }
        }
    }

    /// Stops for good: no restart after this.
    pub fn stop(&mut self, grace: Duration) {
        self.restart_at = None;
        if !self.wait_for_exit(grace) {
            self.signal(libc::SIGTERM);
            if !self.wait_for_exit(grace) {
                self.signal(libc::SIGKILL);
                self.wait_for_exit(Duration::from_secs(5));
            }
        }
        if self.state != ActorState::Failed {
            self.state = ActorState::Done;
        }
    }
}

fn signal_group(pid: u32, signal: i32) {
    // SAFETY: kill(2) with a negative pid signals that process group; no memory is touched.
    unsafe {
        libc::kill(-(pid as i32), signal);
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use huge_runtime::status::{Header, RoleStatus};
    use huge_runtime::{LabellerStatus, LearnerStatus};

    fn status(pid: u32, beats: u64, heartbeat_unix: f64) -> ActorStatus {
        ActorStatus {
            header: Header {
                name: "labeller".into(),
                pid,
                heartbeat_unix,
                beats,
                ..Default::default()
            },
            role: RoleStatus::Labeller(LabellerStatus::default()),
        }
    }

    #[test]
    fn a_process_that_never_beats_is_hung_once_its_start_up_deadline_passes() {
        // Regression: with no heartbeat yet, a new process had unlimited time.
        let start = Instant::now();
        let mut liveness = Liveness::started(7, start);
        let later = start + Duration::from_secs(11);
        // Only its predecessor's status file is there.
        liveness.observe(Some(&status(6, 40, 0.0)), later);
        assert_eq!(liveness.silent_for(later), Duration::from_secs(11));
    }

    #[test]
    fn hang_detection_counts_new_heartbeats_on_the_supervisors_clock_not_wall_clock_times() {
        // Regression: hangs were judged by `now_unix() - heartbeat_unix`, so a wall clock
        // stepped forward (NTP, a resumed VM) made every actor hung at once, and one stepped
        // back hid a real hang.
        let start = Instant::now();
        let mut liveness = Liveness::started(7, start);
        let an_hour_ago = huge_runtime::status::now_unix() - 3600.0;
        for second in 1..=30u64 {
            let now = start + Duration::from_secs(second);
            liveness.observe(Some(&status(7, second, an_hour_ago)), now);
            assert_eq!(liveness.silent_for(now), Duration::ZERO);
        }
        // The same beat again, stamped "now" by a clock set back: no sign of life.
        let beat_30 = start + Duration::from_secs(30);
        let far_future = huge_runtime::status::now_unix() + 3600.0;
        let now = beat_30 + Duration::from_secs(12);
        liveness.observe(Some(&status(7, 30, far_future)), now);
        assert_eq!(liveness.silent_for(now), Duration::from_secs(12));
    }

    fn learner(pid: u32, beats: u64, updates: u64, updates_due: u64) -> ActorStatus {
        ActorStatus {
            header: Header {
                name: "learner".into(),
                pid,
                beats,
                ..Default::default()
            },
            role: RoleStatus::Learner(LearnerStatus {
                updates,
                updates_due,
                ..Default::default()
            }),
        }
    }

    #[test]
    fn an_actor_that_beats_with_work_to_do_and_no_progress_is_stalled_however_often_it_beats() {
        let start = Instant::now();
        let mut liveness = Liveness::started(7, start);
        for second in 1..=30u64 {
            let now = start + Duration::from_secs(second);
            // Beating every second, owing 500 updates, stuck at 100.
            liveness.observe(Some(&learner(7, second, 100, 500)), now);
            assert_eq!(liveness.silent_for(now), Duration::ZERO);
        }
        assert_eq!(
            liveness.stalled_for(start + Duration::from_secs(30)),
            Duration::from_secs(29),
            "stalled since its count last moved (its first status)"
        );
        // One update done: progress, the clock starts again.
        let now = start + Duration::from_secs(31);
        liveness.observe(Some(&learner(7, 31, 101, 499)), now);
        assert_eq!(liveness.stalled_for(now), Duration::ZERO);
    }

    #[test]
    fn an_actor_with_no_work_is_never_stalled_and_roles_that_only_answer_are_not_judged() {
        let start = Instant::now();
        let mut learner_liveness = Liveness::started(7, start);
        let mut labeller_liveness = Liveness::started(8, start);
        for second in 1..=600u64 {
            let now = start + Duration::from_secs(second);
            // Waiting for trajectories: nothing owed, nothing done.
            learner_liveness.observe(Some(&learner(7, second, 100, 0)), now);
            labeller_liveness.observe(Some(&status(8, second, 0.0)), now);
            assert_eq!(learner_liveness.stalled_for(now), Duration::ZERO);
            assert_eq!(labeller_liveness.stalled_for(now), Duration::ZERO);
        }
        assert_eq!(status(8, 1, 0.0).progress(), None);
    }
}
