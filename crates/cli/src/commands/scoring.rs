//! Shared by `eval`, `baseline`, `viz` and `demo`: run a method (a trained model or a
//! non-learned baseline) over a split of a sample store and score every frame (SPEC §5).

use std::path::{Path, PathBuf};

use anyhow::Context;

use cmflow_nn::infer::TrainedRun;
use cmflow_samples::{Sample, SampleStore};
use cmflow_vod::Split;

use crate::logging;

pub use cmflow_nn::scoring::{Method, Scored};

/// Each clip's recorded trajectory and `name`'s, for [`cmflow_viz::trajectory_pictures`].
pub fn recorded_and<'a>(
    trajectories: &'a [cmflow_eval::ClipTrajectory],
    name: &'a str,
) -> Vec<cmflow_viz::ClipRuns<'a>> {
    trajectories
        .iter()
        .map(|t| cmflow_viz::ClipRuns {
            clip: &t.clip,
            runs: vec![("recorded", &t.recorded), (name, &t.predicted)],
        })
        .collect()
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

/// Runs `method` over `samples` and scores each frame, with a progress bar.
pub fn score(method: &Method, samples: &[Sample], label: &str) -> anyhow::Result<Scored> {
    let bar = logging::progress_bar(samples.len() as u64, label);
    let scored = cmflow_nn::scoring::score(method, samples, &|| bar.inc(1));
    logging::clear_progress();
    Ok(scored?)
}

/// Loads a run's network for inference on the CPU.
pub fn load_model(run: &Path, checkpoint: Option<&Path>) -> anyhow::Result<TrainedRun> {
    cmflow_nn::infer::load_trained(run, checkpoint, &cmflow_nn::cpu_device())
        .with_context(|| format!("load the trained model of {}", run.display()))
}
