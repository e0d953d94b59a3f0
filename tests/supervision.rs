//! Faults of supervision and of the files a run keeps, each injected into a real multi-process
//! run of the `huge` binary (docs/RELIABILITY.md lists them all, with what each costs).

mod common;

use common::*;
use huge_runtime::status::read_actor_statuses;
use huge_runtime::{RunDir, SupervisorStatus};
use std::path::Path;
use std::time::{Duration, Instant};

/// The pids of the supervisor's actors right now, by name.
fn actor_pids(dir: &Path) -> Vec<(String, u32)> {
    SupervisorStatus::read(&RunDir::at(dir))
        .map(|s| {
            s.actors
                .into_iter()
                .filter(|a| a.pid != 0)
                .map(|a| (a.name, a.pid))
                .collect()
        })
        .unwrap_or_default()
}

/// Waits until `victim` runs as a process other than `pid`, restarted, and has written its
/// own status (its incarnation counts itself).
fn wait_for_restart(run: &mut KillOnDrop, dir: &Path, victim: &str, pid: u32) {
    wait_on_run(
        run,
        dir,
        Duration::from_secs(30),
        &format!("{victim}'s restart"),
        || {
            let restarted = SupervisorStatus::read(&RunDir::at(dir)).is_ok_and(|s| {
                s.actors
                    .iter()
                    .any(|a| a.name == victim && a.restarts >= 1 && a.pid != pid && a.pid != 0)
            });
            restarted && status(dir, victim).header.pid != pid
        },
    );
}

fn restarts_of(dir: &Path, actor: &str) -> u32 {
    SupervisorStatus::read(&RunDir::at(dir))
        .unwrap()
        .actors
        .iter()
        .find(|a| a.name == actor)
        .map_or(0, |a| a.restarts)
}

#[test]
fn every_actor_is_gone_within_two_seconds_of_a_kill_9_of_its_supervisor() {
    // Regression: the parent-death signal started a graceful stop with no bound; a learner in
    // the middle of a long chunk of updates took 8.6 s to go (once over 10 s). Here a chunk
    // takes seconds: 1,000 updates of a 512x512 network between heartbeats.
    let (_t, dir) = tempdir();
    let mut run = start_run(
        &dir,
        &[
            "run.timesteps=1000000",
            "run.stop_on_success=false",
            "learner.hidden=[512, 512]",
            "learner.updates_per_episode=400",
            "pipeline.snapshot_every_updates=1000",
            "pipeline.hung_after_s=60",
        ],
    );
    wait_on_run(
        &mut run,
        &dir,
        Duration::from_secs(120),
        "the learner's first chunk of updates",
        || {
            read_actor_statuses(&RunDir::at(&dir)).len() >= 4
                && counter(&dir, "learner", "updates") >= 1000
        },
    );
    let pids = actor_pids(&dir);
    assert!(pids.len() >= 4, "{pids:?}");
    kill9(run.id());
    let killed = Instant::now();
    run.wait().unwrap();
    // Polls /proc: a process that is gone, or a zombie nobody has reaped yet, has exited.
    while pids.iter().any(|(_, pid)| alive(*pid)) && killed.elapsed() < Duration::from_secs(20) {
        std::thread::sleep(Duration::from_millis(10));
    }
    let took = killed.elapsed();
    let left: Vec<_> = pids.iter().filter(|(_, pid)| alive(*pid)).collect();
    eprintln!("every actor gone {took:?} after the supervisor's kill -9");
    assert!(left.is_empty(), "still running after {took:?}: {left:?}");
    assert!(
        took < Duration::from_secs(2),
        "the actors took {took:?} to go"
    );
}

#[test]
fn an_actor_restarted_after_the_binary_was_replaced_runs_the_binary_the_run_started_with() {
    // Regression: restarts exec'd `current_exe()`, which names "huge (deleted)" once a
    // rebuild has replaced the file: every restart failed and the run failed with it.
    let (t, dir) = tempdir();
    let program = t.path().join("huge");
    std::fs::copy(env!("CARGO_BIN_EXE_huge"), &program).unwrap();
    let mut run = start_run_of(
        &program,
        &dir,
        &["run.timesteps=1000000", "run.stop_on_success=false"],
    );
    wait_on_run(
        &mut run,
        &dir,
        Duration::from_secs(60),
        "all actors",
        || read_actor_statuses(&RunDir::at(&dir)).len() >= 4,
    );
    // What `cargo build` does to a binary: a new file in the old one's place.
    std::fs::remove_file(&program).unwrap();
    std::fs::write(&program, "#!/bin/sh\nexit 1\n").unwrap();
    let pid = status(&dir, "labeller").header.pid;
    kill9(pid);
    wait_for_restart(&mut run, &dir, "labeller", pid);
    assert_eq!(status(&dir, "labeller").header.incarnation, 1);
    interrupt(run.id());
    let (ok, out) = wait_with_timeout(run, Duration::from_secs(60));
    assert!(ok, "{out}");
}

#[test]
fn a_message_of_another_protocol_version_costs_the_run_nothing_but_a_count() {
    // Regression: every receive ended its actor on a refused message (`?`), so one bad peer
    // on the trajectory topic crash-looped the learner and the selector trainer.
    let (_t, dir) = tempdir();
    let mut run = start_run(
        &dir,
        &["run.timesteps=1000000", "run.stop_on_success=false"],
    );
    wait_on_run(
        &mut run,
        &dir,
        Duration::from_secs(60),
        "some episodes",
        || {
            dir.join("status/rollout-0.json").exists()
                && counter(&dir, "rollout-0", "episodes") >= 3
        },
    );
    let intruders = 3;
    // Kept until the refusals are counted: a publisher's samples go with it.
    let node = huge_ipc::RunNode::join(&run_id(&dir), "intruder").unwrap();
    let publisher = node.trajectory_publisher(64).unwrap();
    let mut t = huge_protocol::Trajectory::with_capacity(2, 1, 2, 1);
    t.commanded_goal = vec![0.0, 0.0];
    t.states.extend_from_slice(&[0.0, 0.0, 0.1, 0.0]);
    t.actions.push(1.0);
    for _ in 0..intruders {
        publisher
            .publish_claiming_protocol(&t, huge_protocol::PROTOCOL_VERSION + 1)
            .unwrap();
    }
    wait_on_run(
        &mut run,
        &dir,
        Duration::from_secs(30),
        "both consumers to count the refusals",
        || {
            counter(&dir, "learner", "refused_messages") >= intruders
                && counter(&dir, "selector", "refused_messages") >= intruders
        },
    );
    drop((publisher, node));
    // `huge status` shows them: the learner's line, its column before the peak memory.
    let status = huge::status_view::render_status(&dir, Duration::from_millis(100)).unwrap();
    let learner = status
        .lines()
        .find(|l| l.starts_with("learner"))
        .unwrap_or_else(|| panic!("{status}"));
    let columns: Vec<&str> = learner.split_whitespace().collect();
    let refused: u64 = columns[columns.len() - 2].parse().unwrap();
    assert!(refused >= intruders, "{status}");
    assert_eq!(restarts_of(&dir, "learner"), 0);
    assert_eq!(restarts_of(&dir, "selector"), 0);
    let before = counter(&dir, "learner", "trajectories");
    wait_on_run(
        &mut run,
        &dir,
        Duration::from_secs(30),
        "more trajectories",
        || counter(&dir, "learner", "trajectories") > before + 2,
    );
    interrupt(run.id());
    let (ok, out) = wait_with_timeout(run, Duration::from_secs(60));
    assert!(ok, "{out}");
    let log = std::fs::read_to_string(dir.join("logs/learner.log")).unwrap();
    let logged = log.matches("refused a message of protocol version").count();
    assert_eq!(logged, 1, "logged once per publisher:\n{log}");
}

#[test]
fn a_run_that_fails_by_its_restart_policy_still_writes_its_summary() {
    // Regression: the supervisor bailed out before the summary, so a failed run left no
    // summary.json (seen after an 80 s stall aborted a run).
    let (_t, dir) = tempdir();
    let mut run = start_run(
        &dir,
        &[
            "run.timesteps=1000000",
            "run.stop_on_success=false",
            "pipeline.labeller_restart={ when = \"never\", max_restarts = 0, window_s = 60.0, backoff_s = 0.2 }",
        ],
    );
    wait_on_run(
        &mut run,
        &dir,
        Duration::from_secs(60),
        "an evaluation and an episode",
        || {
            dir.join("status/rollout-0.json").exists()
                && counter(&dir, "rollout-0", "evals") >= 1
                && counter(&dir, "rollout-0", "episodes") >= 1
        },
    );
    kill9(status(&dir, "labeller").header.pid);
    let (ok, out) = wait_with_timeout(run, Duration::from_secs(60));
    assert!(!ok, "the run should fail: {out}");
    assert!(out.contains("labeller"), "{out}");
    let s = summary(&dir);
    assert!(
        s["failure"]
            .as_str()
            .is_some_and(|f| f.contains("labeller")),
        "{s}"
    );
    assert!(s["episodes"].as_u64().is_some_and(|e| e > 0), "{s}");
    assert!(dir.join("curve.png").is_file());
}

/// Kills `victim` and then its next incarnation as soon as it has written its first status
/// (before its next heartbeat), and waits for the third to count itself.
fn kill_twice_in_quick_succession(run: &mut KillOnDrop, dir: &Path, victim: &str) {
    let first = status(dir, victim).header.pid;
    kill9(first);
    let deadline = Instant::now() + Duration::from_secs(30);
    let second = loop {
        // Polled tightly: the second incarnation must die before its next heartbeat (0.2 s).
        if let Some(s) = read_actor_statuses(&RunDir::at(dir)).remove(victim) {
            if s.header.pid != first {
                break s.header.pid;
            }
        }
        assert!(
            Instant::now() < deadline,
            "no second incarnation of {victim}"
        );
        std::thread::sleep(Duration::from_millis(2));
    };
    kill9(second);
    wait_on_run(
        run,
        dir,
        Duration::from_secs(30),
        &format!("{victim}'s third incarnation"),
        || {
            let s = status(dir, victim).header;
            s.pid != first && s.pid != second && s.incarnation == 2
        },
    );
}

#[test]
fn counters_survive_two_restarts_in_quick_succession() {
    // Regression: a restarted actor wrote empty counters at once; killed again before its
    // next heartbeat, the one after it started from episodes, steps and evaluations 0.
    let (_t, dir) = tempdir();
    let mut run = start_run(&dir, &["run.timesteps=6000", "run.stop_on_success=false"]);
    wait_on_run(
        &mut run,
        &dir,
        Duration::from_secs(60),
        "some evaluations",
        || dir.join("status/rollout-0.json").exists() && counter(&dir, "rollout-0", "evals") >= 3,
    );
    let episodes_at_kill = counter(&dir, "rollout-0", "episodes");
    kill_twice_in_quick_succession(&mut run, &dir, "rollout-0");
    let third = status(&dir, "rollout-0");
    assert!(
        field(&third, "episodes").unwrap() as u64 >= episodes_at_kill,
        "the counters went back: {third:?}, {episodes_at_kill} episodes at the kill"
    );
    let (ok, out) = wait_with_timeout(run, Duration::from_secs(180));
    assert!(ok, "{out}");
    // The learner lived through it all: it received every training step the incarnations
    // took. Theirs may lack what each did after its last heartbeat (at most 0.2 s, twice).
    let steps = counter(&dir, "rollout-0", "env_steps");
    let received = counter(&dir, "learner", "steps_received");
    eprintln!("rollout env_steps {steps}, learner steps_received {received}");
    assert!(
        steps <= received && steps * 10 >= received * 9,
        "rollout counted {steps} steps, the learner received {received}"
    );
    // Every evaluation counted once: one metrics row each (a worker killed between counting
    // an evaluation and sending it counts one the supervisor never saw).
    let rows = std::fs::read_to_string(dir.join("metrics.csv"))
        .unwrap()
        .lines()
        .count() as u64
        - 1;
    let evals = counter(&dir, "rollout-0", "evals");
    assert!(
        rows <= evals && evals <= rows + 2,
        "{evals} evaluations, {rows} rows"
    );
}

#[test]
fn a_restarted_selector_trainer_has_every_synthetic_label_it_had() {
    // Regression: only people's answers were stored; with synthetic labels (the default) a
    // restarted selector trainer started with no comparison at all.
    let (_t, dir) = tempdir();
    let mut run = start_run(
        &dir,
        &["run.timesteps=1000000", "run.stop_on_success=false"],
    );
    wait_on_run(
        &mut run,
        &dir,
        Duration::from_secs(60),
        "some comparisons",
        || {
            dir.join("status/selector.json").exists()
                && counter(&dir, "selector", "comparisons") >= 40
        },
    );
    let had = counter(&dir, "selector", "comparisons");
    let pid = status(&dir, "selector").header.pid;
    kill9(pid);
    wait_for_restart(&mut run, &dir, "selector", pid);
    wait_on_run(
        &mut run,
        &dir,
        Duration::from_secs(30),
        "the new trainer's report",
        || field(&status(&dir, "selector"), "recovered_labels").is_some_and(|n| n > 0.0),
    );
    let recovered = counter(&dir, "selector", "recovered_labels");
    assert!(
        recovered >= had,
        "the trainer had {had} comparisons, its successor recovered {recovered}"
    );
    interrupt(run.id());
    let (ok, out) = wait_with_timeout(run, Duration::from_secs(60));
    assert!(ok, "{out}");
}

fn summary_u64(dir: &Path, key: &str) -> u64 {
    summary(dir)[key]
        .as_u64()
        .unwrap_or_else(|| panic!("summary.json has no {key}"))
}

#[test]
fn a_storm_of_twenty_kills_and_stops_leaves_the_run_paced_and_labelled_to_its_budget() {
    // The same seed and budget undisturbed, then under 16 kill -9 and 4 SIGSTOP, one every
    // 0.75 s. Regressions: after such a storm the rollout worker ran ahead of the learner
    // (36,245 updates still owed at the end), and labels stalled while the selector trainer
    // came back without its comparisons.
    let budget = ["run.timesteps=20000", "run.stop_on_success=false"];
    let overrides: Vec<&str> = budget.iter().chain(storm::POLICIES).copied().collect();
    let (_quiet_t, quiet) = tempdir();
    let (ok, out) = wait_with_timeout(start_run(&quiet, &overrides), Duration::from_secs(300));
    assert!(ok, "{out}");

    let (_t, dir) = tempdir();
    let mut run = start_run(&dir, &overrides);
    wait_on_run(
        &mut run,
        &dir,
        Duration::from_secs(60),
        "every actor's status",
        || {
            storm::VICTIMS
                .iter()
                .all(|v| dir.join(format!("status/{v}.json")).exists())
                && counter(&dir, "rollout-0", "episodes") >= 20
        },
    );
    let faults = storm::strike(
        20,
        |victim| {
            read_actor_statuses(&RunDir::at(&dir))
                .get(victim)
                .map(|s| s.header.pid)
        },
        || {
            assert!(
                run.try_wait().unwrap().is_none(),
                "the run ended in the storm\n{}",
                run_diagnostics(&dir)
            );
            true
        },
    );
    let (ok, out) = wait_with_timeout(run, Duration::from_secs(300));
    assert!(ok, "{out}");
    assert!(summary(&dir).get("failure").is_none(), "{}", summary(&dir));

    let restarts: u32 = storm::VICTIMS.iter().map(|v| restarts_of(&dir, v)).sum();
    assert!(
        restarts as usize >= faults.len(),
        "{restarts} restarts for {faults:?}"
    );
    for (victim, pid) in &faults {
        assert!(!alive(*pid), "{victim} {pid} outlived its fault");
    }
    let (steps, quiet_steps) = (
        summary_u64(&dir, "timesteps"),
        summary_u64(&quiet, "timesteps"),
    );
    let (episodes, quiet_episodes) = (
        summary_u64(&dir, "episodes"),
        summary_u64(&quiet, "episodes"),
    );
    let (labels, quiet_labels) = (summary_u64(&dir, "labels"), summary_u64(&quiet, "labels"));
    let updates = counter(&dir, "learner", "updates");
    let due = counter(&dir, "learner", "updates_due");
    eprintln!(
        "storm: {steps} steps, {episodes} episodes, {labels} labels, {updates} updates ({due} due); \
         quiet: {quiet_steps} steps, {quiet_episodes} episodes, {quiet_labels} labels"
    );
    // The budget is spent, not overspent: past it only what runs between the supervisor's
    // reading of the heartbeats and the workers' stop (counters that went back to zero after
    // quick restarts once overspent budgets by half).
    assert!(steps >= 20_000 && steps <= 21_000, "{steps} steps");
    // Paced: the learner owes no more at the end than an undisturbed learner keeps queued.
    assert!(
        due <= 1_000,
        "the learner still owed {due} updates at the end"
    );
    let per_episode = 50;
    let owed = (episodes.saturating_sub(10)) * per_episode;
    assert!(
        updates * 10 >= owed * 9,
        "{updates} updates for {episodes} episodes ({owed} owed by the schedule)"
    );
    // Labels keep coming: rounds follow episodes, and the storm costs the rounds of its
    // downtime, not a stall. (Per episode: a learner that lost its updates since its last
    // checkpoint acts worse for a while, and its longer episodes make fewer of them.)
    let per = |labels: u64, episodes: u64| labels as f64 / episodes.max(1) as f64;
    assert!(
        per(labels, episodes) >= 0.6 * per(quiet_labels, quiet_episodes),
        "{labels} labels in {episodes} episodes under the storm, {quiet_labels} in \
         {quiet_episodes} without it"
    );
    // Whether a run reaches the target inside 20,000 steps is chance in a multi-process run
    // (each kill of the learner costs it the updates since its last checkpoint), so it is
    // reported, not asserted: the budget, pacing and labels above are what a storm breaks.
    let solved = |d: &Path| summary(d)["solved"].clone();
    eprintln!(
        "solved under the storm: {}; without: {}",
        solved(&dir),
        solved(&quiet)
    );
    // Every label the selector trainer counted is in the database, none stored twice; the
    // answers it missed while dead it read back from there at its restart.
    let stored = huge_web::Store::open(&dir.join("labels.sqlite"))
        .unwrap()
        .all()
        .unwrap();
    let mut ids: Vec<u64> = stored.iter().map(|r| r.query_id).collect();
    ids.sort_unstable();
    ids.dedup();
    assert_eq!(ids.len(), stored.len(), "a query was stored twice");
    let answered = stored.iter().filter(|r| r.answer != "timed_out").count() as u64;
    let (received, recovered) = (
        counter(&dir, "selector", "labels"),
        counter(&dir, "selector", "recovered_labels"),
    );
    eprintln!(
        "storm labels: {answered} stored, {received} received by the selector trainer, \
         {recovered} read back by its last incarnation"
    );
    assert!(
        received <= answered,
        "the selector counted {received} labels, the database holds {answered}"
    );
    assert_each_evaluation_point_once(&dir);
    assert!(
        huge_ipc::leftover_files(&run_id(&dir)).is_empty(),
        "{:?}",
        huge_ipc::leftover_files(&run_id(&dir))
    );
}

fn signal(pid: u32, signal: i32) {
    // SAFETY: kill(2) on an actor of the run this test started.
    unsafe {
        libc::kill(pid as i32, signal);
    }
}

#[test]
fn a_rollout_worker_with_work_and_no_progress_is_restarted_as_stalled_before_any_hang_counts() {
    // Hang detection is pushed out of reach (10 minutes): only the stall rule can restart it.
    // A stopped worker stands in for one whose loop beats without doing episodes (its status
    // is what the supervisor judges): not waiting for the learner, and its count stays put.
    let (_t, dir) = tempdir();
    let mut run = start_run(
        &dir,
        &[
            "run.timesteps=1000000",
            "run.stop_on_success=false",
            "pipeline.hung_after_s=600",
            "pipeline.stalled_after_s=3",
        ],
    );
    wait_on_run(
        &mut run,
        &dir,
        Duration::from_secs(60),
        "20 episodes",
        || {
            dir.join("status/rollout-0.json").exists()
                && counter(&dir, "rollout-0", "episodes") >= 20
        },
    );
    let pid = status(&dir, "rollout-0").header.pid;
    // Stopped at a moment its last status says it has work (not waiting for the learner).
    let stopped_with_work = (0..100).any(|_| {
        signal(pid, libc::SIGSTOP);
        std::thread::sleep(Duration::from_millis(50));
        let s = status(&dir, "rollout-0");
        let work = s.progress().is_some_and(|p| p.has_work);
        if !work {
            signal(pid, libc::SIGCONT);
            std::thread::sleep(Duration::from_millis(100));
        }
        work
    });
    assert!(stopped_with_work, "never caught with work to do");
    // Within wait_for_restart's 30 s: hang detection would take 600.
    wait_for_restart(&mut run, &dir, "rollout-0", pid);
    assert!(
        !alive(pid),
        "the stalled process must be gone, not left stopped"
    );
    interrupt(run.id());
    let (ok, out) = wait_with_timeout(run, Duration::from_secs(60));
    assert!(ok, "{out}");
    let log = std::fs::read_to_string(dir.join("logs/supervisor.log")).unwrap();
    assert!(log.contains("killing it as stalled"), "{log}");
}
