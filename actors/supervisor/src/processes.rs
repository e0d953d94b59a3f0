//! Child processes: start, watch, stop and restart the actors.
//!
//! Each actor is the `huge` binary itself (`huge actor <role> ...`) in its own process group,
//! so that a stop reaches everything it started. Stopping escalates: the stop file (a polite
//! request every actor checks at each heartbeat), then SIGTERM after `grace`, then SIGKILL
//! after another `grace`. Actors ask the kernel to send them SIGTERM when the supervisor dies
//! (`huge_runtime::exit_with_parent`), so even a `kill -9` of the supervisor leaves no orphan behind.

use huge_config::{RestartPolicy, RestartWhen};
use std::collections::VecDeque;
use std::path::PathBuf;
use std::process::{Child, Command, ExitStatus, Stdio};
use std::time::{Duration, Instant};

/// How to start one actor.
#[derive(Clone, Debug)]
pub struct ActorSpec {
    /// Unique within the run: `rollout-0`, `learner`, `selector`, `labeller`.
    pub name: String,
    pub args: Vec<String>,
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

pub struct SupervisedChild {
    pub spec: ActorSpec,
    child: Option<Child>,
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
        let exe = std::env::current_exe()?;
        let child = Command::new(exe)
            .args(&self.spec.args)
            .process_group(0)
            .stdin(Stdio::null())
            .stdout(log.try_clone()?)
            .stderr(log)
            .spawn()?;
        self.child = Some(child);
        self.state = ActorState::Running;
        Ok(())
    }

    pub fn pid(&self) -> Option<u32> {
        self.child.as_ref().map(|c| c.id())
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

    /// Kills a hung actor (its whole group) and handles it as a failure.
    pub fn kill_as_hung(&mut self) {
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
