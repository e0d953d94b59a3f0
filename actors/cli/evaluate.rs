//! `huge eval RUN_DIR`: evaluates a run's saved policy (`checkpoints/policy.safetensors`)
//! toward the task's goal, as the run's own evaluations do (greedy, `horizon` steps), or with
//! sampled steps (`--greedy-prob`), for as many episodes as asked.
//!
//! A run's evaluations are few per point (`eval.episodes`) and always greedy; this answers
//! "how good is the policy I have now", whether a policy that fails greedily solves the task
//! when it may sample, as its training episodes do, and (`--drawn-starts`, the robust
//! evaluation's starts) from which starts it fails.

use anyhow::{bail, Context, Result};
use huge_config::RunConfig;
use huge_rollout::{EvalStart, RolloutWorker};
use huge_runtime::run_dir::SolvedEvaluation;
use huge_runtime::RunDir;
use std::fmt;
use std::path::Path;

/// What the episodes ended with.
#[derive(Clone, Debug, PartialEq)]
pub struct Evaluation {
    pub env: &'static str,
    pub greedy_prob: f64,
    pub horizon: usize,
    pub num_subtasks: usize,
    /// `ended_with[k]`: episodes whose last state solved `k` of the task's sub-tasks.
    pub ended_with: Vec<usize>,
    /// The success measure (solved sub-tasks / `num_subtasks`) of each episode's last state.
    pub success: Vec<f32>,
    /// The oracle distance of each episode's last state to the task's goal.
    pub distance: Vec<f32>,
    /// The run's success threshold (`run.success_threshold`).
    pub success_threshold: f32,
    /// From starts drawn within this (`eval.robust_start_noise`), or `None`: the task's start.
    pub drawn_starts: Option<f32>,
    /// Each episode's first and last state.
    pub first_state: Vec<Vec<f32>>,
    pub last_state: Vec<Vec<f32>>,
}

/// Episodes below the success threshold listed by `huge eval`, at most.
const FAILURES_LISTED: usize = 10;

/// What `huge eval` evaluates, and how.
#[derive(Clone, Debug)]
pub struct EvalOptions<'a> {
    /// The weights of the latest evaluation that reached the success threshold
    /// ([`huge_runtime::run_dir::SOLVED_POLICY`]) instead of the learner's latest.
    pub solved: bool,
    /// `key=value` changes to the run's config (another goal, another start).
    pub overrides: &'a [String],
    pub episodes: usize,
    /// Probability that a step acts greedily, else it samples the policy.
    pub greedy_prob: f64,
    pub seed: u64,
    /// Start each episode where the run's robust evaluation does (`eval.robust_start_noise`).
    pub drawn_starts: bool,
    /// Where to write the first episode as `step-NNN.png` (the goal marked, this many screen
    /// pixels per render pixel) and `trajectory.csv`.
    pub frames: Option<(&'a Path, u32)>,
}

/// The evaluation that saved a run's solved policy, and the same evaluation run again.
#[derive(Clone, Debug)]
pub struct Replay {
    pub recorded: SolvedEvaluation,
    pub replayed: huge_rollout::Evaluation,
}

/// Repeats the evaluation that saved `run_dir`'s solved policy: its weights, its seed, its
/// episodes, the run's config. The same numbers come out unless the weights or the code
/// changed since.
pub fn replay_solved(run_dir: &Path) -> Result<Replay> {
    let run = RunDir::at(run_dir);
    let checkpoint = saved_policy(&run, true)?;
    let recorded = run.read_solved_evaluation()?;
    let config = run.read_config(&[])?;
    let mut worker = acting_with(&config, &checkpoint, 0)?;
    let replayed = worker.evaluate_seeded(
        recorded.seed,
        recorded.paper_episodes,
        recorded.robust_episodes,
    );
    Ok(Replay { recorded, replayed })
}

impl fmt::Display for Replay {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let (r, e) = (&self.recorded, &self.replayed);
        writeln!(
            f,
            "the evaluation that saved the solved policy (at {} episodes, seed {}):",
            r.episodes, r.seed
        )?;
        writeln!(
            f,
            "  paper's  ({:>2} episodes from the task's start): success {:.3} recorded, {:.3} replayed",
            r.paper_episodes, r.paper_success, e.paper.success
        )?;
        writeln!(
            f,
            "  robust   ({:>2} episodes from drawn starts):     success {:.3} recorded, {:.3} replayed",
            r.robust_episodes, r.robust_success, e.robust.success
        )
    }
}

/// The run's solved policy (`solved`) or the learner's latest, refused by name when absent.
fn saved_policy(run: &RunDir, solved: bool) -> Result<std::path::PathBuf> {
    let checkpoint = if solved {
        run.solved_policy()
    } else {
        run.checkpoint("policy")
    };
    if !checkpoint.exists() {
        if solved {
            bail!(
                "{}: no evaluation of this run has reached run.success_threshold",
                checkpoint.display()
            );
        }
        bail!(
            "{}: no policy saved yet (a run saves it every pipeline.checkpoint_every_s, a \
             --lockstep run at its end)",
            checkpoint.display()
        );
    }
    Ok(checkpoint)
}

/// A rollout worker of `config` acting with the weights of `checkpoint`.
fn acting_with(config: &RunConfig, checkpoint: &Path, seed: u64) -> Result<RolloutWorker> {
    let guard = huge_learn::init_torch(seed, config.runtime.torch_threads);
    let mut worker = RolloutWorker::new(0, config, seed);
    drop(guard);
    worker.load_policy_checkpoint(checkpoint)?;
    Ok(worker)
}

/// Runs the episodes `options` asks for with a policy saved in `run_dir`.
pub fn evaluate_run(run_dir: &Path, options: &EvalOptions<'_>) -> Result<Evaluation> {
    let EvalOptions {
        solved,
        overrides,
        episodes,
        greedy_prob,
        seed,
        drawn_starts,
        frames,
    } = *options;
    if !(0.0..=1.0).contains(&greedy_prob) {
        bail!("--greedy-prob {greedy_prob}: expected a probability in [0, 1]");
    }
    if episodes == 0 {
        bail!("--episodes 0: expected at least 1");
    }
    let run = RunDir::at(run_dir);
    let config = run.read_config(overrides)?;
    let checkpoint = saved_policy(&run, solved)?;
    let mut worker = acting_with(&config, &checkpoint, seed)?;
    let spec = worker.spec().clone();
    let n = spec.num_subtasks;
    let mut e = Evaluation {
        env: spec.name,
        greedy_prob,
        horizon: config.rollout.horizon,
        num_subtasks: n,
        ended_with: vec![0; n + 1],
        success: Vec::with_capacity(episodes),
        distance: Vec::with_capacity(episodes),
        success_threshold: config.run.success_threshold,
        drawn_starts: drawn_starts.then_some(config.eval.robust_start_noise),
        first_state: Vec::with_capacity(episodes),
        last_state: Vec::with_capacity(episodes),
    };
    let start = if drawn_starts {
        EvalStart::Drawn
    } else {
        EvalStart::Task
    };
    for episode in 0..episodes {
        let t = worker.eval_episode(start, greedy_prob);
        let env = worker.env();
        if let (0, Some((dir, scale))) = (episode, frames) {
            std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
            let mut image = huge_envs::Rgb64::default();
            // Beside the pictures, the numbers: each step's state, the action taken from it
            // and the oracle distance to the goal.
            let mut csv = String::from("step,distance,action,state\n");
            for step in 0..=t.len() {
                let state = t.state(step);
                env.render(state, Some(&t.commanded_goal), &mut image);
                let path = dir.join(format!("step-{step:03}.png"));
                image
                    .write_png(&path, scale)
                    .with_context(|| format!("writing {}", path.display()))?;
                let action = if step < t.len() { t.action(step) } else { &[] };
                let join = |v: &[f32]| {
                    v.iter()
                        .map(|x| x.to_string())
                        .collect::<Vec<_>>()
                        .join(" ")
                };
                let distance = env.oracle_distance(state, &t.commanded_goal);
                csv += &format!("{step},{distance},{},{}\n", join(action), join(state));
            }
            let path = dir.join("trajectory.csv");
            std::fs::write(&path, csv).with_context(|| format!("writing {}", path.display()))?;
        }
        e.first_state.push(t.state(0).to_vec());
        e.last_state.push(t.state(t.len()).to_vec());
        let score = worker.score(&t);
        let success = score.success as f32;
        e.success.push(success);
        e.distance.push(score.distance as f32);
        e.ended_with[((success * n as f32).round() as usize).min(n)] += 1;
    }
    Ok(e)
}

fn mean(v: &[f32]) -> f64 {
    v.iter().map(|&x| x as f64).sum::<f64>() / v.len().max(1) as f64
}

fn std(v: &[f32]) -> f64 {
    let m = mean(v);
    (v.iter().map(|&x| (x as f64 - m).powi(2)).sum::<f64>() / v.len().max(1) as f64).sqrt()
}

impl fmt::Display for Evaluation {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let acting = if self.greedy_prob >= 1.0 {
            "greedy, as the run's evaluations".to_string()
        } else {
            format!(
                "each step greedy with probability {}, else sampled",
                self.greedy_prob
            )
        };
        let from = match self.drawn_starts {
            Some(noise) => format!("from starts drawn within {noise} of the task's start"),
            None => "from the task's start".to_string(),
        };
        writeln!(
            f,
            "{}: {} episodes of {} steps {from} toward its goal ({acting})",
            self.env,
            self.success.len(),
            self.horizon
        )?;
        let header = format!("sub-tasks solved at the end (of {})", self.num_subtasks);
        write!(f, "{header:<36}")?;
        for k in 0..=self.num_subtasks {
            write!(f, " {k:>5}")?;
        }
        write!(f, "\n{:<36}", "  episodes")?;
        for c in &self.ended_with {
            write!(f, " {c:>5}")?;
        }
        let solved = self
            .success
            .iter()
            .filter(|&&s| s >= self.success_threshold)
            .count();
        writeln!(
            f,
            "\nsuccess {:.3} (mean), final distance {:.4} +- {:.4} (mean +- std); success >= {} in \
             {solved} of {}",
            mean(&self.success),
            mean(&self.distance),
            std(&self.distance),
            self.success_threshold,
            self.success.len()
        )?;
        let failed: Vec<usize> = (0..self.success.len())
            .filter(|&i| self.success[i] < self.success_threshold)
            .collect();
        if failed.is_empty() {
            return Ok(());
        }
        let shown = failed.len().min(FAILURES_LISTED);
        writeln!(
            f,
            "below {}{}: first state -> last state (distance to the goal)",
            self.success_threshold,
            if shown < failed.len() {
                format!(", the first {shown} of {}", failed.len())
            } else {
                String::new()
            }
        )?;
        let join = |v: &[f32]| {
            v.iter()
                .map(|x| format!("{x:.3}"))
                .collect::<Vec<_>>()
                .join(", ")
        };
        for &i in &failed[..shown] {
            writeln!(
                f,
                "  episode {i:>3}: ({}) -> ({}) ({:.4})",
                join(&self.first_state[i]),
                join(&self.last_state[i]),
                self.distance[i]
            )?;
        }
        Ok(())
    }
}
