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
