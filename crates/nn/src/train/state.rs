//! Resuming: the state written after every epoch and the check that a resumed run has the
//! same configuration.

use std::path::Path;

use serde::{Deserialize, Serialize};

use super::{EpochLog, TrainConfig};
use crate::error::NnError;

/// Options of a training call that are not part of the run's identity (not in `config.json`).
#[derive(Clone, Debug, Default, PartialEq, Eq)]
pub struct TrainOptions {
    /// Continue the run in `out` after its last completed epoch (from `train_state.json`,
    /// `last.safetensors` and `last.optim.bpk`). The configuration must equal the run's except
    /// for `epochs`; the resumed run reaches the same weights as an uninterrupted one.
    pub resume: bool,
}

/// Everything besides the weights that continuing a run needs (`train_state.json`). Written
/// last after every epoch, so it only ever names completed epochs; the checksums tie it to the
/// `last.*` files of the same epoch.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub(super) struct TrainState {
    pub(super) config: TrainConfig,
    pub(super) epochs_done: usize,
    /// The learning rate of the next epoch.
    pub(super) next_lr: f64,
    pub(super) best_epoch: Option<usize>,
    pub(super) best_val_rne: Option<f64>,
    pub(super) logs: Vec<EpochLog>,
    pub(super) weights_checksum: u64,
    pub(super) optimizer_checksum: u64,
}

impl TrainState {
    /// The state to resume from (`options.resume`), checked against `cfg`; `None` for a fresh
    /// run, whose stale state file (if any) is removed so that a later resume cannot pick it up.
    pub(super) fn for_run(out: &Path, cfg: &TrainConfig, options: &TrainOptions) -> Result<Option<Self>, NnError> {
        let path = out.join(STATE_FILE);
        if !options.resume {
            let _ = std::fs::remove_file(&path);
            return Ok(None);
        }
        let text = std::fs::read_to_string(&path).map_err(|source| NnError::Io {
            path: path.clone(),
            source,
        })?;
        let state: TrainState = serde_json::from_str(&text)?;
        if let Some(diff) = config_difference(&state.config, cfg)? {
            return Err(NnError::Resume(format!("{}: {diff}", out.display())));
        }
        Ok(Some(state))
    }
}

pub(super) const STATE_FILE: &str = "train_state.json";
pub(super) const LAST_WEIGHTS: &str = "last.safetensors";
pub(super) const LAST_OPTIMIZER: &str = "last.optim.bpk";

/// The first field (in `config.json` order) where `new` differs from the run's `old`
/// configuration, ignoring `epochs`.
pub(super) fn config_difference(old: &TrainConfig, new: &TrainConfig) -> Result<Option<String>, NnError> {
    let (a, b) = (serde_json::to_value(old)?, serde_json::to_value(new)?);
    let (Some(a), Some(b)) = (a.as_object(), b.as_object()) else {
        return Ok(None);
    };
    for (key, va) in a {
        if key == "epochs" {
            continue;
        }
        let vb = b.get(key).unwrap_or(&serde_json::Value::Null);
        if va != vb {
            return Ok(Some(format!(
                "`{key}` differs: the run has {va}, the new configuration {vb}"
            )));
        }
    }
    Ok(None)
}
