//! Where an exploration episode's go phase ends.

use huge_config::RunConfig;
use huge_rollout::{RolloutSettings, RolloutWorker};
use std::path::Path;

fn config(name: &str, overrides: &[&str]) -> RunConfig {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join(format!("../../configs/{name}.toml"));
    let mut all = vec![
        "learner.hidden=[32]".to_string(),
        "selector.hidden=[32]".to_string(),
    ];
    all.extend(overrides.iter().map(|s| s.to_string()));
    RunConfig::load(&path, &all).unwrap()
}

/// Runs `episodes` exploration episodes after the random ones and returns, per episode, how
/// many go-phase steps it took, how many it was allowed, and the first state index (if any)
/// at the commanded goal among the go phase's states before its last.
fn go_phases(config: &RunConfig, episodes: usize) -> Vec<(usize, usize, Option<usize>)> {
    // The untrained policy's weights decide which goals it reaches: seed them, and hold the
    // guard so that the other test's networks cannot draw from libtorch's generator between.
    let guard = huge_learn::init_torch(3, 1);
    let mut worker = RolloutWorker::new(0, config, 3);
    drop(guard);
    let r = &config.rollout;
    let settings = RolloutSettings::from_config(config);
    for _ in 0..r.random_episodes {
        worker.explore_episode();
    }
    (0..episodes)
        .map(|e| {
            let allowed = settings
                .schedule
                .frontier((r.random_episodes + e) as u64)
                .saturating_sub(r.explore_length);
            let t = worker.explore_episode();
            let goal = worker.commanded_goal().to_vec();
            let go = t.len() - r.explore_length;
            let first_at_goal = (0..go).find(|&i| worker.env().reached(t.state(i), &goal));
            let ended_at_goal = worker.env().reached(t.state(go), &goal);
            (go, allowed, first_at_goal.or(ended_at_goal.then_some(go)))
        })
        .collect()
}

#[test]
fn with_explore_at_goal_the_go_phase_ends_at_the_first_state_at_the_commanded_goal() {
    let config = config(
        "four_rooms",
        &[
            "rollout.explore_at_goal=true",
            "rollout.remove_redundant_steps=false",
        ],
    );
    let phases = go_phases(&config, 300);
    let mut early = 0;
    for (episode, &(go, allowed, at_goal)) in phases.iter().enumerate() {
        assert!(
            go <= allowed,
            "episode {episode}: {go} go steps of {allowed}"
        );
        if go < allowed {
            early += 1;
            assert_eq!(
                at_goal,
                Some(go),
                "episode {episode} ended its go phase early off the goal"
            );
        } else {
            assert!(
                at_goal.is_none() || at_goal == Some(go),
                "episode {episode} went on past the goal at state {at_goal:?}"
            );
        }
    }
    assert!(
        early > 0,
        "no go phase of {} reached its goal early",
        phases.len()
    );
}

#[test]
fn without_explore_at_goal_the_go_phase_acts_on_at_the_goal() {
    let config = config("four_rooms", &["rollout.remove_redundant_steps=false"]);
    let phases = go_phases(&config, 300);
    assert!(phases.iter().all(|&(go, allowed, _)| go == allowed));
    assert!(
        phases
            .iter()
            .any(|&(go, _, at_goal)| at_goal.is_some_and(|i| i < go)),
        "no episode passed its commanded goal before the end of its go phase"
    );
}
