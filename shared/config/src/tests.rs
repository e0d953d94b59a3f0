use super::*;

fn shipped_path(name: &str) -> String {
    format!("{}/../../configs/{name}.toml", env!("CARGO_MANIFEST_DIR"))
}

/// The text of a shipped config, `configs/NAME.toml`.
fn shipped_text(name: &str) -> String {
    std::fs::read_to_string(shipped_path(name)).unwrap()
}

fn paper_config() -> String {
    shipped_text("four_rooms")
}

fn parse(text: &str, overrides: &[&str]) -> Result<RunConfig, ConfigError> {
    let overrides: Vec<String> = overrides.iter().map(|s| s.to_string()).collect();
    RunConfig::parse(text, Path::new("configs/four_rooms.toml"), &overrides)
}

#[test]
fn the_shipped_four_rooms_config_is_valid_and_holds_the_papers_values() {
    let c = parse(&paper_config(), &[]).unwrap();
    assert_eq!(c.env.name(), "four_rooms");
    assert_eq!(c.run.timesteps, 400_000);
    assert_eq!(c.rollout.horizon, 70);
    assert_eq!(c.learner.hidden, vec![400, 600, 600, 300]);
    assert_eq!(c.learner.batch_size, 100);
    assert_eq!(c.learner.learning_rate, 5e-4);
    assert_eq!(c.selector.steps_per_round, 400);
}

#[test]
fn an_unknown_key_is_refused_naming_the_file_and_the_key() {
    let text = paper_config().replace("batch_size = 100", "batch_size = 100\nbatch_sise = 3");
    let err = parse(&text, &[]).unwrap_err().to_string();
    assert!(err.contains("configs/four_rooms.toml"), "{err}");
    assert!(err.contains("learner"), "{err}");
    assert!(err.contains("batch_sise"), "{err}");
}

#[test]
fn a_wrong_type_is_refused_naming_the_key_and_the_expected_type() {
    let text = paper_config().replace(
        "updates_per_episode = 100",
        "updates_per_episode = \"many\"",
    );
    let err = parse(&text, &[]).unwrap_err().to_string();
    assert!(err.contains("learner.updates_per_episode"), "{err}");
    assert!(err.contains("integer") || err.contains("usize"), "{err}");
}

#[test]
fn an_out_of_range_value_is_refused_with_the_range_expected() {
    let err = parse(&paper_config(), &["rollout.repeat_action_prob=1.5"])
        .unwrap_err()
        .to_string();
    assert!(err.contains("rollout.repeat_action_prob"), "{err}");
    assert!(err.contains("[0, 1]") && err.contains("1.5"), "{err}");
    let err = parse(&paper_config(), &["learner.batch_size=0"])
        .unwrap_err()
        .to_string();
    assert!(
        err.contains("learner.batch_size") && err.contains(">= 1"),
        "{err}"
    );
}

#[test]
fn a_bad_pipeline_setting_is_refused_naming_the_key() {
    for (set, key) in [
        ("pipeline.rollout_workers=0", "pipeline.rollout_workers"),
        ("pipeline.heartbeat_s=0", "pipeline.heartbeat_s"),
        ("pipeline.hung_after_s=0.1", "pipeline.hung_after_s"),
        ("pipeline.stalled_after_s=0.5", "pipeline.stalled_after_s"),
        (
            "pipeline.policy_lag_episodes=101",
            "pipeline.policy_lag_episodes",
        ),
        (
            "pipeline.checkpoint_every_s=-1",
            "pipeline.checkpoint_every_s",
        ),
        (
            "pipeline.learner_restart={ when = \"always\", window_s = 0 }",
            "pipeline.learner_restart.window_s",
        ),
    ] {
        let err = parse(&paper_config(), &[set]).unwrap_err().to_string();
        assert!(err.contains(key), "{set}: {err}");
    }
}

#[test]
fn a_bad_environment_parameter_is_reported_under_env() {
    let err = parse(&paper_config(), &["env.step_size=-0.1"])
        .unwrap_err()
        .to_string();
    assert!(err.contains("env.step_size"), "{err}");
}

#[test]
fn an_unknown_environment_is_refused() {
    let err = parse(&paper_config(), &["env.name=five_rooms"])
        .unwrap_err()
        .to_string();
    assert!(
        err.contains("five_rooms") && err.contains("four_rooms"),
        "{err}"
    );
}

#[test]
fn a_missing_file_is_reported_with_its_path() {
    let err = RunConfig::load(Path::new("configs/nope.toml"), &[])
        .unwrap_err()
        .to_string();
    assert!(err.contains("configs/nope.toml"), "{err}");
}

#[test]
fn a_missing_section_is_reported() {
    let text = paper_config().replace("[eval]", "[evaluation]");
    let err = parse(&text, &[]).unwrap_err().to_string();
    assert!(err.contains("evaluation") || err.contains("eval"), "{err}");
}

#[test]
fn overrides_apply_with_the_same_checks_as_the_file() {
    let c = parse(
        &paper_config(),
        &[
            "run.algorithm=gcsl",
            "learner.hidden=[64, 64]",
            "run.timesteps=5000",
        ],
    )
    .unwrap();
    assert_eq!(c.run.algorithm, Algorithm::Gcsl);
    assert_eq!(c.learner.hidden, vec![64, 64]);
    assert_eq!(c.run.timesteps, 5000);
    let err = parse(&paper_config(), &["run.algorithm=ppo"])
        .unwrap_err()
        .to_string();
    assert!(
        err.contains("run.algorithm") && err.contains("ppo"),
        "{err}"
    );
    let err = parse(&paper_config(), &["no_equals_sign"])
        .unwrap_err()
        .to_string();
    assert!(err.contains("KEY=VALUE"), "{err}");
}

#[test]
fn the_resolved_config_round_trips_through_toml() {
    let c = parse(&paper_config(), &["seed=7"]).unwrap();
    let again = parse(&c.to_toml(), &[]).unwrap();
    assert_eq!(c, again);
}

#[test]
fn a_replay_database_that_does_not_exist_is_refused_naming_the_key() {
    let err = parse(
        &paper_config(),
        &["labels.replay_from=\"runs/nope/labels.sqlite\""],
    )
    .unwrap_err()
    .to_string();
    assert!(err.contains("labels.replay_from"), "{err}");
    assert!(err.contains("runs/nope/labels.sqlite"), "{err}");
}

#[test]
fn a_replay_database_of_a_run_of_another_env_is_refused_naming_both_envs() {
    // Regression: the selector trainer took the other env's states and panicked in tch at
    // its first round, on every restart, until the run failed.
    let dir = tempfile::tempdir().unwrap();
    let db = dir.path().join("labels.sqlite");
    std::fs::write(&db, b"").unwrap();
    std::fs::write(dir.path().join("config.toml"), "[env]\nname = \"maze\"\n").unwrap();
    let replay = format!("labels.replay_from={:?}", db.to_str().unwrap());
    let err = parse(&paper_config(), &[&replay]).unwrap_err().to_string();
    assert!(err.contains("labels.replay_from"), "{err}");
    assert!(
        err.contains("maze") && err.contains("four_rooms"),
        "both envs named: {err}"
    );
    // A database of the same env replays.
    std::fs::write(
        dir.path().join("config.toml"),
        "[env]\nname = \"four_rooms\"\n",
    )
    .unwrap();
    parse(&paper_config(), &[&replay]).unwrap();
}

#[test]
fn rounds_by_time_must_not_be_negative() {
    let err = parse(&paper_config(), &["labels.every_seconds=-1"])
        .unwrap_err()
        .to_string();
    assert!(err.contains("labels.every_seconds"), "{err}");
}

/// Every shipped benchmark config, parsed as `huge run` would.
fn shipped(name: &str) -> RunConfig {
    RunConfig::parse(&shipped_text(name), Path::new(&shipped_path(name)), &[]).unwrap()
}

#[test]
fn each_shipped_benchmark_config_holds_the_schedule_of_the_original() {
    // docs/PAPER.md, one section per benchmark (the kitchen's horizon: Table F.4, as its config
    // says):
    // (env, horizon, frontier start, growth, every, budget).
    let cases = [
        ("four_rooms", 70, 20, 10, 100, 400_000),
        ("maze", 250, 40, 5, 100, 20_000_000),
        ("pusher", 150, 100, 5, 20, 1_000_000),
        ("kitchen", 100, 40, 5, 10, 10_000_000),
        ("block_stacking", 10, 4, 2, 200, 2_500_000),
        ("bandu", 12, 4, 2, 200, 2_500_000),
    ];
    for (name, horizon, start, growth, every, budget) in cases {
        let c = shipped(name);
        assert_eq!(c.env.name(), name);
        let r = &c.rollout;
        assert_eq!(
            (
                r.horizon,
                r.frontier_start,
                r.frontier_growth,
                r.frontier_every
            ),
            (horizon, start, growth, every),
            "{name}"
        );
        assert_eq!(c.run.timesteps, budget, "{name}");
        assert_eq!(c.learner.batch_size, 100, "{name}");
        assert_eq!(c.selector.steps_per_round, 400, "{name}");
    }
    assert_eq!(shipped("pusher").learner.updates_per_episode, 270);
    assert_eq!(shipped("pusher").rollout.stop_window, 9);
    assert_eq!(shipped("block_stacking").rollout.final_goal_prob, 0.1);
}

#[test]
fn the_maze_counts_the_agent_stuck_within_half_a_cell_as_the_original_does() {
    // Regression: the maze shipped with four rooms' 0.05, a tenth of a maze cell's half-width,
    // so an agent pinned against a wall of the maze was rarely seen as stopped.
    assert_eq!(shipped("maze").rollout.stop_radius, 0.5);
    assert_eq!(shipped("four_rooms").rollout.stop_radius, 0.05);
}

#[test]
fn a_bad_mixture_size_is_refused_naming_the_key() {
    let stacking = shipped_text("block_stacking");
    for (set, wanted) in [
        ("learner.action_mixture=0", "learner.action_mixture"),
        ("learner.action_mixture=9", "at most 8"),
    ] {
        let err = parse(&stacking, &[set]).unwrap_err().to_string();
        assert!(err.contains(wanted), "{set}: {err}");
    }
    let unset = parse(&paper_config(), &[]).unwrap();
    assert_eq!(unset.learner.action_mixture, 1, "the default: one Gaussian");
}

/// The error of `set` on the paper's config, as `huge check` prints it.
fn refusal(set: &str) -> String {
    parse(&paper_config(), &[set]).expect_err(set).to_string()
}

#[test]
fn every_config_in_the_configs_folder_is_valid() {
    let dir = format!("{}/../../configs", env!("CARGO_MANIFEST_DIR"));
    let mut seen = 0;
    for entry in std::fs::read_dir(&dir).unwrap() {
        let path = entry.unwrap().path();
        if path.extension().is_some_and(|e| e == "toml") {
            RunConfig::load(&path, &[]).unwrap_or_else(|e| panic!("{e}"));
            seen += 1;
        }
    }
    assert!(seen >= 6, "only {seen} configs in {dir}");
}

#[test]
fn a_non_finite_number_is_refused_wherever_it_is_naming_the_key_and_the_value() {
    for (set, key, value) in [
        ("pipeline.grace_s=inf", "pipeline.grace_s", "inf"),
        (
            "pipeline.learner_restart.backoff_s=inf",
            "pipeline.learner_restart.backoff_s",
            "inf",
        ),
        (
            "pipeline.rollout_restart={ backoff_s = nan }",
            "pipeline.rollout_restart.backoff_s",
            "NaN",
        ),
        ("rollout.temperature=nan", "rollout.temperature", "NaN"),
        ("rollout.greedy_prob=nan", "rollout.greedy_prob", "NaN"),
        ("run.success_threshold=nan", "run.success_threshold", "NaN"),
        ("labels.every_seconds=nan", "labels.every_seconds", "NaN"),
        ("learner.learning_rate=inf", "learner.learning_rate", "inf"),
        ("env.step_size=inf", "env.step_size", "inf"),
        ("env.goal=[0.25, nan]", "env.goal[1]", "NaN"),
    ] {
        let err = refusal(set);
        assert!(err.contains("configs/four_rooms.toml"), "{set}: {err}");
        assert!(err.contains(&format!("`{key}`")), "{set}: {err}");
        assert!(
            err.contains(value) && err.contains("finite"),
            "{set}: {err}"
        );
    }
}

#[test]
fn a_number_too_large_for_a_single_precision_key_is_refused_as_not_finite() {
    // 1e39 is a finite f64 but becomes inf as the f32 that `rollout.temperature` is.
    let err = refusal("rollout.temperature=1e39");
    assert!(
        err.contains("rollout.temperature") && err.contains("finite"),
        "{err}"
    );
}

#[test]
fn an_absurd_size_is_refused_with_the_largest_allowed() {
    for (set, key, largest) in [
        (
            "learner.batch_size=100000000000",
            "learner.batch_size",
            "65536",
        ),
        ("selector.batch_size=65537", "selector.batch_size", "65536"),
        ("learner.hidden=[400, 100000]", "learner.hidden", "4096"),
        (
            "selector.hidden=[8, 8, 8, 8, 8, 8, 8, 8, 8, 8, 8, 8, 8, 8, 8, 8, 8]",
            "selector.hidden",
            "16",
        ),
        (
            "learner.replay_trajectories=1000001",
            "learner.replay_trajectories",
            "1000000",
        ),
        (
            "selector.comparisons=2000000",
            "selector.comparisons",
            "1000000",
        ),
        (
            "rollout.goal_candidates=100001",
            "rollout.goal_candidates",
            "100000",
        ),
        ("rollout.horizon=10001", "rollout.horizon", "10000"),
        (
            "rollout.frontier_growth=1000000000000",
            "rollout.frontier_growth",
            "10000",
        ),
        (
            "run.timesteps=1000000000001",
            "run.timesteps",
            "1000000000000",
        ),
        (
            "learner.updates_per_episode=100001",
            "learner.updates_per_episode",
            "100000",
        ),
        (
            "selector.steps_per_round=1000000",
            "selector.steps_per_round",
            "100000",
        ),
        (
            "pipeline.snapshot_every_updates=10001",
            "pipeline.snapshot_every_updates",
            "10000",
        ),
        ("eval.episodes=10001", "eval.episodes", "10000"),
        ("runtime.torch_threads=257", "runtime.torch_threads", "256"),
        ("learner.learning_rate=2", "learner.learning_rate", "1"),
    ] {
        let err = refusal(set);
        let given = set.split_once('=').unwrap().1;
        assert!(err.contains(&format!("`{key}`")), "{set}: {err}");
        assert!(err.contains(largest), "{set}: {err}");
        assert!(
            err.contains(given) || key.ends_with("hidden"),
            "{set}: {err}"
        );
    }
    for ok in [
        "learner.batch_size=65536",
        "learner.hidden=[4096]",
        "learner.replay_trajectories=1000000",
        "run.timesteps=1000000000",
        "learner.learning_rate=1",
    ] {
        parse(&paper_config(), &[ok]).unwrap_or_else(|e| panic!("{ok}: {e}"));
    }
}

#[test]
fn a_replay_buffer_of_more_steps_than_allowed_is_refused_naming_both_keys() {
    let text = paper_config();
    // A million 70-step trajectories fit (7e7 steps); a million of 250 do not.
    parse(&text, &["learner.replay_trajectories=1000000"]).unwrap();
    let err = parse(
        &text,
        &["learner.replay_trajectories=1000000", "rollout.horizon=250"],
    )
    .unwrap_err()
    .to_string();
    assert!(err.contains("`learner.replay_trajectories`"), "{err}");
    assert!(
        err.contains("rollout.horizon") && err.contains("100000000"),
        "{err}"
    );
    assert!(err.contains("1000000 x 250 = 250000000"), "{err}");
}

#[test]
fn more_rollout_workers_than_the_trajectory_topic_holds_are_refused() {
    let err = refusal("pipeline.rollout_workers=100");
    assert!(err.contains("pipeline.rollout_workers"), "{err}");
    assert!(err.contains("<= 16") && err.contains("100"), "{err}");
    assert!(err.contains("topic"), "says why: {err}");
    assert!(refusal("pipeline.rollout_workers=17").contains("<= 16"));
    let c = parse(&paper_config(), &["pipeline.rollout_workers=16"]).unwrap();
    assert_eq!(c.pipeline.rollout_workers, MAX_ROLLOUT_WORKERS);
}

#[test]
fn more_queries_per_round_than_the_query_topic_holds_are_refused() {
    let err = refusal("labels.per_round=1000");
    assert!(err.contains("labels.per_round"), "{err}");
    assert!(err.contains("<= 128") && err.contains("1000"), "{err}");
    assert!(refusal("labels.per_round=129").contains("<= 128"));
    let c = parse(&paper_config(), &["labels.per_round=128"]).unwrap();
    assert_eq!(c.labels.per_round, MAX_QUERIES_PER_ROUND);
    assert!(refusal("labels.per_round=0").contains("no labels at all"));
    parse(
        &paper_config(),
        &["labels.per_round=0", "run.algorithm=gcsl"],
    )
    .expect("no queries for a method that asks none: allowed");
}

#[test]
fn a_probability_outside_zero_to_one_is_refused() {
    for set in [
        "rollout.greedy_prob=-0.1",
        "rollout.final_goal_prob=1.01",
        "run.success_threshold=2",
        "selector.validation_fraction=-0.5",
    ] {
        let key = set.split_once('=').unwrap().0;
        assert!(refusal(set).contains(key), "{set}");
    }
}

#[test]
fn holding_every_comparison_out_of_training_is_refused() {
    let err = refusal("selector.validation_fraction=1");
    assert!(
        err.contains("selector.validation_fraction") && err.contains("[0, 1)"),
        "{err}"
    );
    parse(&paper_config(), &["selector.validation_fraction=0"]).unwrap();
}

#[test]
fn a_negative_or_endless_time_is_refused() {
    for (set, key) in [
        ("pipeline.grace_s=-1", "pipeline.grace_s"),
        (
            "pipeline.learner_restart.backoff_s=-0.1",
            "pipeline.learner_restart.backoff_s",
        ),
        ("pipeline.query_timeout_s=0", "pipeline.query_timeout_s"),
        ("pipeline.query_timeout_s=-3", "pipeline.query_timeout_s"),
        // Past about 1.8e19 s a Duration cannot hold it: the actor would panic at start.
        ("labels.every_seconds=1e300", "labels.every_seconds"),
        (
            "pipeline.checkpoint_every_s=1e9",
            "pipeline.checkpoint_every_s",
        ),
        ("pipeline.hung_after_s=1e20", "pipeline.hung_after_s"),
        ("pipeline.stalled_after_s=1e20", "pipeline.stalled_after_s"),
        (
            "pipeline.selector_restart.window_s=0",
            "pipeline.selector_restart.window_s",
        ),
    ] {
        let err = refusal(set);
        assert!(err.contains(&format!("`{key}`")), "{set}: {err}");
        assert!(
            err.contains("finite value"),
            "says what is allowed: {set}: {err}"
        );
    }
    let week = parse(&paper_config(), &["pipeline.query_timeout_s=604800"]).unwrap();
    assert_eq!(week.pipeline.query_timeout_s, MAX_SECONDS);
}

#[test]
fn a_heartbeat_of_zero_or_a_hang_at_or_below_it_is_refused() {
    assert!(refusal("pipeline.heartbeat_s=0").contains("pipeline.heartbeat_s"));
    let err = refusal("pipeline.heartbeat_s=0.001");
    assert!(err.contains(">= 0.01"), "{err}");
    let err = refusal("pipeline.hung_after_s=0.5");
    assert!(
        err.contains("`pipeline.hung_after_s`") && err.contains("pipeline.heartbeat_s (0.5)"),
        "{err}"
    );
}

#[test]
fn a_restart_back_off_that_would_double_past_a_week_is_refused() {
    // 0.2 s doubled 999 times is about 1e300 s: the supervisor would panic on the Duration.
    let err = refusal("pipeline.rollout_restart.max_restarts=1000");
    assert!(
        err.contains("`pipeline.rollout_restart.backoff_s`"),
        "{err}"
    );
    assert!(
        err.contains("pipeline.rollout_restart.max_restarts"),
        "{err}"
    );
    assert!(err.contains("604800"), "{err}");
    let err = refusal("pipeline.rollout_restart.max_restarts=1001");
    assert!(err.contains("pipeline.rollout_restart.max_restarts") && err.contains("1000"));
    // Without a back-off any number of restarts up to the most is fine.
    parse(
        &paper_config(),
        &["pipeline.rollout_restart={ max_restarts = 1000, backoff_s = 0 }"],
    )
    .unwrap();
    // 0.2 x 2^21 s is about 4.9 days; 2^22 would be 9.7.
    parse(
        &paper_config(),
        &["pipeline.rollout_restart.max_restarts=22"],
    )
    .unwrap();
    refusal("pipeline.rollout_restart.max_restarts=23");
}

#[test]
fn a_refusal_names_the_file_the_key_the_value_and_what_is_allowed() {
    let err = refusal("learner.batch_size=100000000000");
    assert_eq!(
        err,
        "configs/four_rooms.toml: key `learner.batch_size`: expected a value >= 1 and \
         <= 65536 (the largest minibatch), got 100000000000"
    );
}

#[test]
fn a_label_limit_shortens_the_round_that_reaches_it_and_then_asks_for_none() {
    let limited = parse(&paper_config(), &["labels.limit=50"]).unwrap();
    let schedule = Schedule::of(&limited);
    // Rounds of 20: 20, 20, then the 10 left, then none.
    assert_eq!(schedule.queries_in_round(0), 20);
    assert_eq!(schedule.queries_in_round(40), 10);
    assert_eq!(schedule.queries_in_round(50), 0);
    assert_eq!(schedule.queries_in_round(70), 0);
    let unlimited = Schedule::of(&parse(&paper_config(), &[]).unwrap());
    assert_eq!(unlimited.queries_in_round(1_000_000), 20);
    let err = parse(&paper_config(), &["labels.limit=0"])
        .unwrap_err()
        .to_string();
    assert!(
        err.contains("labels.limit") && err.contains(">= 1"),
        "{err}"
    );
}
