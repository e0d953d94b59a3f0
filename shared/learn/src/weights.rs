//! Weight snapshots and checkpoints.
//!
//! A snapshot is every parameter of a [`VarStore`] flattened into one `f32` slice, in the
//! order of the parameters' names: two stores built by the same constructor agree on it, so
//! a learner's weights load into a rollout worker's copy without any metadata on the wire.
//! Checkpoints are safetensors files (loadable by PyTorch's `safetensors.torch.load_file`).

use anyhow::{bail, Context, Result};
use std::path::Path;
use tch::nn::VarStore;
use tch::Tensor;

fn sorted_variables(vs: &VarStore) -> Vec<(String, Tensor)> {
    let mut vars: Vec<_> = vs.variables().into_iter().collect();
    vars.sort_by(|a, b| a.0.cmp(&b.0));
    vars
}

/// Number of `f32` values in a snapshot of `vs`.
pub fn parameter_count(vs: &VarStore) -> usize {
    vs.variables().values().map(|t| t.numel()).sum()
}

/// Writes all parameters of `vs` into `out` (resized to fit), reusing its allocation.
pub fn flatten_into(vs: &VarStore, out: &mut Vec<f32>) {
    out.resize(parameter_count(vs), 0.0);
    let mut offset = 0;
    for (_, tensor) in sorted_variables(vs) {
        let n = tensor.numel();
        tensor
            .to_device(tch::Device::Cpu)
            .copy_data(&mut out[offset..offset + n], n);
        offset += n;
    }
}

pub fn flatten(vs: &VarStore) -> Vec<f32> {
    let mut out = Vec::new();
    flatten_into(vs, &mut out);
    out
}

/// Overwrites the parameters of `vs` with a snapshot taken from a store of the same shape.
pub fn load_flat(vs: &mut VarStore, flat: &[f32]) -> Result<()> {
    let expected = parameter_count(vs);
    if flat.len() != expected {
        bail!("weight snapshot has {} values, this network has {expected}: was it made for another network shape?", flat.len());
    }
    let mut offset = 0;
    tch::no_grad(|| {
        for (_, mut tensor) in sorted_variables(vs) {
            let n = tensor.numel();
            let src = Tensor::from_slice(&flat[offset..offset + n]).view(tensor.size().as_slice());
            tensor.copy_(&src.to_device(tensor.device()));
            offset += n;
        }
    });
    Ok(())
}

/// Saves `vs` as safetensors, durably, keeping the previous checkpoint ([`crate::durable`]).
pub fn save_checkpoint(vs: &VarStore, path: &Path) -> Result<()> {
    crate::durable::write_durably(path, |tmp| {
        vs.save(tmp)
            .with_context(|| format!("writing checkpoint {}", tmp.display()))
    })
}

/// Loads a checkpoint [`save_checkpoint`] wrote; a damaged one falls back to the previous.
pub fn load_checkpoint(vs: &mut VarStore, path: &Path) -> Result<()> {
    crate::durable::read_with_fallback(path, |p| {
        vs.load(p)
            .with_context(|| format!("loading checkpoint {}", p.display()))
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::net::{Mlp, NetConfig};
    use tch::Device;

    fn store(seed: i64) -> VarStore {
        let vs = VarStore::new(Device::Cpu);
        crate::seeded_init(seed, || {
            Mlp::new(
                &vs.root(),
                2,
                3,
                &NetConfig {
                    hidden: vec![8, 8],
                    fourier: true,
                },
            )
        });
        vs
    }

    #[test]
    fn a_snapshot_loads_into_a_differently_initialised_twin() {
        let a = store(1);
        let mut b = store(2);
        assert_ne!(flatten(&a), flatten(&b));
        load_flat(&mut b, &flatten(&a)).unwrap();
        assert_eq!(flatten(&a), flatten(&b));
    }

    #[test]
    fn a_snapshot_of_the_wrong_size_is_refused_and_changes_nothing() {
        let mut b = store(2);
        let before = flatten(&b);
        let err = load_flat(&mut b, &[0.0; 3]).unwrap_err();
        assert!(err.to_string().contains("has 3 values"), "{err}");
        assert_eq!(flatten(&b), before);
    }

    #[test]
    fn a_checkpoint_round_trips_through_safetensors() {
        let dir = std::env::temp_dir().join(format!("huge-ckpt-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("policy.safetensors");
        let a = store(3);
        save_checkpoint(&a, &path).unwrap();
        let mut b = store(4);
        load_checkpoint(&mut b, &path).unwrap();
        assert_eq!(flatten(&a), flatten(&b));
        // The file is plain safetensors: an 8-byte little-endian header length, then JSON.
        let bytes = std::fs::read(&path).unwrap();
        let header_len = u64::from_le_bytes(bytes[..8].try_into().unwrap()) as usize;
        let header = std::str::from_utf8(&bytes[8..8 + header_len]).unwrap();
        assert!(header.contains("\"F32\""), "{header}");
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn a_corrupt_checkpoint_falls_back_to_the_previous_one() {
        // Regression: a checkpoint cut short (a crash, a full disk) was fatal at every restart.
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("policy.safetensors");
        let (older, newer) = (store(5), store(6));
        save_checkpoint(&older, &path).unwrap();
        save_checkpoint(&newer, &path).unwrap();
        let bytes = std::fs::read(&path).unwrap();
        std::fs::write(&path, &bytes[..bytes.len() / 2]).unwrap();
        let mut loaded = store(7);
        load_checkpoint(&mut loaded, &path).unwrap();
        assert_eq!(flatten(&loaded), flatten(&older));
    }
}
