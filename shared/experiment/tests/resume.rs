//! Running a grid: resuming after a kill, failures, and `--jobs`.

mod common;

use std::collections::BTreeMap;
use std::path::Path;
use std::process::{Command, Stdio};
use std::time::Duration;

use common::{alive, run, wait_for, Repo};
use huge_experiment::{ExperimentOptions, Grid, Mode, CELL_DONE, RESULTS_CSV, RESULTS_MD};

/// One benchmark, two methods, three seeds: six cells, run in the order huge s1, s2, s3,
/// gcsl s1, s2, s3.
const GRID: &str = r#"
name = "grid"
description = "six cells"
seeds = [1, 2, 3]

[[benchmark]]
config = "configs/four_rooms.toml"
budget = 2000

[[method]]
name = "huge"
set = ["run.algorithm=huge"]

[[method]]
name = "gcsl"
set = ["run.algorithm=gcsl"]
"#;

/// The environment variable that makes [`runner_process`] run a grid: the experiment file
/// and the stand-in's path, one per line.
const RUNNER_ENV: &str = "HUGE_EXPERIMENT_TEST_RUNNER";

/// Not a test: the runner process that the kill test starts (this test binary run again with
/// `--exact runner_process --ignored`) and kills. Without the variable it does nothing.
#[test]
#[ignore = "the runner process of the kill test, started and killed by it"]
fn runner_process() {
    let Ok(spec) = std::env::var(RUNNER_ENV) else {
        return;
    };
    let (file, huge) = spec.split_once('\n').unwrap();
    let options = ExperimentOptions {
        file: file.into(),
        out: None,
        jobs: 1,
        mode: Mode::Run,
        huge: huge.into(),
    };
    huge_experiment::run_experiment(&options, &mut std::io::sink()).unwrap();
}

/// Starts [`runner_process`] on `file`, waits until cell `id` (which must hang) has started,
/// and kills the runner (SIGKILL). Returns the pid of the hanging cell.
fn run_and_kill_at(repo: &Repo, file: &Path, id: &str) -> u32 {
    let mut runner = Command::new(std::env::current_exe().unwrap())
        .args([
            "--exact",
            "runner_process",
            "--ignored",
            "--nocapture",
            "--test-threads=1",
        ])
        .env(
            RUNNER_ENV,
            format!("{}\n{}", file.display(), repo.huge.display()),
        )
        .stdin(Stdio::null())
        .stdout(Stdio::null())
        .stderr(std::fs::File::create(repo.root().join("runner.err")).unwrap())
        .spawn()
        .unwrap();
    let hung = wait_for(
        &format!("cell {id} to hang"),
        Duration::from_secs(120),
        || {
            if let Some(status) = runner.try_wait().unwrap() {
                panic!(
                    "the runner ended ({status}) before the hanging cell: {}",
                    std::fs::read_to_string(repo.root().join("runner.err")).unwrap_or_default()
                );
            }
            std::fs::read_to_string(repo.ctl.join(format!("pid-{id}")))
                .ok()
                .and_then(|s| s.trim().parse().ok())
        },
    );
    runner.kill().unwrap();
    runner.wait().unwrap();
    hung
}

fn signal(pid: u32, signal: i32) {
    // SAFETY: kill(2) touches no memory.
    assert_eq!(unsafe { libc::kill(pid as i32, signal) }, 0, "kill {pid}");
}

fn counts(ids: &[String]) -> BTreeMap<String, usize> {
    let mut m = BTreeMap::new();
    for id in ids {
        *m.entry(id.clone()).or_default() += 1;
    }
    m
}

fn cell_dir(repo: &Repo, method: &str, seed: u64) -> std::path::PathBuf {
    repo.out("grid")
        .join("four_rooms")
        .join(method)
        .join(format!("s{seed}"))
}

#[test]
fn a_grid_killed_in_the_middle_and_started_again_finishes_without_rerunning_finished_cells_and_gives_the_same_results(
) {
    let repo = Repo::new();
    let file = repo.experiment("grid", GRID);
    // The fourth cell hangs after writing half its metrics: the runner is killed there.
    repo.control("hang-gcsl-1", "");
    let hung = run_and_kill_at(&repo, &file, "gcsl-1");

    assert_eq!(repo.invoked_ids(), ["huge-1", "huge-2", "huge-3", "gcsl-1"]);
    for seed in 1..=3 {
        assert!(
            cell_dir(&repo, "huge", seed).join(CELL_DONE).is_file(),
            "huge s{seed} not marked"
        );
    }
    let half = cell_dir(&repo, "gcsl", 1);
    assert!(half.join("metrics.csv").is_file() && !half.join(CELL_DONE).exists());
    assert!(!cell_dir(&repo, "gcsl", 2).exists());
    // The killed runner's child does not go on: it got SIGTERM when its parent died.
    wait_for(
        "the hanging stand-in to die with the runner",
        Duration::from_secs(10),
        || (!alive(hung)).then_some(()),
    );

    // Started again, two at a time, with nothing hanging: the half-written cell is deleted
    // (the stand-in, like huge run, refuses a non-empty run directory) and run again.
    repo.uncontrol("hang-gcsl-1");
    let (result, _) = run(&repo.options(&file, Mode::Run, 2));
    let report = result.unwrap().run.unwrap();
    assert_eq!(
        (
            report.already_finished,
            report.restarted,
            report.finished_now
        ),
        (3, 1, 3),
        "{report:?}"
    );
    assert!(report.failed.is_empty(), "{report:?}");
    let runs = counts(&repo.invoked_ids());
    assert_eq!(runs.values().sum::<usize>(), 7, "{runs:?}");
    assert_eq!(runs["gcsl-1"], 2, "{runs:?}");
    assert!(
        runs.iter().all(|(id, n)| *n == 1 || id == "gcsl-1"),
        "{runs:?}"
    );
    let csv = std::fs::read_to_string(repo.out("grid").join(RESULTS_CSV)).unwrap();
    let md = std::fs::read_to_string(repo.out("grid").join(RESULTS_MD)).unwrap();
    assert_eq!(csv.lines().count(), 7, "{csv}");
    assert!(
        md.contains("| huge | 2000 | 2800 (median) | 3 | 3 of 3 |"),
        "{md}"
    );

    // The same grid in one go, into another directory, gives the same tables.
    let mut fresh = repo.options(&file, Mode::Run, 1);
    let other = repo.root().join("fresh");
    fresh.out = Some(other.clone());
    run(&fresh).0.unwrap();
    assert_eq!(
        std::fs::read_to_string(other.join(RESULTS_CSV)).unwrap(),
        csv
    );
    assert_eq!(std::fs::read_to_string(other.join(RESULTS_MD)).unwrap(), md);

    // Once more on the finished grid: nothing runs, the tables stay.
    let before = repo.invocations().len();
    let report = run(&repo.options(&file, Mode::Run, 2))
        .0
        .unwrap()
        .run
        .unwrap();
    assert_eq!((report.already_finished, report.finished_now), (6, 0));
    assert_eq!(repo.invocations().len(), before);
    assert_eq!(
        std::fs::read_to_string(repo.out("grid").join(RESULTS_CSV)).unwrap(),
        csv
    );
}

#[test]
fn a_cell_that_fails_gets_no_marker_the_others_finish_and_the_next_run_retries_only_it() {
    let repo = Repo::new();
    let file = repo.experiment("grid", GRID);
    repo.control("fail-gcsl-2", "");
    let (result, _) = run(&repo.options(&file, Mode::Run, 2));
    let err = format!("{:#}", result.unwrap_err());
    assert!(err.contains("1 of 6 cells failed"), "{err}");
    assert!(err.contains("four_rooms/gcsl/s2"), "{err}");
    assert!(
        err.contains("failing gcsl-2 on purpose"),
        "the log's tail: {err}"
    );
    assert!(
        err.contains(&format!(
            "logs{}four_rooms-gcsl-s2.log",
            std::path::MAIN_SEPARATOR
        )),
        "{err}"
    );
    assert!(!cell_dir(&repo, "gcsl", 2).join(CELL_DONE).exists());
    // The results of the five others are written all the same.
    let csv = std::fs::read_to_string(repo.out("grid").join(RESULTS_CSV)).unwrap();
    assert_eq!(csv.lines().count(), 6, "{csv}");

    repo.uncontrol("fail-gcsl-2");
    let report = run(&repo.options(&file, Mode::Run, 2))
        .0
        .unwrap()
        .run
        .unwrap();
    assert_eq!(
        (
            report.already_finished,
            report.restarted,
            report.finished_now
        ),
        (5, 1, 1)
    );
    let runs = counts(&repo.invoked_ids());
    assert_eq!(runs["gcsl-2"], 2);
    assert_eq!(runs.values().sum::<usize>(), 7);
    assert!(cell_dir(&repo, "gcsl", 2).join(CELL_DONE).is_file());
}

#[test]
fn a_finished_cell_that_ran_with_another_config_stops_the_grid_naming_the_cell_and_the_key() {
    let repo = Repo::new();
    let file = repo.experiment("grid", GRID);
    run(&repo.options(&file, Mode::Run, 2)).0.unwrap();
    // Each cell's config.toml as `huge run` writes it (the stand-in writes none).
    let grid = Grid::load(&file, None).unwrap();
    for cell in &grid.cells {
        std::fs::write(cell.dir.join("config.toml"), cell.resolved.to_toml()).unwrap();
    }
    let report = run(&repo.options(&file, Mode::Run, 2))
        .0
        .unwrap()
        .run
        .unwrap();
    assert_eq!((report.already_finished, report.finished_now), (6, 0));

    // One cell ran before the shipped config's label period changed.
    let stale = grid
        .cells
        .iter()
        .find(|c| c.method == "gcsl" && c.seed == 2)
        .unwrap();
    let mut before = stale.resolved.clone();
    before.labels.every_episodes += 1;
    std::fs::write(stale.dir.join("config.toml"), before.to_toml()).unwrap();
    let results = std::fs::read(repo.out("grid").join(RESULTS_CSV)).unwrap();
    let key = format!(
        "labels.every_episodes = {} (now: {})",
        before.labels.every_episodes, stale.resolved.labels.every_episodes
    );
    for mode in [Mode::Run, Mode::Collect, Mode::PrintCommands] {
        let err = format!("{:#}", run(&repo.options(&file, mode, 2)).0.unwrap_err());
        assert!(
            err.contains("1 finished cell ran with another config")
                && err.contains("four_rooms/gcsl/s2")
                && err.contains(&key)
                && err.contains("nothing was run or written"),
            "{mode:?}: {err}"
        );
    }
    assert_eq!(repo.invocations().len(), 6, "a cell ran again");
    assert_eq!(
        std::fs::read(repo.out("grid").join(RESULTS_CSV)).unwrap(),
        results,
        "the results were rewritten"
    );
    // The listing shows it, and moving the cell away lets it run again.
    let (_, listing) = run(&repo.options(&file, Mode::DryRun, 1));
    let line = listing.lines().find(|l| l.contains("gcsl seed 2")).unwrap();
    assert!(
        line.contains(&key) && line.contains("move it away"),
        "{line}"
    );
    std::fs::remove_dir_all(&stale.dir).unwrap();
    let report = run(&repo.options(&file, Mode::Run, 2))
        .0
        .unwrap()
        .run
        .unwrap();
    assert_eq!((report.already_finished, report.finished_now), (5, 1));
}

#[test]
fn a_run_that_was_interrupted_exits_0_but_its_cell_is_not_finished() {
    // `huge run` stopped by Ctrl-C writes its summary and exits 0: the notice it prints is
    // what tells the runner that the budget was not spent.
    let repo = Repo::new();
    let file = repo.experiment("grid", GRID);
    repo.control("interrupt-huge-3", "");
    let err = format!(
        "{:#}",
        run(&repo.options(&file, Mode::Run, 1)).0.unwrap_err()
    );
    assert!(
        err.contains("four_rooms/huge/s3: it was interrupted before its budget"),
        "{err}"
    );
    let dir = cell_dir(&repo, "huge", 3);
    assert!(dir.join("summary.json").is_file() && !dir.join(CELL_DONE).exists());
    let outcome = run(&repo.options(&file, Mode::Collect, 1)).0.unwrap();
    assert_eq!(
        outcome.missing,
        ["four_rooms/huge/s3: not finished (no cell.done)"]
    );
}

#[test]
fn with_two_jobs_two_cells_run_at_once_and_never_more() {
    let repo = Repo::new();
    let file = repo.experiment("grid", GRID);
    // huge s1 finishes only if huge s2 starts while it runs; every cell lingers a little.
    repo.control("wait-huge-1", "huge-2");
    repo.control("delay", "0.2");
    let report = run(&repo.options(&file, Mode::Run, 2))
        .0
        .unwrap()
        .run
        .unwrap();
    assert_eq!(report.finished_now, 6, "{report:?}");
    let most = concurrency(&repo).iter().map(|&(n, _)| n).max().unwrap();
    assert_eq!(most, 2);
    // Every cell ran in lockstep (the default) with the benchmark's budget.
    assert!(
        repo.invocations()
            .iter()
            .all(|l| l.ends_with("lockstep=yes timesteps=2000")),
        "{:?}",
        repo.invocations()
    );
}

/// What each cell saw running as it started: (cells, multi-process cells among them).
fn concurrency(repo: &Repo) -> Vec<(usize, usize)> {
    std::fs::read_to_string(repo.ctl.join("concurrency.log"))
        .unwrap()
        .lines()
        .map(|l| {
            let f: Vec<&str> = l.split_whitespace().collect();
            (f[1].parse().unwrap(), f[3].parse().unwrap())
        })
        .collect()
}

#[test]
fn a_multi_process_cell_runs_alone_whatever_jobs_says_and_lockstep_cells_queued_behind_it_go_first()
{
    let repo = Repo::new();
    // In file order: gcsl s1, s2 (lockstep), huge s1, s2 (multi-process), oracle s1, s2
    // (lockstep).
    let file = repo.experiment(
        "mixed",
        r#"
name = "mixed"
description = "pipeline and lockstep cells"
seeds = [1, 2]

[[benchmark]]
config = "configs/four_rooms.toml"
budget = 2000

[[method]]
name = "gcsl"
set = ["run.algorithm=gcsl"]

[[method]]
name = "pipeline"
lockstep = false
set = ["run.algorithm=huge"]

[[method]]
name = "oracle"
set = ["run.algorithm=oracle"]
"#,
    );
    // gcsl s1 finishes only once gcsl s2 has started beside it: lockstep cells still pair up.
    repo.control("wait-gcsl-1", "gcsl-2");
    repo.control("delay", "0.3");
    let report = run(&repo.options(&file, Mode::Run, 2))
        .0
        .unwrap()
        .run
        .unwrap();
    assert_eq!(report.finished_now, 6, "{report:?}");
    let seen = concurrency(&repo);
    assert_eq!(seen.len(), 6, "{seen:?}");
    assert!(
        seen.iter().all(|&(n, pipelines)| pipelines == 0 || n == 1),
        "a multi-process cell ran beside another: {seen:?}"
    );
    assert_eq!(seen.iter().map(|&(n, _)| n).max(), Some(2), "{seen:?}");
    // When one gcsl cell finished beside the other, the next lockstep cell took its place
    // rather than the multi-process one waiting in front of it.
    let ids = repo.invoked_ids();
    let at = |id: &str| ids.iter().position(|i| i == id).unwrap();
    assert!(at("oracle-1") < at("huge-1"), "{ids:?}");
}

#[test]
fn the_cells_of_a_killed_runner_keep_the_grid_locked_until_they_are_gone() {
    let repo = Repo::new();
    let file = repo.experiment("grid", GRID);
    // huge s2 hangs and ignores the SIGTERM its runner's death sends: a cell slow to stop.
    repo.control("hang-huge-2", "");
    repo.control("deaf-huge-2", "");
    let hung = run_and_kill_at(&repo, &file, "huge-2");
    std::thread::sleep(Duration::from_millis(300));
    assert!(alive(hung), "the deaf cell died");
    // A new runner must not delete the directory that cell is still writing.
    let err = format!(
        "{:#}",
        run(&repo.options(&file, Mode::Run, 1)).0.unwrap_err()
    );
    assert!(err.contains("cells of one that was stopped"), "{err}");
    assert!(cell_dir(&repo, "huge", 2).join("metrics.csv").is_file());
    assert_eq!(repo.invoked_ids(), ["huge-1", "huge-2"]);

    // Once it is gone, the grid is free and finishes.
    repo.uncontrol("hang-huge-2");
    signal(hung, libc::SIGKILL);
    wait_for("the deaf cell to die", Duration::from_secs(10), || {
        (!alive(hung)).then_some(())
    });
    let report = run(&repo.options(&file, Mode::Run, 2))
        .0
        .unwrap()
        .run
        .unwrap();
    assert_eq!(
        (
            report.already_finished,
            report.restarted,
            report.finished_now
        ),
        (1, 1, 5)
    );
}

#[test]
fn two_runners_on_the_same_output_directory_are_refused() {
    let repo = Repo::new();
    let file = repo.experiment("grid", GRID);
    repo.control("hang-huge-1", "");
    let options = repo.options(&file, Mode::Run, 1);
    let first = std::thread::spawn({
        let options = options.clone();
        move || run(&options)
    });
    wait_for(
        "the first runner's cell to start",
        Duration::from_secs(60),
        || repo.ctl.join("pid-huge-1").exists().then_some(()),
    );
    let err = format!("{:#}", run(&options).0.unwrap_err());
    assert!(err.contains("in use by another `huge experiment`"), "{err}");
    assert_eq!(repo.invoked_ids(), ["huge-1"]);
    // Let the first one go: kill the hanging cell, its runner records a failure and ends.
    let pid: u32 = std::fs::read_to_string(repo.ctl.join("pid-huge-1"))
        .unwrap()
        .trim()
        .parse()
        .unwrap();
    repo.uncontrol("hang-huge-1");
    signal(pid, libc::SIGTERM);
    let err = format!("{:#}", first.join().unwrap().0.unwrap_err());
    assert!(err.contains("four_rooms/huge/s1"), "{err}");
    assert!(Path::new(&repo.out("grid").join(RESULTS_CSV)).is_file());
}
