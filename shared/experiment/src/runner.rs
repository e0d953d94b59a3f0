//! Runs a grid's unfinished cells, `jobs` at a time (a multi-process cell alone), as `huge run`
//! child processes.
//!
//! - A finished cell (`summary.json` and `cell.done`) is never run again; a cell directory
//!   without the marker is what a killed or failed run left, and is deleted and run afresh.
//! - Each child gets a thread that blocks in `wait` and reports on a channel; the scheduler
//!   blocks on that channel. Nothing polls.
//! - A child's stdout and stderr go to `<out>/logs/<benchmark>-<method>-s<seed>.log` (the
//!   run directory itself must be empty when `huge run` starts).
//! - On Linux each child asks the kernel for SIGTERM when the runner dies
//!   (`PR_SET_PDEATHSIG`): `huge run` then stops cleanly, and since the runner is gone no
//!   marker is written, so the cell is started again next time. The children hold the grid's
//!   lock until they are gone, so no orphan goes on writing into a directory that the next
//!   runner deletes.

use std::collections::VecDeque;
use std::fs::File;
use std::io::Read;
use std::path::{Path, PathBuf};
use std::process::{Command, ExitStatus, Stdio};
use std::sync::mpsc;
use std::time::{Duration, Instant};

use anyhow::{bail, Context, Result};

use crate::cell::{CellState, CELL_DONE};
use crate::spec::{Cell, Grid};

/// What `huge run` prints when Ctrl-C (or SIGTERM) stopped it before its budget: it still exits
/// 0, but such a cell is not finished.
const INTERRUPTED_NOTICE: &str = "interrupted before the budget";

/// How a grid's run went.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct RunReport {
    /// Cells already finished before this invocation (not run again).
    pub already_finished: usize,
    /// Cells whose leftover directory (no marker) was deleted before running them again.
    pub restarted: usize,
    /// Cells run to completion by this invocation.
    pub finished_now: usize,
    /// Cells that failed (their id and why).
    pub failed: Vec<(String, String)>,
}

pub fn log_path(grid: &Grid, cell: &Cell) -> PathBuf {
    grid.out.join("logs").join(format!(
        "{}-{}-s{}.log",
        cell.benchmark, cell.method, cell.seed
    ))
}

/// Seconds as `1h 02m`, `3m 04s`, `5.2 s`.
pub fn duration(s: f64) -> String {
    if !s.is_finite() {
        return "?".to_owned();
    }
    if s < 60.0 {
        return format!("{s:.1} s");
    }
    let t = s.round() as u64;
    if t >= 3600 {
        format!("{}h {:02}m", t / 3600, t / 60 % 60)
    } else {
        format!("{}m {:02}s", t / 60, t % 60)
    }
}

/// An exclusive `flock` on `<out>/.lock`, so that two runners never share a grid.
///
/// The runner's children inherit the descriptor, and a `flock` lives as long as any process
/// holds it: after a runner is killed, its cells (stopping cleanly on their SIGTERM, writing
/// their last files) keep the grid locked until they are gone, so a runner started again at
/// once cannot delete a cell directory that is still being written.
struct OutLock {
    file: File,
}

impl OutLock {
    fn take(out: &Path) -> Result<OutLock> {
        use std::os::fd::AsRawFd;
        let path = out.join(".lock");
        let file = std::fs::OpenOptions::new()
            .create(true)
            .truncate(false)
            .read(true)
            .write(true)
            .open(&path)
            .with_context(|| format!("cannot open {}", path.display()))?;
        // SAFETY: flock(2) on a descriptor this function owns; no memory is touched.
        if unsafe { libc::flock(file.as_raw_fd(), libc::LOCK_EX | libc::LOCK_NB) } != 0 {
            bail!(
                "{} is in use by another `huge experiment`, or by cells of one that was stopped and \
                 are still stopping (they hold {}); wait for them or stop them",
                out.display(),
                path.display()
            );
        }
        Ok(OutLock { file })
    }

    fn fd(&self) -> i32 {
        use std::os::fd::AsRawFd;
        self.file.as_raw_fd()
    }
}

fn spawn(
    huge: &Path,
    cell: &Cell,
    cwd: &Path,
    log: &Path,
    lock: &OutLock,
) -> std::io::Result<std::process::Child> {
    use std::os::unix::process::CommandExt;
    let log = File::create(log)?;
    let mut command = Command::new(huge);
    command
        .args(cell.args(cwd))
        .stdin(Stdio::null())
        .stdout(log.try_clone()?)
        .stderr(log);
    let lock = lock.fd();
    let runner = std::process::id();
    // SAFETY: between fork and exec only async-signal-safe calls (fcntl, prctl, getppid) and
    // no allocation: errors are made from a raw errno.
    unsafe {
        command.pre_exec(move || {
            // The child keeps the grid's lock (see OutLock): clear close-on-exec on its copy.
            if libc::fcntl(lock, libc::F_SETFD, 0) != 0 {
                return Err(std::io::Error::last_os_error());
            }
            #[cfg(target_os = "linux")]
            {
                if libc::prctl(libc::PR_SET_PDEATHSIG, libc::SIGTERM) != 0 {
                    return Err(std::io::Error::last_os_error());
                }
                // The runner died before prctl took effect: do not start at all.
                if libc::getppid() as u32 != runner {
                    return Err(std::io::Error::from_raw_os_error(libc::ESRCH));
                }
            }
            let _ = runner;
            Ok(())
        });
    }
    command.spawn()
}

/// The last `n` lines of a log, for a failure message.
fn tail(path: &Path, n: usize) -> String {
    let mut text = String::new();
    let _ = File::open(path).and_then(|mut f| f.read_to_string(&mut text));
    let lines: Vec<&str> = text.lines().collect();
    lines[lines.len().saturating_sub(n)..].join("\n    ")
}

struct Finished {
    index: usize,
    status: std::io::Result<ExitStatus>,
    elapsed: Duration,
}

/// Runs every unfinished cell of `grid`, `jobs` at a time (a `lockstep = false` cell alone),
/// with `huge` as the `huge` binary.
/// Progress goes to stderr. Returns what happened; failed cells are in the report (the caller
/// decides whether that is an error), and are run again next time.
pub fn run_grid(grid: &Grid, huge: &Path, jobs: usize) -> Result<RunReport> {
    if jobs == 0 {
        bail!("--jobs 0: expected at least one cell at a time");
    }
    let cwd = std::env::current_dir().context("cannot read the current directory")?;
    std::fs::create_dir_all(grid.out.join("logs"))
        .with_context(|| format!("cannot create {}", grid.out.join("logs").display()))?;
    let lock = OutLock::take(&grid.out)?;
    // The experiment file as it was run, beside its results.
    let _ = std::fs::copy(&grid.file, grid.out.join("experiment.toml"));

    let mut report = RunReport::default();
    let mut queue = VecDeque::new();
    for (i, cell) in grid.cells.iter().enumerate() {
        match cell.state() {
            CellState::Finished => report.already_finished += 1,
            CellState::Partial => {
                std::fs::remove_dir_all(&cell.dir).with_context(|| {
                    format!(
                        "cannot delete the unfinished cell {} to run it again",
                        cell.dir.display()
                    )
                })?;
                report.restarted += 1;
                queue.push_back(i);
            }
            CellState::Absent => queue.push_back(i),
        }
    }
    let total = grid.cells.len();
    eprintln!(
        "experiment {}: {total} cells, {} finished earlier, {} to run ({} restarted from scratch), {jobs} at a time; logs in {}",
        grid.name,
        report.already_finished,
        queue.len(),
        report.restarted,
        grid.out.join("logs").display()
    );

    let (tx, rx) = mpsc::channel::<Finished>();
    let mut running = 0usize;
    let mut times = crate::estimate::WallTimes::of_finished(grid);
    // Cells running now: when each started, for the ETA.
    let mut started_at: std::collections::HashMap<usize, Instant> = Default::default();
    let progress = |done: usize,
                    started_at: &std::collections::HashMap<usize, Instant>,
                    queue: &VecDeque<usize>,
                    times: &crate::estimate::WallTimes,
                    what: &str| {
        let running = started_at.len();
        // Each cell's estimate (its method's finished cells, else its benchmark's, else any),
        // less what a running one has already spent, shared by the jobs.
        let estimate = |i: usize| {
            let c = &grid.cells[i];
            times
                .estimate(&c.benchmark, &c.method)
                .map(|e| e.seconds)
                .or_else(|| times.mean_of_all())
        };
        let work: Option<f64> = queue
            .iter()
            .map(|&i| estimate(i))
            .chain(
                started_at
                    .iter()
                    .map(|(&i, t)| estimate(i).map(|s| (s - t.elapsed().as_secs_f64()).max(0.0))),
            )
            .sum();
        let eta = match work {
            _ if running + queue.len() == 0 => "all done".to_owned(),
            None => "ETA after the first cell".to_owned(),
            Some(work) => format!(
                "ETA {}",
                duration(work / jobs.min(running + queue.len()) as f64)
            ),
        };
        eprintln!(
            "[{done}/{total} done, {running} running, {} left, {eta}] {what}",
            queue.len()
        );
    };
    loop {
        while running < jobs {
            // A multi-process cell spreads its actors over every core and its results depend
            // on their timing, so it runs alone; lockstep cells queued behind it go first.
            if started_at.keys().any(|&r| !grid.cells[r].lockstep) {
                break;
            }
            let next = if running == 0 {
                0
            } else {
                match queue.iter().position(|&q| grid.cells[q].lockstep) {
                    Some(p) => p,
                    None => break,
                }
            };
            let Some(i) = queue.remove(next) else { break };
            let cell = &grid.cells[i];
            let log = log_path(grid, cell);
            match spawn(huge, cell, &cwd, &log, &lock) {
                Ok(mut child) => {
                    running += 1;
                    let tx = tx.clone();
                    let started = Instant::now();
                    started_at.insert(i, started);
                    std::thread::spawn(move || {
                        let status = child.wait();
                        let _ = tx.send(Finished {
                            index: i,
                            status,
                            elapsed: started.elapsed(),
                        });
                    });
                    progress(
                        report.already_finished + report.finished_now,
                        &started_at,
                        &queue,
                        &times,
                        &format!("started {}", cell.id()),
                    );
                }
                Err(e) => {
                    report
                        .failed
                        .push((cell.id(), format!("cannot start {}: {e}", huge.display())));
                }
            }
        }
        if running == 0 {
            break;
        }
        let done = rx.recv().expect("a waiting thread per running child");
        running -= 1;
        started_at.remove(&done.index);
        let cell = &grid.cells[done.index];
        let log = log_path(grid, cell);
        let secs = done.elapsed.as_secs_f64();
        let outcome = match done.status {
            Ok(status) if status.success() => {
                let mut text = String::new();
                let _ = File::open(&log).and_then(|mut f| f.read_to_string(&mut text));
                if text.contains(INTERRUPTED_NOTICE) {
                    Err("it was interrupted before its budget (exit 0, not finished)".to_owned())
                } else if !cell.dir.join(huge_report::SUMMARY_FILE).is_file() {
                    Err(format!(
                        "it exited 0 but wrote no {}",
                        huge_report::SUMMARY_FILE
                    ))
                } else {
                    std::fs::write(
                        cell.dir.join(CELL_DONE),
                        format!("huge run exited 0 after {secs:.1} s\n"),
                    )
                    .map_err(|e| format!("cannot write {CELL_DONE}: {e}"))
                }
            }
            Ok(status) => Err(format!("huge run failed ({status})")),
            Err(e) => Err(format!("cannot wait for huge run: {e}")),
        };
        let what = match outcome {
            Ok(()) => {
                report.finished_now += 1;
                times.add(&cell.benchmark, &cell.method, secs);
                format!("finished {} in {}", cell.id(), duration(secs))
            }
            Err(why) => {
                let message = format!("{why}; log {}:\n    {}", log.display(), tail(&log, 5));
                let line = format!("FAILED {} after {}: {message}", cell.id(), duration(secs));
                report.failed.push((cell.id(), message));
                line
            }
        };
        progress(
            report.already_finished + report.finished_now,
            &started_at,
            &queue,
            &times,
            &what,
        );
    }
    Ok(report)
}
