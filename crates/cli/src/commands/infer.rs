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
        let p = runner
            .next_pair(&place, &previous, &current, args.dt as f32)
            .with_context(|| format!("inference on frames {}–{}", frame_name(w[0]), frame_name(w[1])))?;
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
