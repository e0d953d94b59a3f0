//! The learner's replay buffer on disk, so that a restarted learner resumes with the data its
//! earlier incarnation had (at most one checkpoint interval lost) instead of an empty buffer.
//!
//! A safetensors file (like the weight checkpoints; PyTorch's `safetensors.torch.load_file`
//! reads it): `dims` (obs, action, goal), per trajectory `lengths` and `meta` (worker,
//! episode, kind, policy version, selector version), and the concatenated `states`,
//! `actions` and `goals`. Written durably, the previous file kept ([`crate::durable`]): a
//! crash never leaves half a file, and a damaged one falls back to the one before.

use crate::gcsl::ReplayBuffer;
use anyhow::{bail, Context, Result};
use huge_protocol::{EpisodeKind, Trajectory};
use std::path::Path;
use tch::Tensor;

const META: usize = 5;

/// Writes every trajectory of `buffer` to `path`. An empty buffer writes nothing.
pub fn save_replay(buffer: &ReplayBuffer, path: &Path) -> Result<()> {
    let Some(first) = buffer.iter().next() else {
        return Ok(());
    };
    let (obs_dim, action_dim, goal_dim) =
        (first.obs_dim, first.action_dim, first.commanded_goal.len());
    let n = buffer.len();
    let (mut lengths, mut meta) = (Vec::with_capacity(n), Vec::with_capacity(n * META));
    let mut states = Vec::with_capacity((buffer.steps() + n) * obs_dim);
    let mut actions = Vec::with_capacity(buffer.steps() * action_dim);
    let mut goals = Vec::with_capacity(n * goal_dim);
    for t in buffer.iter() {
        lengths.push(t.len() as i64);
        meta.extend_from_slice(&[
            t.worker as i64,
            t.episode as i64,
            t.kind as u8 as i64,
            t.policy_version as i64,
            t.selector_version as i64,
        ]);
        states.extend_from_slice(&t.states);
        actions.extend_from_slice(&t.actions);
        goals.extend_from_slice(&t.commanded_goal);
    }
    let dims = [obs_dim as i64, action_dim as i64, goal_dim as i64];
    let tensors = [
        ("dims", Tensor::from_slice(&dims)),
        ("lengths", Tensor::from_slice(&lengths)),
        ("meta", Tensor::from_slice(&meta)),
        ("states", Tensor::from_slice(&states)),
        ("actions", Tensor::from_slice(&actions)),
        ("goals", Tensor::from_slice(&goals)),
    ];
    crate::durable::write_durably(path, |tmp| {
        Tensor::write_safetensors(&tensors, tmp)
            .with_context(|| format!("writing the replay buffer to {}", tmp.display()))
    })
}

/// Reads demonstrations: a file in [`save_replay`]'s format (what `huge demos` writes), every
/// trajectory of it. Refuses one whose dimensions are not the run's, and an empty one.
pub fn load_demos(
    path: &Path,
    obs_dim: usize,
    action_dim: usize,
    goal_dim: usize,
) -> Result<Vec<Trajectory>> {
    const MOST_DEMOS: usize = 10_000;
    let buffer = read_replay(path, MOST_DEMOS, obs_dim, action_dim, goal_dim)
        .with_context(|| format!("reading the demonstrations (run.demos) {}", path.display()))?;
    if buffer.is_empty() {
        bail!("run.demos {}: no demonstration in it", path.display());
    }
    Ok(buffer.iter().cloned().collect())
}

/// Reads a file [`save_replay`] wrote into a buffer of `capacity` (the newest trajectories
/// kept if the file holds more); a damaged one falls back to the previous file. Refuses a
/// file whose dimensions are not the run's.
pub fn load_replay(
    path: &Path,
    capacity: usize,
    obs_dim: usize,
    action_dim: usize,
    goal_dim: usize,
) -> Result<ReplayBuffer> {
    crate::durable::read_with_fallback(path, |p| {
        read_replay(p, capacity, obs_dim, action_dim, goal_dim)
    })
}

fn read_replay(
    path: &Path,
    capacity: usize,
    obs_dim: usize,
    action_dim: usize,
    goal_dim: usize,
) -> Result<ReplayBuffer> {
    let file = format!("replay buffer {}", path.display());
    let tensors = Tensor::read_safetensors(path).with_context(|| file.clone())?;
    fn get<T: tch::kind::Element + Copy>(
        tensors: &[(String, Tensor)],
        name: &str,
        what: &str,
    ) -> Result<Vec<T>> {
        let (_, t) = tensors
            .iter()
            .find(|(n, _)| n == name)
            .with_context(|| format!("{what}: no tensor {name}"))?;
        Vec::<T>::try_from(t).with_context(|| format!("{what}: tensor {name}"))
    }
    let get_i64 = |name: &str| get::<i64>(&tensors, name, &file);
    let get_f32 = |name: &str| get::<f32>(&tensors, name, &file);
    let dims = get_i64("dims")?;
    let want = [obs_dim as i64, action_dim as i64, goal_dim as i64];
    if dims != want {
        bail!("{file}: dimensions (obs, action, goal) {dims:?}, this run has {want:?}");
    }
    let (lengths, meta) = (get_i64("lengths")?, get_i64("meta")?);
    let (states, actions, goals) = (get_f32("states")?, get_f32("actions")?, get_f32("goals")?);
    let steps: usize = lengths.iter().map(|&l| l.max(0) as usize).sum();
    let n = lengths.len();
    if lengths.iter().any(|&l| l < 1)
        || meta.len() != n * META
        || states.len() != (steps + n) * obs_dim
        || actions.len() != steps * action_dim
        || goals.len() != n * goal_dim
    {
        bail!("{file}: the arrays do not agree with {n} trajectories of {steps} steps");
    }
    let mut buffer = ReplayBuffer::new(capacity);
    let (mut s, mut a) = (0, 0);
    for (i, &len) in lengths.iter().enumerate() {
        let len = len as usize;
        let m = &meta[i * META..(i + 1) * META];
        let kind = u8::try_from(m[2])
            .map_err(|e| e.to_string())
            .and_then(EpisodeKind::try_from)
            .map_err(|e| anyhow::anyhow!("{file}: trajectory {i}: {e}"))?;
        let mut t = Trajectory::with_capacity(obs_dim, action_dim, goal_dim, len);
        t.worker = m[0] as u32;
        t.episode = m[1] as u64;
        t.kind = kind;
        t.policy_version = m[3] as u64;
        t.selector_version = m[4] as u64;
        t.commanded_goal
            .copy_from_slice(&goals[i * goal_dim..(i + 1) * goal_dim]);
        t.states
            .extend_from_slice(&states[s..s + (len + 1) * obs_dim]);
        t.actions
            .extend_from_slice(&actions[a..a + len * action_dim]);
        s += (len + 1) * obs_dim;
        a += len * action_dim;
        buffer.push(t);
    }
    Ok(buffer)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn trajectory(len: usize, episode: u64, kind: EpisodeKind) -> Trajectory {
        let mut t = Trajectory::with_capacity(3, 2, 2, len);
        t.worker = 1;
        t.episode = episode;
        t.kind = kind;
        t.policy_version = 100 + episode;
        t.selector_version = 7;
        t.commanded_goal = vec![0.5, -(episode as f32)];
        for i in 0..=len {
            t.states
                .extend_from_slice(&[i as f32, episode as f32, 0.25 * i as f32]);
        }
        for i in 0..len {
            t.actions.extend_from_slice(&[i as f32, -(i as f32)]);
        }
        t
    }

    #[test]
    fn a_saved_replay_buffer_loads_back_the_same_trajectories_in_order() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("replay.safetensors");
        let mut buffer = ReplayBuffer::new(10);
        buffer.push(trajectory(4, 1, EpisodeKind::Random));
        buffer.push(trajectory(1, 2, EpisodeKind::Explore));
        buffer.push(trajectory(7, 3, EpisodeKind::Eval));
        save_replay(&buffer, &path).unwrap();
        let back = load_replay(&path, 10, 3, 2, 2).unwrap();
        assert_eq!(back.len(), 3);
        assert_eq!(back.steps(), 12);
        assert!(buffer.iter().eq(back.iter()), "the trajectories differ");
        assert!(!path.with_extension("partial.safetensors").exists());
    }

    #[test]
    fn a_smaller_buffer_keeps_the_newest_trajectories_of_the_file() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("replay.safetensors");
        let mut buffer = ReplayBuffer::new(10);
        (1..=5).for_each(|e| buffer.push(trajectory(2, e, EpisodeKind::Explore)));
        save_replay(&buffer, &path).unwrap();
        let back = load_replay(&path, 2, 3, 2, 2).unwrap();
        let episodes: Vec<u64> = back.iter().map(|t| t.episode).collect();
        assert_eq!(episodes, [4, 5]);
    }

    #[test]
    fn a_replay_file_of_other_dimensions_is_refused_with_its_name() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("replay.safetensors");
        let mut buffer = ReplayBuffer::new(10);
        buffer.push(trajectory(2, 1, EpisodeKind::Explore));
        save_replay(&buffer, &path).unwrap();
        let err = load_replay(&path, 10, 4, 2, 2).err().unwrap().to_string();
        assert!(
            err.contains("replay.safetensors") && err.contains("[3, 2, 2]"),
            "{err}"
        );
    }

    #[test]
    fn a_corrupt_replay_file_falls_back_to_the_previous_one() {
        // Regression: a damaged replay file was fatal to the learner at every restart.
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("replay.safetensors");
        let mut buffer = ReplayBuffer::new(10);
        buffer.push(trajectory(2, 1, EpisodeKind::Explore));
        save_replay(&buffer, &path).unwrap();
        buffer.push(trajectory(3, 2, EpisodeKind::Explore));
        save_replay(&buffer, &path).unwrap();
        let bytes = std::fs::read(&path).unwrap();
        std::fs::write(&path, &bytes[..bytes.len() / 2]).unwrap();
        let back = load_replay(&path, 10, 3, 2, 2).unwrap();
        assert_eq!(back.len(), 1, "the previous file, of one trajectory");
    }

    #[test]
    fn an_empty_buffer_writes_no_file() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("replay.safetensors");
        save_replay(&ReplayBuffer::new(10), &path).unwrap();
        assert!(!path.exists());
    }
}
