//! How an evaluation episode ends: at the goal (the original's evaluation), or at the horizon.

use huge_config::RunConfig;
use huge_rollout::RolloutWorker;
use std::path::Path;

fn worker(overrides: &[&str]) -> (RunConfig, RolloutWorker) {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../configs/four_rooms.toml");
    let mut all = vec![
        "learner.hidden=[32]".to_string(),
        "selector.hidden=[32]".to_string(),
    ];
    all.extend(overrides.iter().map(|s| s.to_string()));
    let config = RunConfig::load(&path, &all).unwrap();
    let guard = huge_learn::init_torch(3, 1);
    let worker = RolloutWorker::new(0, &config, 3);
    drop(guard);
    (config, worker)
}

#[test]
fn an_evaluation_episode_ends_at_the_first_state_close_to_the_goal_and_reads_success_there() {
    // The goal 0.03 from the start: the start itself is close to it.
    let (_, mut w) = worker(&["env.goal=[0.43, -0.4]"]);
    let t = w.eval_episode();
    assert_eq!(t.len(), 0, "ended before its first step");
    let score = w.score(&t);
    assert_eq!(score.success, 1.0);
    assert!(score.distance < 0.05, "{score:?}");
}

#[test]
fn without_the_stop_an_evaluation_episode_runs_its_whole_horizon() {
    let (config, mut w) = worker(&["env.goal=[0.43, -0.4]", "eval.stop_at_goal=false"]);
    let t = w.eval_episode();
    assert_eq!(t.len(), config.rollout.horizon);
}
