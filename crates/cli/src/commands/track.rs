//! `cmflow track`: tracks one sequence's 3D detections, each class with its own tracker and
//! setting, and writes one output for all classes (the layout is unchanged by per-class
//! tracking: ids are unique over the classes of a sequence).

use std::collections::{BTreeMap, BTreeSet};
use std::path::{Path, PathBuf};

use anyhow::Context;

use cmflow_tracker::{
    DetectionSet, ImageSize, ReadOptions, TrackedBox, TrackerConfig, VOD_IMAGE_SIZE, read_ab3dmot_detections,
    read_kitti_detection_dir, track_sequence, write_kitti_tracking, write_label_track_pre,
};
use cmflow_vod::{FrameId, VodLayout, read_calib, read_clip_poses, write_atomic};

#[derive(clap::Args)]
pub struct Args {
    /// Detections of one sequence: a file in the AB3DMOT layout (comma separated: frame,
    /// class id, x1 y1 x2 y2, score, h w l, x y z, rotation_y, alpha), or a folder of per-frame
    /// KITTI object files with a score column.
    #[arg(long)]
    detections: PathBuf,
    /// Output folder: NAME.txt (KITTI tracking), NAME/FRAME.txt (label_track_pre layout, for
    /// `cmflow prepare --tracks OUT`) and NAME.tracker.toml (the resolved tracker config), NAME
    /// being the detections' file stem or folder name.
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
    /// Tracker parameters (TOML, keys of `TrackerConfig`: `[default]`, `[classes.<Class>]`,
    /// `[aliases]`, ...; see crates/tracker/config/per_class.toml). Default: AB3DMOT's
    /// per-class KITTI settings.
    #[arg(long)]
    config: Option<PathBuf>,
    /// Track every class with the config's `default` setting (the car setting unless the
    /// config changes it): the single-setting behaviour before per-class settings.
    #[arg(long)]
    single_setting: bool,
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

fn tracker_config(args: &Args) -> anyhow::Result<TrackerConfig> {
    let config: TrackerConfig = match &args.config {
        Some(path) => super::read_config(path)?,
        None => TrackerConfig::default(),
    };
    let config = if args.single_setting {
        config.with_single_setting()
    } else {
        config
    };
    config.validate()?;
    Ok(config)
}

fn read_detections(args: &Args) -> anyhow::Result<DetectionSet> {
    let options = ReadOptions {
        min_score: args.min_score,
    };
    Ok(if args.detections.is_dir() {
        read_kitti_detection_dir(&args.detections, &options)?
    } else {
        read_ab3dmot_detections(&args.detections, &options)?
    })
}

/// `Class: N tracks (setting S)` for every class with tracks, so a run shows which setting
/// each class took.
fn class_summary(per_frame: &[(FrameId, Vec<TrackedBox>)], config: &TrackerConfig) -> String {
    let mut ids: BTreeMap<&str, (BTreeSet<u64>, &str)> = BTreeMap::new();
    for t in per_frame.iter().flat_map(|(_, boxes)| boxes) {
        let entry = ids
            .entry(t.class.name())
            .or_insert_with(|| (Default::default(), config.setting_name(&t.class)));
        entry.0.insert(t.id);
    }
    let parts: Vec<String> = ids
        .iter()
        .map(|(class, (ids, setting))| format!("{class}: {} tracks (setting {setting})", ids.len()))
        .collect();
    parts.join("; ")
}

pub fn run(args: Args) -> anyhow::Result<()> {
    let config = tracker_config(&args)?;
    let set = read_detections(&args)?;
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
    let config_file = args.out.join(format!("{name}.tracker.toml"));
    write_atomic(&config_file, toml::to_string(&config)?.as_bytes())?;
    let boxes: usize = per_frame.iter().map(|(_, t)| t.len()).sum();
    let ids: BTreeSet<u64> = per_frame.iter().flat_map(|(_, t)| t.iter().map(|b| b.id)).collect();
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
    println!("{}", class_summary(&per_frame, &config));
    Ok(())
}
