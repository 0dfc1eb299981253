//! Shared by `eval`, `baseline`, `viz` and `demo`: run a method (a trained model or a
//! non-learned baseline) over a split of a sample store and score every frame (SPEC §5).

use std::path::{Path, PathBuf};
use std::time::Instant;

use anyhow::Context;

use cmflow_eval::{FrameMetrics, IcpConfig, Prediction, Summary};
use cmflow_nn::infer::TrainedRun;
use cmflow_samples::{Sample, SampleStore};
use cmflow_vod::Split;

use crate::logging;

/// What makes the predictions.
pub enum Method {
    /// A trained network: its run folder and checkpoint file.
    Model { run: PathBuf, checkpoint: Option<PathBuf> },
    /// Point-to-point ICP between pc1 and pc2 (the paper's non-learned baseline).
    Icp(IcpConfig),
    /// The recorded ego motion as the flow of every point (what static accuracy can give).
    EgoOracle,
}

/// A method's predictions and scores on one split.
pub struct Scored {
    pub frames: Vec<FrameMetrics>,
    pub summary: Summary,
    /// Per sample, in store order.
    pub predictions: Vec<Prediction>,
    /// Seconds of prediction (not counting reading the samples), per frame pair.
    pub seconds_per_frame: f64,
}

/// Reads every sample of `split`, in manifest order (clips in order, frames consecutive).
pub fn load_split(store: &Path, split: Split) -> anyhow::Result<Vec<Sample>> {
    let samples = SampleStore::new(store).load_split(split, None)?;
    anyhow::ensure!(
        !samples.is_empty(),
        "{}: the {split} split has no samples",
        store.display()
    );
    Ok(samples)
}

/// The run folder of a checkpoint file (`RUN/best.safetensors` → `RUN`).
pub fn run_of_checkpoint(checkpoint: &Path) -> anyhow::Result<PathBuf> {
    let run = checkpoint.parent().map(Path::to_owned).unwrap_or_default();
    anyhow::ensure!(
        run.join("config.json").is_file(),
        "{}: no config.json beside the checkpoint (it must sit in its training run folder)",
        checkpoint.display()
    );
    Ok(run)
}

/// Runs `method` over `samples` and scores each frame.
pub fn score(method: &Method, samples: &[Sample], label: &str) -> anyhow::Result<Scored> {
    let bar = logging::progress_bar(samples.len() as u64, label);
    let start = Instant::now();
    let predictions = match method {
        Method::Model { run, checkpoint } => predict_with_model(run, checkpoint.as_deref(), samples, &|| bar.inc(1))?,
        Method::Icp(config) => samples
            .iter()
            .map(|s| {
                bar.inc(1);
                cmflow_eval::icp_baseline(s, config)
                    .map(|(p, _)| p)
                    .with_context(|| format!("ICP on {}", s.info.id))
            })
            .collect::<anyhow::Result<_>>()?,
        Method::EgoOracle => samples
            .iter()
            .map(|s| {
                bar.inc(1);
                cmflow_eval::ego_oracle(s)
            })
            .collect(),
    };
    let seconds_per_frame = start.elapsed().as_secs_f64() / samples.len().max(1) as f64;
    logging::clear_progress();
    let frames = samples
        .iter()
        .zip(&predictions)
        .map(|(s, p)| cmflow_eval::evaluate_sample(s, p))
        .collect::<Result<Vec<_>, _>>()
        .context("scoring")?;
    let summary = Summary::from_frames(&frames)?;
    Ok(Scored {
        frames,
        summary,
        predictions,
        seconds_per_frame,
    })
}

/// Loads a run's network for inference on the CPU.
pub fn load_model(run: &Path, checkpoint: Option<&Path>) -> anyhow::Result<TrainedRun> {
    cmflow_nn::infer::load_trained(run, checkpoint, &cmflow_nn::cpu_device())
        .with_context(|| format!("load the trained model of {}", run.display()))
}

/// Full clouds, batch 1, frame after frame; CMFlow(T)'s GRU state is restarted as in
/// training (`cmflow_nn::sequence::HiddenSchedule`).
fn predict_with_model(
    run: &Path,
    checkpoint: Option<&Path>,
    samples: &[Sample],
    tick: &dyn Fn(),
) -> anyhow::Result<Vec<Prediction>> {
    let trained = load_model(run, checkpoint)?;
    let mut runner = trained.sequence_runner(&cmflow_nn::cpu_device());
    let mut out = Vec::with_capacity(samples.len());
    for s in samples {
        let p = runner
            .next_pair(&s.info.place(), &s.pc1, &s.pc2, s.info.dt as f32)
            .with_context(|| format!("inference on {}", s.info.id))?;
        out.push(Prediction {
            flow: p.flow,
            pred_static: Some(p.static_mask),
            transform: Some(p.radar2_from_radar1),
        });
        tick();
    }
    Ok(out)
}
