//! The oracle diagnostics a rollout worker reports beside its evaluations.

use huge_config::RunConfig;
use huge_rollout::RolloutWorker;
use std::path::Path;

fn four_rooms() -> RunConfig {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../configs/four_rooms.toml");
    RunConfig::load(
        &path,
        &["learner.hidden=[32]".into(), "selector.hidden=[32]".into()],
    )
    .unwrap()
}

#[test]
fn the_best_explored_distance_is_never_above_any_visited_state_or_the_frontier_goal() {
    let config = four_rooms();
    let mut worker = RolloutWorker::new(0, &config, 7);
    assert!(
        worker.frontier_goal_distance().is_nan(),
        "no goal chosen yet"
    );
    assert_eq!(worker.best_explored_distance(), f32::INFINITY);
    let random = config.rollout.random_episodes;
    let mut lowest_seen = f32::INFINITY;
    for _ in 0..random + 3 {
        let t = worker.explore_episode();
        let goal = worker.env().final_goal().to_vec();
        for i in 0..=t.len() {
            lowest_seen = lowest_seen.min(worker.env().oracle_distance(t.state(i), &goal));
        }
        assert_eq!(worker.best_explored_distance(), lowest_seen);
    }
    // After the random episodes a frontier goal was chosen among visited states.
    let frontier = worker.frontier_goal_distance();
    assert!(
        frontier.is_finite(),
        "a frontier goal was chosen: {frontier}"
    );
    assert!(frontier >= worker.best_explored_distance());
}

#[test]
fn the_go_phase_end_is_reported_only_once_a_frontier_goal_was_commanded() {
    let config = four_rooms();
    let mut worker = RolloutWorker::new(0, &config, 7);
    for _ in 0..config.rollout.random_episodes {
        worker.explore_episode();
        assert!(
            worker.go_end_distance().is_nan(),
            "random episodes have no go phase"
        );
    }
    let mut seen = Vec::new();
    for _ in 0..5 {
        worker.explore_episode();
        seen.push(worker.go_end_distance());
    }
    assert!(seen.iter().all(|d| d.is_finite() && *d >= 0.0), "{seen:?}");
}
