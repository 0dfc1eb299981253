//! Shared by `eval`, `baseline`, `viz` and `demo`: run a method (a trained model or a
//! non-learned baseline) over a split of a sample store and score every frame (SPEC §5).

use std::path::{Path, PathBuf};
use std::time::Instant;

use anyhow::Context;

use cmflow_eval::{FrameMetrics, IcpConfig, Prediction, Summary, TrajectoryMetrics};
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
    let store = SampleStore::new(store);
    let manifest = store.read_manifest(split)?;
    anyhow::ensure!(
        !manifest.samples.is_empty(),
        "{}: the {split} split has no samples",
        store.root().display()
    );
    manifest
        .samples
        .iter()
        .map(|entry| store.load(split, entry).map_err(anyhow::Error::from))
        .collect()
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

/// One clip's chained odometry: predicted and recorded poses in the first radar frame.
pub struct ClipTrajectory {
    pub clip: String,
    pub metrics: TrajectoryMetrics,
    pub predicted: Vec<[f64; 16]>,
    pub recorded: Vec<[f64; 16]>,
}

/// Long-term odometry of each clip of the split: the chained predicted ego motion against the
/// chained recorded one (SPEC §5). Clips whose pairs are not consecutive are split there.
pub fn clip_trajectories(samples: &[Sample], predictions: &[Prediction]) -> anyhow::Result<Vec<ClipTrajectory>> {
    let mut out = Vec::new();
    let mut start = 0;
    for i in 1..=samples.len() {
        let breaks = i == samples.len()
            || samples[i].info.clip != samples[i - 1].info.clip
            || samples[i].info.frame1 != samples[i - 1].info.frame2;
        if !breaks {
            continue;
        }
        let range = start..i;
        start = i;
        let Some(pred) = range
            .clone()
            .map(|k| predictions[k].transform)
            .collect::<Option<Vec<[f32; 16]>>>()
        else {
            continue;
        };
        let gt: Vec<[f32; 16]> = range.clone().map(|k| samples[k].radar2_from_radar1).collect();
        let (pred, gt) = (cmflow_eval::chain(&pred)?, cmflow_eval::chain(&gt)?);
        let metrics = cmflow_eval::compare_trajectories(&pred, &gt)?;
        out.push(ClipTrajectory {
            clip: samples[range.start].info.clip.clone(),
            metrics,
            predicted: pred,
            recorded: gt,
        });
    }
    Ok(out)
}

/// Writes the trajectory plot of one clip: recorded vs predicted positions seen from above.
pub fn plot_trajectory(path: &Path, clip: &str, runs: &[(&str, &[[f64; 16]])]) -> anyhow::Result<()> {
    let series: Vec<cmflow_viz::Series> = runs
        .iter()
        .map(|(name, poses)| {
            // Radar frame: x forward, y left; plotted with y to the left as on a map.
            cmflow_viz::Series::new(*name, poses.iter().map(|p| (-p[7], p[3])).collect())
        })
        .collect();
    let mut spec = cmflow_viz::PlotSpec::new(
        format!("{clip}: trajectory in the first radar frame"),
        "−y (right) [m]",
        "x (forward) [m]",
    );
    spec.equal_axes = true;
    cmflow_viz::line_plot(path, &spec, &series)?;
    Ok(())
}

/// One line per clip: ATE, final error, drift.
pub fn trajectory_lines(trajectories: &[ClipTrajectory]) -> String {
    let mut s = String::from("| clip | frames | path [m] | ATE [m] | final error [m] | drift [%/100 m] |\n");
    s.push_str("| --- | --- | --- | --- | --- | --- |\n");
    for ClipTrajectory { clip, metrics: m, .. } in trajectories {
        s.push_str(&format!(
            "| {clip} | {} | {:.1} | {:.3} | {:.3} | {} |\n",
            m.frames,
            m.path_length_m,
            m.ate_rmse_m,
            m.final_error_m,
            m.drift_percent_per_100m.map_or("–".into(), |d| format!("{d:.2}"))
        ));
    }
    s
}
