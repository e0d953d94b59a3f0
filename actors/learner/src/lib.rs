//! The learner role: keeps the replay buffer, runs GCSL updates, publishes policy snapshots.
//!
//! [`process`] is its process in a pipeline run.

pub mod process;

use anyhow::Result;
use huge_config::RunConfig;
use huge_learn::gcsl::{GcslLearner, GcslSettings, ReplayBuffer};
use huge_learn::net::NetConfig;
use huge_learn::policy::{ActionKind, Policy};
use huge_learn::replay_file::{load_replay, save_replay};
use huge_learn::weights::{flatten_into, load_checkpoint, save_checkpoint};
use huge_protocol::{EpisodeKind, Model, Trajectory, WeightSnapshot};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use std::ops::Range;
use std::path::Path;

pub struct Learner {
    buffer: ReplayBuffer,
    gcsl: GcslLearner,
    rng: ChaCha8Rng,
    /// Bumped after every batch of updates; 0 = the initial weights.
    version: u64,
    pub trajectories_received: u64,
    /// Floats per stored action, for the replay file's check.
    action_dim: usize,
}

impl Learner {
    pub fn new(
        config: &RunConfig,
        obs_dim: usize,
        goal_range: Range<usize>,
        actions: &ActionKind,
        seed: u64,
    ) -> Result<Self> {
        let l = &config.learner;
        let policy = Policy::new(
            obs_dim,
            goal_range.len(),
            actions,
            l.action_mixture,
            &NetConfig {
                hidden: l.hidden.clone(),
                fourier: l.fourier,
            },
        );
        let settings = GcslSettings {
            learning_rate: l.learning_rate,
            batch_size: l.batch_size,
            max_grad_norm: l.max_grad_norm,
        };
        Ok(Learner {
            buffer: ReplayBuffer::new(l.replay_trajectories),
            gcsl: GcslLearner::new(policy, goal_range, settings)?,
            rng: ChaCha8Rng::seed_from_u64(seed),
            version: 0,
            trajectories_received: 0,
            action_dim: actions.stored_dim(),
        })
    }

    /// Training trajectories enter the replay buffer; evaluation ones are not training data.
    /// By value: the caller's copy (out of shared memory, or the lockstep rollout's) is the
    /// one the buffer keeps.
    pub fn on_trajectory(&mut self, trajectory: Trajectory) {
        self.trajectories_received += 1;
        if trajectory.kind != EpisodeKind::Eval {
            self.buffer.push(trajectory);
        }
    }

    /// BC's pretraining: the demonstrations join the replay buffer (they stay), then `updates`
    /// GCSL updates in chunks of at most `chunk`, `after_chunk(done)` called after each (a
    /// process beats there).
    pub fn learn_demonstrations(
        &mut self,
        demos: Vec<Trajectory>,
        updates: u64,
        chunk: u64,
        mut after_chunk: impl FnMut(u64) -> Result<()>,
    ) -> Result<()> {
        for demo in demos {
            self.on_trajectory(demo);
        }
        let mut done = 0;
        while done < updates {
            let n = (updates - done).min(chunk.max(1));
            self.train(n as usize);
            done += n;
            after_chunk(n)?;
        }
        Ok(())
    }

    /// Runs `n` GCSL updates; returns the mean loss (`None` before there is any data).
    pub fn train(&mut self, n: usize) -> Option<f32> {
        let mut sum = 0.0;
        let mut done = 0;
        for _ in 0..n {
            if let Some(loss) = self.gcsl.update(&self.buffer, &mut self.rng) {
                sum += loss;
                done += 1;
            }
        }
        if done == 0 {
            return None;
        }
        self.version += 1;
        Some(sum / done as f32)
    }

    pub fn version(&self) -> u64 {
        self.version
    }

    pub fn updates(&self) -> u64 {
        self.gcsl.updates
    }

    pub fn buffer(&self) -> &ReplayBuffer {
        &self.buffer
    }

    /// The current policy weights, written into `snapshot` (its allocation is reused).
    pub fn snapshot_into(&self, snapshot: &mut WeightSnapshot) {
        snapshot.model = Model::Policy;
        snapshot.version = self.version;
        flatten_into(self.gcsl.policy.vs(), &mut snapshot.weights);
    }

    pub fn snapshot(&self) -> WeightSnapshot {
        let mut s = WeightSnapshot {
            model: Model::Policy,
            version: 0,
            weights: Vec::new(),
        };
        self.snapshot_into(&mut s);
        s
    }

    pub fn save_checkpoint(&self, path: &Path) -> Result<()> {
        save_checkpoint(self.gcsl.policy.vs(), path)
    }

    /// Resumes from a checkpoint (a restarted learner; see [`Learner::load_replay`] for its data).
    pub fn load_checkpoint(&mut self, path: &Path) -> Result<()> {
        load_checkpoint(self.gcsl.policy.vs_mut(), path)
    }

    /// Writes the replay buffer (nothing while it is empty).
    pub fn save_replay(&self, path: &Path) -> Result<()> {
        save_replay(&self.buffer, path)
    }

    /// Replaces the replay buffer with the one saved at `path` (a restarted learner).
    pub fn load_replay(&mut self, path: &Path) -> Result<()> {
        let (obs_dim, goal_dim) = self.gcsl.policy.dims();
        self.buffer = load_replay(
            path,
            self.buffer.capacity(),
            obs_dim,
            self.action_dim,
            goal_dim,
        )?;
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    #[test]
    fn the_config_allows_exactly_the_mixture_sizes_the_policy_can_build() {
        // huge-config cannot see huge-learn (it sits below it), so it keeps its own copy.
        assert_eq!(
            huge_config::MAX_ACTION_MIXTURE,
            huge_learn::policy::MAX_MIXTURE_COMPONENTS
        );
    }
}
