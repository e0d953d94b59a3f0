//! Helpers of the multi-process end-to-end tests (tests/pipeline.rs, tests/web.rs): start the
//! real `huge` binary, wait with deadlines, read the actors' status files, kill on purpose.
#![allow(dead_code)] // each test file uses its own part

pub mod storm;

use huge_runtime::status::read_actor_statuses;
use huge_runtime::{ActorStatus, RunDir};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

pub const CONFIG: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/configs/four_rooms.toml");

/// A small task (a goal in the start room) with small networks: solved in seconds.
pub const SMALL: &[&str] = &[
    "env.goal=[0.25, -0.2]",
    "learner.hidden=[64, 64]",
    "selector.hidden=[64, 64]",
    "selector.steps_per_round=50",
    "learner.updates_per_episode=50",
    "pipeline.heartbeat_s=0.2",
    "pipeline.hung_after_s=20",
    "pipeline.grace_s=2",
    "rollout.frontier_start=30",
    "run.success_threshold=0.8",
    "eval.every_episodes=10",
    // Success read at the end of the horizon: with the original's stop at the goal, an
    // untrained policy that passes within 0.05 of this near goal already counts as solved.
    "eval.stop_at_goal=false",
];

/// A child process that is killed (SIGKILL) and reaped when the handle drops, so that a test
/// that fails half-way (a panic unwinds through it) leaves no process running: a killed
/// supervisor takes its actors with it (they die with their parent), a web labeller leaves
/// when its supervisor is gone. Derefs to the [`Child`]; `Child::from` takes it back out.
pub struct KillOnDrop(Option<Child>);

impl KillOnDrop {
    pub fn new(child: Child) -> Self {
        KillOnDrop(Some(child))
    }
}

impl std::ops::Deref for KillOnDrop {
    type Target = Child;
    fn deref(&self) -> &Child {
        self.0
            .as_ref()
            .expect("taken only by Child::from, which consumes the handle")
    }
}

impl std::ops::DerefMut for KillOnDrop {
    fn deref_mut(&mut self) -> &mut Child {
        self.0
            .as_mut()
            .expect("taken only by Child::from, which consumes the handle")
    }
}

impl From<KillOnDrop> for Child {
    fn from(mut guard: KillOnDrop) -> Child {
        guard.0.take().expect("present until taken here")
    }
}

impl Drop for KillOnDrop {
    fn drop(&mut self) {
        if let Some(child) = self.0.as_mut() {
            if matches!(child.try_wait(), Ok(None)) {
                let _ = child.kill();
            }
            let _ = child.wait();
        }
    }
}

pub fn start_run(dir: &Path, extra: &[&str]) -> KillOnDrop {
    start_run_of(Path::new(env!("CARGO_BIN_EXE_huge")), dir, extra)
}

/// [`start_run`] with the `huge` binary at `program` (a copy the test may replace).
pub fn start_run_of(program: &Path, dir: &Path, extra: &[&str]) -> KillOnDrop {
    let mut args = vec![
        "run".to_string(),
        CONFIG.into(),
        "--seed".into(),
        "0".into(),
        "--run-dir".into(),
        dir.to_string_lossy().into(),
    ];
    for o in SMALL.iter().chain(extra) {
        args.push("--set".into());
        args.push(o.to_string());
    }
    KillOnDrop::new(
        Command::new(program)
            .args(&args)
            .stdout(Stdio::piped())
            .stderr(Stdio::piped())
            .spawn()
            .unwrap(),
    )
}

/// Waits for a child with a deadline; kills it (and fails) if it runs over.
pub fn wait_with_timeout(child: impl Into<Child>, timeout: Duration) -> (bool, String) {
    let mut child: Child = child.into();
    let deadline = Instant::now() + timeout;
    loop {
        if let Some(status) = child.try_wait().unwrap() {
            let out = child.wait_with_output().unwrap();
            let text = format!(
                "{}{}",
                String::from_utf8_lossy(&out.stdout),
                String::from_utf8_lossy(&out.stderr)
            );
            return (status.success(), text);
        }
        if Instant::now() > deadline {
            let _ = child.kill();
            let out = child.wait_with_output().unwrap();
            panic!(
                "timed out after {timeout:?}: {}{}",
                String::from_utf8_lossy(&out.stdout),
                String::from_utf8_lossy(&out.stderr)
            );
        }
        std::thread::sleep(Duration::from_millis(50));
    }
}

pub fn wait_until(timeout: Duration, what: &str, mut cond: impl FnMut() -> bool) {
    let deadline = Instant::now() + timeout;
    while !cond() {
        assert!(Instant::now() < deadline, "timed out waiting for {what}");
        std::thread::sleep(Duration::from_millis(50));
    }
}

/// [`wait_until`] for a condition on a running run: fails at once if the run ended first, and
/// either failure shows the supervisor's status and the end of its log, so that a failure on a
/// CI machine says what the run was doing.
pub fn wait_on_run(
    run: &mut Child,
    dir: &Path,
    timeout: Duration,
    what: &str,
    mut cond: impl FnMut() -> bool,
) {
    let deadline = Instant::now() + timeout;
    while !cond() {
        let ended = run.try_wait().unwrap();
        if ended.is_some() || Instant::now() >= deadline {
            let why = match ended {
                Some(exit) => format!("the run ended ({exit}) before {what}"),
                None => format!("timed out after {timeout:?} waiting for {what}"),
            };
            panic!("{why}\n{}", run_diagnostics(dir));
        }
        std::thread::sleep(Duration::from_millis(50));
    }
}

/// The supervisor's status file and the last lines of its log.
pub fn run_diagnostics(dir: &Path) -> String {
    let read =
        |p: &str| std::fs::read_to_string(dir.join(p)).unwrap_or_else(|e| format!("({p}: {e})"));
    let log = read("logs/supervisor.log");
    let lines: Vec<&str> = log.lines().collect();
    let tail = lines[lines.len().saturating_sub(40)..].join("\n");
    format!(
        "status/supervisor.json: {}\nlogs/supervisor.log (last 40 lines):\n{tail}",
        read("status/supervisor.json")
    )
}

pub fn status(dir: &Path, actor: &str) -> ActorStatus {
    read_actor_statuses(&RunDir::at(dir))
        .remove(actor)
        .unwrap_or_else(|| panic!("no status of {actor} in {}", dir.display()))
}

/// A number of an actor's status file by its name in the file (0 when absent or null).
pub fn counter(dir: &Path, actor: &str, key: &str) -> u64 {
    field(&status(dir, actor), key).map_or(0, |v| v as u64)
}

/// A field of a status by its name in the file.
pub fn field(status: &ActorStatus, key: &str) -> Option<f64> {
    serde_json::to_value(status).unwrap()[key].as_f64()
}

pub fn summary(dir: &Path) -> serde_json::Value {
    serde_json::from_str(&std::fs::read_to_string(dir.join("summary.json")).unwrap()).unwrap()
}

pub fn run_id(dir: &Path) -> huge_ipc::RunId {
    huge_ipc::RunId::new(
        std::fs::read_to_string(dir.join("control/run_id"))
            .unwrap()
            .trim(),
    )
    .unwrap()
}

pub fn alive(pid: u32) -> bool {
    huge_ipc::process_alive(pid)
}

pub fn kill9(pid: u32) {
    // SAFETY: kill(2) on a pid this test started.
    unsafe {
        libc::kill(pid as i32, libc::SIGKILL);
    }
}

/// SIGINT, as Ctrl-C would send it, to a process this test started (a supervisor: it stops the
/// run cleanly).
pub fn interrupt(pid: u32) {
    // SAFETY: kill(2) on a pid this test started.
    unsafe {
        libc::kill(pid as i32, libc::SIGINT);
    }
}

pub fn tempdir() -> (tempfile::TempDir, PathBuf) {
    let t = tempfile::tempdir().unwrap();
    let p = t.path().join("run");
    (t, p)
}

/// The episode counts of metrics.csv's rows, asserted strictly increasing.
pub fn assert_each_evaluation_point_once(dir: &std::path::Path) -> Vec<u64> {
    let metrics = std::fs::read_to_string(dir.join("metrics.csv")).unwrap();
    let episodes: Vec<u64> = metrics
        .lines()
        .skip(1)
        .map(|row| row.split(',').nth(1).unwrap().parse().unwrap())
        .collect();
    assert!(
        episodes.windows(2).all(|w| w[0] < w[1]),
        "an evaluation point was evaluated twice:\n{metrics}"
    );
    episodes
}
