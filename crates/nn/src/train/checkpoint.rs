//! Checkpoints (burn's SafetensorsStore, written atomically), optimiser state and JSON / CSV side
//! files.

use std::io::Write;
use std::path::Path;

use burn::module::Module;
use burn::optim::ModuleOptimizer;
use burn::store::{ModuleSnapshot, SafetensorsStore};
use serde::Serialize;

use crate::error::NnError;
use crate::model::Network;

/// Saves the module's parameters and batch-norm statistics; writes a temporary file beside the
/// target and renames it, so a killed run never leaves a half-written checkpoint.
pub fn save(net: &Network, path: &Path) -> Result<(), NnError> {
    let tmp = path.with_extension("safetensors.tmp");
    let mut store = SafetensorsStore::from_file(&tmp).overwrite(true);
    // `valid()` folds pending batch-norm running-statistic updates into the stored values
    // (reading the module directly would save the statistics one update behind).
    net.valid().save_into(&mut store).map_err(|e| NnError::Checkpoint {
        path: tmp.clone(),
        message: e.to_string(),
    })?;
    std::fs::rename(&tmp, path).map_err(|source| NnError::Io {
        path: path.to_owned(),
        source,
    })
}

/// Loads parameters saved by [`save`] into a network of the same configuration.
pub fn load(net: &mut Network, path: &Path) -> Result<(), NnError> {
    if !path.is_file() {
        return Err(NnError::Checkpoint {
            path: path.to_owned(),
            message: "no such checkpoint".into(),
        });
    }
    let mut store = SafetensorsStore::from_file(path);
    let result = net.load_from(&mut store).map_err(|e| NnError::Checkpoint {
        path: path.to_owned(),
        message: e.to_string(),
    })?;
    tracing::debug!(
        applied = result.applied.len(),
        skipped = result.skipped.len(),
        unused = result.unused.len(),
        "checkpoint loaded"
    );
    if !result.errors.is_empty() || !result.missing.is_empty() {
        return Err(NnError::Checkpoint {
            path: path.to_owned(),
            message: format!("{} errors, missing {:?}", result.errors.len(), result.missing),
        });
    }
    Ok(())
}

/// Writes `bytes` to `path` atomically (temporary file, fsync, rename).
pub fn write_bytes(path: &Path, bytes: &[u8]) -> Result<(), NnError> {
    cmflow_vod::write_atomic(path, bytes).map_err(|e| NnError::Checkpoint {
        path: path.to_owned(),
        message: e.to_string(),
    })
}

pub fn read_bytes(path: &Path) -> Result<Vec<u8>, NnError> {
    std::fs::read(path).map_err(|source| NnError::Io {
        path: path.to_owned(),
        source,
    })
}

/// Pretty JSON, written atomically.
pub fn write_json<T: Serialize>(path: &Path, value: &T) -> Result<(), NnError> {
    let text = serde_json::to_string_pretty(value)?;
    write_bytes(path, text.as_bytes())
}

/// Saves burn's optimiser state (Adam moments and step counts, keyed by parameter id; see
/// `StableParamIds` in the model) atomically. Returns the bytes' checksum.
pub fn save_optimizer(optim: &ModuleOptimizer, path: &Path) -> Result<u64, NnError> {
    let bytes = optim.into_bytes().map_err(|e| NnError::Checkpoint {
        path: path.to_owned(),
        message: format!("optimizer state: {e:?}"),
    })?;
    write_bytes(path, &bytes)?;
    Ok(fnv1a(&bytes))
}

/// Loads optimiser state saved by [`save_optimizer`] into `optim`, checking its checksum.
pub fn load_optimizer(optim: ModuleOptimizer, path: &Path, checksum: u64) -> Result<ModuleOptimizer, NnError> {
    let bytes = read_bytes(path)?;
    if fnv1a(&bytes) != checksum {
        return Err(NnError::Checkpoint {
            path: path.to_owned(),
            message: "optimizer state does not match train_state.json (interrupted while saving?)".into(),
        });
    }
    optim
        .from_bytes(burn::tensor::Bytes::from_bytes_vec(bytes))
        .map_err(|e| NnError::Checkpoint {
            path: path.to_owned(),
            message: format!("optimizer state: {e:?}"),
        })
}

/// FNV-1a, 64 bit: ties the side files of a resumable checkpoint together.
pub fn fnv1a(bytes: &[u8]) -> u64 {
    bytes.iter().fold(0xcbf2_9ce4_8422_2325u64, |h, &b| {
        (h ^ u64::from(b)).wrapping_mul(0x0000_0100_0000_01b3)
    })
}

/// The checksum of a file.
pub fn file_checksum(path: &Path) -> Result<u64, NnError> {
    Ok(fnv1a(&read_bytes(path)?))
}

/// One JSON line per item, the whole file rewritten atomically.
pub fn write_jsonl<T: Serialize>(path: &Path, items: &[T]) -> Result<(), NnError> {
    let mut text = String::new();
    for item in items {
        text.push_str(&serde_json::to_string(item)?);
        text.push('\n');
    }
    write_bytes(path, text.as_bytes())
}

/// Reads a [`write_jsonl`] file: one item per non-empty line; a bad line is named by number.
pub fn read_jsonl<T: serde::de::DeserializeOwned>(path: &Path) -> Result<Vec<T>, NnError> {
    let text = std::fs::read_to_string(path).map_err(|source| NnError::Io {
        path: path.to_owned(),
        source,
    })?;
    text.lines()
        .enumerate()
        .filter(|(_, l)| !l.trim().is_empty())
        .map(|(i, l)| {
            serde_json::from_str(l).map_err(|e| NnError::Checkpoint {
                path: path.to_owned(),
                message: format!("line {}: {e}", i + 1),
            })
        })
        .collect()
}

pub fn append_jsonl<T: Serialize>(path: &Path, value: &T) -> Result<(), NnError> {
    let line = serde_json::to_string(value)?;
    let mut f = std::fs::OpenOptions::new()
        .create(true)
        .append(true)
        .open(path)
        .map_err(|source| NnError::Io {
            path: path.to_owned(),
            source,
        })?;
    writeln!(f, "{line}").map_err(|source| NnError::Io {
        path: path.to_owned(),
        source,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::model::{ForwardOptions, ModelConfig, ModelKind, SizePreset};
    use burn::optim::{AdamConfig, GradientsParams};
    use burn::prelude::*;

    #[test]
    fn save_load_gives_identical_outputs() {
        let ad = Device::flex().autodiff();
        let cfg = ModelConfig::new(ModelKind::Cmflow, SizePreset::Small);
        let mut net = cfg.init(1, &ad);
        // One step so that weights and batch-norm statistics differ from any fresh init.
        let x = crate::model::tests::random_input(4, 2, 30, 30, &cfg, &ad);
        let out = net.forward(&cfg, &x, &ForwardOptions::default());
        let grads = GradientsParams::from_grads(out.flow.square().mean().backward(), &net);
        net = AdamConfig::new().init().step(1e-2, net, grads);
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("m.safetensors");
        save(&net, &path).unwrap();
        save(&net, &path).unwrap(); // overwriting works
        let plain = Device::flex();
        let mut other = cfg.init(99, &plain);
        load(&mut other, &path).unwrap();
        let xp = crate::model::tests::random_input(5, 1, 40, 33, &cfg, &plain);
        let a = net
            .valid()
            .forward(&cfg, &xp, &ForwardOptions::default())
            .flow
            .into_data();
        let b = other
            .valid()
            .forward(&cfg, &xp, &ForwardOptions::default())
            .flow
            .into_data();
        assert_eq!(a.try_to_vec::<f32>().unwrap(), b.try_to_vec::<f32>().unwrap());
        assert!(load(&mut other, &dir.path().join("missing.safetensors")).is_err());
    }
}
