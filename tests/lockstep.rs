//! End-to-end tests of the lockstep driver: the whole algorithm, in one process, for real.

use huge_config::RunConfig;
use huge_report::read_metrics;
use huge_runtime::RunDir;
use huge_supervisor::record::Silent;
use huge_supervisor::{run_lockstep, LockstepOutcome};
use std::path::Path;
use std::sync::atomic::AtomicBool;

/// The shipped Four Rooms config with `overrides`, or why it is refused.
fn load(overrides: &[&str]) -> Result<RunConfig, huge_config::ConfigError> {
    let overrides: Vec<String> = overrides.iter().map(|s| s.to_string()).collect();
    RunConfig::load(
        Path::new(concat!(
            env!("CARGO_MANIFEST_DIR"),
            "/configs/four_rooms.toml"
        )),
        &overrides,
    )
}

fn config(overrides: &[&str]) -> RunConfig {
    load(overrides).unwrap()
}

/// A lockstep run to its end (no stop request), silent.
fn run_to_end(config: &RunConfig, seed: u64, run_dir: &RunDir) -> LockstepOutcome {
    run_lockstep(config, seed, run_dir, &AtomicBool::new(false), &mut Silent).unwrap()
}

/// Label rounds in `episodes` episodes, counted by hand: one after each episode `e` past the
/// random ones with `e % labels.every_episodes == 0`.
fn label_rounds(config: &RunConfig, episodes: u64) -> u64 {
    let (random, every) = (
        config.rollout.random_episodes as u64,
        config.labels.every_episodes as u64,
    );
    (0..episodes)
        .filter(|e| *e > random && e % every == 0)
        .count() as u64
}

/// Small networks and a short budget: the schedule is the paper's, the sizes are a test's.
const TINY: &[&str] = &[
    "learner.hidden=[32, 32]",
    "selector.hidden=[32, 32]",
    "selector.steps_per_round=20",
    "learner.updates_per_episode=10",
    "run.timesteps=1500",
    "eval.every_episodes=10",
    "eval.episodes=2",
    "rollout.frontier_start=30",
    "labels.every_episodes=3",
];

#[test]
fn a_seeded_lockstep_run_is_deterministic() {
    let dir = tempfile::tempdir().unwrap();
    let run = |name: &str, seed: u64| {
        let run_dir = RunDir::create(&dir.path().join(name)).unwrap();
        let outcome = run_to_end(&config(TINY), seed, &run_dir);
        let rows: Vec<_> = outcome
            .rows
            .iter()
            .map(|r| {
                (
                    r.timesteps,
                    r.episodes,
                    r.labels,
                    r.eval_success,
                    r.eval_distance,
                )
            })
            .collect();
        let policy = std::fs::read(run_dir.checkpoint("policy")).unwrap();
        let selector = std::fs::read(run_dir.checkpoint("selector")).unwrap();
        (rows, policy, selector)
    };
    let a = run("a", 5);
    let b = run("b", 5);
    assert!(a.0.len() > 3, "expected several evaluations, got {:?}", a.0);
    assert_eq!(a.0, b.0, "same seed, same metrics");
    assert!(a.1 == b.1, "same seed, same policy weights");
    assert!(a.2 == b.2, "same seed, same selector weights");
    let c = run("c", 6);
    assert!(a.1 != c.1, "another seed must give other weights");
}

#[test]
fn a_short_run_learns_to_reach_a_goal_in_the_start_room() {
    let dir = tempfile::tempdir().unwrap();
    let run_dir = RunDir::create(&dir.path().join("near")).unwrap();
    let overrides = [
        "env.goal=[0.25, -0.2]", // in the start room, 0.25 from the start
        "learner.hidden=[64, 64]",
        "selector.hidden=[64, 64]",
        "selector.steps_per_round=50",
        "learner.updates_per_episode=50",
        "rollout.frontier_start=30",
        "run.timesteps=12000",
        "run.stop_on_success=true",
        "run.success_threshold=0.8",
        "eval.every_episodes=10",
        // Success read at the end of the horizon: with the original's stop at the goal, an
        // untrained policy that passes within 0.05 of this near goal already counts as solved.
        "eval.stop_at_goal=false",
    ];
    let outcome = run_to_end(&config(&overrides), 0, &run_dir);
    let first = outcome.rows.first().unwrap();
    let best = outcome
        .rows
        .iter()
        .map(|r| r.eval_success)
        .fold(0.0, f32::max);
    assert!(
        first.eval_success < 0.8,
        "the untrained policy must not already succeed: {first:?}"
    );
    assert!(
        best >= 0.8,
        "no evaluation reached 80% success: {:?}",
        outcome.rows
    );
    assert!(
        run_dir
            .path
            .join("checkpoints")
            .join(huge_runtime::run_dir::SOLVED_POLICY)
            .is_file(),
        "the solving evaluation's policy was not saved"
    );
    // Repeated with the saved weights and the recorded seed, that evaluation gives the same
    // numbers: what `huge eval --solved --replay` shows a user.
    let r = huge::evaluate::replay_solved(&run_dir.path).unwrap();
    assert!(r.recorded.robust_success >= 0.8, "{r:?}");
    assert_eq!(
        r.replayed.robust.success, r.recorded.robust_success,
        "{r:?}"
    );
    assert_eq!(r.replayed.paper.success, r.recorded.paper_success, "{r:?}");
}

#[test]
fn a_run_directory_holds_config_metrics_checkpoints_summary_and_curve() {
    let dir = tempfile::tempdir().unwrap();
    let run_dir = RunDir::create(&dir.path().join("r")).unwrap();
    let outcome = run_to_end(&config(TINY), 1, &run_dir);
    let p = &run_dir.path;
    let resolved = RunConfig::load(&p.join("config.toml"), &[]).unwrap();
    assert_eq!(resolved.seed, 1, "the resolved config records the seed");
    let rows = read_metrics(&p.join("metrics.csv")).unwrap();
    assert_eq!(rows.len(), outcome.rows.len());
    assert!(rows.last().unwrap().timesteps >= 1500);
    assert!(p.join("checkpoints/policy.safetensors").is_file());
    assert!(p.join("checkpoints/selector.safetensors").is_file());
    let summary: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(p.join("summary.json")).unwrap()).unwrap();
    assert_eq!(summary["timesteps"], rows.last().unwrap().timesteps);
    assert!(std::fs::metadata(p.join("curve.png")).unwrap().len() > 1000);
    // `huge eval` of the saved policy, greedy, reproduces the run's last evaluation: the same
    // weights (the checkpoint is written after it), the same start (no start noise).
    let last = rows.last().unwrap();
    let frames = dir.path().join("frames");
    let options = huge::evaluate::EvalOptions {
        solved: false,
        overrides: &[],
        episodes: 3,
        greedy_prob: 1.0,
        seed: 9,
        drawn_starts: false,
        frames: Some((&frames, 1)),
    };
    let e = huge::evaluate::evaluate_run(p, &options).unwrap();
    let mean = |v: &[f32]| v.iter().sum::<f32>() / v.len() as f32;
    assert_eq!(e.success.len(), 3);
    assert!(
        (mean(&e.success) - last.eval_success).abs() < 1e-5,
        "{e:?} {last:?}"
    );
    assert!(
        (mean(&e.distance) - last.eval_distance).abs() < 1e-4,
        "{e:?} {last:?}"
    );
    // The first episode's frames: its start and each of its steps (the horizon, or fewer
    // when it ended at the goal), one CSV row each.
    let pngs = std::fs::read_dir(&frames)
        .unwrap()
        .filter(|f| f.as_ref().unwrap().path().extension() == Some("png".as_ref()))
        .count();
    assert!(
        (2..=resolved.rollout.horizon + 1).contains(&pngs),
        "{pngs} frames"
    );
    let csv = std::fs::read_to_string(frames.join("trajectory.csv")).unwrap();
    assert_eq!(csv.lines().count(), 1 + pngs, "{csv}");

    // From the robust evaluation's starts: each drawn within eval.robust_start_noise of the
    // task's start, no two alike, and every episode below the threshold listed by its states.
    let task_start = &e.first_state[0];
    assert!(e.first_state.iter().all(|s| s == task_start), "{e:?}");
    let drawn = huge::evaluate::evaluate_run(
        p,
        &huge::evaluate::EvalOptions {
            drawn_starts: true,
            episodes: 8,
            frames: None,
            ..options
        },
    )
    .unwrap();
    let noise = resolved.eval.robust_start_noise;
    for start in &drawn.first_state {
        let off: Vec<f32> = start.iter().zip(task_start).map(|(a, b)| a - b).collect();
        assert!(off.iter().all(|d| d.abs() <= noise + 1e-6), "{off:?}");
        assert!(off.iter().any(|d| d.abs() > 1e-6), "{off:?}");
    }
    assert_ne!(drawn.first_state[0], drawn.first_state[1]);
    let shown = drawn.to_string();
    assert!(
        shown.contains(&format!("from starts drawn within {noise}")),
        "{shown}"
    );
    let failed = drawn
        .success
        .iter()
        .filter(|&&s| s < drawn.success_threshold)
        .count();
    assert_eq!(shown.matches("  episode ").count(), failed, "{shown}");
}

#[test]
fn a_stop_request_ends_the_run_early_and_still_writes_the_summary() {
    let dir = tempfile::tempdir().unwrap();
    let run_dir = RunDir::create(&dir.path().join("stopped")).unwrap();
    let outcome = run_lockstep(
        &config(TINY),
        2,
        &run_dir,
        &AtomicBool::new(true),
        &mut Silent,
    )
    .unwrap();
    assert!(outcome.interrupted);
    assert!(run_dir.path.join("summary.json").is_file());
    assert!(run_dir.checkpoint("policy").is_file());
}

#[test]
fn horizon_accounting_charges_the_horizon_per_episode_like_the_papers_code() {
    let dir = tempfile::tempdir().unwrap();
    let run_dir = RunDir::create(&dir.path().join("h")).unwrap();
    let mut overrides = TINY.to_vec();
    overrides.extend([
        "run.timestep_accounting=horizon",
        "run.timesteps=700",
        "run.algorithm=gcsl",
    ]);
    let outcome = run_to_end(&config(&overrides), 3, &run_dir);
    let last = outcome.rows.last().unwrap();
    assert_eq!(last.episodes, 10, "700 / horizon 70 = 10 episodes");
    assert!(
        last.timesteps < 700,
        "the real steps are recorded, and early episodes are shorter: {last:?}"
    );
    assert_eq!(last.labels, 0, "the GCSL baseline asks for no labels");
    assert!(
        !run_dir.checkpoint("selector").exists(),
        "and trains no selector"
    );
}

#[test]
fn every_shipped_config_checks_and_runs_a_few_episodes() {
    let configs = std::fs::read_dir(concat!(env!("CARGO_MANIFEST_DIR"), "/configs")).unwrap();
    let mut names = Vec::new();
    for entry in configs {
        let path = entry.unwrap().path();
        // configs/experiments/ holds experiment files, not run configs.
        if path.extension().is_none_or(|e| e != "toml") {
            continue;
        }
        let overrides: Vec<String> = [
            "learner.hidden=[16]",
            "selector.hidden=[16]",
            "selector.steps_per_round=5",
            "learner.updates_per_episode=2",
            "run.timesteps=300",
            "eval.every_episodes=5",
            "eval.episodes=1",
            "rollout.random_episodes=2",
            "labels.every_episodes=1",
        ]
        .iter()
        .map(|s| s.to_string())
        .collect();
        let config = RunConfig::load(&path, &overrides).unwrap_or_else(|e| panic!("{e}"));
        let dir = tempfile::tempdir().unwrap();
        let run_dir = RunDir::create(&dir.path().join("r")).unwrap();
        let outcome = run_to_end(&config, 0, &run_dir);
        assert!(
            outcome.rows.last().unwrap().timesteps >= 300,
            "{}",
            path.display()
        );
        names.push(config.env.name());
    }
    names.sort();
    assert_eq!(
        names,
        [
            "bandu",
            "block_stacking",
            "four_rooms",
            "kitchen",
            "maze",
            "pusher"
        ]
    );
}

/// The held rows: a short seeded lockstep run's metrics.csv without its wall-clock column.
/// A change that alters the algorithm on purpose regenerates them in a commit of its own
/// (`HUGE_BLESS=1 cargo test --release --test lockstep held`) and says why.
const HELD_ROWS: &str = concat!(
    env!("CARGO_MANIFEST_DIR"),
    "/tests/fixtures/lockstep-four-rooms-s0.csv"
);

/// Where `held_rows_run` writes its run, set by the test that starts it.
const HELD_RUN_DIR: &str = "HUGE_HELD_RUN_DIR";

#[test]
fn a_short_seeded_lockstep_run_gives_the_held_metrics_rows() {
    // libtorch picks its vector kernels by CPU, and AVX-512 ones round differently from AVX2
    // ones: the run is made in a child process with libtorch's AVX2 kernels, so the held rows
    // are the same on every x86-64 machine with AVX2 (the rows were made so).
    let dir = tempfile::tempdir().unwrap();
    let child = std::process::Command::new(std::env::current_exe().unwrap())
        .args(["--exact", "held_rows_run", "--ignored", "--quiet"])
        .env("ATEN_CPU_CAPABILITY", "avx2")
        .env(HELD_RUN_DIR, dir.path())
        .output()
        .unwrap();
    assert!(
        child.status.success(),
        "{}{}",
        String::from_utf8_lossy(&child.stdout),
        String::from_utf8_lossy(&child.stderr)
    );
    let csv = std::fs::read_to_string(dir.path().join("held").join("metrics.csv")).unwrap();
    let without_wall: String = csv
        .lines()
        .map(|l| {
            l.rsplit_once(',')
                .map_or(l, |(rest, _wall)| rest)
                .to_owned()
                + "\n"
        })
        .collect();
    if std::env::var_os("HUGE_BLESS").is_some() {
        std::fs::write(HELD_ROWS, &without_wall).unwrap();
    }
    let held =
        std::fs::read_to_string(HELD_ROWS).expect("the held rows (HUGE_BLESS=1 writes them)");
    assert!(held.lines().count() > 10, "a few hundred episodes: {held}");
    assert_eq!(without_wall, held, "the algorithm's results changed");
}

#[test]
#[ignore = "the run of the held-rows test, started by it in a process of its own"]
fn held_rows_run() {
    let Some(dir) = std::env::var_os(HELD_RUN_DIR) else {
        return;
    };
    let overrides = [
        "learner.hidden=[32, 32]",
        "selector.hidden=[32, 32]",
        "selector.steps_per_round=20",
        "learner.updates_per_episode=10",
        "run.timesteps=12000",
        "run.stop_on_success=false",
        "eval.every_episodes=25",
        "eval.episodes=2",
    ];
    let run_dir = RunDir::create(&Path::new(&dir).join("held")).unwrap();
    run_to_end(&config(&overrides), 0, &run_dir);
}

#[test]
fn go_explore_covers_more_of_four_rooms_than_uniform_random_actions_at_the_same_budget() {
    let dir = tempfile::tempdir().unwrap();
    let visited = |name: &str, method: &[&str]| {
        let run_dir = RunDir::create(&dir.path().join(name)).unwrap();
        let mut overrides = vec![
            "learner.hidden=[64, 64]",
            "run.timesteps=8000",
            "eval.every_episodes=1000",
        ];
        overrides.extend_from_slice(method);
        let outcome = run_to_end(&config(&overrides), 2, &run_dir);
        assert!(outcome.summary.timesteps >= 8000);
        outcome.summary.visited_cells.unwrap()
    };
    let go_explore = visited("go-explore", &["run.algorithm=go_explore"]);
    // Every episode random: no policy, no goals.
    let random = visited(
        "random",
        &["run.algorithm=gcsl", "rollout.random_episodes=1000000"],
    );
    // Measured 232 against 165 cells of 0.05 (seeds 2 and 3: 1.4x and 1.7x).
    assert!(
        go_explore as f64 >= 1.2 * random as f64,
        "go-explore entered {go_explore} cells, uniform random actions {random}"
    );
}

#[test]
fn a_human_preferences_run_asks_the_labeller_on_the_schedule_and_keeps_its_reward_model() {
    let dir = tempfile::tempdir().unwrap();
    let run_dir = RunDir::create(&dir.path().join("prefs")).unwrap();
    let mut overrides = TINY.to_vec();
    overrides.extend_from_slice(&["run.algorithm=human_preferences", "labels.per_round=4"]);
    let config = config(&overrides);
    let outcome =
        huge_supervisor::ppo::run_ppo(&config, 3, &run_dir, &AtomicBool::new(false), &mut Silent)
            .unwrap();
    let s = &outcome.summary;
    // A round after each episode e past the random ones with e % labels.every_episodes == 0
    // (as HUGE's schedule), 4 comparisons each.
    let rounds = label_rounds(&config, s.episodes);
    assert!(rounds >= 2, "{s:?}");
    assert_eq!(s.labels, 4 * rounds, "{s:?}");
    assert!(run_dir.checkpoint("selector").is_file());
    assert!(run_dir.checkpoint("ppo").is_file());
}

#[test]
fn a_ddl_run_spends_one_comparison_per_knockout_match_at_each_label_round() {
    let dir = tempfile::tempdir().unwrap();
    let run_dir = RunDir::create(&dir.path().join("ddl")).unwrap();
    let mut overrides = TINY.to_vec();
    overrides.extend_from_slice(&[
        "run.algorithm=ddl",
        "labels.per_round=4",
        "ddl.hidden=[32, 32]",
        "ddl.steps_per_episode=5",
    ]);
    let config = config(&overrides);
    let outcome =
        huge_supervisor::ppo::run_ppo(&config, 3, &run_dir, &AtomicBool::new(false), &mut Silent)
            .unwrap();
    let s = &outcome.summary;
    // Four comparisons pick one goal among five recent states, at HUGE's label rounds.
    let rounds = label_rounds(&config, s.episodes);
    assert!(rounds >= 2, "{s:?}");
    assert_eq!(s.labels, 4 * rounds, "{s:?}");
}

#[test]
fn bc_on_five_demonstrations_reproduces_its_demonstrator_from_their_start() {
    let dir = tempfile::tempdir().unwrap();
    let demos = dir.path().join("demos.safetensors");
    let made = huge::demos::write_demos(&config(&[]), 5, 0, false, &demos).unwrap();
    assert_eq!(made.successes, 5, "the demonstrator itself: {made:?}");
    let run_dir = RunDir::create(&dir.path().join("bc")).unwrap();
    let demos_key = format!("run.demos={:?}", demos.display().to_string());
    let overrides = [
        "run.algorithm=bc",
        demos_key.as_str(),
        "learner.hidden=[64, 64]",
        "bc.updates=1500",
    ];
    let outcome = run_to_end(&config(&overrides), 0, &run_dir);
    let s = &outcome.summary;
    assert_eq!(s.episodes, 0, "BC runs no episodes of its own: {s:?}");
    assert_eq!(
        s.final_eval_success, 1.0,
        "from the demonstrations' start, as they did: {s:?}"
    );
}

#[test]
fn bc_without_demonstrations_is_refused_naming_run_demos() {
    let err = load(&["run.algorithm=bc"]).unwrap_err();
    assert!(format!("{err:#}").contains("run.demos"), "{err:#}");
}

#[test]
fn a_method_that_learns_from_labels_with_none_per_round_is_refused_naming_the_key() {
    for algorithm in ["human_preferences", "huge", "ddl", "labelled_goal"] {
        let key = format!("run.algorithm={algorithm}");
        let err = load(&[key.as_str(), "labels.per_round=0"]).unwrap_err();
        let message = format!("{err:#}");
        assert!(
            message.contains("labels.per_round") && message.contains(algorithm),
            "{message}"
        );
    }
    // A method that asks for none may say so.
    load(&["run.algorithm=gcsl", "labels.per_round=0"]).unwrap();
}

#[test]
fn bc_plus_huge_starts_its_episodes_from_the_pretrained_policy_and_a_warm_selector() {
    let dir = tempfile::tempdir().unwrap();
    let demos = dir.path().join("demos.safetensors");
    huge::demos::write_demos(&config(&[]), 5, 0, false, &demos).unwrap();
    let run_dir = RunDir::create(&dir.path().join("bc-huge")).unwrap();
    let demos_key = format!("run.demos={:?}", demos.display().to_string());
    let mut overrides = TINY.to_vec();
    overrides.extend_from_slice(&[
        "run.algorithm=huge",
        demos_key.as_str(),
        "learner.hidden=[64, 64]",
        "bc.updates=1500",
        "bc.selector_pairs=200",
    ]);
    let outcome = run_to_end(&config(&overrides), 0, &run_dir);
    let first = &outcome.rows[0];
    assert_eq!(first.episodes, 0);
    assert_eq!(
        first.eval_success, 1.0,
        "evaluated before any episode: {first:?}"
    );
    assert!(outcome.summary.episodes > 0 && outcome.summary.labels > 0);
}

#[test]
fn a_selector_frozen_by_distance_asks_no_labels_once_exploration_got_that_close() {
    let labels_with = |freeze: Option<&str>| {
        let dir = tempfile::tempdir().unwrap();
        let run_dir = RunDir::create(&dir.path().join("frozen")).unwrap();
        let mut overrides = TINY.to_vec();
        overrides.extend(freeze);
        run_to_end(&config(&overrides), 0, &run_dir).summary.labels
    };
    assert!(labels_with(None) > 0);
    // Every state is within 100 of the goal: frozen before the first round.
    assert_eq!(labels_with(Some("labels.freeze_below_distance=100.0")), 0);
    // Nothing comes within 0.001 in 1,500 steps: rounds as usual.
    assert_eq!(
        labels_with(Some("labels.freeze_below_distance=0.001")),
        labels_with(None)
    );
}

#[test]
fn a_label_limit_is_the_most_a_run_asks_and_its_last_round_asks_what_is_left() {
    let labels_with = |extra: &[&str]| {
        let dir = tempfile::tempdir().unwrap();
        let run_dir = RunDir::create(&dir.path().join("limited")).unwrap();
        let overrides: Vec<&str> = TINY.iter().chain(extra).copied().collect();
        run_to_end(&config(&overrides), 0, &run_dir).summary.labels
    };
    let unlimited = labels_with(&[]);
    // Rounds of 20 (the shipped size): 50 is two rounds and half of a third.
    assert!(
        unlimited > 50,
        "{unlimited} labels: too few rounds to test a limit of 50"
    );
    assert_eq!(labels_with(&["labels.limit=50"]), 50);
    assert_eq!(
        labels_with(&["labels.limit=50", "run.algorithm=labelled_goal"]),
        50
    );
}

#[test]
fn labelled_goal_spends_each_rounds_comparisons_on_one_knockout_for_the_next_frontier_goal() {
    let dir = tempfile::tempdir().unwrap();
    let run_dir = RunDir::create(&dir.path().join("labelled")).unwrap();
    let mut overrides = TINY.to_vec();
    overrides.extend_from_slice(&["run.algorithm=labelled_goal", "labels.per_round=4"]);
    let config = config(&overrides);
    let outcome = run_to_end(&config, 0, &run_dir);
    let s = &outcome.summary;
    // Four comparisons pick one of five candidates, at HUGE's label rounds.
    let rounds = label_rounds(&config, s.episodes);
    assert!(rounds >= 2, "{s:?}");
    assert_eq!(s.labels, 4 * rounds, "{s:?}");
}

#[test]
fn the_heatmaps_show_the_saved_selector_and_the_oracle_over_four_rooms() {
    let dir = tempfile::tempdir().unwrap();
    let run_dir = RunDir::create(&dir.path().join("heat")).unwrap();
    run_to_end(&config(TINY), 0, &run_dir);
    let out = dir.path().join("maps");
    let h = huge::heatmap::write_heatmaps(&run_dir.path, &out, 2).unwrap();
    for png in [&h.selector_png, &h.oracle_png] {
        let bytes = std::fs::read(png).unwrap();
        assert_eq!(&bytes[1..4], b"PNG");
        // 128 x 128: the IHDR chunk's width and height.
        assert_eq!(&bytes[16..24], &[0, 0, 0, 128, 0, 0, 0, 128]);
    }
    assert!(h.score_range.0 < h.score_range.1, "{h:?}");
    assert!((0.0..=1.0).contains(&h.agreement), "{h:?}");
}

#[test]
fn a_run_that_keeps_its_selectors_history_gets_one_map_per_kept_point() {
    let dir = tempfile::tempdir().unwrap();
    let run_dir = RunDir::create(&dir.path().join("series")).unwrap();
    let overrides: Vec<&str> = TINY
        .iter()
        .copied()
        .chain(["runtime.selector_history_every_episodes=10"])
        .collect();
    let outcome = run_to_end(&config(&overrides), 0, &run_dir);
    let out = dir.path().join("maps");
    let h = huge::heatmap::write_heatmaps(&run_dir.path, &out, 1).unwrap();
    let kept: Vec<u64> = h.series.iter().map(|(e, _, _)| *e).collect();
    let expected: Vec<u64> = (1..=outcome.summary.episodes / 10)
        .map(|k| 10 * k)
        .collect();
    assert!(expected.len() >= 3, "{:?}", outcome.summary);
    assert_eq!(kept, expected);
    for (_, png, agreement) in &h.series {
        assert_eq!(&std::fs::read(png).unwrap()[1..4], b"PNG");
        assert!((0.0..=1.0).contains(agreement));
    }
    // The selector changes over the run: not every kept map is the same.
    let first = std::fs::read(&h.series[0].1).unwrap();
    assert!(h
        .series
        .iter()
        .any(|(_, png, _)| std::fs::read(png).unwrap() != first));
}

#[test]
fn a_lockstep_run_saves_its_replay_buffer_and_huge_inspect_reads_it_with_the_comparisons_asked() {
    let dir = tempfile::tempdir().unwrap();
    let run_dir = RunDir::create(&dir.path().join("inspect")).unwrap();
    let outcome = run_to_end(&config(TINY), 0, &run_dir);
    let inspection = huge::inspect::inspect_run(&run_dir.path).unwrap();
    // Every training episode, within the buffer's 1,000 trajectories.
    let episodes = outcome.summary.episodes as usize;
    assert_eq!(
        inspection.trajectories,
        episodes.min(1000),
        "{inspection:?}"
    );
    assert_eq!(
        inspection.best_state.iter().sum::<usize>(),
        inspection.trajectories
    );
    // The synthetic labeller stores both oracle distances of every comparison it answers.
    assert!(outcome.summary.labels > 0);
    let queries = inspection
        .queries
        .expect("comparisons read from labels.sqlite");
    assert_eq!(queries.comparisons as u64, outcome.summary.labels);
    assert!(
        queries.quartiles[0] <= queries.quartiles[1]
            && queries.quartiles[1] <= queries.quartiles[2]
    );
}
