//! `cmflow infer`: the radar-only runtime ([`cmflow_nn::infer::infer_clip`]) on one clip of a
//! log: reads nothing but the radar scans and the radar calibration, and writes per pair the
//! flow, static probability, mask and ego transform, plus the chained trajectory.

use std::path::PathBuf;

use anyhow::Context;

use cmflow_nn::infer::{InferProgress, LogLayout, RadarOnlyOptions, RadarRuntime, infer_clip, infer_two_clouds};

use super::scoring;
use crate::logging;

#[derive(clap::Args)]
pub struct Args {
    /// A checkpoint inside a training run folder (for example RUN/best.safetensors).
    #[arg(long)]
    checkpoint: PathBuf,
    /// Log root (only the radar scans and their calibration are read).
    #[arg(long, required_unless_present = "pc1", requires = "clip")]
    root: Option<PathBuf>,
    /// The log's layout: vod (radar/training/velodyne) or tj4d (TJ4DRadSet's
    /// training/velodyne, 8 columns; Power takes RCS's place).
    #[arg(long, value_enum, default_value_t = LayoutArg::Vod)]
    layout: LayoutArg,
    /// Clip name. vod: from ROOT/splits.toml when the log has one, else the built-in CMFlow
    /// clip list; tj4d: `tj4d_<first frame>`, a run of consecutive scans.
    #[arg(long, requires = "root")]
    clip: Option<String>,
    /// Instead of a log: frame 1 of a pair of clouds from any radar, a float32 binary (a record
    /// of the --columns numbers per point) or a NumPy .npy array (points × columns, float32 or
    /// float64). Used as given: no field-of-view or height filter.
    #[arg(long, conflicts_with_all = ["root", "clip"], requires_all = ["pc2", "columns"])]
    pc1: Option<PathBuf>,
    /// Frame 2 of the pair (same format as --pc1).
    #[arg(long, requires = "pc1")]
    pc2: Option<PathBuf>,
    /// What each column of --pc1/--pc2 holds, in order: x, y, z, v_r (the measured radial
    /// velocity, m/s), rcs; any other name (`_`, range, power…) is read past. Without rcs the
    /// RCS feature is 0, which the model did not see in training (a warning says so).
    #[arg(long, value_parser = str::parse::<cmflow_vod::PointColumns>, requires = "pc1")]
    columns: Option<cmflow_vod::PointColumns>,
    /// Output folder: pairs/FRAME1_FRAME2.safetensors, predictions.jsonl, trajectory.csv and
    /// trajectory.png.
    #[arg(long)]
    out: PathBuf,
    /// Camera image size for the field-of-view filter (SPEC §1.2); VoD's by default, so that
    /// no camera file is read (tj4d: the frame's own image when it is there).
    #[arg(long, num_args = 2, value_names = ["WIDTH", "HEIGHT"], default_values_t = [1936u32, 1216])]
    image_size: Vec<u32>,
    /// Frame interval in seconds (the radar's 10 Hz).
    #[arg(long, default_value_t = 0.1)]
    dt: f64,
    /// Keep points with z in this range, metres (SPEC §1.2).
    #[arg(long, num_args = 2, value_names = ["MIN", "MAX"], default_values_t = [-3.0f64, 3.0])]
    z_range: Vec<f64>,
    /// Whose ego motion the output uses: the network's, or the radar's Doppler on the points
    /// the network calls static (docs/doppler.md).
    #[arg(long, value_enum, default_value_t = super::eval::EgoSource::Network)]
    ego: super::eval::EgoSource,
    /// With `--ego doppler`: where the rotation comes from (yaw-rate needs the radar's
    /// mounting: `--mounting`, or the one a cue-d run calibrated, from its config.json).
    #[arg(long, value_enum, default_value_t = super::baseline::RotationArg::YawRate)]
    doppler_rotation: super::baseline::RotationArg,
    /// The radar's mounting for the yaw-rate rotation: its forward offset from the rear axle in
    /// metres, and optionally its lateral-per-forward misalignment (`2.5` or `2.5,-0.006`).
    #[arg(long, value_parser = parse_mounting)]
    mounting: Option<cmflow_geometry::YawRateModel>,
}

/// `--layout`.
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
enum LayoutArg {
    Vod,
    Tj4d,
}

impl From<LayoutArg> for LogLayout {
    fn from(layout: LayoutArg) -> Self {
        match layout {
            LayoutArg::Vod => LogLayout::Vod,
            LayoutArg::Tj4d => LogLayout::Tj4d,
        }
    }
}

fn parse_mounting(s: &str) -> Result<cmflow_geometry::YawRateModel, String> {
    let parts: Vec<&str> = s.split(',').map(str::trim).collect();
    let number = |t: &str| t.parse::<f64>().map_err(|e| format!("{t:?}: {e}"));
    let (forward, lateral) = match parts.as_slice() {
        [f] => (number(f)?, 0.0),
        [f, l] => (number(f)?, number(l)?),
        _ => return Err(format!("{s:?}: expected FORWARD_M or FORWARD_M,LATERAL_PER_FORWARD")),
    };
    if !(forward.is_finite() && forward.abs() >= 0.1 && lateral.is_finite()) {
        return Err(format!(
            "{s:?}: the forward offset must be finite and at least 0.1 m from zero"
        ));
    }
    Ok(cmflow_geometry::YawRateModel {
        forward_offset_m: forward,
        lateral_per_forward: lateral,
    })
}

/// The Doppler ego settings of `--ego doppler`, or `None` for the network's own ego motion.
fn doppler_ego(
    args: &Args,
    trained: &cmflow_nn::infer::TrainedRun,
) -> anyhow::Result<Option<cmflow_eval::DopplerEgoConfig>> {
    if args.ego == super::eval::EgoSource::Network {
        return Ok(None);
    }
    Ok(Some(trained.doppler_ego(args.doppler_rotation.into(), args.mounting)?))
}

pub fn run(args: Args) -> anyhow::Result<()> {
    let run = scoring::run_of_checkpoint(&args.checkpoint)?;
    let trained = scoring::load_model(&run, Some(&args.checkpoint))?;
    let mut runtime = RadarRuntime::new(&trained, doppler_ego(&args, &trained)?, &cmflow_nn::cpu_device());
    let options = RadarOnlyOptions {
        image_size: (args.image_size[0], args.image_size[1]),
        z_range: (args.z_range[0], args.z_range[1]),
        dt: args.dt,
    };
    let bar = std::cell::OnceCell::new();
    let on_progress = |event| match event {
        InferProgress::Start { pairs } => {
            let _ = bar.set(logging::progress_bar(pairs as u64, "infer"));
        }
        InferProgress::Pair => {
            if let Some(bar) = bar.get() {
                bar.inc(1);
            }
        }
    };
    let (report, what) = match (&args.root, &args.clip, &args.pc1, &args.pc2, &args.columns) {
        (Some(root), Some(clip), ..) => {
            let log = (root.as_path(), args.layout.into(), clip.as_str());
            let report = infer_clip(&mut runtime, log, &args.out, &options, &on_progress);
            logging::clear_progress();
            let what = format!("clip {clip} of {}", root.display());
            (report.with_context(|| format!("infer {what}"))?, what)
        }
        (.., Some(pc1), Some(pc2), Some(columns)) => {
            if !columns.has_rcs() {
                tracing::warn!("--columns has no rcs: the RCS feature is 0, which the model never saw in training");
            }
            let read = |path: &PathBuf| cmflow_vod::read_point_file(path, columns);
            let clouds = [read(pc1)?, read(pc2)?];
            let what = format!("{} → {}", pc1.display(), pc2.display());
            let report = infer_two_clouds(&mut runtime, clouds, &args.out, args.dt);
            (report.with_context(|| format!("infer {what}"))?, what)
        }
        _ => anyhow::bail!("give --root and --clip, or --pc1, --pc2 and --columns"),
    };
    println!(
        "{} frame pairs of {} → {}: {:.1} ms per pair in the model ({:.1} pairs/s)",
        report.pairs,
        what,
        args.out.display(),
        1e3 * report.model_seconds / report.pairs as f64,
        report.pairs as f64 / report.model_seconds.max(1e-12)
    );
    let picture = args.out.join("trajectory.png");
    cmflow_viz::trajectory_plot(&picture, &what, &[("predicted", report.poses.as_slice())])?;
    println!("trajectory: {}", picture.display());
    match report.median_agreement() {
        Some((residual, share)) => println!(
            "ego motion against the radar's own Doppler (static returns, label-free): median residual {:.3} m/s, \
             {:.1} % within {} m/s (medians over pairs; per pair in predictions.jsonl)",
            residual,
            100.0 * share,
            cmflow_eval::agreement_threshold_mps()
        ),
        None => println!("ego motion against the radar's own Doppler: no pair had static returns to compare"),
    }
    Ok(())
}
