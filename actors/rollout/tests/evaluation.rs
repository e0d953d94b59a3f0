//! How an evaluation episode ends: at the goal (the original's evaluation), or at the horizon.

use huge_config::RunConfig;
use huge_rollout::{EvalStart, RolloutWorker};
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
    let t = w.eval_episode(EvalStart::Task, 1.0);
    assert_eq!(t.len(), 0, "ended before its first step");
    let score = w.score(&t);
    assert_eq!(score.success, 1.0);
    assert!(score.distance < 0.05, "{score:?}");
}

#[test]
fn without_the_stop_an_evaluation_episode_runs_its_whole_horizon() {
    let (config, mut w) = worker(&["env.goal=[0.43, -0.4]", "eval.stop_at_goal=false"]);
    let t = w.eval_episode(EvalStart::Task, 1.0);
    assert_eq!(t.len(), config.rollout.horizon);
}

/// Grid action 3 moves by (-1, 0): west.
fn walk_west(_obs: &[f32], _goal: &[f32], action: &mut [f32]) {
    action[0] = 3.0;
}

#[test]
fn a_scripted_walk_through_the_goal_succeeds_where_it_stops_and_fails_at_the_horizon() {
    // Start (0.4, -0.4), goal 0.13 west of it: after two steps of 0.05 the agent is 0.03 from
    // it (close, and a success); the walk goes on to the wall.
    let goal = ["env.goal=[0.27, -0.4]"];
    let (_, mut w) = worker(&goal);
    let t = w.eval_episode_scripted(EvalStart::Task, walk_west);
    assert_eq!(t.len(), 2, "ended on the first state close to the goal");
    let at_goal = w.score(&t);
    assert_eq!(at_goal.success, 1.0, "{at_goal:?}");

    let (config, mut w) = worker(&[goal[0], "eval.stop_at_goal=false"]);
    let t = w.eval_episode_scripted(EvalStart::Task, walk_west);
    assert_eq!(t.len(), config.rollout.horizon);
    let past_it = w.score(&t);
    assert_eq!(
        past_it.success, 0.0,
        "read at the wall, past the goal: {past_it:?}"
    );
}

#[test]
fn drawn_starts_spread_as_the_robust_noise_says_and_task_starts_do_not_move() {
    let (_, mut w) = worker(&["eval.robust_start_noise=0.1"]);
    let start = |t: &huge_protocol::Trajectory| [t.state(0)[0], t.state(0)[1]];
    let task: Vec<[f32; 2]> = (0..5)
        .map(|_| start(&w.eval_episode_scripted(EvalStart::Task, walk_west)))
        .collect();
    assert!(task.iter().all(|s| *s == [0.4, -0.4]), "{task:?}");
    let drawn: Vec<[f32; 2]> = (0..20)
        .map(|_| start(&w.eval_episode_scripted(EvalStart::Drawn, walk_west)))
        .collect();
    assert!(
        drawn
            .iter()
            .all(|s| (s[0] - 0.4).abs() <= 0.1 && (s[1] + 0.4).abs() <= 0.1),
        "{drawn:?}"
    );
    let distinct = drawn.windows(2).filter(|p| p[0] != p[1]).count();
    assert!(distinct >= 15, "starts barely vary: {drawn:?}");
}

#[test]
fn training_starts_drawn_with_env_start_noise_leave_the_papers_evaluation_at_the_task_start() {
    let (config, mut w) = worker(&["env.start_noise=0.1", "eval.robust_start_noise=0.02"]);
    let task_start = [0.4f32, -0.4];
    let off = |s: &[f32]| {
        (s[0] - task_start[0])
            .abs()
            .max((s[1] - task_start[1]).abs())
    };
    let training: Vec<f32> = (0..20).map(|_| off(w.explore_episode().state(0))).collect();
    assert!(training.iter().all(|&d| d <= 0.1 + 1e-6), "{training:?}");
    assert!(training.iter().any(|&d| d > 0.02), "{training:?}");
    for _ in 0..5 {
        assert_eq!(off(w.eval_episode(EvalStart::Task, 1.0).state(0)), 0.0);
        let drawn = off(w.eval_episode(EvalStart::Drawn, 1.0).state(0));
        assert!(drawn <= config.eval.robust_start_noise + 1e-6, "{drawn}");
    }
    // Training goes on from its own starts after the evaluations.
    assert!((0..20).any(|_| off(w.explore_episode().state(0)) > 0.02));
}
