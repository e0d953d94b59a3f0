//! One HUGE schedule for both drivers: for every shipped config, the bookkeeping the pipeline's
//! actors keep (the learner's update debt, the selector trainer's round clock, rollout worker
//! 0's evaluation clock) gives the same updates, label rounds and evaluation points, episode by
//! episode, as the lockstep driver's calls to the schedule.

use huge_config::{RunConfig, Schedule};
use huge_learner::process::UpdateDebt;
use huge_protocol::EpisodeKind;
use huge_rollout::process::EvalClock;
use huge_selector::process::RoundClock;

fn shipped_configs() -> Vec<(String, RunConfig)> {
    let dir = concat!(env!("CARGO_MANIFEST_DIR"), "/configs");
    let mut out: Vec<_> = std::fs::read_dir(dir)
        .unwrap()
        .map(|e| e.unwrap().path())
        .filter(|p| p.extension().is_some_and(|x| x == "toml"))
        .map(|p| (p.display().to_string(), RunConfig::load(&p, &[]).unwrap()))
        .collect();
    out.sort_by(|a, b| a.0.cmp(&b.0));
    assert_eq!(out.len(), 6, "the six benchmarks");
    out
}

/// What happens after each episode: (updates owed, a label round, an evaluation).
type Step = (u64, bool, bool);

fn lockstep_steps(schedule: &Schedule, episodes: u64) -> Vec<Step> {
    (0..episodes)
        .map(|e| {
            (
                schedule.updates_after(e),
                schedule.label_round_after(e),
                schedule.evaluates_at(e + 1),
            )
        })
        .collect()
}

fn pipeline_steps(schedule: &Schedule, episodes: u64) -> Vec<Step> {
    let mut debt = UpdateDebt::default();
    let mut rounds = RoundClock::new(0.0);
    let mut evals = EvalClock::new(1, None);
    assert!(
        evals.due(schedule, 0),
        "an evaluation before the first episode"
    );
    (0..episodes)
        .map(|e| {
            let kind = if schedule.is_random(e) {
                EpisodeKind::Random
            } else {
                EpisodeKind::Explore
            };
            debt.on_trajectory(schedule, kind, e);
            let updates = debt.take(u64::MAX);
            rounds.on_episode(schedule);
            (updates, rounds.begin(), evals.due(schedule, e + 1))
        })
        .collect()
}

#[test]
fn the_pipeline_follows_the_lockstep_schedule_for_every_shipped_config() {
    for (path, config) in shipped_configs() {
        let schedule = Schedule::of(&config);
        let episodes = 3_000;
        let lockstep = lockstep_steps(&schedule, episodes);
        let pipeline = pipeline_steps(&schedule, episodes);
        for (e, (l, p)) in lockstep.iter().zip(&pipeline).enumerate() {
            assert_eq!(l, p, "{path}: episode {e}: lockstep {l:?}, pipeline {p:?}");
        }
        assert!(lockstep.iter().any(|s| s.1), "{path}: HUGE asks for labels");
    }
}

#[test]
fn the_pipeline_owes_updates_per_episode_whatever_the_episode_length() {
    for (path, config) in shipped_configs() {
        let schedule = Schedule::of(&config);
        let mut debt = UpdateDebt::default();
        let first_explore = schedule.random_episodes;
        debt.on_trajectory(&schedule, EpisodeKind::Explore, first_explore);
        assert_eq!(
            debt.due, config.learner.updates_per_episode as u64,
            "{path}"
        );
        debt.on_trajectory(&schedule, EpisodeKind::Eval, first_explore + 1);
        assert_eq!(
            debt.due, config.learner.updates_per_episode as u64,
            "{path}: evaluations owe none"
        );
    }
    let pusher = RunConfig::load(
        std::path::Path::new(concat!(env!("CARGO_MANIFEST_DIR"), "/configs/pusher.toml")),
        &[],
    )
    .unwrap();
    assert_eq!(
        pusher.learner.updates_per_episode, 270,
        "the paper's pusher"
    );
}

#[test]
fn a_label_round_due_while_one_is_open_is_asked_once_it_closes() {
    let config = RunConfig::load(
        std::path::Path::new(concat!(
            env!("CARGO_MANIFEST_DIR"),
            "/configs/four_rooms.toml"
        )),
        &[],
    )
    .unwrap();
    let schedule = Schedule::of(&config);
    let mut clock = RoundClock::new(0.0);
    // Episodes 0..=20: rounds are due after 15 and 20 (every 5 after the 10 random ones).
    for _ in 0..=20 {
        clock.on_episode(&schedule);
    }
    assert!(clock.begin(), "the points that passed make one round");
    assert!(!clock.begin(), "and only one");
}
