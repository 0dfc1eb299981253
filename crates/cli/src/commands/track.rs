use std::path::{Path, PathBuf};

use anyhow::Context;

use cmflow_tracker::{
    ImageSize, ReadOptions, TrackerConfig, VOD_IMAGE_SIZE, read_ab3dmot_detections, read_kitti_detection_dir,
    track_sequence, write_kitti_tracking, write_label_track_pre,
};
use cmflow_vod::{FrameId, VodLayout, read_calib, read_clip_poses};

#[derive(clap::Args)]
pub struct Args {
    /// Detections of one sequence: a file in the AB3DMOT layout (comma separated: frame,
    /// class id, x1 y1 x2 y2, score, h w l, x y z, rotation_y, alpha), or a folder of per-frame
    /// KITTI object files with a score column.
    #[arg(long)]
    detections: PathBuf,
    /// Output folder: NAME.txt (KITTI tracking) and NAME/FRAME.txt (label_track_pre layout, for
    /// `cmflow prepare --tracks OUT`), NAME being the detections' file stem or folder name.
    #[arg(long)]
    out: PathBuf,
    /// Sequence name (default: from --detections). Use the clip name to feed `prepare --tracks`.
    #[arg(long)]
    name: Option<String>,
    /// VoD root with lidar/training/pose/: compensate the ego motion while tracking.
    #[arg(long)]
    poses: Option<PathBuf>,
    /// Calib file whose P2 projects the 3D boxes to 2D boxes in the output (else −1s).
    #[arg(long)]
    calib: Option<PathBuf>,
    /// Image size `W,H` for clipping 2D boxes.
    #[arg(long, value_delimiter = ',', num_args = 2, default_values_t = [VOD_IMAGE_SIZE.width, VOD_IMAGE_SIZE.height])]
    image_size: Vec<u32>,
    /// Keep detections with at least this score (default: keep all; scores may be logits).
    #[arg(long, default_value_t = f64::NEG_INFINITY, allow_negative_numbers = true)]
    min_score: f64,
    /// Tracker parameters (TOML, keys of `TrackerConfig`).
    #[arg(long)]
    config: Option<PathBuf>,
}

fn sequence_name(args: &Args) -> String {
    args.name.clone().unwrap_or_else(|| {
        args.detections
            .file_stem()
            .map(|s| s.to_string_lossy().into_owned())
            .unwrap_or_else(|| "sequence".into())
    })
}

fn poses(root: &Path, frames: &[FrameId]) -> anyhow::Result<Vec<cmflow_geometry::Transform3>> {
    Ok(read_clip_poses(&VodLayout::new(root), frames)?.odom_from_camera)
}

pub fn run(args: Args) -> anyhow::Result<()> {
    let config: TrackerConfig = match &args.config {
        Some(path) => super::read_config(path)?,
        None => TrackerConfig::default(),
    };
    let options = ReadOptions {
        min_score: args.min_score,
    };
    let set = if args.detections.is_dir() {
        read_kitti_detection_dir(&args.detections, &options)?
    } else {
        read_ab3dmot_detections(&args.detections, &options)?
    };
    let Some((&first, &last)) = set.frames.keys().next().zip(set.frames.keys().next_back()) else {
        anyhow::bail!("{}: no detections found", args.detections.display());
    };
    let frames: Vec<FrameId> = (first..=last).collect();
    let world_from_camera = args.poses.as_deref().map(|root| poses(root, &frames)).transpose()?;
    let start = std::time::Instant::now();
    let tracked = track_sequence(&set.dense(&frames), world_from_camera.as_deref(), &config)?;
    let seconds = start.elapsed().as_secs_f64();
    let calib = args.calib.as_deref().map(read_calib).transpose()?;
    let image = ImageSize {
        width: args.image_size[0],
        height: args.image_size[1],
    };
    let per_frame: Vec<(FrameId, Vec<_>)> = frames.iter().copied().zip(tracked).collect();
    let name = sequence_name(&args);
    let file = args.out.join(format!("{name}.txt"));
    write_kitti_tracking(&file, &per_frame, calib.as_ref(), image)
        .with_context(|| format!("writing {}", file.display()))?;
    write_label_track_pre(&args.out.join(&name), &per_frame, calib.as_ref(), image)?;
    let boxes: usize = per_frame.iter().map(|(_, t)| t.len()).sum();
    let ids: std::collections::BTreeSet<u64> = per_frame.iter().flat_map(|(_, t)| t.iter().map(|b| b.id)).collect();
    println!(
        "{}: {} frames, {} tracked boxes, {} tracks ({:.0} frames/s); {} detections dropped (NaN or negative size), {} below --min-score",
        file.display(),
        frames.len(),
        boxes,
        ids.len(),
        frames.len() as f64 / seconds.max(1e-9),
        set.dropped.invalid,
        set.dropped.low_score
    );
    Ok(())
}
