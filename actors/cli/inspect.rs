//! `huge inspect RUN_DIR`: what exploration reached, read from the learner's replay buffer
//! (`checkpoints/replay.safetensors`) with the run's own environment and oracle.
//!
//! The evaluation curve says how well the policy follows the task's goal; this says where the
//! data is: how many of the task's sub-tasks the trajectories' states solved, how many the
//! commanded frontier goals had, and how often an episode got as far as its commanded goal.
//! When a run stalls, it tells "exploration never got there" (raise the budget, explore more)
//! from "exploration got there, the policy does not follow" (a learning problem).

use anyhow::{bail, Context, Result};
use huge_envs::Env;
use huge_protocol::Trajectory;
use std::collections::HashMap;
use std::fmt;
use std::path::Path;

/// Counts and closest approaches over every trajectory of a replay buffer.
#[derive(Clone, Debug, PartialEq)]
pub struct ReplayInspection {
    pub env: &'static str,
    pub trajectories: usize,
    pub steps: usize,
    /// Episode numbers of the oldest and the newest trajectory.
    pub episodes: (u64, u64),
    /// Trajectories by kind: random, explore, eval.
    pub kinds: [usize; 3],
    pub num_subtasks: usize,
    /// `best_state[k]`: trajectories whose best state solved `k` of the task's sub-tasks.
    pub best_state: Vec<usize>,
    /// The same for each trajectory's last state.
    pub last_state: Vec<usize>,
    /// The same for the goal each trajectory was commanded toward: the task's goal counts
    /// all; a frontier goal counts what the visited state it was taken from solved.
    pub commanded_goal: Vec<usize>,
    /// Commanded goals that are neither the task's goal nor a state still in the buffer (the
    /// trajectory they came from was dropped), left out of `commanded_goal` and `followed`.
    pub commanded_unknown: usize,
    /// `followed[k]`: of the trajectories commanded toward a goal with `k` sub-tasks solved,
    /// those whose best state solved at least `k` (so `followed[0] == commanded_goal[0]`).
    pub followed: Vec<usize>,
    /// The state closest to the task's goal by the oracle: distance, episode and step.
    pub closest: (f32, u64, usize),
    /// How the saved goal selector would choose frontier goals from the newest trajectories
    /// (HUGE runs with a selector checkpoint; `None` otherwise).
    pub frontier: Option<FrontierSelection>,
    /// How far apart the oracle put the two states of each comparison the run asked
    /// (`labels.sqlite`; `None` when it has none with oracle distances).
    pub queries: Option<QueryGaps>,
}

/// The oracle's distance gap |d(left) - d(right)| over a run's comparisons. A query strategy
/// that asks about near ties (pairs the oracle barely orders) teaches the selector little
/// about which frontier state is further along: this says whether it does.
#[derive(Clone, Debug, PartialEq)]
pub struct QueryGaps {
    pub comparisons: usize,
    /// The gap's 25th, 50th and 75th percentiles.
    pub quartiles: [f32; 3],
    /// Below this gap a pair counts as a near tie: 5 % of the start's distance to the goal.
    pub tie_gap: f32,
    pub near_ties: usize,
}

/// Gaps of the `(oracle_left, oracle_right)` pairs; `None` for no pairs.
pub fn query_gaps(pairs: &[(f32, f32)], start_distance: f32) -> Option<QueryGaps> {
    if pairs.is_empty() {
        return None;
    }
    let mut gaps: Vec<f32> = pairs.iter().map(|(l, r)| (l - r).abs()).collect();
    gaps.sort_by(f32::total_cmp);
    // Nearest rank: the smallest gap with at least q of them at or below it.
    let rank = |q: f32| gaps[((q * gaps.len() as f32).ceil() as usize).clamp(1, gaps.len()) - 1];
    let tie_gap = 0.05 * start_distance;
    Some(QueryGaps {
        comparisons: gaps.len(),
        quartiles: [rank(0.25), rank(0.5), rank(0.75)],
        tie_gap,
        near_ties: gaps.iter().filter(|&&g| g < tie_gap).count(),
    })
}

/// The frontier-goal draw of a rollout worker, replayed with the run's saved selector over
/// the candidates it would have now: the last `candidate_last_steps` states of the newest
/// `candidate_last_trajectories` trajectories. Per number of the task's sub-tasks a
/// candidate solves: how many there are, their mean selector score, and how often the
/// worker's draw (`goal_candidates` candidates, then softmax(f / temperature)) picks one,
/// at the run's temperature and at the paper's 1. It says whether a stalled frontier lacks
/// good candidates or does not prefer them.
#[derive(Clone, Debug, PartialEq)]
pub struct FrontierSelection {
    pub trajectories: usize,
    pub temperature: f32,
    pub candidates: Vec<usize>,
    pub mean_score: Vec<f32>,
    pub chosen: Vec<f64>,
    pub chosen_at_1: Vec<f64>,
}

/// Draws made to estimate how often each level is chosen.
const SELECTION_DRAWS: usize = 4000;

/// `pool[i]`: the candidate states of trajectory `i` as (sub-tasks solved, selector score).
/// Replays the worker's draw `SELECTION_DRAWS` times with a fixed seed.
pub fn frontier_selection(
    pool: &[Vec<(usize, f32)>],
    num_subtasks: usize,
    goal_candidates: usize,
    temperature: f32,
) -> FrontierSelection {
    use rand::{Rng, SeedableRng};
    let levels = num_subtasks + 1;
    let mut candidates = vec![0; levels];
    let mut score_sum = vec![0.0f64; levels];
    for &(level, score) in pool.iter().flatten() {
        candidates[level] += 1;
        score_sum[level] += score as f64;
    }
    let mean_score = (0..levels)
        .map(|k| (score_sum[k] / candidates[k] as f64) as f32)
        .collect();
    let pool: Vec<&Vec<(usize, f32)>> = pool.iter().filter(|t| !t.is_empty()).collect();
    let chosen_at = |temperature: f32| -> Vec<f64> {
        let mut chosen = vec![0.0; levels];
        if pool.is_empty() {
            return chosen;
        }
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(0);
        let (mut drawn, mut scores) = (Vec::new(), Vec::new());
        for _ in 0..SELECTION_DRAWS {
            drawn.clear();
            scores.clear();
            // As the rollout worker draws: a trajectory, then one of its candidate states.
            for _ in 0..goal_candidates {
                let t = pool[rng.gen_range(0..pool.len())];
                let c = t[rng.gen_range(0..t.len())];
                drawn.push(c.0);
                scores.push(c.1);
            }
            let i = huge_learn::policy::sample_softmax_t(&scores, temperature, &mut rng);
            chosen[drawn[i]] += 1.0 / SELECTION_DRAWS as f64;
        }
        chosen
    };
    FrontierSelection {
        trajectories: pool.len(),
        temperature,
        candidates,
        mean_score,
        chosen: chosen_at(temperature),
        chosen_at_1: chosen_at(1.0),
    }
}

/// Reads `RUN_DIR/config.toml` and `RUN_DIR/checkpoints/replay.safetensors` and inspects
/// the buffer with the run's environment.
pub fn inspect_run(run_dir: &Path) -> Result<ReplayInspection> {
    let run = huge_runtime::RunDir::at(run_dir);
    let config = run.read_config(&[])?;
    let replay = run.checkpoint("replay");
    if !replay.exists() {
        bail!(
            "{}: no replay buffer yet (the learner of a multi-process run saves it every \
             pipeline.checkpoint_every_s, a --lockstep run every \
             runtime.checkpoint_every_episodes and at its end)",
            replay.display()
        );
    }
    let mut env = config.env.build();
    let spec = env.spec();
    let buffer = huge_learn::replay_file::load_replay(
        &replay,
        config.learner.replay_trajectories,
        spec.obs_dim,
        spec.action_space.stored_dim(),
        spec.goal_dim(),
    )
    .with_context(|| format!("inspecting {}", run_dir.display()))?;
    let trajectories: Vec<&Trajectory> = buffer.iter().collect();
    let mut report = inspect(env.as_ref(), &trajectories);
    let selector = run.checkpoint("selector");
    if config.run.algorithm == huge_config::Algorithm::Huge && selector.exists() {
        let mut net = huge_learn::selector::GoalSelector::new(
            spec.obs_dim,
            spec.goal_dim(),
            &huge_learn::net::NetConfig {
                hidden: config.selector.hidden.clone(),
                fourier: config.selector.fourier,
            },
        );
        huge_learn::weights::load_checkpoint(&mut net.vs, &selector)?;
        let r = &config.rollout;
        let n = spec.num_subtasks;
        let newest = &trajectories[trajectories
            .len()
            .saturating_sub(r.candidate_last_trajectories)..];
        let (mut states, mut scores) = (Vec::new(), Vec::new());
        let pool = newest
            .iter()
            .map(|t| {
                let first = (t.len() + 1).saturating_sub(r.candidate_last_steps);
                states.clear();
                for step in first..=t.len() {
                    states.extend_from_slice(t.state(step));
                }
                net.score_into(&states, env.final_goal(), &mut scores);
                states
                    .chunks(spec.obs_dim)
                    .zip(&scores)
                    .map(|(s, &f)| (solved_subtasks(env.as_ref(), s), f))
                    .collect()
            })
            .collect::<Vec<_>>();
        report.frontier = Some(frontier_selection(
            &pool,
            n,
            r.goal_candidates,
            r.temperature,
        ));
    }
    let labels_db = run.labels_db();
    if labels_db.exists() {
        let store = huge_labels::Store::open(&labels_db)?;
        let pairs: Vec<(f32, f32)> = store
            .all()?
            .iter()
            .filter_map(|l| Some((l.oracle_left? as f32, l.oracle_right? as f32)))
            .collect();
        let mut start = vec![0.0; spec.obs_dim];
        env.reset(&mut rand::rngs::mock::StepRng::new(0, 0), &mut start);
        report.queries = query_gaps(&pairs, env.oracle_distance(&start, env.final_goal()));
    }
    Ok(report)
}

/// How many of the task's sub-tasks a state solves.
fn solved_subtasks(env: &dyn Env, state: &[f32]) -> usize {
    let n = env.spec().num_subtasks;
    ((env.success(state, env.final_goal()) * n as f32)
        .round()
        .max(0.0) as usize)
        .min(n)
}

/// Inspects trajectories of `env` (oldest first).
pub fn inspect(env: &dyn Env, trajectories: &[&Trajectory]) -> ReplayInspection {
    let spec = env.spec();
    let n = spec.num_subtasks;
    let final_goal = env.final_goal();
    let solved = |state: &[f32]| solved_subtasks(env, state);
    let mut report = ReplayInspection {
        env: spec.name,
        trajectories: trajectories.len(),
        steps: 0,
        episodes: (u64::MAX, 0),
        kinds: [0; 3],
        num_subtasks: n,
        best_state: vec![0; n + 1],
        last_state: vec![0; n + 1],
        commanded_goal: vec![0; n + 1],
        commanded_unknown: 0,
        followed: vec![0; n + 1],
        closest: (f32::INFINITY, 0, 0),
        frontier: None,
        queries: None,
    };
    // A goal's sub-tasks can only be counted with the whole state it was taken from (success
    // may read more than goal space: a block's height in the stack). Frontier goals are
    // visited states, so look each one up among the buffer's states by its exact bits.
    let key = |goal: &[f32]| goal.iter().map(|v| v.to_bits()).collect::<Vec<u32>>();
    let mut level_of_goal = HashMap::new();
    let mut best = Vec::with_capacity(trajectories.len());
    for t in trajectories {
        report.steps += t.len();
        report.episodes = (
            report.episodes.0.min(t.episode),
            report.episodes.1.max(t.episode),
        );
        report.kinds[t.kind as usize] += 1;
        let mut best_level = 0;
        for step in 0..=t.len() {
            let s = t.state(step);
            let level = solved(s);
            best_level = best_level.max(level);
            level_of_goal.entry(key(spec.goal_of(s))).or_insert(level);
            let d = env.oracle_distance(s, final_goal);
            if d < report.closest.0 {
                report.closest = (d, t.episode, step);
            }
        }
        best.push(best_level);
        report.best_state[best_level] += 1;
        report.last_state[solved(t.final_state())] += 1;
    }
    for (t, &best_level) in trajectories.iter().zip(&best) {
        let commanded = if t.commanded_goal == final_goal {
            Some(n)
        } else {
            level_of_goal.get(&key(&t.commanded_goal)).copied()
        };
        match commanded {
            Some(k) => {
                report.commanded_goal[k] += 1;
                report.followed[k] += (best_level >= k) as usize;
            }
            None => report.commanded_unknown += 1,
        }
    }
    if trajectories.is_empty() {
        report.episodes = (0, 0);
    }
    report
}

impl fmt::Display for ReplayInspection {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let [random, explore, eval] = self.kinds;
        writeln!(
            f,
            "{}: {} trajectories in the replay buffer, episodes {}-{} ({random} random, \
             {explore} explore, {eval} eval), {} steps",
            self.env, self.trajectories, self.episodes.0, self.episodes.1, self.steps
        )?;
        let n = self.num_subtasks;
        let header = format!("sub-tasks of the task's goal solved (of {n})");
        write!(f, "\n{header:<42}")?;
        for k in 0..=n {
            write!(f, " {k:>6}")?;
        }
        writeln!(f)?;
        for (what, counts) in [
            ("  best state of a trajectory", &self.best_state),
            ("  last state of a trajectory", &self.last_state),
            ("  the goal it was commanded toward", &self.commanded_goal),
            ("    of those, best state solved as many", &self.followed),
        ] {
            write!(f, "{what:<42}")?;
            for c in counts {
                write!(f, " {c:>6}")?;
            }
            writeln!(f)?;
        }
        if self.commanded_unknown > 0 {
            writeln!(
                f,
                "  ({} commanded goals not found among the buffer's states are left out)",
                self.commanded_unknown
            )?;
        }
        let (d, episode, step) = self.closest;
        writeln!(
            f,
            "\nclosest to the task's goal: oracle distance {d:.4} (episode {episode}, step {step})"
        )?;
        if let Some(sel) = &self.frontier {
            writeln!(
                f,
                "\nfrontier goals the saved selector would choose from the newest {} trajectories",
                sel.trajectories
            )?;
            write!(f, "{:<42}", "  candidate states")?;
            for c in &sel.candidates {
                write!(f, " {c:>6}")?;
            }
            write!(f, "\n{:<42}", "  mean selector score")?;
            for m in &sel.mean_score {
                if m.is_nan() {
                    write!(f, " {:>6}", "-")?;
                } else {
                    write!(f, " {m:>6.1}")?;
                }
            }
            let mut rows = vec![(
                format!("  chosen, temperature {}", sel.temperature),
                &sel.chosen,
            )];
            if sel.temperature != 1.0 {
                rows.push(("  chosen, temperature 1".to_string(), &sel.chosen_at_1));
            }
            for (what, chosen) in rows {
                write!(f, "\n{what:<42}")?;
                for c in chosen {
                    write!(f, " {c:>6.3}")?;
                }
            }
            writeln!(f)?;
        }
        if let Some(q) = &self.queries {
            let [q1, median, q3] = q.quartiles;
            writeln!(
                f,
                "\ncomparisons asked (labels.sqlite): {}, the oracle's gap |d(left) - d(right)|\n  \
                 quartiles {q1:.3} / {median:.3} / {q3:.3}; near ties (gap under {:.3}, 5 % of \
                 the start's distance to the goal): {} ({:.1} %)",
                q.comparisons,
                q.tie_gap,
                q.near_ties,
                100.0 * q.near_ties as f64 / q.comparisons as f64
            )?;
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use huge_envs::kitchen::{Kitchen, KitchenParams, MICROWAVE, OBS_DIM, SLIDE};
    use huge_protocol::EpisodeKind;

    /// A kitchen trajectory through the given (slide, microwave) joint values, commanded to
    /// `goal` (slide, microwave); the hinge stays shut.
    fn kitchen_trajectory(
        kind: EpisodeKind,
        episode: u64,
        joints: &[(f32, f32)],
        goal: (f32, f32),
    ) -> Trajectory {
        let state = |(slide, microwave): (f32, f32)| {
            let mut s = [0.0; OBS_DIM];
            s[SLIDE] = slide;
            s[MICROWAVE] = microwave;
            s
        };
        let mut t = Trajectory::with_capacity(OBS_DIM, 1, OBS_DIM, joints.len());
        t.kind = kind;
        t.episode = episode;
        t.commanded_goal.copy_from_slice(&state(goal));
        for (i, &j) in joints.iter().enumerate() {
            t.states.extend_from_slice(&state(j));
            if i > 0 {
                t.actions.push(0.0);
            }
        }
        t
    }

    #[test]
    fn inspection_counts_sub_tasks_solved_by_states_and_commanded_goals_and_goals_followed() {
        let env = Kitchen::new(KitchenParams::default()).unwrap();
        let (open_slide, open_microwave) = (0.37, -0.75);
        let mut eval = kitchen_trajectory(
            EpisodeKind::Eval,
            4,
            &[(0.0, 0.0), (open_slide, 0.0)],
            (0.0, 0.0),
        );
        eval.commanded_goal.copy_from_slice(env.final_goal());
        let trajectories = [
            // Random: nothing opened; its goal (a state it visited) none either.
            kitchen_trajectory(
                EpisodeKind::Random,
                0,
                &[(0.0, 0.0), (0.1, 0.0)],
                (0.1, 0.0),
            ),
            // Commanded to a visited state with both open; opens the slide, then the
            // microwave, then shuts the slide again: best state 2 of 3, last state 0 of 3.
            kitchen_trajectory(
                EpisodeKind::Explore,
                1,
                &[
                    (0.0, 0.0),
                    (open_slide, 0.0),
                    (open_slide, open_microwave),
                    (0.0, open_microwave),
                ],
                (open_slide, open_microwave),
            ),
            // Commanded there too; opens only the slide.
            kitchen_trajectory(
                EpisodeKind::Explore,
                2,
                &[(0.0, 0.0), (open_slide, 0.0)],
                (open_slide, open_microwave),
            ),
            // Commanded to a state that is not in the buffer.
            kitchen_trajectory(
                EpisodeKind::Explore,
                3,
                &[(0.0, 0.0), (0.2, 0.0)],
                (0.2, -0.1),
            ),
            // An evaluation, commanded to the task's goal (all 3); opens the slide.
            eval,
        ];
        let r = inspect(&env, &trajectories.iter().collect::<Vec<_>>());
        assert_eq!(r.trajectories, 5);
        assert_eq!(r.steps, 1 + 3 + 1 + 1 + 1);
        assert_eq!(r.episodes, (0, 4));
        assert_eq!(r.kinds, [1, 3, 1]);
        assert_eq!(r.best_state, vec![2, 2, 1, 0]);
        assert_eq!(r.last_state, vec![3, 2, 0, 0]);
        assert_eq!(r.commanded_goal, vec![1, 0, 2, 1]);
        assert_eq!(r.commanded_unknown, 1);
        // Episode 1 got as far as its commanded goal (2 of 3), episode 2 a task short of it,
        // the evaluation two short.
        assert_eq!(r.followed, vec![1, 0, 1, 0]);
        // The closest state to the task's goal is one with both doors open (episode 1, step 2).
        assert_eq!((r.closest.1, r.closest.2), (1, 2));
        let text = r.to_string();
        let row = text
            .lines()
            .find_map(|l| l.strip_prefix("    of those, best state solved as many"))
            .unwrap_or_else(|| panic!("{text}"));
        assert_eq!(
            row.split_whitespace().collect::<Vec<_>>(),
            ["1", "0", "1", "0"],
            "{text}"
        );
    }

    #[test]
    fn query_gaps_are_the_oracles_distance_gaps_with_near_ties_under_5_percent_of_the_start() {
        // Gaps 0.01, 0.05, 0.1, 0.2, 0.4, 0.8, 1.0, 1.5 (in either order of the pair).
        let pairs = [
            (1.0, 1.01),
            (0.55, 0.5),
            (0.3, 0.4),
            (1.2, 1.0),
            (0.1, 0.5),
            (1.6, 0.8),
            (0.0, 1.0),
            (1.5, 0.0),
        ];
        let q = query_gaps(&pairs, 1.6).unwrap();
        assert_eq!(q.comparisons, 8);
        let [q1, median, q3] = q.quartiles;
        assert!((q1 - 0.05).abs() < 1e-6, "{q:?}");
        assert!((median - 0.2).abs() < 1e-6, "{q:?}");
        assert!((q3 - 0.8).abs() < 1e-6, "{q:?}");
        assert!((q.tie_gap - 0.08).abs() < 1e-6);
        assert_eq!(q.near_ties, 2, "0.01 and 0.05 are under 0.08");
        assert_eq!(query_gaps(&[], 1.6), None);
    }

    #[test]
    fn frontier_selection_replays_the_workers_draw_at_the_runs_temperature_and_at_1() {
        // Two trajectories: one with a state solving nothing (score 0) and one solving a
        // sub-task (score 1); the other with one state solving nothing. A draw picks a
        // trajectory, then a state: a candidate solves a sub-task with probability 1/4.
        let pool = vec![vec![(0, 0.0), (1, 1.0)], vec![(0, 0.0)]];
        let sel = frontier_selection(&pool, 2, 100, 0.05);
        assert_eq!(sel.trajectories, 2);
        assert_eq!(sel.candidates, vec![2, 1, 0]);
        assert_eq!(sel.mean_score[..2], [0.0, 1.0]);
        assert!(sel.mean_score[2].is_nan());
        for chosen in [&sel.chosen, &sel.chosen_at_1] {
            assert!(
                (chosen.iter().sum::<f64>() - 1.0).abs() < 1e-9,
                "{chosen:?}"
            );
            assert_eq!(chosen[2], 0.0);
        }
        // Sharp: whenever one of the ~25 drawn candidates solves a sub-task, it is chosen.
        assert!(sel.chosen[1] > 0.99, "{:?}", sel.chosen);
        // At temperature 1: about 25 e / (25 e + 75) = 0.475.
        assert!(
            (sel.chosen_at_1[1] - 0.475).abs() < 0.03,
            "{:?}",
            sel.chosen_at_1
        );

        let mut report = inspect(&Kitchen::new(KitchenParams::default()).unwrap(), &[]);
        report.frontier = Some(sel);
        let text = report.to_string();
        let row = |prefix: &str| {
            text.lines()
                .find_map(|l| l.strip_prefix(prefix))
                .unwrap_or_else(|| panic!("no row {prefix:?} in {text}"))
                .split_whitespace()
                .count()
        };
        assert_eq!(row("  candidate states"), 3);
        assert_eq!(row("  chosen, temperature 0.05"), 3);
        assert_eq!(row("  chosen, temperature 1"), 3);
    }
}
