//! `huge demos CONFIG --out FILE`: demonstrations by the benchmark's scripted demonstrator
//! (`Env::demonstrate`), from the task's start, toward the task's goal, each ended at the goal
//! as an evaluation episode is. The file is the replay buffer's format, which the BC
//! baselines read (`run.demos`); demonstrations recorded some other way can be written in it
//! too (see `huge_learn::replay_file`).

use anyhow::{bail, Result};
use huge_config::RunConfig;
use huge_learn::gcsl::ReplayBuffer;
use huge_protocol::EpisodeKind;
use huge_rollout::{EvalStart, RolloutWorker};
use std::path::Path;

/// What the demonstrations reached.
#[derive(Clone, Debug)]
pub struct DemoReport {
    pub env: &'static str,
    pub episodes: usize,
    pub steps: usize,
    pub successes: usize,
}

/// Runs `episodes` demonstrations of `config`'s benchmark and writes them to `out`; refuses a
/// benchmark without a demonstrator, and an `out` that exists.
pub fn write_demos(
    config: &RunConfig,
    episodes: usize,
    seed: u64,
    drawn_starts: bool,
    out: &Path,
) -> Result<DemoReport> {
    if episodes == 0 {
        bail!("--episodes 0: expected at least 1");
    }
    if out.exists() {
        bail!(
            "{}: exists; demonstrations are never written over",
            out.display()
        );
    }
    let demonstrator = config.env.build();
    let guard = huge_learn::init_torch(seed, config.runtime.torch_threads);
    let mut worker = RolloutWorker::new(0, config, seed);
    drop(guard);
    let env = worker.spec().name;
    let mut probe = vec![0.0f32; worker.spec().action_space.stored_dim()];
    let start = vec![0.0f32; worker.spec().obs_dim];
    if !demonstrator.demonstrate(&start, demonstrator.final_goal(), &mut probe) {
        bail!(
            "{env} has no scripted demonstrator; record demonstrations another \
             way and write them in the replay file format"
        );
    }
    let starts = if drawn_starts {
        EvalStart::Drawn
    } else {
        EvalStart::Task
    };
    let mut buffer = ReplayBuffer::new(episodes);
    let mut report = DemoReport {
        env,
        episodes,
        steps: 0,
        successes: 0,
    };
    for episode in 0..episodes {
        let mut t = worker.eval_episode_scripted(starts, |obs, goal, action| {
            demonstrator.demonstrate(obs, goal, action);
        });
        report.steps += t.len();
        report.successes += (worker.score(&t).success >= 1.0) as usize;
        t.kind = EpisodeKind::Explore;
        t.episode = episode as u64;
        buffer.push(t);
    }
    if let Some(dir) = out.parent().filter(|d| !d.as_os_str().is_empty()) {
        std::fs::create_dir_all(dir)?;
    }
    huge_learn::replay_file::save_replay(&buffer, out)?;
    Ok(report)
}
