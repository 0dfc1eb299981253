use std::path::PathBuf;

use anyhow::Context;

use cmflow_samples::{PrepareConfig, PrepareOptions, Progress, prepare};
use cmflow_supervision::Compat;
use cmflow_vod::{ClipSet, Split, builtin_cmflow_clips};

use crate::logging;

#[derive(clap::Args)]
pub struct Args {
    /// VoD root folder (holding radar/ and lidar/).
    #[arg(long)]
    root: PathBuf,
    /// Sample store to create or complete.
    #[arg(long)]
    out: PathBuf,
    /// Splits to prepare, comma separated.
    #[arg(long, value_delimiter = ',', default_value = "train,val,test")]
    splits: Vec<Split>,
    /// Clip list and split (TOML). Default: ROOT/splits.toml if present, else CMFlow's VoD split.
    #[arg(long)]
    split_file: Option<PathBuf>,
    /// Precomputed LiDAR tracks for the train split (label_track_pre layout: CLIP/FRAME.txt).
    #[arg(long)]
    tracks: Option<PathBuf>,
    /// Preparation config (TOML; see docs/sample-format.md). Flags override it.
    #[arg(long)]
    config: Option<PathBuf>,
    /// `fixed` (default) or `official` (reproduce the official code's box-centre quirk).
    #[arg(long)]
    compat: Option<Compat>,
}

fn clip_set(args: &Args) -> anyhow::Result<ClipSet> {
    let default_file = args.root.join("splits.toml");
    match &args.split_file {
        Some(path) => Ok(ClipSet::read(path)?),
        None if default_file.is_file() => {
            tracing::info!("clips and split from {}", default_file.display());
            Ok(ClipSet::read(&default_file)?)
        }
        None => {
            tracing::info!("clips and split: CMFlow's View-of-Delft split (built in)");
            Ok(builtin_cmflow_clips())
        }
    }
}

pub fn run(args: Args) -> anyhow::Result<()> {
    let mut config: PrepareConfig = match &args.config {
        Some(path) => super::read_config(path)?,
        None => PrepareConfig::default(),
    };
    if let Some(compat) = args.compat {
        config.compat = compat;
    }
    if !args.root.is_dir() {
        anyhow::bail!("--root {} is not a folder", args.root.display());
    }
    let options = PrepareOptions {
        root: args.root.clone(),
        store: args.out.clone(),
        splits: args.splits.clone(),
        clips: clip_set(&args)?,
        tracks: args.tracks.clone(),
        config,
    };
    let bar = std::sync::OnceLock::new();
    let on_progress = |event: Progress| match event {
        Progress::Start { pairs } => {
            let _ = bar.set(logging::progress_bar(pairs as u64, "prepare"));
        }
        Progress::Pair => {
            if let Some(b) = bar.get() {
                b.inc(1);
            }
        }
    };
    let result = prepare(&options, &on_progress);
    logging::clear_progress();
    let report = result
        .with_context(|| format!("prepare {} → {}", args.root.display(), args.out.display()))?;
    println!(
        "{}: {} samples written, {} reused from an earlier run",
        args.out.display(),
        report.written,
        report.reused
    );
    for s in &report.summaries {
        println!("{s}");
    }
    if report.boxes.duplicate_ids > 0 {
        println!(
            "warning: {} boxes share their track id with another box of the same frame; ground truth \
             needs labels with persistent track ids (VoD's tracking release)",
            report.boxes.duplicate_ids
        );
    }
    if report.boxes.unmatched > 0 || report.boxes.gated > 0 {
        println!(
            "boxes: {} seen, {} without a match in the next frame, {} over the flow gate",
            report.boxes.boxes, report.boxes.unmatched, report.boxes.gated
        );
    }
    if report.dropped_non_finite > 0 {
        println!(
            "{} radar points dropped for NaN/inf values",
            report.dropped_non_finite
        );
    }
    Ok(())
}
