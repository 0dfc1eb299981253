use std::path::PathBuf;

use anyhow::Context;
use cmflow_samples::{PrepareConfig, RadarStats, RadarStatsParams, RadarStatsRequest, log_clips, radar_stats};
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
        print!("{}", render(&stats));
    }
    Ok(())
}

/// The statistics as an aligned two-column table (also in the demo report).
pub fn render(s: &RadarStats) -> String {
    let pct = |v: Option<f64>| v.map_or("–".into(), |v| format!("{:.1} %", 100.0 * v));
    let spread = |v: Option<cmflow_samples::radar_stats::Spread>, unit: &str| {
        v.map_or("–".into(), |v| {
            format!("{:.1} / {:.1} / {:.1}{unit}", v.p10, v.median, v.p90)
        })
    };
    let mps = |v: Option<cmflow_samples::radar_stats::Spread>| {
        v.map_or("–".into(), |v| {
            format!("{:.3} / {:.3} / {:.3} m/s", v.p10, v.median, v.p90)
        })
    };
    let rows = [
        ("frames (annotated)", format!("{} ({})", s.frames, s.annotated_frames)),
        ("points after the filter", s.points.to_string()),
        ("points per frame p10 / median / p90", spread(s.points_per_frame, "")),
        ("beyond 30 m", pct(s.fraction_beyond_30m)),
        ("beyond 50 m", pct(s.fraction_beyond_50m)),
        ("RCS p10 / median / p90", spread(s.rcs_dbsm, " dBsm")),
        ("points of annotated frames within 50 m", s.doppler_points.to_string()),
        (
            "static σ of v_r_comp (1.4826·MAD, |v| < 0.3)",
            s.static_sigma_mps.map_or("–".into(), |v| format!("{v:.3} m/s")),
        ),
        ("|v_r_comp| > 0.3 outside every box", pct(s.off_box_large_doppler)),
        ("|v_r_comp| > 0.3 inside a box", pct(s.in_box_large_doppler)),
        ("points inside any box", pct(s.in_box_share)),
        ("consecutive annotated pairs", s.pairs.to_string()),
        ("truly moving points", s.moving_points.to_string()),
        ("movers with |v_r_comp| < 0.3 (unseen by S^v)", pct(s.slow_mover_share)),
        ("S^v false-moving rate", pct(s.sv_false_moving_rate)),
        (
            "Doppler ego-velocity fit: frames (failed)",
            format!("{} ({})", s.doppler_fit_frames, s.doppler_fit_failures),
        ),
        (
            "Doppler fit inliers p10 / median / p90",
            s.doppler_inlier_share.map_or("–".into(), |v| {
                format!(
                    "{:.1} / {:.1} / {:.1} %",
                    100.0 * v.p10,
                    100.0 * v.median,
                    100.0 * v.p90
                )
            }),
        ),
        (
            "Doppler fit residual σ p10 / median / p90",
            mps(s.doppler_residual_sigma_mps),
        ),
        (
            "|fit − odometer velocity| p10 / median / p90",
            mps(s.doppler_vs_odometer_mps),
        ),
    ];
    let width = rows.iter().map(|(k, _)| k.chars().count()).max().unwrap_or(0);
    rows.iter().map(|(k, v)| format!("{k:<width$}  {v}\n")).collect()
}
