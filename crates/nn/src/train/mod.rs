//! Training (SPEC §4): Adam (lr 1e-3, weight decay 1e-4) with lr × 0.9 per epoch, seeded
//! resampling to 256 points, seeded initialisation, validation RNE every epoch on a fixed seeded
//! subset (SPEC §11), best-on-val checkpoint (safetensors) with the resolved config and a
//! metrics log (`metrics.jsonl`, `metrics.csv`) beside it.
//!
//! After every epoch the run also writes `last.safetensors`, the optimiser state
//! (`last.optim.bpk`) and `train_state.json` (epoch, learning rate, best so far, the log), all
//! atomically and the state last, so [`train_with_options`] with `resume` continues exactly: on
//! CPU a resumed run reaches bit-identical weights (test `resumed_run_reaches_the_same_weights`).
//! Nothing else carries over between epochs: batches and resampling are seeded per epoch.
//!
//! The loop is our own rather than burn-train's `Learner`: CMFlow(T) takes one optimiser step per
//! frame of a mini-clip with the detached GRU state carried between steps (SPEC §2.5), and the
//! pseudo labels are recomputed on every resampled batch; both are awkward to express as a
//! `TrainStep` over a `DataLoader` of independent items.

pub mod checkpoint;

use std::path::{Path, PathBuf};
use std::time::Instant;

use burn::module::{Flag, ModuleMapper, Param};
use burn::optim::{AdamConfig, GradientsParams, decay::WeightDecayConfig};
use burn::prelude::*;
use cmflow_samples::{ManifestEntry, Sample, SampleStore, resample_sample, sample_rng};
use cmflow_supervision::{Compat, MotionLabelParams};
use cmflow_vod::Split;
use rand::SeedableRng;
use rand::seq::SliceRandom;
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use crate::batch::{pair_input, xyz};
use crate::error::NnError;
use crate::loss::{CameraModel, LossValues, LossWeights, OptInfo, Supervision, build_targets, total_loss};
use crate::metrics::{FlowMetrics, MetricsMean, frame_metrics};
use crate::model::{ForwardOptions, ModelConfig, ModelKind, Network, SizePreset};
use crate::sequence::HiddenSchedule;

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
            #[cfg(feature = "gpu")]
            DeviceChoice::Gpu => Ok(Device::wgpu(burn::tensor::DeviceKind::DefaultDevice)),
            #[cfg(not(feature = "gpu"))]
            DeviceChoice::Gpu => Err(NnError::Config(
                "this binary was built without the `gpu` feature (rebuild with `cargo build --release --features gpu`)"
                    .into(),
            )),
        }
    }
}

/// Everything a training run depends on; written to `config.json` beside the checkpoint.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct TrainConfig {
    pub model: ModelKind,
    pub size: SizePreset,
    pub supervision: Supervision,
    pub compat: Compat,
    pub epochs: usize,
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
    pub camera: CameraModel,
    /// Train the unfactorised (direct) formulation (same function; for comparisons).
    pub direct: bool,
    pub device: DeviceChoice,
}

impl Default for TrainConfig {
    fn default() -> Self {
        Self {
            model: ModelKind::Cmflow,
            size: SizePreset::Paper,
            supervision: Supervision::ALL,
            compat: Compat::Fixed,
            epochs: 60,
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
            camera: CameraModel::default(),
            direct: false,
            device: DeviceChoice::Cpu,
        }
    }
}

impl TrainConfig {
    pub fn model_config(&self) -> ModelConfig {
        let mut m = ModelConfig::new(self.model, self.size);
        m.raflow_official_centroid = self.compat == Compat::Official;
        m
    }

    fn validate(&self) -> Result<(), NnError> {
        if self.batch_size == 0 || self.val_batch_size == 0 || self.points == 0 || self.clip_len == 0 {
            return Err(NnError::Config("batch sizes, points and clip_len must be ≥ 1".into()));
        }
        if let Some(f) = self.train_fraction
            && !(f > 0.0 && f <= 1.0)
        {
            return Err(NnError::Config(format!("train_fraction must lie in (0, 1], got {f}")));
        }
        if self.model == ModelKind::Raflow && self.supervision != Supervision::NONE {
            return Err(NnError::Config(format!(
                "RaFlow trains self-supervised only (supervision none, got {})",
                self.supervision
            )));
        }
        Ok(())
    }
}

/// The per-epoch log of a run folder (`RUN/metrics.jsonl`), as [`train`] writes it.
pub fn read_metrics_log(run: &Path) -> Result<Vec<EpochLog>, NnError> {
    checkpoint::read_jsonl(&run.join(METRICS_LOG))
}

/// The per-epoch log's file name inside a run folder.
pub const METRICS_LOG: &str = "metrics.jsonl";

/// One epoch of the metrics log (`metrics.jsonl`).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct EpochLog {
    pub epoch: usize,
    pub lr: f64,
    pub steps: usize,
    /// Mean of the per-step loss values.
    pub train: LossValues,
    pub val: Option<FlowMetrics>,
    pub best: bool,
    pub seconds: f64,
}

/// Progress events for a progress bar.
#[derive(Clone, Debug)]
pub enum TrainProgress {
    EpochStart {
        epoch: usize,
        steps: usize,
    },
    Step {
        epoch: usize,
        step: usize,
        loss: LossValues,
    },
    EpochEnd(EpochLog),
}

/// What a run produced.
#[derive(Clone, Debug)]
pub struct TrainReport {
    pub epochs: Vec<EpochLog>,
    pub best_epoch: Option<usize>,
    pub best_val_rne: Option<f64>,
    /// `best.safetensors` (or the last epoch's weights when there is no validation split).
    pub checkpoint: PathBuf,
}

/// Sets every batch-norm layer's training flag (SPEC §9 item 3, `compat = "official"`: eval-mode
/// batch norm after the first epoch).
struct BatchNormTraining(bool);

/// SPEC §9 item 3: the official CMFlow / RaFlow loop never calls `train()`, so from the second
/// epoch on it trains with eval-mode batch norm; its CMFlow(T) clip loop does call it every
/// epoch, so CMFlow(T) keeps training-mode batch norm even with `compat = "official"`.
fn official_eval_mode_batch_norm(cfg: &TrainConfig) -> bool {
    cfg.compat == Compat::Official && cfg.model != ModelKind::CmflowT
}

impl ModuleMapper for BatchNormTraining {
    fn map_flag(&mut self, flag: Param<Flag>) -> Param<Flag> {
        flag.with_value(self.0)
    }
}

/// The optical-flow cue of a sample (keys `radar_uv`, `opt_flow`, `opt_valid`), when it has one.
fn opt_info(sample: &Sample) -> Option<OptInfo> {
    Some(OptInfo {
        uv: sample.radar_uv.clone()?,
        flow: sample.opt_flow.clone()?,
        valid: sample.opt_valid.clone()?,
    })
}

fn load_split(store: &SampleStore, split: Split, limit: Option<usize>) -> Result<Vec<Sample>, NnError> {
    let manifest = match store.read_manifest(split) {
        Ok(m) => m,
        Err(e) if split != Split::Train => {
            tracing::warn!("no {split:?} split: {e}");
            return Ok(Vec::new());
        }
        Err(e) => return Err(e.into()),
    };
    let mut entries: Vec<&ManifestEntry> = manifest.samples.iter().collect();
    if let Some(n) = limit {
        entries.truncate(n);
    }
    entries
        .into_iter()
        .map(|e| store.load(split, e).map_err(NnError::from))
        .collect()
}

/// The training samples: the train split, limited by `max_train_samples` and `train_fraction`.
fn training_samples(cfg: &TrainConfig, store: &SampleStore) -> Result<Vec<Sample>, NnError> {
    let mut set = load_split(store, Split::Train, cfg.max_train_samples)?;
    if let Some(fraction) = cfg.train_fraction {
        let clips = clips_for_fraction(&set, fraction, cfg.seed);
        set.retain(|s| clips.contains(&s.info.clip));
        tracing::info!(fraction, clips = ?clips, samples = set.len(), "training on a fraction of the clips");
    }
    Ok(set)
}

/// The clips `train_fraction` keeps: the clips of `set` in first-seen order, shuffled with
/// `seed`, the first ⌈fraction · clips⌉ (at least one). One permutation per seed, so a smaller
/// fraction's clips are always among a larger one's.
pub fn clips_for_fraction(set: &[Sample], fraction: f64, seed: u64) -> Vec<String> {
    let mut clips: Vec<String> = Vec::new();
    for s in set {
        if !clips.contains(&s.info.clip) {
            clips.push(s.info.clip.clone());
        }
    }
    clips.shuffle(&mut ChaCha8Rng::seed_from_u64(seed ^ 0xF4AC_7105));
    let keep = ((fraction * clips.len() as f64).ceil() as usize).clamp(1, clips.len().max(1));
    clips.truncate(keep);
    clips
}

/// The fixed, seeded validation subset of a store, resampled to `cfg.points` (the same every
/// epoch and every call; SPEC §11 item 4).
pub fn validation_set(cfg: &TrainConfig, store: &Path) -> Result<Vec<Sample>, NnError> {
    Ok(resample_validation(
        cfg,
        &validation_pool(cfg, &SampleStore::new(store))?,
        0,
    ))
}

/// The val samples with ground truth, limited to a seeded subset of `max_val_samples`, in
/// store order; not resampled.
fn validation_pool(cfg: &TrainConfig, store: &SampleStore) -> Result<Vec<Sample>, NnError> {
    let mut val_set = load_split(store, Split::Val, None)?;
    val_set.retain(|s| s.gt_flow.is_some());
    if let Some(n) = cfg.max_val_samples
        && n < val_set.len()
    {
        let mut rng = ChaCha8Rng::seed_from_u64(cfg.seed ^ 0x5EED_0A11);
        let mut idx: Vec<usize> = (0..val_set.len()).collect();
        idx.shuffle(&mut rng);
        idx.truncate(n);
        idx.sort_unstable();
        val_set = idx.into_iter().map(|i| val_set[i].clone()).collect();
    }
    Ok(val_set)
}

/// The validation samples of `epoch`, resampled to `cfg.points` (SPEC §11 item 4): the same
/// seeded subset every epoch with `compat = "fixed"`; a fresh random subset of points each epoch
/// (still seeded, so reruns agree) with `"official"`, as the official code validates.
fn resample_validation(cfg: &TrainConfig, pool: &[Sample], epoch: usize) -> Vec<Sample> {
    let draw = match cfg.compat {
        Compat::Fixed => 0,
        Compat::Official => epoch as u64,
    };
    pool.iter()
        .enumerate()
        .map(|(i, s)| resample_sample(s, cfg.points, &mut sample_rng(cfg.seed ^ 0x0A11_DA7E, draw, i as u64)))
        .collect()
}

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
struct TrainState {
    config: TrainConfig,
    epochs_done: usize,
    /// The learning rate of the next epoch.
    next_lr: f64,
    best_epoch: Option<usize>,
    best_val_rne: Option<f64>,
    logs: Vec<EpochLog>,
    weights_checksum: u64,
    optimizer_checksum: u64,
}

const STATE_FILE: &str = "train_state.json";
const LAST_WEIGHTS: &str = "last.safetensors";
const LAST_OPTIMIZER: &str = "last.optim.bpk";

/// The first field (in `config.json` order) where `new` differs from the run's `old`
/// configuration, ignoring `epochs`.
fn config_difference(old: &TrainConfig, new: &TrainConfig) -> Result<Option<String>, NnError> {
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

/// Trains a model on `store`, writing `config.json`, `metrics.jsonl`, `metrics.csv`,
/// `best.safetensors`, `last.safetensors`, `last.optim.bpk` and `train_state.json` into `out`.
pub fn train(
    cfg: &TrainConfig,
    store: &Path,
    out: &Path,
    progress: &(dyn Fn(TrainProgress) + Sync),
) -> Result<TrainReport, NnError> {
    train_with_options(cfg, store, out, &TrainOptions::default(), progress)
}

/// [`train`] with [`TrainOptions`] (resuming).
pub fn train_with_options(
    cfg: &TrainConfig,
    store: &Path,
    out: &Path,
    options: &TrainOptions,
    progress: &(dyn Fn(TrainProgress) + Sync),
) -> Result<TrainReport, NnError> {
    cfg.validate()?;
    crate::tune_allocator();
    std::fs::create_dir_all(out).map_err(|source| NnError::Io {
        path: out.to_owned(),
        source,
    })?;
    let state_path = out.join(STATE_FILE);
    let resumed: Option<TrainState> = if options.resume {
        let text = std::fs::read_to_string(&state_path).map_err(|source| NnError::Io {
            path: state_path.clone(),
            source,
        })?;
        let state: TrainState = serde_json::from_str(&text)?;
        if let Some(diff) = config_difference(&state.config, cfg)? {
            return Err(NnError::Resume(format!("{}: {diff}", out.display())));
        }
        Some(state)
    } else {
        let _ = std::fs::remove_file(&state_path);
        None
    };
    checkpoint::write_json(&out.join("config.json"), cfg)?;
    let store = SampleStore::new(store);
    let train_set = training_samples(cfg, &store)?;
    if train_set.is_empty() {
        return Err(NnError::EmptySplit("train".into()));
    }
    let val_pool = validation_pool(cfg, &store)?;
    tracing::info!(
        train = train_set.len(),
        val = val_pool.len(),
        model = ?cfg.model,
        supervision = %cfg.supervision,
        resume_after = ?resumed.as_ref().map(|s| s.epochs_done),
        "training"
    );

    let base = cfg.device.device()?;
    let ad = base.clone().autodiff();
    let mcfg = cfg.model_config();
    let mut net = mcfg.init(cfg.seed, &ad);
    let mut optim = AdamConfig::new()
        .with_epsilon(1e-8)
        .with_weight_decay(Some(WeightDecayConfig::new(cfg.weight_decay)))
        .init();
    let params = MotionLabelParams::default();
    let loss_weights = cfg.supervision.effective_weights(&cfg.loss_weights);
    let log_path = out.join(METRICS_LOG);
    let csv_path = out.join("metrics.csv");
    let best_path = out.join("best.safetensors");
    let last_path = out.join(LAST_WEIGHTS);
    let optim_path = out.join(LAST_OPTIMIZER);
    let mut best: Option<(usize, f64)> = None;
    let mut logs = Vec::new();
    let mut lr = cfg.lr;
    let mut first_epoch = 0;
    match resumed {
        Some(state) => {
            if checkpoint::file_checksum(&last_path)? != state.weights_checksum {
                return Err(NnError::Resume(format!(
                    "{} does not match {STATE_FILE} (interrupted while saving?)",
                    last_path.display()
                )));
            }
            checkpoint::load(&mut net, &last_path)?;
            optim = checkpoint::load_optimizer(optim, &optim_path, state.optimizer_checksum)?;
            best = state.best_epoch.map(|e| (e, state.best_val_rne.unwrap_or(f64::NAN)));
            logs = state.logs;
            lr = state.next_lr;
            first_epoch = state.epochs_done;
            tracing::info!(epochs_done = first_epoch, lr, "resuming");
        }
        None => {
            let _ = std::fs::remove_file(&log_path);
            let _ = std::fs::remove_file(&csv_path);
        }
    }

    for epoch in first_epoch..cfg.epochs {
        let t0 = Instant::now();
        if official_eval_mode_batch_norm(cfg) {
            net = net.map(&mut BatchNormTraining(epoch == 0));
        }
        let batches = epoch_batches(cfg, &train_set, epoch as u64);
        let steps_planned = batches.len()
            * if cfg.model == ModelKind::CmflowT {
                cfg.clip_len
            } else {
                1
            };
        progress(TrainProgress::EpochStart {
            epoch,
            steps: steps_planned,
        });
        let mut sum = LossValues::default();
        let mut steps = 0usize;
        for batch in &batches {
            // batch: per frame of the (mini-)clip, the sample indices of the batch.
            let mut hidden: Option<Tensor<2>> = None;
            for frame in batch {
                let samples: Vec<Sample> = frame
                    .iter()
                    .map(|&i| {
                        resample_sample(
                            &train_set[i],
                            cfg.points,
                            &mut sample_rng(cfg.seed, epoch as u64, i as u64),
                        )
                    })
                    .collect();
                let r1: Vec<&[[f32; 5]]> = samples.iter().map(|s| s.pc1.as_slice()).collect();
                let r2: Vec<&[[f32; 5]]> = samples.iter().map(|s| s.pc2.as_slice()).collect();
                let dts: Vec<f32> = samples.iter().map(|s| interval(s, cfg.compat)).collect();
                let x = pair_input(&r1, &r2, &dts, &mcfg.neighbor_spec(), &ad)?;
                let opts: Vec<Option<OptInfo>> = samples.iter().map(opt_info).collect();
                let targets = build_targets(&samples, &opts, cfg.supervision, cfg.compat, &cfg.camera, &params, &ad)?;
                let fwd = ForwardOptions {
                    static_label: targets.static_label.clone(),
                    hidden: hidden.take(),
                    direct: cfg.direct,
                };
                let output = net.forward(&mcfg, &x, &fwd);
                hidden = output.hidden.clone().map(Tensor::detach);
                let terms = total_loss(&output, &x.pos1, &x.pos2, &targets, &loss_weights);
                let values = terms.values();
                if !values.total.is_finite() {
                    return Err(NnError::Config(format!(
                        "non-finite loss at epoch {epoch}, step {steps}: {values:?}"
                    )));
                }
                let grads = terms.total.backward();
                let grads = GradientsParams::from_grads(grads, &net);
                net = optim.step(lr, net, grads);
                accumulate(&mut sum, &values);
                steps += 1;
                progress(TrainProgress::Step {
                    epoch,
                    step: steps,
                    loss: values,
                });
            }
        }
        let train_mean = scale(&sum, steps);
        let val = if val_pool.is_empty() {
            None
        } else {
            let val_set = resample_validation(cfg, &val_pool, epoch);
            Some(validate(&net, &mcfg, cfg, &val_set, &base)?)
        };
        let is_best = match (val, best) {
            (Some(v), Some((_, b))) => v.rne <= b,
            (Some(_), None) => true,
            (None, _) => true,
        };
        if is_best {
            best = Some((epoch, val.map_or(f64::NAN, |v| v.rne)));
            checkpoint::save(&net, &best_path)?;
        }
        checkpoint::save(&net, &last_path)?;
        let optimizer_checksum = checkpoint::save_optimizer(&optim, &optim_path)?;
        let weights_checksum = checkpoint::file_checksum(&last_path)?;
        let log = EpochLog {
            epoch,
            lr,
            steps,
            train: train_mean,
            val,
            best: is_best,
            seconds: t0.elapsed().as_secs_f64(),
        };
        logs.push(log.clone());
        checkpoint::write_jsonl(&log_path, &logs)?;
        checkpoint::write_bytes(&csv_path, metrics_csv(&logs).as_bytes())?;
        lr *= cfg.lr_decay;
        let state = TrainState {
            config: cfg.clone(),
            epochs_done: epoch + 1,
            next_lr: lr,
            best_epoch: best.map(|b| b.0),
            best_val_rne: best.map(|b| b.1).filter(|v| v.is_finite()),
            logs: logs.clone(),
            weights_checksum,
            optimizer_checksum,
        };
        checkpoint::write_json(&state_path, &state)?;
        tracing::info!(epoch, loss = log.train.total, val_rne = ?val.map(|v| v.rne), "epoch done");
        progress(TrainProgress::EpochEnd(log));
    }
    Ok(TrainReport {
        epochs: logs,
        best_epoch: best.map(|b| b.0),
        best_val_rne: best.map(|b| b.1).filter(|v| v.is_finite()),
        checkpoint: best_path,
    })
}

/// The header of `metrics.csv`.
pub const METRICS_CSV_HEADER: &str = "epoch,lr,seconds,steps,loss_total,loss_chamfer,loss_smooth,loss_radial,\
loss_ego,loss_seg,loss_opt,loss_mot,val_epe,val_acc_s,val_acc_r,val_rne,best";

/// `metrics.csv`: one row per epoch; empty cells where a loss term is unused or there is no
/// validation split.
pub fn metrics_csv(logs: &[EpochLog]) -> String {
    let opt = |v: Option<f32>| v.map_or_else(String::new, |v| v.to_string());
    let mut text = String::from(METRICS_CSV_HEADER);
    text.push('\n');
    for l in logs {
        let t = &l.train;
        let val = l.val.map_or_else(
            || ",,,".to_string(),
            |v| format!("{},{},{},{}", v.epe, v.acc_s, v.acc_r, v.rne),
        );
        text.push_str(&format!(
            "{},{},{:.3},{},{},{},{},{},{},{},{},{},{},{}\n",
            l.epoch,
            l.lr,
            l.seconds,
            l.steps,
            t.total,
            t.chamfer,
            t.smooth,
            t.radial,
            opt(t.ego),
            opt(t.seg),
            opt(t.opt),
            opt(t.mot),
            val,
            l.best
        ));
    }
    text
}

fn interval(s: &Sample, compat: Compat) -> f32 {
    match compat {
        Compat::Official => 0.1,
        Compat::Fixed => s.info.dt as f32,
    }
}

/// The batches of one epoch. Each batch is a list of frames; each frame a list of sample
/// indices (one frame per batch for CMFlow/RaFlow; `clip_len` frames of consecutive samples
/// for CMFlow(T)). Shuffled with the epoch's seed; the last incomplete batch is dropped unless
/// it is the only one.
fn epoch_batches(cfg: &TrainConfig, set: &[Sample], epoch: u64) -> Vec<Vec<Vec<usize>>> {
    let mut rng = ChaCha8Rng::seed_from_u64(cfg.seed.wrapping_add(epoch.wrapping_mul(0x9E37_79B9)));
    let units: Vec<Vec<usize>> = if cfg.model == ModelKind::CmflowT {
        // Non-overlapping mini-clips of consecutive samples within a clip.
        let mut order: Vec<usize> = (0..set.len()).collect();
        order.sort_by(|&a, &b| (&set[a].info.clip, set[a].info.frame1).cmp(&(&set[b].info.clip, set[b].info.frame1)));
        let mut clips: Vec<Vec<usize>> = Vec::new();
        let mut start = 0;
        while start < order.len() {
            let clip = &set[order[start]].info.clip;
            let end = order[start..]
                .iter()
                .position(|&i| &set[i].info.clip != clip)
                .map_or(order.len(), |p| start + p);
            for chunk in order[start..end].chunks_exact(cfg.clip_len) {
                clips.push(chunk.to_vec());
            }
            start = end;
        }
        clips
    } else {
        (0..set.len()).map(|i| vec![i]).collect()
    };
    let mut units = units;
    units.shuffle(&mut rng);
    let bs = cfg.batch_size;
    let groups: Vec<Vec<Vec<usize>>> = if units.len() < bs {
        vec![units]
    } else {
        units.chunks_exact(bs).map(<[Vec<usize>]>::to_vec).collect()
    };
    // Transpose each group (units × frames) into frames × units.
    groups
        .into_iter()
        .filter(|g| !g.is_empty())
        .map(|g| {
            let frames = g[0].len();
            (0..frames).map(|f| g.iter().map(|u| u[f]).collect()).collect()
        })
        .collect()
}

/// Validation metrics of `net` (eval mode) on resampled val samples. CMFlow(T) runs the frames
/// in order at batch 1 with the hidden state restarted by [`HiddenSchedule`] (the rule eval,
/// infer and viz use too).
pub fn validate(
    net: &Network,
    mcfg: &ModelConfig,
    cfg: &TrainConfig,
    val: &[Sample],
    device: &Device,
) -> Result<FlowMetrics, NnError> {
    let model = net.valid();
    let mut mean = MetricsMean::default();
    let bs = if mcfg.kind == ModelKind::CmflowT {
        1
    } else {
        cfg.val_batch_size
    };
    let mut hidden: Option<Tensor<2>> = None;
    let mut schedule = HiddenSchedule::new(cfg.clip_len, cfg.compat);
    for chunk in val.chunks(bs) {
        let r1: Vec<&[[f32; 5]]> = chunk.iter().map(|s| s.pc1.as_slice()).collect();
        let r2: Vec<&[[f32; 5]]> = chunk.iter().map(|s| s.pc2.as_slice()).collect();
        let dts: Vec<f32> = chunk.iter().map(|s| interval(s, cfg.compat)).collect();
        let x = pair_input(&r1, &r2, &dts, &mcfg.neighbor_spec(), device)?;
        if mcfg.kind == ModelKind::CmflowT && schedule.restart_before(&chunk[0].info.place()) {
            hidden = None;
        }
        let out = model.forward(
            mcfg,
            &x,
            &ForwardOptions {
                hidden: hidden.take(),
                ..Default::default()
            },
        );
        hidden = out.hidden.clone();
        let n = chunk[0].pc1.len();
        let flow = out
            .flow
            .into_data()
            .try_to_vec::<f32>()
            .map_err(|e| NnError::Batch(format!("{e:?}")))?;
        for (b, s) in chunk.iter().enumerate() {
            let pred: Vec<[f32; 3]> = (0..n)
                .map(|i| {
                    [
                        flow[(b * n + i) * 3],
                        flow[(b * n + i) * 3 + 1],
                        flow[(b * n + i) * 3 + 2],
                    ]
                })
                .collect();
            if let Some(gt) = &s.gt_flow {
                mean.add(frame_metrics(&xyz(&s.pc1), &pred, gt));
            }
        }
    }
    Ok(mean.mean())
}

fn accumulate(sum: &mut LossValues, v: &LossValues) {
    let add = |a: &mut Option<f32>, b: Option<f32>| {
        if let Some(b) = b {
            *a = Some(a.unwrap_or(0.0) + b);
        }
    };
    sum.total += v.total;
    sum.chamfer += v.chamfer;
    sum.smooth += v.smooth;
    sum.radial += v.radial;
    add(&mut sum.ego, v.ego);
    add(&mut sum.seg, v.seg);
    add(&mut sum.opt, v.opt);
    add(&mut sum.mot, v.mot);
}

fn scale(sum: &LossValues, n: usize) -> LossValues {
    let k = 1.0 / n.max(1) as f32;
    LossValues {
        total: sum.total * k,
        chamfer: sum.chamfer * k,
        smooth: sum.smooth * k,
        radial: sum.radial * k,
        ego: sum.ego.map(|v| v * k),
        seg: sum.seg.map(|v| v * k),
        opt: sum.opt.map(|v| v * k),
        mot: sum.mot.map(|v| v * k),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use cmflow_samples::SampleInfo;

    fn sample(clip: &str, frame1: u32) -> Sample {
        let cloud = |k: f32| (0..40).map(|i| [i as f32 + k, 0.0, 0.0, 1.0, 0.0]).collect();
        let info = SampleInfo {
            id: format!("{clip}/{frame1}"),
            clip: clip.into(),
            frame1,
            frame2: frame1 + 1,
            dt: 0.1,
            pose_filled: false,
        };
        Sample::new(info, cloud(0.0), cloud(0.5), [0.0; 16])
    }

    #[test]
    fn train_fractions_take_whole_clips_nested() {
        let set: Vec<Sample> = (0..8)
            .flat_map(|c| (0..3).map(move |f| sample(&format!("clip{c}"), f)))
            .collect();
        for seed in [1, 2, 3] {
            let quarter = clips_for_fraction(&set, 0.25, seed);
            let half = clips_for_fraction(&set, 0.5, seed);
            let all = clips_for_fraction(&set, 1.0, seed);
            assert_eq!((quarter.len(), half.len(), all.len()), (2, 4, 8));
            assert!(
                quarter.iter().all(|c| half.contains(c)),
                "seed {seed}: {quarter:?} ⊄ {half:?}"
            );
            assert!(half.iter().all(|c| all.contains(c)));
        }
        // A tiny fraction still keeps one clip; different seeds pick different clips.
        assert_eq!(clips_for_fraction(&set, 0.01, 1).len(), 1);
        let picks: std::collections::BTreeSet<Vec<String>> =
            (0..6).map(|seed| clips_for_fraction(&set, 0.25, seed)).collect();
        assert!(picks.len() > 1, "the seed does not change the subset");
        let bad = TrainConfig {
            train_fraction: Some(0.0),
            ..TrainConfig::default()
        };
        assert!(bad.validate().is_err());
    }

    #[test]
    fn official_batch_norm_quirk_spares_cmflow_t() {
        let cfg = |model, compat| TrainConfig {
            model,
            compat,
            ..TrainConfig::default()
        };
        assert!(official_eval_mode_batch_norm(&cfg(ModelKind::Cmflow, Compat::Official)));
        assert!(official_eval_mode_batch_norm(&cfg(ModelKind::Raflow, Compat::Official)));
        assert!(!official_eval_mode_batch_norm(&cfg(
            ModelKind::CmflowT,
            Compat::Official
        )));
        assert!(!official_eval_mode_batch_norm(&cfg(ModelKind::Cmflow, Compat::Fixed)));
    }

    #[test]
    fn validation_points_are_fixed_unless_official() {
        let pool: Vec<Sample> = (0..3).map(|f| sample("v", f)).collect();
        for compat in [Compat::Fixed, Compat::Official] {
            let cfg = TrainConfig {
                compat,
                points: 16,
                ..TrainConfig::default()
            };
            let (a, b) = (resample_validation(&cfg, &pool, 0), resample_validation(&cfg, &pool, 1));
            assert_eq!(a, resample_validation(&cfg, &pool, 0), "seeded");
            assert_eq!(a[0].pc1.len(), 16);
            match compat {
                Compat::Fixed => assert_eq!(a, b, "fixed: the same subset every epoch"),
                Compat::Official => assert_ne!(a, b, "official: a fresh subset each epoch"),
            }
        }
    }
}
