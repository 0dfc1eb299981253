//! `cmflow infer`: the radar-only runtime. Reads nothing but the radar scans and the radar
//! calibration of one clip (no LiDAR, camera or poses), runs the model frame after frame
//! (keeping CMFlow(T)'s hidden state), and writes per pair the flow, static probability,
//! mask and ego transform, plus the chained trajectory.

use std::io::Write as _;
use std::path::{Path, PathBuf};
use std::time::Instant;

use anyhow::Context;

use cmflow_samples::filter_radar_points;
use cmflow_vod::{FrameId, VodLayout, frame_name, read_calib, read_radar_bin, write_atomic};

use super::scoring;
use crate::logging;
use cmflow_nn::sequence::PairPlace;

#[derive(clap::Args)]
pub struct Args {
    /// A checkpoint inside a training run folder (for example RUN/best.safetensors).
    #[arg(long)]
    checkpoint: PathBuf,
    /// Log root in the View-of-Delft layout (only radar/ is read).
    #[arg(long)]
    root: PathBuf,
    /// Clip name: from ROOT/splits.toml when the log has one, else the built-in CMFlow clip list.
    #[arg(long)]
    clip: String,
    /// Output folder: pairs/FRAME1_FRAME2.safetensors, predictions.jsonl, trajectory.csv.
    #[arg(long)]
    out: PathBuf,
    /// Camera image size for the field-of-view filter (SPEC §1.2); VoD's by default, so that
    /// no camera file is read.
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
    let rotation = args.doppler_rotation.into();
    let yaw = args.mounting.or(trained.train.doppler.yaw);
    let config = cmflow_eval::DopplerEgoConfig {
        rotation,
        yaw,
        ..cmflow_eval::DopplerEgoConfig::default()
    };
    anyhow::ensure!(
        !config.needs_calibration(),
        "--ego doppler with the yaw-rate rotation needs the radar's mounting: give --mounting FORWARD_M \
         (the radar's distance ahead of the rear axle), or --doppler-rotation registration | none"
    );
    Ok(Some(config))
}

/// The model's prediction with the Doppler ego motion on its static points; the frame-1 fit is
/// searched near `prior` (the previous pair's frame-2 velocity). A pair whose fit fails keeps
/// the network's ego motion, with a warning.
fn apply_doppler_ego(
    p: &mut cmflow_nn::infer::Prediction,
    (clip, frames, dt): (&str, &[FrameId], f64),
    (pc1, pc2): (&[[f32; 5]], &[[f32; 5]]),
    config: &cmflow_eval::DopplerEgoConfig,
    prior: &mut Option<cmflow_geometry::VelocityPrior>,
) {
    let info = cmflow_samples::SampleInfo::new(clip, frames[0], frames[1], dt);
    let sample = cmflow_samples::Sample::new(info, pc1.to_vec(), pc2.to_vec(), p.radar2_from_radar1);
    match cmflow_eval::sample_doppler_ego(&sample, config, prior.as_ref()) {
        Ok(ego) => {
            let network = cmflow_eval::Prediction {
                flow: std::mem::take(&mut p.flow),
                pred_static: Some(p.static_mask.clone()),
                transform: Some(p.radar2_from_radar1),
            };
            let fused = cmflow_eval::with_doppler_ego(&sample, &network, &ego);
            p.flow = fused.flow;
            p.radar2_from_radar1 = fused.transform.unwrap_or(p.radar2_from_radar1);
            *prior = Some(cmflow_geometry::VelocityPrior {
                velocity: ego.frame2.velocity,
                radius_mps: config.fit.max_acceleration_mps2 * dt,
            });
        }
        Err(e) => {
            tracing::warn!("{e}; the network's own ego motion is kept for this pair");
            *prior = None;
        }
    }
}

fn clip_frames(root: &Path, clip: &str) -> anyhow::Result<Vec<FrameId>> {
    let split_file = root.join(cmflow_vod::LOG_SPLIT_FILE);
    let clips = cmflow_vod::clips_of_log(root, None)?;
    let range = clips.clip(clip).with_context(|| {
        format!(
            "no clip {clip:?} in {}",
            if split_file.is_file() {
                split_file.display().to_string()
            } else {
                "the built-in CMFlow clip list".into()
            }
        )
    })?;
    Ok(range.frames())
}

/// The filtered radar cloud of one frame (`x y z RCS v_r`).
fn radar_frame(layout: &VodLayout, frame: FrameId, args: &Args) -> anyhow::Result<Vec<[f32; 5]>> {
    let scan_path = layout.radar_scan(frame);
    let scan = read_radar_bin(&scan_path)?;
    let calib = read_calib(&layout.radar_calib(frame))?;
    let points = filter_radar_points(
        &scan.points,
        &calib,
        (args.image_size[0], args.image_size[1]),
        (args.z_range[0], args.z_range[1]),
    );
    anyhow::ensure!(
        !points.is_empty(),
        "{}: no radar points left after the field-of-view filter",
        scan_path.display()
    );
    Ok(points)
}

pub fn run(args: Args) -> anyhow::Result<()> {
    let run = scoring::run_of_checkpoint(&args.checkpoint)?;
    let trained = scoring::load_model(&run, Some(&args.checkpoint))?;
    let doppler = doppler_ego(&args, &trained)?;
    let mut prior = None;
    let mut runner = trained.sequence_runner(&cmflow_nn::cpu_device());
    let layout = VodLayout::new(&args.root);
    let frames = clip_frames(&args.root, &args.clip)?;
    anyhow::ensure!(frames.len() >= 2, "clip {} has fewer than two frames", args.clip);
    let pairs_dir = args.out.join("pairs");
    std::fs::create_dir_all(&pairs_dir).with_context(|| format!("cannot create {}", pairs_dir.display()))?;

    let bar = logging::progress_bar((frames.len() - 1) as u64, "infer");
    let mut lines = Vec::new();
    let mut transforms = Vec::new();
    let mut previous = radar_frame(&layout, frames[0], &args)?;
    let mut model_seconds = 0.0;
    for w in frames.windows(2) {
        let current = radar_frame(&layout, w[1], &args)?;
        let start = Instant::now();
        let place = PairPlace::new(&args.clip, w[0], w[1]);
        let mut p = runner
            .next_pair(&place, &previous, &current, args.dt as f32)
            .with_context(|| format!("inference on frames {}–{}", frame_name(w[0]), frame_name(w[1])))?;
        if let Some(config) = &doppler {
            apply_doppler_ego(
                &mut p,
                (&args.clip, w, args.dt),
                (&previous, &current),
                config,
                &mut prior,
            );
        }
        let ms = start.elapsed().as_secs_f64() * 1e3;
        model_seconds += ms / 1e3;
        let name = format!("{}_{}", frame_name(w[0]), frame_name(w[1]));
        cmflow_nn::infer::write_prediction(&pairs_dir.join(format!("{name}.safetensors")), &p)?;
        let moving = p.static_mask.iter().filter(|s| !**s).count();
        lines.push(serde_json::json!({
            "frame1": w[0], "frame2": w[1], "points": p.flow.len(), "moving": moving,
            "radar2_from_radar1": p.radar2_from_radar1, "ms": ms,
        }));
        transforms.push(p.radar2_from_radar1);
        previous = current;
        bar.inc(1);
    }
    logging::clear_progress();
    let mut jsonl = Vec::new();
    for line in &lines {
        writeln!(jsonl, "{line}")?;
    }
    write_atomic(&args.out.join("predictions.jsonl"), &jsonl)?;
    let poses = cmflow_eval::chain(&transforms)?;
    cmflow_eval::write_trajectory_csv(&args.out.join("trajectory.csv"), &poses)?;
    let pairs = transforms.len();
    println!(
        "{pairs} frame pairs of {} → {}: {:.1} ms per pair in the model ({:.1} pairs/s)",
        args.clip,
        args.out.display(),
        1e3 * model_seconds / pairs as f64,
        pairs as f64 / model_seconds.max(1e-12)
    );
    Ok(())
}
