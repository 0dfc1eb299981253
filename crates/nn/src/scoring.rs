//! Run a method (a trained model or a non-learned baseline) over samples of a store and score
//! every frame (SPEC §5): what `eval`, `baseline`, `viz`, `demo` and `study` share.

use std::path::{Path, PathBuf};
use std::time::Instant;

use cmflow_eval::{DopplerEgoConfig, FrameMetrics, GraphPriorConfig, IcpConfig, Prediction, Summary};
use cmflow_samples::Sample;

use crate::error::NnError;
use crate::infer::load_trained;
use crate::saved_predictions::{SavedError, SavedFormat, read_saved_predictions};

/// What makes the predictions.
#[derive(Clone, Debug)]
pub enum Method {
    /// A trained network: its run folder and checkpoint file (`best.safetensors` when None);
    /// with `doppler_ego`, its ego motion is replaced by the radar's Doppler ego motion
    /// (test-time Doppler ego, [`cmflow_eval::with_doppler_ego`]).
    Model {
        run: PathBuf,
        checkpoint: Option<PathBuf>,
        doppler_ego: Option<DopplerEgoConfig>,
    },
    /// Point-to-point ICP between pc1 and pc2 (the paper's non-learned baseline).
    Icp(IcpConfig),
    /// Graph Prior: per-pair optimisation of the flow (Chamfer + graph-Laplacian prior).
    GraphPrior(GraphPriorConfig),
    /// The recorded ego motion as the flow of every point (what static accuracy can give).
    EgoOracle,
    /// The radar's Doppler ego motion as every point's flow, the Doppler fit's inliers as the
    /// static mask: learning-free, radar only.
    Doppler(DopplerEgoConfig),
    /// Predictions another process saved under `dir` ([`crate::saved_predictions`]).
    Saved { dir: PathBuf, format: SavedFormat },
}

/// A method's predictions and scores on one split.
#[derive(Clone, Debug)]
pub struct Scored {
    pub frames: Vec<FrameMetrics>,
    pub summary: Summary,
    /// Per sample, in store order.
    pub predictions: Vec<Prediction>,
    /// Seconds of prediction (not counting reading the samples), per frame pair.
    pub seconds_per_frame: f64,
}

/// Why scoring failed.
#[derive(Debug, thiserror::Error)]
pub enum ScoreError {
    // `error`, not `source`: the message carries it, so an error chain does not print it twice.
    #[error("load the trained model of {run}: {error}")]
    Model { run: PathBuf, error: NnError },
    #[error("{method} on {sample}: {message}")]
    Predict {
        method: &'static str,
        sample: String,
        message: String,
    },
    #[error("scoring: {0}")]
    Eval(#[from] cmflow_eval::EvalError),
    #[error("sample store: {0}")]
    Store(#[from] cmflow_samples::SampleError),
    #[error("saved predictions: {0}")]
    Saved(#[from] SavedError),
}

/// Runs `method` over `samples` (in store order, so CMFlow(T)'s state follows the clips) and
/// scores each frame; `tick` is called once per sample.
pub fn score(method: &Method, samples: &[Sample], tick: &dyn Fn()) -> Result<Scored, ScoreError> {
    let start = Instant::now();
    let predictions = match method {
        Method::Model {
            run,
            checkpoint,
            doppler_ego,
        } => {
            let network = predict_with_model(run, checkpoint.as_deref(), samples, tick)?;
            match doppler_ego {
                Some(config) => replace_ego_by_doppler(samples, network, config),
                None => network,
            }
        }
        Method::Doppler(config) => {
            let egos = cmflow_eval::doppler_ego_sequence(samples, config);
            samples
                .iter()
                .zip(egos)
                .map(|(s, ego)| {
                    tick();
                    ego.map(|ego| cmflow_eval::doppler_prediction(s, &ego))
                        .map_err(|e| ScoreError::Predict {
                            method: "Doppler",
                            sample: s.info.id.clone(),
                            message: e.to_string(),
                        })
                })
                .collect::<Result<_, _>>()?
        }
        Method::Icp(config) => samples
            .iter()
            .map(|s| {
                tick();
                cmflow_eval::icp_baseline(s, config)
                    .map(|(p, _)| p)
                    .map_err(|e| ScoreError::Predict {
                        method: "ICP",
                        sample: s.info.id.clone(),
                        message: e.to_string(),
                    })
            })
            .collect::<Result<_, _>>()?,
        Method::GraphPrior(config) => samples
            .iter()
            .map(|s| {
                tick();
                cmflow_eval::graph_prior_baseline(s, config).map_err(|e| ScoreError::Predict {
                    method: "Graph Prior",
                    sample: s.info.id.clone(),
                    message: e.to_string(),
                })
            })
            .collect::<Result<_, _>>()?,
        Method::EgoOracle => samples
            .iter()
            .map(|s| {
                tick();
                cmflow_eval::ego_oracle(s)
            })
            .collect(),
        Method::Saved { dir, format } => read_saved_predictions(dir, *format, samples)?,
    };
    let seconds_per_frame = start.elapsed().as_secs_f64() / samples.len().max(1) as f64;
    let frames = samples
        .iter()
        .zip(&predictions)
        .map(|(s, p)| cmflow_eval::evaluate_sample(s, p))
        .collect::<Result<Vec<_>, _>>()?;
    let summary = Summary::from_frames(&frames)?;
    Ok(Scored {
        frames,
        summary,
        predictions,
        seconds_per_frame,
    })
}

impl Method {
    /// The Doppler settings this method uses, if any.
    fn doppler_mut(&mut self) -> Option<&mut DopplerEgoConfig> {
        match self {
            Method::Doppler(config) => Some(config),
            Method::Model { doppler_ego, .. } => doppler_ego.as_mut(),
            _ => None,
        }
    }

    /// Fills in the radar's mounting where the method's Doppler rotation needs it, calibrated
    /// on `store`'s train split; a method without Doppler is returned as it is.
    pub fn calibrated_on(self, store: &Path) -> Result<Self, ScoreError> {
        self.calibrated_with(|| Ok(cmflow_eval::calibrate_yaw_rate_on_store(store)?.model))
    }

    /// [`Self::calibrated_on`] with the mounting from `mounting`, called only when it is
    /// needed (a study calibrates once for all its runs).
    pub fn calibrated_with(
        mut self,
        mounting: impl FnOnce() -> Result<cmflow_geometry::YawRateModel, ScoreError>,
    ) -> Result<Self, ScoreError> {
        if let Some(config) = self.doppler_mut()
            && config.needs_calibration()
        {
            config.yaw = Some(mounting()?);
        }
        Ok(self)
    }
}

/// Test-time Doppler ego: each pair's network prediction with the Doppler ego motion on its
/// static points. A pair whose Doppler fit fails (too few returns, no consensus) keeps the
/// network's own ego motion, with a warning naming the pair.
fn replace_ego_by_doppler(samples: &[Sample], network: Vec<Prediction>, config: &DopplerEgoConfig) -> Vec<Prediction> {
    let egos = cmflow_eval::doppler_ego_sequence(samples, config);
    samples
        .iter()
        .zip(network)
        .zip(egos)
        .map(|((s, p), ego)| match ego {
            Ok(ego) => cmflow_eval::with_doppler_ego(s, &p, &ego),
            Err(e) => {
                tracing::warn!("{e}; the network's own ego motion is kept for this pair");
                p
            }
        })
        .collect()
}

/// Full clouds, batch 1, frame after frame on the CPU; CMFlow(T)'s GRU state is restarted as
/// in training ([`crate::model::HiddenSchedule`]).
fn predict_with_model(
    run: &Path,
    checkpoint: Option<&Path>,
    samples: &[Sample],
    tick: &dyn Fn(),
) -> Result<Vec<Prediction>, ScoreError> {
    let trained = load_trained(run, checkpoint, &crate::cpu_device()).map_err(|error| ScoreError::Model {
        run: run.to_owned(),
        error,
    })?;
    let mut runner = trained.sequence_runner(&crate::cpu_device());
    let mut out = Vec::with_capacity(samples.len());
    for s in samples {
        let p = runner
            .next_pair(&s.info.place(), &s.pc1, &s.pc2, s.info.dt as f32)
            .map_err(|e| ScoreError::Predict {
                method: "the model",
                sample: s.info.id.clone(),
                message: e.to_string(),
            })?;
        out.push(Prediction {
            flow: p.flow,
            pred_static: Some(p.static_mask),
            transform: Some(p.radar2_from_radar1),
        });
        tick();
    }
    Ok(out)
}
