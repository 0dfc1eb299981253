//! Checkpoints (burn's SafetensorsStore, written atomically) and JSON side files.

use std::io::Write;
use std::path::Path;

use burn::module::Module;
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

pub fn write_json<T: Serialize>(path: &Path, value: &T) -> Result<(), NnError> {
    let text = serde_json::to_string_pretty(value)?;
    std::fs::write(path, text).map_err(|source| NnError::Io {
        path: path.to_owned(),
        source,
    })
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
