use std::path::PathBuf;

use anyhow::Context;

use cmflow_samples::{
    FlowSource, PrepareConfig, PrepareError, PrepareOptions, PrepareReport, Progress, TrackSource, prepare,
};
use cmflow_supervision::Compat;
use cmflow_vod::{Split, clips_of_log};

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
    #[arg(long, conflicts_with_all = ["detections", "no_lidar"])]
    tracks: Option<PathBuf>,
    /// External 3D detections for the train split, tracked by cmflow: DIR/CLIP.txt (AB3DMOT
    /// layout) or DIR/CLIP/FRAME.txt / DIR/FRAME.txt (KITTI lines with a score).
    /// Default (neither --tracks nor --detections): cmflow's own LiDAR detector.
    #[arg(long, conflicts_with = "no_lidar")]
    detections: Option<PathBuf>,
    /// Keep detections with at least this score (default: keep all).
    #[arg(long, default_value_t = f64::NEG_INFINITY, allow_negative_numbers = true)]
    min_score: f64,
    /// No LiDAR cue for the train split (no foreground labels).
    #[arg(long)]
    no_lidar: bool,
    /// Precomputed optical flow for the train split: DIR/FRAME1.flo or DIR/FRAME1.png (KITTI
    /// 16-bit), frame 1 → frame 2 (e.g. RAFT output). Default: cmflow's own estimator.
    #[arg(long, conflicts_with = "no_camera")]
    flow: Option<PathBuf>,
    /// No camera cue for the train split (no optical flow).
    #[arg(long)]
    no_camera: bool,
    /// Preparation config (TOML; see docs/sample-format.md). Flags override it.
    #[arg(long)]
    config: Option<PathBuf>,
    /// `fixed` (default) or `official` (reproduce the official code's box-centre quirk).
    #[arg(long)]
    compat: Option<Compat>,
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
    let tracks = match (&args.tracks, &args.detections, args.no_lidar) {
        (_, _, true) => None,
        (Some(dir), _, _) => Some(TrackSource::Precomputed(dir.clone())),
        (None, Some(dir), _) => Some(TrackSource::Detections {
            dir: dir.clone(),
            min_score: args.min_score,
        }),
        (None, None, false) => Some(TrackSource::Detector(config.detector.clone())),
    };
    let flow = match (&args.flow, args.no_camera) {
        (_, true) => None,
        (Some(dir), _) => Some(FlowSource::Precomputed(dir.clone())),
        (None, false) => Some(FlowSource::Estimate(config.optical_flow.clone())),
    };
    let options = PrepareOptions {
        root: args.root.clone(),
        store: args.out.clone(),
        splits: args.splits.clone(),
        clips: clips_of_log(&args.root, args.split_file.as_deref())?,
        tracks,
        flow,
        config,
    };
    let report = prepare_with_bar(&options)
        .with_context(|| format!("prepare {} → {}", args.root.display(), args.out.display()))?;
    print_report(&args.out, &report);
    Ok(())
}

/// [`prepare`] with a progress bar over the pairs (shared by `prepare` and `demo`).
pub fn prepare_with_bar(options: &PrepareOptions) -> Result<PrepareReport, PrepareError> {
    let bar = std::sync::OnceLock::new();
    let result = prepare(options, &|event| match event {
        Progress::Start { pairs } => {
            let _ = bar.set(logging::progress_bar(pairs as u64, "prepare"));
        }
        Progress::Pair => {
            if let Some(b) = bar.get() {
                b.inc(1);
            }
        }
    });
    logging::clear_progress();
    result
}

/// Prints what a prepare run did: counts, per-split statistics, warnings and the pseudo-label
/// quality table.
pub fn print_report(store: &std::path::Path, report: &PrepareReport) {
    println!(
        "{}: {} samples written, {} reused from an earlier run",
        store.display(),
        report.written,
        report.reused
    );
    for s in &report.summaries {
        println!("{s}");
    }
    for (what, boxes) in [("annotated", &report.boxes), ("tracked", &report.track_boxes)] {
        if boxes.duplicate_ids > 0 {
            println!(
                "warning: {} {what} boxes share their track id with another box of the same frame; box flow \
                 needs persistent track ids (for annotations: VoD's tracking release)",
                boxes.duplicate_ids
            );
        }
        if boxes.unmatched > 0 || boxes.gated > 0 {
            println!(
                "{what} boxes: {} seen, {} without a match in the next frame, {} over the flow gate",
                boxes.boxes, boxes.unmatched, boxes.gated
            );
        }
        if boxes.doppler_overruled > 0 {
            println!(
                "{what} boxes: {} moved against the radar's radial velocities and took the ego motion (Doppler check)",
                boxes.doppler_overruled
            );
        }
    }
    if report.camera_absent > 0 {
        println!(
            "{} train pairs without a camera cue (missing image or flow file)",
            report.camera_absent
        );
    }
    if report.dropped_non_finite > 0 {
        println!("{} radar points dropped for NaN/inf values", report.dropped_non_finite);
    }
    if let Some(q) = &report.quality {
        println!("\n{q}");
    }
}
