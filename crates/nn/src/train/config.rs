//! The configuration of a training run (`config.json` beside its checkpoint).

use burn::prelude::*;
use cmflow_supervision::Compat;
use serde::{Deserialize, Serialize};

use crate::error::NnError;
use crate::loss::{CameraModel, DopplerCueConfig, LossWeights, Supervision};
use crate::model::{ModelConfig, ModelKind, SizePreset};

/// Which device trains.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum DeviceChoice {
    #[default]
    Cpu,
    /// burn's wgpu backend (needs the `gpu` feature).
    Gpu,
}

impl DeviceChoice {
    /// The plain (inference) device.
    pub fn device(self) -> Result<Device, NnError> {
        match self {
            DeviceChoice::Cpu => Ok(Device::flex()),
            DeviceChoice::Gpu => crate::gpu_device(),
        }
    }
}

/// Everything a training run depends on; written to `config.json` beside the checkpoint. Read
/// from `train --config` files and study plans, where an unknown key (a typo) is an error.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct TrainConfig {
    pub model: ModelKind,
    pub size: SizePreset,
    pub supervision: Supervision,
    pub compat: Compat,
    /// The most epochs; with `patience`, training may stop earlier.
    pub epochs: usize,
    /// Stop when validation RNE has not improved for this many epochs (the learning-rate
    /// schedule is unchanged); `None`: train all `epochs`. Not written when unset, so earlier
    /// configs compare equal.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub patience: Option<usize>,
    pub batch_size: usize,
    pub val_batch_size: usize,
    /// Points per cloud after resampling (train and validation).
    pub points: usize,
    pub lr: f64,
    pub lr_decay: f64,
    pub weight_decay: f32,
    pub seed: u64,
    /// Use at most this many training samples (the first ones of the manifest).
    pub max_train_samples: Option<usize>,
    /// Train on this fraction (0, 1] of the train split's clips: whole clips, in an order
    /// shuffled with `seed`, the first ⌈F · clips⌉ of it, so for one seed the subsets are
    /// nested (25 % ⊂ 50 % ⊂ 100 %). All clips when None.
    pub train_fraction: Option<f64>,
    /// Validate on a fixed seeded subset of this many val samples (all when None).
    pub max_val_samples: Option<usize>,
    /// CMFlow(T) mini-clip length (SPEC §2.5).
    pub clip_len: usize,
    pub loss_weights: LossWeights,
    /// The camera model of L_opt. `None` (the default; `[camera]` absent from a config file):
    /// the store's own, from its source log's calibration ([`CameraModel::of_store`]), or
    /// View-of-Delft's when that is not readable (a warning says so).
    pub camera: Option<CameraModel>,
    /// Train the unfactorised (direct) formulation (same function; for comparisons).
    pub direct: bool,
    pub device: DeviceChoice,
    /// How supervision `d` (the radar's Doppler ego motion) supervises the ego motion; unused
    /// by the other supervisions. Not written when default, so earlier configs compare equal.
    #[serde(skip_serializing_if = "DopplerCueConfig::is_default")]
    pub doppler: DopplerCueConfig,
}

impl Default for TrainConfig {
    fn default() -> Self {
        Self {
            model: ModelKind::Cmflow,
            size: SizePreset::Paper,
            supervision: Supervision::ALL,
            compat: Compat::Fixed,
            epochs: 60,
            patience: None,
            batch_size: 16,
            val_batch_size: 8,
            points: 256,
            lr: 1e-3,
            lr_decay: 0.9,
            weight_decay: 1e-4,
            seed: 1234,
            max_train_samples: None,
            train_fraction: None,
            max_val_samples: None,
            clip_len: 5,
            loss_weights: LossWeights::default(),
            camera: None,
            direct: false,
            device: DeviceChoice::Cpu,
            doppler: DopplerCueConfig::default(),
        }
    }
}

/// Most samples per batch [`TrainConfig`] accepts.
pub const MAX_BATCH: usize = 1024;
/// Most points per resampled cloud.
pub const MAX_POINTS: usize = 16_384;
/// Longest CMFlow(T) mini-clip.
pub const MAX_CLIP_LEN: usize = 1000;
/// Most epochs.
pub const MAX_EPOCHS: usize = 100_000;

impl TrainConfig {
    /// The supervision a model trains with unless told otherwise: CMFlow and CMFlow(T) all
    /// cross-modal cues (o,l,c), RaFlow its self-supervised losses alone (`none`), the only
    /// kind it takes.
    pub fn default_supervision(model: ModelKind) -> Supervision {
        match model {
            ModelKind::Raflow => Supervision::NONE,
            ModelKind::Cmflow | ModelKind::CmflowT => Supervision::ALL,
        }
    }

    /// This config for `model`. A supervision left at the previous model's default becomes the
    /// new model's (so `train --model raflow` needs no `--supervision`); one chosen otherwise
    /// is kept (and checked by [`Self::validate`]).
    pub fn with_model(mut self, model: ModelKind) -> Self {
        if self.supervision == Self::default_supervision(self.model) {
            self.supervision = Self::default_supervision(model);
        }
        self.model = model;
        self
    }

    pub fn model_config(&self) -> ModelConfig {
        let mut m = ModelConfig::new(self.model, self.size);
        m.raflow_official_centroid = self.compat == Compat::Official;
        m
    }

    /// Checks the config before anything is read or allocated (what `train` does first).
    pub fn validate(&self) -> Result<(), NnError> {
        if self.batch_size == 0 || self.val_batch_size == 0 || self.points == 0 || self.clip_len == 0 {
            return Err(NnError::Config("batch sizes, points and clip_len must be ≥ 1".into()));
        }
        self.check_sizes()?;
        if let Some(f) = self.train_fraction
            && !(f > 0.0 && f <= 1.0)
        {
            return Err(NnError::Config(format!("train_fraction must lie in (0, 1], got {f}")));
        }
        if self.model == ModelKind::Raflow && !self.supervision.is_self_supervised() {
            return Err(NnError::Config(format!(
                "RaFlow trains self-supervised only (supervision none, jgwtf or pointpwc; got {})",
                self.supervision
            )));
        }
        Ok(())
    }

    /// Refuses sizes that are surely typos before anything is allocated, naming the limit. Memory
    /// grows linearly in `batch × points` (the losses and the cost volume are neighbour-sparse;
    /// `cmflow bench` reports a training step's peak).
    fn check_sizes(&self) -> Result<(), NnError> {
        let too_big = |what: &str, value: u128, limit: u128, why: &str| {
            NnError::Config(format!("{what} = {value} exceeds the limit {limit} ({why})"))
        };
        for (what, value, limit) in [
            ("batch_size", self.batch_size, MAX_BATCH),
            ("val_batch_size", self.val_batch_size, MAX_BATCH),
            ("points", self.points, MAX_POINTS),
            ("clip_len", self.clip_len, MAX_CLIP_LEN),
            ("epochs", self.epochs, MAX_EPOCHS),
        ] {
            if value > limit {
                return Err(too_big(
                    what,
                    value as u128,
                    limit as u128,
                    "a typo is more likely than a need",
                ));
            }
        }
        Ok(())
    }

    /// The config a run on `store` records and uses: `camera` filled in by
    /// [`Self::camera_for`], so that `config.json` says which camera L_opt projected with.
    pub fn resolved(&self, store: &std::path::Path) -> TrainConfig {
        TrainConfig {
            camera: Some(self.camera_for(store)),
            ..self.clone()
        }
    }

    /// The camera model training uses with `store` (see [`Self::camera`]).
    pub fn camera_for(&self, store: &std::path::Path) -> CameraModel {
        if let Some(camera) = &self.camera {
            return camera.clone();
        }
        CameraModel::of_store(store).unwrap_or_else(|| {
            tracing::warn!(
                "cannot read the camera calibration of {}'s source log; the optical-flow loss uses \
                 View-of-Delft's intrinsics (set [camera] in the config to override)",
                store.display()
            );
            CameraModel::default()
        })
    }
}

#[cfg(test)]
mod tests {
    #[test]
    fn raflow_takes_its_own_default_supervision() {
        let cfg = super::TrainConfig::default().with_model(super::ModelKind::Raflow);
        assert_eq!(cfg.supervision, super::Supervision::NONE);
        assert!(cfg.validate().is_ok());
        // Back to CMFlow: the cross-modal default again.
        let back = cfg.with_model(super::ModelKind::Cmflow);
        assert_eq!(back.supervision, super::Supervision::ALL);
        // A supervision chosen on purpose is kept, and RaFlow refuses a cue by name.
        let chosen = super::TrainConfig {
            supervision: "o".parse().unwrap(),
            ..Default::default()
        }
        .with_model(super::ModelKind::Raflow);
        assert_eq!(chosen.supervision.to_string(), "o");
        assert!(
            chosen
                .validate()
                .unwrap_err()
                .to_string()
                .contains("self-supervised only")
        );
    }

    use super::*;

    #[test]
    fn absurd_sizes_are_refused_naming_the_limit() {
        assert!(TrainConfig::default().validate().is_ok());
        let with = |f: fn(&mut TrainConfig)| {
            let mut cfg = TrainConfig::default();
            f(&mut cfg);
            cfg.validate().err().map(|e| e.to_string()).unwrap_or_default()
        };
        let err = with(|c| c.points = 1_000_000_000);
        assert!(err.contains("points = 1000000000") && err.contains("16384"), "{err}");
        let err = with(|c| c.batch_size = 1 << 20);
        assert!(err.contains("batch_size") && err.contains("1024"), "{err}");
        let err = with(|c| c.epochs = usize::MAX);
        assert!(err.contains("epochs"), "{err}");
        // No dense point-to-point matrix limits batch × points any more (losses and cost
        // volume are neighbour-sparse): B = 16 at 8192 points is a valid config.
        assert_eq!(
            with(|c| {
                c.points = 8192;
                c.batch_size = 16;
            }),
            ""
        );
    }
}
