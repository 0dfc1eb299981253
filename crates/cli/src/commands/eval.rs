//! `cmflow eval`: score a trained model, or predictions saved by another process, on a split of
//! a sample store (full clouds, batch 1, predicted mask; SPEC §5), with the paper's Table 1
//! layout, JSON, per-frame CSV and the long-term odometry of each clip.

use std::path::{Path, PathBuf};

use anyhow::Context;

use cmflow_vod::Split;

use cmflow_nn::saved_predictions::SavedFormat;

use super::scoring::{self, Method, Scored};

#[derive(clap::Args)]
pub struct Args {
    /// Training run folder (uses its best.safetensors).
    #[arg(long, conflicts_with_all = ["checkpoint", "predictions"], required_unless_present_any = ["checkpoint", "predictions"])]
    run: Option<PathBuf>,
    /// A checkpoint file inside a training run folder (for example RUN/last.safetensors).
    #[arg(long, conflicts_with = "predictions")]
    checkpoint: Option<PathBuf>,
    /// Instead of a model: score predictions saved under this folder by another process
    /// (`cmflow infer`'s pairs/*.safetensors, or the official code's --save_res JSON; see
    /// --format), matched to the store's samples.
    #[arg(long)]
    predictions: Option<PathBuf>,
    /// The format of --predictions: cmflow (`<f1>_<f2>.safetensors`, matched by frame ids) or
    /// official (`<index>.json` with pc1, pred_f, pred_m, pred_t; index = the pair's place in
    /// the split, its pc1 must be the sample's to 1e-4 m).
    #[arg(long, value_enum, default_value_t = SavedFormatArg::Cmflow, requires = "predictions")]
    format: SavedFormatArg,
    /// Sample store made by `cmflow prepare`.
    #[arg(long)]
    store: PathBuf,
    #[arg(long, default_value = "test")]
    split: Split,
    /// Where the ego motion comes from: the network's own (Kabsch on its static points), or
    /// the radar's Doppler (test-time Doppler ego: the static points' flow is recomputed from
    /// it; the radar's mounting is calibrated once on the store's train split).
    #[arg(long, value_enum, default_value_t = EgoSource::Network)]
    ego: EgoSource,
    #[command(flatten)]
    outputs: Outputs,
}

/// `--format`.
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
enum SavedFormatArg {
    Cmflow,
    Official,
}

/// `--ego`: whose ego motion a network's prediction uses.
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum EgoSource {
    Network,
    Doppler,
}

/// Where the scores go besides the printed tables (shared with `baseline`).
#[derive(clap::Args)]
pub struct Outputs {
    /// Write the summary (and every trajectory's metrics) as JSON here.
    #[arg(long)]
    json: Option<PathBuf>,
    /// Write one CSV row of metrics per frame pair here.
    #[arg(long)]
    per_frame: Option<PathBuf>,
    /// Write a trajectory picture per clip (predicted vs recorded odometry) into this folder.
    #[arg(long)]
    plots: Option<PathBuf>,
}

/// The run folder and checkpoint of `--run` / `--checkpoint`.
fn model_method(run: Option<&Path>, checkpoint: Option<&Path>) -> anyhow::Result<(PathBuf, Option<PathBuf>)> {
    match (run, checkpoint) {
        (Some(run), _) => Ok((run.to_owned(), None)),
        (None, Some(ck)) => Ok((scoring::run_of_checkpoint(ck)?, Some(ck.to_owned()))),
        (None, None) => anyhow::bail!("give --run or --checkpoint"),
    }
}

/// Writes the outputs every scoring command shares and prints the tables.
pub fn report(
    name: &str,
    scored: &Scored,
    samples: &[cmflow_samples::Sample],
    outputs: &Outputs,
) -> anyhow::Result<()> {
    let (json, per_frame, plots) = (
        outputs.json.as_deref(),
        outputs.per_frame.as_deref(),
        outputs.plots.as_deref(),
    );
    println!("{}", cmflow_eval::markdown_table(&[(name, &scored.summary)]));
    println!(
        "{} frame pairs, {:.1} ms per pair ({:.1} pairs/s)",
        scored.frames.len(),
        1e3 * scored.seconds_per_frame,
        1.0 / scored.seconds_per_frame.max(1e-12)
    );
    if let Some(bucketed) = &scored.summary.bucketed {
        println!("\nBucketed EPE (Argoverse 2, 2024): per class, static EPE [m] / dynamic EPE normalised by speed:\n");
        println!("{}", cmflow_eval::bucketed_table(&[(name, bucketed)]));
    }
    let trajectories = cmflow_eval::clip_trajectories(samples, &scored.predictions)?;
    if !trajectories.is_empty() {
        println!("\nLong-term odometry (chained ego motion, no loop closure):\n");
        println!("{}", cmflow_eval::trajectory_table(&trajectories));
    }
    if let Some(dir) = plots {
        for path in cmflow_viz::trajectory_pictures(dir, &super::scoring::recorded_and(&trajectories, name))? {
            println!("trajectory picture: {}", path.display());
        }
    }
    if let Some(path) = per_frame {
        cmflow_eval::write_per_frame_csv(path, &scored.frames)?;
        println!("per-frame metrics: {}", path.display());
    }
    if let Some(path) = json {
        let value = serde_json::json!({
            "method": name,
            "summary": scored.summary,
            "ms_per_frame": 1e3 * scored.seconds_per_frame,
            "trajectories": trajectories.iter().map(|t| serde_json::json!({"clip": t.clip, "metrics": t.metrics})).collect::<Vec<_>>(),
        });
        cmflow_eval::write_json(path, &value)?;
        println!("summary: {}", path.display());
    }
    Ok(())
}

pub fn run(args: Args) -> anyhow::Result<()> {
    if let Some(dir) = &args.predictions {
        let samples = scoring::load_split(&args.store, args.split)?;
        let format = match args.format {
            SavedFormatArg::Cmflow => SavedFormat::Cmflow,
            SavedFormatArg::Official => SavedFormat::Official,
        };
        let method = Method::Saved {
            dir: dir.clone(),
            format,
        };
        let name = dir.display().to_string();
        let scored = scoring::score(&method, &samples, "eval").with_context(|| format!("evaluate {name}"))?;
        return report(&name, &scored, &samples, &args.outputs);
    }
    let (run, checkpoint) = model_method(args.run.as_deref(), args.checkpoint.as_deref())?;
    let samples = scoring::load_split(&args.store, args.split)?;
    let name = run
        .file_name()
        .map_or("model".into(), |n| n.to_string_lossy().into_owned());
    let doppler_ego = match args.ego {
        EgoSource::Network => None,
        EgoSource::Doppler => Some(cmflow_eval::DopplerEgoConfig::default()),
    };
    let method = Method::Model {
        run,
        checkpoint,
        doppler_ego,
    }
    .calibrated_on(&args.store)?;
    let scored = scoring::score(&method, &samples, "eval").with_context(|| format!("evaluate {name}"))?;
    report(&name, &scored, &samples, &args.outputs)
}
