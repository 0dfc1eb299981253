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
mod config;
mod data;
mod logs;
mod state;
mod validate;

use std::path::Path;
use std::time::Instant;

use burn::module::{Flag, ModuleMapper, Param};
use burn::optim::{AdamConfig, GradientsParams, decay::WeightDecayConfig};
use burn::prelude::*;
use cmflow_samples::{Sample, SampleStore, resample_sample, sample_rng};
use cmflow_supervision::{Compat, MotionLabelParams};
use cmflow_vod::Split;

use crate::batch::pair_input;
use crate::error::NnError;
use crate::loss::{
    CameraModel, DopplerCue, LossTargets, LossTerms, LossValues, LossWeights, OptInfo, SelfSupervisedLosses,
    build_targets, doppler_cues, self_supervised, total_loss,
};
pub use crate::metrics::ValidationMetrics;
use crate::model::{ForwardOptions, ModelConfig, ModelKind, Network, Output, PairInput};
use burn::optim::ModuleOptimizer;

pub use config::{DeviceChoice, TrainConfig};
pub use data::{clips_for_fraction, validation_set};
pub use logs::{EpochLog, METRICS_CSV_HEADER, METRICS_LOG, TrainProgress, TrainReport, metrics_csv, read_metrics_log};
pub use state::TrainOptions;
pub use validate::validate;

use data::{epoch_batches, interval, opt_info, resample_validation, training_samples, validation_pool};
use logs::{accumulate, scale};
use state::{LAST_OPTIMIZER, LAST_WEIGHTS, STATE_FILE, TrainState};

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

/// Whether `out` holds a run that [`train_with_options`] can resume (one finished epoch or more).
pub fn has_resumable_state(out: &Path) -> bool {
    out.join(STATE_FILE).is_file()
}

/// [`train`] that continues an interrupted run of the same config in `out` (the
/// `train_state.json` an earlier call left after each epoch). A state that cannot be resumed
/// (another config, a damaged file) is logged and the run starts afresh; the result is the
/// same as one uninterrupted run either way (CPU).
pub fn train_or_resume(
    cfg: &TrainConfig,
    store: &Path,
    out: &Path,
    progress: &(dyn Fn(TrainProgress) + Sync),
) -> Result<TrainReport, NnError> {
    let resumable = has_resumable_state(out);
    let report = train_with_options(cfg, store, out, &TrainOptions { resume: resumable }, progress);
    match report {
        Err(NnError::Resume(why)) if resumable => {
            tracing::warn!("{}: not resuming ({why}); training afresh", out.display());
            train_with_options(cfg, store, out, &TrainOptions::default(), progress)
        }
        other => other,
    }
}

/// `out`'s run of `cfg`, read back when it is finished: the same resolved config (epochs
/// included) and every epoch trained, or training stopped by `patience`. Nothing is trained and
/// no sample is read (except to calibrate the radar's mounting for supervision `d`).
pub fn finished_run(cfg: &TrainConfig, store: &Path, out: &Path) -> Option<TrainReport> {
    let text = std::fs::read_to_string(out.join(STATE_FILE)).ok()?;
    let state: state::TrainState = serde_json::from_str(&text).ok()?;
    let checkpoint = out.join("best.safetensors");
    let done =
        state.epochs_done == cfg.epochs || converged(cfg.patience, state.best_epoch, state.epochs_done).is_some();
    if !done || !checkpoint.is_file() || state.config != with_doppler_mounting(cfg.resolved(store), store).ok()? {
        return None;
    }
    Some(TrainReport {
        epochs: state.logs,
        best_epoch: state.best_epoch,
        best_val_rne: state.best_val_rne,
        checkpoint,
    })
}

/// Trains `cfg` into `out` once: a finished run of it there is returned as it is
/// ([`finished_run`]; `true` = reused), an interrupted one is resumed ([`train_or_resume`]).
/// The demo's and a study's runs both go through here, so a rerun never trains twice.
pub fn train_once(
    cfg: &TrainConfig,
    store: &Path,
    out: &Path,
    progress: &(dyn Fn(TrainProgress) + Sync),
) -> Result<(TrainReport, bool), NnError> {
    if let Some(report) = finished_run(cfg, store, out) {
        return Ok((report, true));
    }
    Ok((train_or_resume(cfg, store, out, progress)?, false))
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
    let cfg = &with_doppler_mounting(cfg.resolved(store), store)?;
    crate::tune_allocator();
    std::fs::create_dir_all(out).map_err(|source| NnError::Io {
        path: out.to_owned(),
        source,
    })?;
    let state_path = out.join(STATE_FILE);
    let resumed = TrainState::for_run(out, cfg, options)?;
    checkpoint::write_json(&out.join("config.json"), cfg)?;
    let store = SampleStore::new(store);
    let train_set = training_samples(cfg, &store)?;
    if train_set.is_empty() {
        return Err(NnError::EmptySplit("train".into()));
    }
    let val_pool = validation_pool(cfg, &store)?;
    let doppler = if cfg.supervision.doppler {
        doppler_cues(&train_set, &cfg.doppler)
    } else {
        Vec::new()
    };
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
    let ctx = EpochContext {
        cfg,
        camera: cfg.camera_for(store.root()),
        model: &mcfg,
        train_set: &train_set,
        doppler: &doppler,
        params: store.read_manifest(Split::Train)?.config.motion_label_params(),
        loss_weights: cfg.supervision.effective_weights(&cfg.loss_weights),
        device: &ad,
    };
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
        if let Some(best_epoch) = converged(cfg.patience, best.map(|b| b.0), epoch) {
            tracing::info!(
                "stopping before epoch {epoch}: validation RNE has not improved for {} epochs (best: epoch {best_epoch})",
                epoch - 1 - best_epoch
            );
            break;
        }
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
        let (trained, train_mean, steps) = train_epoch(&ctx, net, &mut optim, &batches, epoch, lr, progress)?;
        net = trained;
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
        // Debug: the caller's progress handler prints the epoch's one line.
        tracing::debug!(epoch, loss = log.train.total, val_rne = ?val.map(|v| v.rne), "epoch done");
        progress(TrainProgress::EpochEnd(log));
    }
    Ok(TrainReport {
        epochs: logs,
        best_epoch: best.map(|b| b.0),
        best_val_rne: best.map(|b| b.1).filter(|v| v.is_finite()),
        checkpoint: best_path,
    })
}

/// Supervision `d` with the yaw-rate rotation and no mounting given: the mounting calibrated
/// once on the store's train split (its recorded ego motion; logged), so that `config.json`
/// records the two numbers the run used.
fn with_doppler_mounting(mut cfg: TrainConfig, store: &Path) -> Result<TrainConfig, NnError> {
    if cfg.supervision.doppler && cfg.doppler.ego_config().needs_calibration() {
        let calibration = cmflow_eval::calibrate_yaw_rate_on_store(store)
            .map_err(|e| NnError::Config(format!("supervision d: calibrating the radar's mounting: {e}")))?;
        cfg.doppler.yaw = Some(calibration.model);
    }
    Ok(cfg)
}

/// The stopping rule: with `patience` P, training stops before `epoch` when the best
/// validation epoch is more than P epochs back (epochs best + 1 … best + P did not improve).
/// Returns the best epoch when it stops. Checked at the top of every epoch, so a resumed run
/// stops where the uninterrupted one did.
pub fn converged(patience: Option<usize>, best_epoch: Option<usize>, epoch: usize) -> Option<usize> {
    let (p, b) = (patience?, best_epoch?);
    (epoch > b + p).then_some(b)
}

/// What every training epoch of a run shares.
struct EpochContext<'a> {
    cfg: &'a TrainConfig,
    model: &'a ModelConfig,
    train_set: &'a [Sample],
    /// Supervision `d`: each train sample's Doppler cue (empty otherwise).
    doppler: &'a [Option<DopplerCue>],
    /// L_opt's camera ([`TrainConfig::camera_for`]).
    camera: CameraModel,
    params: MotionLabelParams,
    loss_weights: LossWeights,
    /// The autodiff device.
    device: &'a Device,
}

/// One step's inputs, built from the data alone (no network): the resampled samples, the
/// batch's device tensors and neighbour lists, and the loss targets.
struct PreparedStep {
    samples: Vec<Sample>,
    dts: Vec<f32>,
    x: PairInput,
    targets: LossTargets,
    /// The first frame of a mini-clip (the GRU state of CMFlow(T) starts afresh).
    clip_start: bool,
}

/// Builds one step's inputs for the frame `frame` (sample indices) of `epoch`.
fn prepare_step(ctx: &EpochContext, frame: &[usize], epoch: usize, clip_start: bool) -> Result<PreparedStep, NnError> {
    let cfg = ctx.cfg;
    let samples: Vec<Sample> = frame
        .iter()
        .map(|&i| {
            resample_sample(
                &ctx.train_set[i],
                cfg.points,
                &mut sample_rng(cfg.seed, epoch as u64, i as u64),
            )
        })
        .collect();
    let r1: Vec<&[[f32; 5]]> = samples.iter().map(|s| s.pc1.as_slice()).collect();
    let r2: Vec<&[[f32; 5]]> = samples.iter().map(|s| s.pc2.as_slice()).collect();
    let dts: Vec<f32> = samples.iter().map(|s| interval(s, cfg.compat)).collect();
    let x = pair_input(&r1, &r2, &dts, &ctx.model.neighbor_spec(), ctx.device)?;
    let opts: Vec<Option<OptInfo>> = samples.iter().map(opt_info).collect();
    let cues: Vec<Option<DopplerCue>> = frame.iter().map(|&i| ctx.doppler.get(i).cloned().flatten()).collect();
    let targets = build_targets(
        &samples,
        &opts,
        &cues,
        cfg.supervision,
        cfg.compat,
        &ctx.camera,
        &ctx.params,
        ctx.device,
    )?;
    Ok(PreparedStep {
        samples,
        dts,
        x,
        targets,
        clip_start,
    })
}

/// One epoch over `batches` (per batch, per frame of its mini-clip, the sample indices): one
/// optimiser step per frame. Returns the trained network, the mean of the step losses and the
/// number of steps.
///
/// The next step's inputs are built on a second thread while the current step trains: they
/// depend on the data alone, so the steps and their results are the same as built in turn, and
/// the serial parts of both overlap on the two cores.
fn train_epoch(
    ctx: &EpochContext,
    net: Network,
    optim: &mut ModuleOptimizer,
    batches: &[Vec<Vec<usize>>],
    epoch: usize,
    lr: f64,
    progress: &(dyn Fn(TrainProgress) + Sync),
) -> Result<(Network, LossValues, usize), NnError> {
    std::thread::scope(|scope| {
        // One step waits in the channel while the next is built: two ahead at most.
        let (tx, rx) = std::sync::mpsc::sync_channel::<Result<PreparedStep, NnError>>(1);
        scope.spawn(move || {
            for batch in batches {
                for (f, frame) in batch.iter().enumerate() {
                    let step = prepare_step(ctx, frame, epoch, f == 0);
                    let failed = step.is_err();
                    // A closed channel: the trainer stopped (an error); so do we.
                    if tx.send(step).is_err() || failed {
                        return;
                    }
                }
            }
        });
        train_steps(ctx, net, optim, rx.into_iter(), epoch, lr, progress)
    })
}

/// The optimiser steps of one epoch over prepared steps, in order.
fn train_steps(
    ctx: &EpochContext,
    mut net: Network,
    optim: &mut ModuleOptimizer,
    prepared: impl Iterator<Item = Result<PreparedStep, NnError>>,
    epoch: usize,
    lr: f64,
    progress: &(dyn Fn(TrainProgress) + Sync),
) -> Result<(Network, LossValues, usize), NnError> {
    let mut sum = LossValues::default();
    let mut steps = 0usize;
    // The GRU state (CMFlow(T)) runs along the frames of a mini-clip, detached per step.
    let mut hidden: Option<Tensor<2>> = None;
    for step in prepared {
        let PreparedStep {
            samples,
            dts,
            x,
            targets,
            clip_start,
        } = step?;
        if clip_start {
            hidden = None;
        }
        let fwd = ForwardOptions {
            static_label: targets.static_label.clone(),
            hidden: hidden.take(),
            direct: ctx.cfg.direct,
        };
        let output = net.forward(ctx.model, &x, &fwd);
        hidden = output.hidden.clone().map(Tensor::detach);
        let terms = step_loss(ctx, &net, &samples, &dts, &x, &output, &targets)?;
        let values = terms.values();
        if !values.total.is_finite() {
            return Err(NnError::Diverged {
                epoch,
                step: steps,
                loss: format!("{values:?}"),
            });
        }
        let grads = GradientsParams::from_grads(terms.total.backward(), &net);
        net = optim.step(lr, net, grads);
        accumulate(&mut sum, &values);
        steps += 1;
        progress(TrainProgress::Step {
            epoch,
            step: steps,
            loss: values,
        });
    }
    Ok((net, scale(&sum, steps), steps))
}

/// The loss of one step: SPEC §3.7's total for RaFlow's self-supervised set (with whatever
/// cues the supervision adds), or another method's loss set ([`SelfSupervisedLosses`]).
fn step_loss(
    ctx: &EpochContext,
    net: &Network,
    samples: &[Sample],
    dts: &[f32],
    x: &PairInput,
    output: &Output,
    targets: &LossTargets,
) -> Result<LossTerms, NnError> {
    Ok(match ctx.cfg.supervision.self_supervised {
        SelfSupervisedLosses::Raflow => total_loss(output, &x.pos1, &x.pos2, targets, &ctx.loss_weights),
        SelfSupervisedLosses::Pointpwc => self_supervised::pointpwc_loss(output, &x.pos1, &x.pos2),
        SelfSupervisedLosses::Jgwtf => {
            let warped = self_supervised::host_clouds(&(x.pos1.clone() + output.flow.clone()));
            let anchored: Vec<Vec<[f32; 3]>> = warped
                .iter()
                .zip(samples)
                .map(|(w, s)| self_supervised::anchored_points(w, &cmflow_samples::cloud_xyz(&s.pc2)))
                .collect();
            let reverse = reverse_clouds(samples, &anchored);
            let r1: Vec<&[[f32; 5]]> = reverse.iter().map(|(a, _)| a.as_slice()).collect();
            let r2: Vec<&[[f32; 5]]> = reverse.iter().map(|(_, p)| p.as_slice()).collect();
            let back = pair_input(&r1, &r2, dts, &ctx.model.neighbor_spec(), ctx.device)?;
            let backward = net.forward(ctx.model, &back, &ForwardOptions::default());
            self_supervised::jgwtf_loss(output, &x.pos1, &x.pos2, &anchored, backward.flow)
        }
    })
}

/// Points `x y z RCS v_r`, as samples hold them.
type RadarCloud = Vec<[f32; 5]>;

/// JGWTF's backward pass input per sample: the anchored points, carrying their source
/// points' features, to the source cloud. Time runs backwards, so the Doppler of both clouds
/// changes sign (RaFlow's static test and the inputs see a consistent reversed pair).
fn reverse_clouds(samples: &[Sample], anchored: &[Vec<[f32; 3]>]) -> Vec<(RadarCloud, RadarCloud)> {
    let reversed = |p: &[f32; 5], at: [f32; 3]| [at[0], at[1], at[2], p[3], -p[4]];
    samples
        .iter()
        .zip(anchored)
        .map(|(s, a)| {
            let from: Vec<[f32; 5]> = s.pc1.iter().zip(a).map(|(p, &at)| reversed(p, at)).collect();
            let to: Vec<[f32; 5]> = s.pc1.iter().map(|p| reversed(p, [p[0], p[1], p[2]])).collect();
            (from, to)
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use cmflow_samples::SampleInfo;
    use data::clips_for_fraction;

    fn sample(clip: &str, frame1: u32) -> Sample {
        let cloud = |k: f32| (0..40).map(|i| [i as f32 + k, 0.0, 0.0, 1.0, 0.0]).collect();
        let info = SampleInfo::new(clip, frame1, frame1 + 1, 0.1);
        Sample::new(info, cloud(0.0), cloud(0.5), [0.0; 16])
    }

    #[test]
    fn the_stopping_rule_waits_patience_epochs_after_the_best() {
        // Best at epoch 3, patience 2: epochs 4 and 5 run without improving, 6 does not.
        assert_eq!(converged(Some(2), Some(3), 4), None);
        assert_eq!(converged(Some(2), Some(3), 5), None);
        assert_eq!(converged(Some(2), Some(3), 6), Some(3));
        // Without patience, or before any validation, training goes on.
        assert_eq!(converged(None, Some(0), 50), None);
        assert_eq!(converged(Some(1), None, 9), None);
        // Patience 0: stop right after an epoch that did not improve.
        assert_eq!(converged(Some(0), Some(3), 4), Some(3));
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
