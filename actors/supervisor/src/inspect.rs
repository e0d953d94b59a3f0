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
}

/// Reads `RUN_DIR/config.toml` and `RUN_DIR/checkpoints/replay.safetensors` and inspects
/// the buffer with the run's environment.
pub fn inspect_run(run_dir: &Path) -> Result<ReplayInspection> {
    let config = crate::run_dir::read_run_config(run_dir, &[])?;
    let replay = run_dir.join("checkpoints").join("replay.safetensors");
    if !replay.exists() {
        bail!(
            "{}: no replay buffer yet (the learner of a multi-process run saves it every \
             pipeline.checkpoint_every_s; a --lockstep run does not save one)",
            replay.display()
        );
    }
    let env = config.env.build();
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
    Ok(inspect(env.as_ref(), &trajectories))
}

/// Inspects trajectories of `env` (oldest first).
pub fn inspect(env: &dyn Env, trajectories: &[&Trajectory]) -> ReplayInspection {
    let spec = env.spec();
    let n = spec.num_subtasks;
    let final_goal = env.final_goal();
    let solved = |state: &[f32]| -> usize {
        ((env.success(state, final_goal) * n as f32).round().max(0.0) as usize).min(n)
    };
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
}
