use std::path::PathBuf;

use anyhow::Context;
use cmflow_samples::{PrepareConfig, RadarStatsParams, RadarStatsRequest, log_clips, radar_stats};
use cmflow_vod::{FrameId, Split};

#[derive(clap::Args)]
pub struct Args {
    /// Root of a View-of-Delft-layout log (real or simulated).
    #[arg(long)]
    root: PathBuf,
    /// Clip list and split (TOML). Default: `ROOT/splits.toml` when present, else every radar
    /// frame of the log (consecutive frame ids are paired).
    #[arg(long)]
    split_file: Option<PathBuf>,
    /// Only the clips of this split (train, val or test), from the clip list; a log without
    /// one takes CMFlow's View-of-Delft split.
    #[arg(long)]
    split: Option<Split>,
    /// Only frames in this inclusive range, `A..B`.
    #[arg(long, value_parser = parse_frames)]
    frames: Option<(FrameId, FrameId)>,
    /// Preparation config (TOML) for the filter's height band, image size and label folder.
    #[arg(long)]
    config: Option<PathBuf>,
    /// Print the statistics as JSON.
    #[arg(long)]
    json: bool,
}

fn parse_frames(s: &str) -> Result<(FrameId, FrameId), String> {
    let (a, b) = s
        .split_once("..")
        .ok_or_else(|| format!("{s:?}: expected A..B, e.g. 0..500"))?;
    let parse = |t: &str| t.trim().parse::<FrameId>().map_err(|e| format!("{t:?}: {e}"));
    let (a, b) = (parse(a)?, parse(b)?);
    if a > b {
        return Err(format!("{s:?}: the range is empty ({a} > {b})"));
    }
    Ok((a, b))
}

pub fn run(args: Args) -> anyhow::Result<()> {
    let clips = match (log_clips(&args.root, args.split_file.as_deref())?, args.split) {
        // A split asked of a log without a clip list: CMFlow's View-of-Delft split.
        (None, Some(_)) => {
            tracing::info!("clips and split: CMFlow's View-of-Delft split (built in)");
            Some(cmflow_vod::builtin_cmflow_clips())
        }
        (clips, _) => clips,
    };
    let prepare = match &args.config {
        Some(path) => super::read_config(path)?,
        None => PrepareConfig::default(),
    };
    let request = RadarStatsRequest {
        root: args.root.clone(),
        clips,
        split: args.split,
        frames: args.frames,
        prepare,
        params: RadarStatsParams::default(),
    };
    let stats = radar_stats(&request).with_context(|| format!("radar statistics of {}", args.root.display()))?;
    if args.json {
        println!("{}", serde_json::to_string_pretty(&stats)?);
    } else {
        print!("{stats}");
    }
    Ok(())
}
