//! End-to-end tests of the multi-process pipeline: the real `huge` binary, real processes,
//! real shared memory. Processes are killed on purpose; every process a test starts ends by
//! itself (timeouts, and the actors die with their supervisor).

mod common;

use common::*;
use huge_runtime::status::read_actor_statuses;
use huge_runtime::{RunDir, SupervisorStatus};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

#[test]
fn a_short_multi_process_run_reaches_its_target_and_leaves_no_shared_memory_behind() {
    let (_t, dir) = tempdir();
    // Solved in 2,000-3,000 steps as a rule, but GCSL on this small task sometimes stays stuck
    // at the start for a long stretch (once, on a loaded machine, for a whole 15,000-step
    // budget): room for that, at no cost to a run that stops on success.
    let (ok, out) = wait_with_timeout(
        start_run(&dir, &["run.timesteps=40000"]),
        Duration::from_secs(180),
    );
    assert!(ok, "{out}");
    let s = summary(&dir);
    assert!(s["solved"].is_object(), "not solved: {s}");
    let sup: SupervisorStatus = SupervisorStatus::read(&RunDir::at(&dir)).unwrap();
    assert!(sup.actors.iter().all(|a| a.state == "done"), "{sup:?}");
    // The worker saved the weights that solved (the learner's own checkpoint has moved on)
    // and the evaluation that passed: repeated with those weights, it gives the same numbers.
    let r = huge::evaluate::replay_solved(&dir).unwrap();
    let threshold = RunDir::at(&dir)
        .read_config(&[])
        .unwrap()
        .run
        .success_threshold;
    assert!(
        huge_rollout::process::reaches_threshold(r.recorded.robust_success, threshold),
        "saved on a robust success below the threshold: {r:?}"
    );
    assert_eq!(
        r.replayed.robust.success, r.recorded.robust_success,
        "{r:?}"
    );
    assert_eq!(r.replayed.paper.success, r.recorded.paper_success, "{r:?}");
    assert!(
        huge_ipc::leftover_files(&run_id(&dir)).is_empty(),
        "{:?}",
        huge_ipc::leftover_files(&run_id(&dir))
    );
}

#[test]
fn trajectories_and_labels_are_neither_lost_nor_duplicated_between_processes() {
    let (_t, dir) = tempdir();
    let (ok, out) = wait_with_timeout(
        start_run(&dir, &["run.timesteps=6000", "run.stop_on_success=false"]),
        Duration::from_secs(120),
    );
    assert!(ok, "{out}");
    let sent = counter(&dir, "rollout-0", "sent_trajectories");
    assert!(sent > 50, "too few trajectories to say anything: {sent}");
    assert_eq!(
        counter(&dir, "rollout-0", "episodes"),
        sent,
        "every episode was published once"
    );
    assert_eq!(
        counter(&dir, "learner", "trajectories"),
        sent,
        "the learner got every trajectory once"
    );
    assert_eq!(
        counter(&dir, "selector", "trajectories"),
        sent,
        "the selector got every trajectory once"
    );
    let answered = counter(&dir, "labeller", "labels");
    assert!(answered > 0);
    assert_eq!(
        counter(&dir, "selector", "labels"),
        answered,
        "every label reached the selector once"
    );
    assert_eq!(counter(&dir, "selector", "unknown_labels"), 0);
    assert_eq!(counter(&dir, "rollout-0", "dropped_trajectories"), 0);
    // pipeline.policy_lag_episodes = 0: every episode was acted by the policy trained on
    // every episode before it, as in lockstep.
    assert_eq!(
        counter(&dir, "learner", "policy_lag_sum"),
        0,
        "a trajectory came from a policy behind the learner"
    );
}

#[test]
fn a_worker_that_waits_for_the_learner_evaluates_once_per_evaluation_point() {
    // Regression: rollout worker 0 checked "is this an evaluation episode?" at the top of its
    // loop, and a worker waiting for the learner comes back there with the same episode count,
    // so it evaluated again on every wake-up: repeated rows in metrics.csv (seen in pusher and
    // web-labelled runs). 200 updates per episode make the worker wait after most episodes.
    let (_t, dir) = tempdir();
    let (ok, out) = wait_with_timeout(
        start_run(
            &dir,
            &[
                "run.timesteps=4000",
                "run.stop_on_success=false",
                "learner.updates_per_episode=200",
            ],
        ),
        Duration::from_secs(120),
    );
    assert!(ok, "{out}");
    let episodes = assert_each_evaluation_point_once(&dir);
    assert!(episodes.len() >= 4, "too few evaluations: {episodes:?}");
    let evaluations = counter(&dir, "rollout-0", "evals");
    let points = counter(&dir, "rollout-0", "episodes") / 10 + 1;
    assert!(
        evaluations <= points,
        "{evaluations} evaluations for {points} evaluation points"
    );
}

#[test]
fn killing_a_rollout_worker_and_the_learner_mid_run_does_not_stop_the_run() {
    let (_t, dir) = tempdir();
    // The run spends its whole budget (no stop on success), so that it cannot end before the
    // kills: with a stop on success it once did, when an evaluation between the two kills
    // solved the task. The learner checkpoints every half second, and is killed once it has.
    let mut child = start_run(
        &dir,
        &[
            "run.timesteps=12000",
            "run.stop_on_success=false",
            "pipeline.checkpoint_every_s=0.5",
        ],
    );
    let mut learner_version_at_kill = 0;
    for victim in ["rollout-0", "learner"] {
        wait_on_run(
            &mut child,
            &dir,
            Duration::from_secs(60),
            "episodes and a replay checkpoint before the kill",
            || {
                dir.join("status/rollout-0.json").exists()
                    && counter(&dir, "rollout-0", "episodes") >= 5
                    && dir.join("checkpoints/replay.safetensors").exists()
            },
        );
        let pid = status(&dir, victim).header.pid;
        learner_version_at_kill = counter(&dir, "learner", "updates");
        kill9(pid);
        wait_on_run(
            &mut child,
            &dir,
            Duration::from_secs(30),
            &format!("{victim}'s restart"),
            || {
                SupervisorStatus::read(&RunDir::at(&dir)).is_ok_and(|s| {
                    s.actors
                        .iter()
                        .any(|a| a.name == victim && a.restarts >= 1 && a.pid != pid && a.pid != 0)
                })
            },
        );
        // Regression: the new incarnation's first heartbeat once overwrote the counters it
        // was to resume from (versions, episodes), before it had read them.
        wait_on_run(
            &mut child,
            &dir,
            Duration::from_secs(30),
            &format!("{victim}'s new incarnation to count itself"),
            || {
                let s = status(&dir, victim);
                s.header.pid != pid && s.header.incarnation == 1
            },
        );
    }
    let after_kills = counter(&dir, "rollout-0", "episodes");
    let resyncs_at_kills = counter(&dir, "rollout-0", "learner_resyncs");
    let (ok, out) = wait_with_timeout(child, Duration::from_secs(180));
    assert!(ok, "{out}");
    let (rollout, learner) = (status(&dir, "rollout-0"), status(&dir, "learner"));
    // Regressions: a learner killed between publishing a version and writing it down restarted
    // below the workers' version, and they ignored its weights; and a worker that forgave a
    // restarted learner its lost steps started over at the limit and stalled again after
    // every episode. Either way: a stall per episode. One is the cost of the lost steps.
    let resyncs = counter(&dir, "rollout-0", "learner_resyncs") - resyncs_at_kills;
    assert!(
        resyncs <= 1,
        "the worker took the learner for restarted {resyncs} times after the kills"
    );
    assert!(
        field(&rollout, "policy_version").unwrap() > learner_version_at_kill as f64,
        "the worker never acted with the restarted learner's weights: {rollout:?} {learner:?}"
    );
    let episodes = counter(&dir, "rollout-0", "episodes");
    assert!(
        episodes > after_kills + 100,
        "the budget went on stalls: {episodes} episodes in all, {after_kills} at the kills"
    );
    assert!(
        field(&learner, "trajectories").unwrap() as u64 + 10 >= episodes - after_kills,
        "the restarted learner missed trajectories: {learner:?}, {episodes} episodes"
    );
    // Regression: a restarted learner began with an empty replay buffer; with the random
    // episodes gone, GCSL stayed stuck at the start for the rest of a 12,000-step run in 3 of
    // 6 runs (with the buffer restored: 0 of 6 alone, 1 of 7 in all).
    assert!(
        field(&learner, "restored_trajectories").unwrap() >= 10.0,
        "the restarted learner did not resume the replay buffer: {learner:?}"
    );
    // Every evaluation point once, across the worker's restart too. (Whether the task then
    // gets solved is not asserted: on this small task GCSL sometimes stays stuck at the start
    // for a whole short run, with or without kills; the short run above asserts solving.)
    assert_each_evaluation_point_once(&dir);
    assert!(
        huge_ipc::leftover_files(&run_id(&dir)).is_empty(),
        "a killed actor's shared memory was left behind"
    );
    // The replay buffer the restarted learner saved reads back with the run's oracle: every
    // trajectory counted once in each table (a commanded goal whose state has left the
    // buffer, among the unknown), explore episodes among them.
    let inspection = huge::inspect::inspect_run(&dir).unwrap();
    let sum = |v: &[usize]| v.iter().sum::<usize>();
    assert!(
        inspection.trajectories >= 10 && inspection.kinds[1] >= 1,
        "{inspection:?}"
    );
    let n = inspection.trajectories;
    assert_eq!(sum(&inspection.best_state), n, "{inspection:?}");
    assert_eq!(sum(&inspection.last_state), n, "{inspection:?}");
    let commanded = sum(&inspection.commanded_goal) + inspection.commanded_unknown;
    assert_eq!(commanded, n, "{inspection:?}");
    let out = Command::new(env!("CARGO_BIN_EXE_huge"))
        .args(["inspect", dir.to_str().unwrap()])
        .output()
        .unwrap();
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(
        stdout.starts_with(&format!(
            "four_rooms: {} trajectories",
            inspection.trajectories
        )),
        "{stdout}"
    );
}

#[test]
fn killing_the_supervisor_leaves_no_actor_running() {
    let (_t, dir) = tempdir();
    let mut child = start_run(
        &dir,
        &["run.timesteps=1000000", "run.stop_on_success=false"],
    );
    wait_until(Duration::from_secs(60), "all actors", || {
        read_actor_statuses(&RunDir::at(&dir)).len() >= 4
    });
    let pids: Vec<u32> = read_actor_statuses(&RunDir::at(&dir))
        .values()
        .map(|s| s.header.pid)
        .collect();
    kill9(child.id());
    let killed = Instant::now();
    child.wait().unwrap();
    wait_until(Duration::from_secs(5), "the actors to exit", || {
        pids.iter().all(|p| !alive(*p))
    });
    // An orphan stops cleanly within ORPHAN_GRACE (1 s) and then exits regardless.
    let gone = killed.elapsed();
    eprintln!("the actors were gone {gone:?} after the supervisor's kill -9");
    assert!(
        gone < Duration::from_secs(2),
        "the actors outlived their supervisor by {gone:?}"
    );
}

#[test]
fn a_crashed_runs_shared_memory_is_removed_by_the_next_start() {
    let (_t, dir) = tempdir();
    let mut child = start_run(
        &dir,
        &["run.timesteps=1000000", "run.stop_on_success=false"],
    );
    wait_until(Duration::from_secs(60), "all actors", || {
        read_actor_statuses(&RunDir::at(&dir)).len() >= 4
    });
    // SIGKILL everything at once: nobody gets to clean up.
    let pids: Vec<u32> = read_actor_statuses(&RunDir::at(&dir))
        .values()
        .map(|s| s.header.pid)
        .collect();
    kill9(child.id());
    pids.iter().for_each(|p| kill9(*p));
    child.wait().unwrap();
    wait_until(Duration::from_secs(5), "the actors to die", || {
        pids.iter().all(|p| !alive(*p))
    });
    let crashed = run_id(&dir);
    assert!(
        !huge_ipc::leftover_files(&crashed).is_empty(),
        "a SIGKILLed run should leave files for this test to mean anything"
    );
    let (_t2, next) = tempdir();
    let (ok, out) = wait_with_timeout(
        start_run(&next, &["run.timesteps=300", "run.stop_on_success=false"]),
        Duration::from_secs(60),
    );
    assert!(ok, "{out}");
    let log = std::fs::read_to_string(next.join("logs/supervisor.log")).unwrap_or_default();
    assert!(
        huge_ipc::leftover_files(&crashed).is_empty(),
        "left: {:?}\n{log}",
        huge_ipc::leftover_files(&crashed)
    );
    assert!(huge_ipc::leftover_files(&run_id(&next)).is_empty());
}

#[test]
fn a_labeller_can_attach_answer_detach_and_attach_again() {
    let (_t, dir) = tempdir();
    let child = start_run(
        &dir,
        &[
            "pipeline.labels=\"people\"",
            "pipeline.query_timeout_s=2",
            // Stopped by the test once both visits are done: a fixed budget could run out
            // before the second visit on a fast machine.
            "run.timesteps=100000000",
            "run.stop_on_success=false",
        ],
    );
    wait_until(Duration::from_secs(60), "the selector", || {
        dir.join("status/selector.json").exists()
    });
    let attach = || {
        Command::new(env!("CARGO_BIN_EXE_huge"))
            .args([
                "label",
                "--run",
                dir.to_str().unwrap(),
                "--name",
                "tester",
                "--max-labels",
                "20",
            ])
            .stdout(Stdio::piped())
            .stderr(Stdio::piped())
            .spawn()
            .unwrap()
    };
    // Every answer reaches the selector: used, or counted late when its query had expired
    // (a loaded machine can take longer than the timeout to answer; CI once did).
    let arrived =
        || counter(&dir, "selector", "labels") + counter(&dir, "selector", "unknown_labels");
    let (ok, out) = wait_with_timeout(attach(), Duration::from_secs(60));
    assert!(ok, "first attach: {out}");
    // The selector reports on its next heartbeat.
    wait_until(
        Duration::from_secs(20),
        "the first visit's 20 answers",
        || arrived() >= 20,
    );
    let first = arrived();
    let (ok, out) = wait_with_timeout(attach(), Duration::from_secs(60));
    assert!(ok, "second attach: {out}");
    wait_until(
        Duration::from_secs(20),
        "the second visit's answers",
        || arrived() >= first + 20,
    );
    // With nobody attached again, let at least one query expire before stopping.
    wait_until(Duration::from_secs(30), "an expired query", || {
        counter(&dir, "selector", "timed_out") > 0
    });
    interrupt(child.id());
    let (ok, out) = wait_with_timeout(child, Duration::from_secs(60));
    assert!(ok, "{out}");
    assert!(
        counter(&dir, "selector", "labels") > 0,
        "no answer came in time to be used"
    );
    assert!(
        counter(&dir, "selector", "timed_out") > 0,
        "with nobody attached, queries must expire"
    );
}

/// A run with a budget it will not reach, once its rollout worker has done 20 episodes.
fn start_a_long_run_and_wait_for_some_episodes(dir: &std::path::Path) -> KillOnDrop {
    let child = start_run(dir, &["run.timesteps=1000000", "run.stop_on_success=false"]);
    wait_until(Duration::from_secs(60), "some episodes", || {
        dir.join("status/rollout-0.json").exists() && counter(dir, "rollout-0", "episodes") >= 20
    });
    child
}

#[test]
fn an_interrupt_delivered_twice_at_once_as_timeout_sends_it_still_stops_with_a_summary() {
    // timeout(1) signals its command and then its whole process group: the supervisor gets
    // the same SIGINT twice within microseconds. That is one interrupt, not "Ctrl-C again to
    // abort" (it was: runs stopped by `timeout -s INT` lost their summary and curve).
    let (_t, dir) = tempdir();
    let child = start_a_long_run_and_wait_for_some_episodes(&dir);
    interrupt(child.id());
    // Apart enough to be handled one by one (two signals sent back to back often merge into
    // one pending signal), well within the half second that makes them one interrupt.
    std::thread::sleep(Duration::from_millis(50));
    interrupt(child.id());
    let (ok, out) = wait_with_timeout(child, Duration::from_secs(60));
    assert!(ok, "{out}");
    assert!(dir.join("summary.json").is_file(), "{out}");
    assert!(dir.join("curve.png").is_file(), "{out}");
}

#[test]
fn ctrl_c_stops_the_run_cleanly_with_a_summary_a_checkpoint_and_no_shared_memory_left() {
    let (_t, dir) = tempdir();
    let child = start_a_long_run_and_wait_for_some_episodes(&dir);
    interrupt(child.id());
    let (ok, out) = wait_with_timeout(child, Duration::from_secs(60));
    assert!(ok, "{out}");
    assert!(out.contains("interrupted"), "{out}");
    assert!(dir.join("summary.json").is_file());
    assert!(dir.join("checkpoints/policy.safetensors").is_file());
    assert!(
        huge_ipc::leftover_files(&run_id(&dir)).is_empty(),
        "{:?}",
        huge_ipc::leftover_files(&run_id(&dir))
    );
}

#[test]
fn a_tap_on_a_live_runs_trajectories_that_stops_reading_does_not_slow_the_run() {
    // Regression: an outside subscriber that stopped reading blocked the rollout worker until
    // the supervisor killed it as hung, again and again, and the run aborted.
    let (_t, dir) = tempdir();
    let child = start_a_long_run_and_wait_for_some_episodes(&dir);
    let node = huge_ipc::RunNode::join(&run_id(&dir), "tap").unwrap();
    let tap = node.trajectory_tap().unwrap();
    wait_until(Duration::from_secs(30), "a trajectory on the tap", || {
        tap.receive().unwrap().is_some()
    });
    // The tap stops reading; its queue holds 16.
    let from = counter(&dir, "rollout-0", "episodes");
    wait_until(Duration::from_secs(90), "60 more episodes", || {
        counter(&dir, "rollout-0", "episodes") >= from + 60
    });
    assert!(counter(&dir, "rollout-0", "dropped_for_outside_readers") > 0);
    assert_eq!(counter(&dir, "rollout-0", "dropped_trajectories"), 0);
    let restarts: u32 = SupervisorStatus::read(&RunDir::at(&dir))
        .unwrap()
        .actors
        .iter()
        .map(|a| a.restarts)
        .sum();
    assert_eq!(restarts, 0, "{}", run_diagnostics(&dir));
    interrupt(child.id());
    let (ok, out) = wait_with_timeout(child, Duration::from_secs(60));
    assert!(ok, "{out}");
    assert!(dir.join("summary.json").is_file(), "{out}");
}

#[test]
fn an_actor_that_stops_sending_heartbeats_is_restarted_as_hung() {
    let (_t, dir) = tempdir();
    let child = start_run(
        &dir,
        &[
            "run.timesteps=1000000",
            "run.stop_on_success=false",
            "pipeline.hung_after_s=1.5",
        ],
    );
    wait_until(Duration::from_secs(60), "the labeller", || {
        dir.join("status/labeller.json").exists()
    });
    let pid = status(&dir, "labeller").header.pid;
    // SAFETY: kill(2) on an actor of the run this test started. A stopped process is alive
    // but silent: exactly a hang.
    unsafe {
        libc::kill(pid as i32, libc::SIGSTOP);
    }
    wait_until(
        Duration::from_secs(30),
        "the hung labeller's restart",
        || {
            SupervisorStatus::read(&RunDir::at(&dir)).is_ok_and(|s| {
                s.actors
                    .iter()
                    .any(|a| a.name == "labeller" && a.restarts >= 1 && a.pid != pid && a.pid != 0)
            })
        },
    );
    assert!(
        !alive(pid),
        "the hung process must be gone, not left stopped"
    );
    interrupt(child.id());
    let (ok, out) = wait_with_timeout(child, Duration::from_secs(60));
    assert!(ok, "{out}");
}

#[test]
fn with_rounds_by_time_queries_are_asked_at_most_once_per_interval() {
    // Regression (CI, 2026-12-15): a fixed budget of 8000 steps ended before the first round
    // on a fast machine ("no round at all"). The test now waits for rounds, whatever the
    // machine's speed, and then stops the run.
    let (_t, dir) = tempdir();
    let started = std::time::Instant::now();
    let child = start_run(
        &dir,
        &[
            "run.timesteps=100000000",
            "run.stop_on_success=false",
            "labels.every_episodes=1",
            "labels.every_seconds=3",
        ],
    );
    wait_until(Duration::from_secs(120), "two rounds of queries", || {
        dir.join("status/selector.json").exists() && counter(&dir, "selector", "rounds") >= 2
    });
    interrupt(child.id());
    let (ok, out) = wait_with_timeout(child, Duration::from_secs(60));
    assert!(ok, "{out}");
    let elapsed = started.elapsed().as_secs_f64();
    let rounds = counter(&dir, "selector", "rounds");
    let queries = counter(&dir, "selector", "queries");
    assert!(rounds >= 2, "{rounds} rounds after two were seen");
    assert!(
        (rounds as f64) <= elapsed / 3.0 + 1.0,
        "{rounds} rounds in {elapsed:.1} s at one per 3 s"
    );
    // The last round may still be open when the run ends.
    assert!(
        queries >= rounds * 20 && queries <= (rounds + 1) * 20,
        "{queries} queries in {rounds} rounds of 20"
    );
}

#[test]
fn a_label_limit_holds_across_a_restart_of_the_selector_trainer() {
    let (_t, dir) = tempdir();
    let mut run = start_run(
        &dir,
        &[
            "run.timesteps=100000000",
            "run.stop_on_success=false",
            "labels.every_episodes=1",
            "labels.limit=50",
        ],
    );
    wait_on_run(
        &mut run,
        &dir,
        Duration::from_secs(120),
        "the first rounds",
        || dir.join("status/selector.json").exists() && counter(&dir, "selector", "queries") >= 20,
    );
    // A restarted trainer counts on from its predecessor's queries, not from zero.
    kill9(status(&dir, "selector").header.pid);
    wait_on_run(
        &mut run,
        &dir,
        Duration::from_secs(120),
        "the limit spent by the new trainer",
        || {
            status(&dir, "selector").header.incarnation >= 1
                && counter(&dir, "selector", "queries") >= 50
        },
    );
    let episodes = counter(&dir, "rollout-0", "episodes");
    wait_on_run(
        &mut run,
        &dir,
        Duration::from_secs(120),
        "20 more episodes",
        || counter(&dir, "rollout-0", "episodes") >= episodes + 20,
    );
    interrupt(run.id());
    let (ok, out) = wait_with_timeout(run, Duration::from_secs(60));
    assert!(ok, "{out}");
    assert_eq!(counter(&dir, "selector", "queries"), 50, "{out}");
    let answered = counter(&dir, "labeller", "labels");
    assert!(answered <= 50, "the labeller answered {answered} queries");
    assert!(summary(&dir)["labels"].as_u64().unwrap() <= 50, "{out}");
}

#[test]
fn bc_plus_huge_in_the_pipeline_evaluates_the_pretrained_policy_before_any_episode() {
    let (_t, dir) = tempdir();
    let demos = dir.with_extension("demos.safetensors");
    let overrides: Vec<String> = SMALL.iter().map(|s| s.to_string()).collect();
    let config = huge_config::RunConfig::load(std::path::Path::new(CONFIG), &overrides).unwrap();
    huge::demos::write_demos(&config, 5, 0, false, &demos).unwrap();
    let demos_key = format!("run.demos={:?}", demos.display().to_string());
    let (ok, out) = wait_with_timeout(
        start_run(
            &dir,
            &[
                &demos_key,
                "bc.updates=1500",
                "run.timesteps=1000",
                "run.stop_on_success=false",
            ],
        ),
        Duration::from_secs(120),
    );
    std::fs::remove_file(&demos).ok();
    assert!(ok, "{out}");
    let rows = huge_report::read_metrics(&dir.join("metrics.csv")).unwrap();
    assert_eq!(rows[0].episodes, 0);
    assert_eq!(rows[0].eval_success, 1.0, "{rows:?}");
    assert!(counter(&dir, "learner", "updates") >= 1500);
    assert!(
        counter(&dir, "selector", "rounds") >= 1,
        "the warm start trains a round"
    );
}

fn resume(dir: &std::path::Path, extra: &[&str]) -> KillOnDrop {
    let mut args = vec!["resume".to_string(), dir.to_string_lossy().into()];
    for o in extra {
        args.push("--set".into());
        args.push(o.to_string());
    }
    KillOnDrop::new(
        Command::new(env!("CARGO_BIN_EXE_huge"))
            .args(&args)
            .stdout(Stdio::piped())
            .stderr(Stdio::piped())
            .spawn()
            .unwrap(),
    )
}

fn metrics_rows(dir: &std::path::Path) -> Vec<String> {
    std::fs::read_to_string(dir.join("metrics.csv"))
        .unwrap()
        .lines()
        .skip(1)
        .map(str::to_string)
        .collect()
}

#[test]
fn an_interrupted_run_resumed_goes_on_from_where_it_was_to_its_budget() {
    let (_t, dir) = tempdir();
    let child = start_run(&dir, &["run.timesteps=8000", "run.stop_on_success=false"]);
    wait_until(Duration::from_secs(60), "some evaluations", || {
        dir.join("status/rollout-0.json").exists() && counter(&dir, "rollout-0", "evals") >= 3
    });
    interrupt(child.id());
    let (ok, out) = wait_with_timeout(child, Duration::from_secs(60));
    assert!(ok, "{out}");
    let rows_before = metrics_rows(&dir);
    let (episodes, updates, labels) = (
        counter(&dir, "rollout-0", "episodes"),
        counter(&dir, "learner", "updates"),
        counter(&dir, "selector", "labels"),
    );
    assert!(summary(&dir)["timesteps"].as_u64().unwrap() < 8000);

    let (ok, out) = wait_with_timeout(resume(&dir, &[]), Duration::from_secs(180));
    assert!(ok, "{out}");
    assert!(
        summary(&dir)["timesteps"].as_u64().unwrap() >= 8000,
        "{out}"
    );
    let rows = metrics_rows(&dir);
    assert!(rows.len() > rows_before.len(), "{rows:?}");
    assert_eq!(
        rows[..rows_before.len()],
        rows_before[..],
        "the earlier rows were kept"
    );
    let points = assert_each_evaluation_point_once(&dir);
    assert!(points.len() == rows.len());
    let wall: Vec<f64> = rows
        .iter()
        .map(|r| r.rsplit(',').next().unwrap().parse().unwrap())
        .collect();
    assert!(
        wall.windows(2).all(|w| w[0] <= w[1]),
        "wall time went back: {wall:?}"
    );
    // Every actor went on from its counters and checkpoints, as after a restart.
    assert!(counter(&dir, "rollout-0", "episodes") > episodes);
    assert!(counter(&dir, "learner", "updates") > updates);
    assert!(counter(&dir, "selector", "labels") >= labels);
    assert!(status(&dir, "learner").header.incarnation >= 1);

    // Nothing is left to do: refused, naming why and what to change.
    let (ok, out) = wait_with_timeout(resume(&dir, &[]), Duration::from_secs(30));
    assert!(
        !ok && out.contains("spent its budget") && out.contains("run.timesteps"),
        "{out}"
    );
    let (ok, out) = wait_with_timeout(
        resume(&dir, &["learner.hidden=[8]"]),
        Duration::from_secs(30),
    );
    assert!(!ok && out.contains("learner.hidden"), "{out}");
}

#[test]
fn resume_refuses_a_directory_that_is_not_a_multi_process_run() {
    let (_t, dir) = tempdir();
    let (ok, out) = wait_with_timeout(resume(&dir, &[]), Duration::from_secs(30));
    assert!(!ok && out.contains("no config.toml"), "{out}");
    std::fs::create_dir_all(&dir).unwrap();
    std::fs::copy(CONFIG, dir.join("config.toml")).unwrap();
    let (ok, out) = wait_with_timeout(resume(&dir, &[]), Duration::from_secs(30));
    assert!(!ok && out.contains("--lockstep"), "{out}");
}

#[test]
fn a_run_whose_supervisor_was_killed_resumes_to_its_budget_with_a_summary() {
    let (_t, dir) = tempdir();
    let mut child = start_run(&dir, &["run.timesteps=6000", "run.stop_on_success=false"]);
    wait_until(Duration::from_secs(60), "some evaluations", || {
        dir.join("status/rollout-0.json").exists() && counter(&dir, "rollout-0", "evals") >= 2
    });
    let actors: Vec<u32> = SupervisorStatus::read(&RunDir::at(&dir))
        .unwrap()
        .actors
        .iter()
        .map(|a| a.pid)
        .collect();
    kill9(child.id());
    let _ = child.wait();
    wait_until(Duration::from_secs(10), "the orphaned actors' exit", || {
        actors.iter().all(|&pid| !alive(pid))
    });
    assert!(!dir.join("summary.json").exists());

    let (ok, out) = wait_with_timeout(resume(&dir, &[]), Duration::from_secs(180));
    assert!(ok, "{out}");
    assert!(
        summary(&dir)["timesteps"].as_u64().unwrap() >= 6000,
        "{out}"
    );
    assert_each_evaluation_point_once(&dir);
}
