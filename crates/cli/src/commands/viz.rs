//! `cmflow viz`: pictures of a model's predictions on samples of a store. Per sample, side by
//! side: (1) bird's-eye view of pc1 and pc2 with the predicted object motion (flow beyond the
//! predicted ego motion) as arrows in the flow colour wheel; (2) predicted vs ground-truth motion; (3) the radar points on the
//! camera image, coloured by predicted motion, when the source log has the image.

use std::path::{Path, PathBuf};

use anyhow::Context;

use cmflow_eval::Prediction;
use cmflow_samples::{Sample, SampleStore};
use cmflow_viz::{Arrow, BevPoint, BevView, Canvas, ImagePoint, bev_scatter, flow_color, hstack, overlay_points};
use cmflow_vod::{Split, VodLayout, read_calib};

use super::scoring::{self, Method};

#[derive(clap::Args)]
pub struct Args {
    /// Training run folder (best.safetensors).
    #[arg(long)]
    run: PathBuf,
    #[arg(long)]
    store: PathBuf,
    #[arg(long, default_value = "test")]
    split: Split,
    /// One sample id (`clip/frame1_frame2`, see `cmflow inspect`), written to `--out`.
    #[arg(long, conflicts_with = "all", required_unless_present = "all")]
    sample: Option<String>,
    /// Every sample of the split, into the folder `--out`.
    #[arg(long)]
    all: bool,
    /// PNG file (with --sample) or folder (with --all).
    #[arg(long)]
    out: PathBuf,
}

const PANEL_HEIGHT: u32 = 640;
const PC1: [u8; 3] = [70, 130, 255];
const PC2: [u8; 3] = [120, 120, 130];
const TRUE_MOVING: [u8; 3] = [255, 60, 40];
const FALSE_MOVING: [u8; 3] = [255, 190, 0];
const MISSED_MOVING: [u8; 3] = [220, 0, 255];
const TRUE_STATIC: [u8; 3] = [60, 140, 255];

/// A view that holds both clouds, 0.5 m margin, square metres.
fn view_of(sample: &Sample) -> BevView {
    let pts = sample.pc1.iter().chain(&sample.pc2);
    let (mut x1, mut y) = (10.0f64, 5.0f64);
    for p in pts {
        x1 = x1.max(f64::from(p[0]));
        y = y.max(f64::from(p[1]).abs());
    }
    let (x0, x1, y) = (-3.0, x1 + 3.0, y + 3.0);
    BevView {
        x_range: (x0, x1),
        y_range: (-y, y),
        pixels_per_metre: f64::from(PANEL_HEIGHT) / (x1 - x0),
        grid_metres: 10.0,
    }
}

fn dot(x: f32, y: f32, color: [u8; 3], radius: f64) -> BevPoint {
    BevPoint {
        x: f64::from(x),
        y: f64::from(y),
        color,
        radius,
    }
}

/// Flow beyond the predicted ego motion (the objects' own motion), when the method predicts an
/// ego transform; the whole flow otherwise.
fn object_flow(sample: &Sample, prediction: &Prediction) -> Vec<[f32; 3]> {
    let xyz = cmflow_eval::sample_points(sample);
    let rigid = prediction
        .transform
        .map_or_else(|| vec![[0.0; 3]; xyz.len()], |t| cmflow_eval::rigid_flow(&xyz, &t));
    prediction
        .flow
        .iter()
        .zip(&rigid)
        .map(|(f, r)| [f[0] - r[0], f[1] - r[1], f[2] - r[2]])
        .collect()
}

/// Arrows are drawn this many times longer than the motion, so that 0.1 m shows.
const ARROW_GAIN: f32 = 5.0;
/// Object motion below this (m per frame) is drawn as static.
const MOTION_FLOOR: f32 = 0.05;

fn flow_panel(sample: &Sample, prediction: &Prediction, view: &BevView) -> Canvas {
    let motion = object_flow(sample, prediction);
    let max = motion.iter().map(|f| f[0].hypot(f[1])).fold(0.1f32, f32::max);
    let mut points: Vec<BevPoint> = sample.pc2.iter().map(|p| dot(p[0], p[1], PC2, 2.0)).collect();
    let mut arrows = Vec::new();
    for (p, m) in sample.pc1.iter().zip(&motion) {
        if m[0].hypot(m[1]) < MOTION_FLOOR {
            points.push(dot(p[0], p[1], PC1, 2.0));
            continue;
        }
        // Wheel colour of the BEV motion: screen right = −y, screen down = −x.
        let colour = flow_color(-m[1], -m[0], max);
        points.push(dot(p[0], p[1], colour, 3.0));
        arrows.push(Arrow {
            from: (f64::from(p[0]), f64::from(p[1])),
            to: (f64::from(p[0] + ARROW_GAIN * m[0]), f64::from(p[1] + ARROW_GAIN * m[1])),
            color: colour,
        });
    }
    bev_scatter(&points, &arrows, view)
}

/// Colour of a point by predicted and true motion.
fn motion_colour(pred_static: bool, gt_static: Option<u8>) -> [u8; 3] {
    match (pred_static, gt_static) {
        (false, Some(0)) | (false, None) => TRUE_MOVING,
        (false, Some(_)) => FALSE_MOVING,
        (true, Some(0)) => MISSED_MOVING,
        (true, _) => TRUE_STATIC,
    }
}

fn point_colours(sample: &Sample, prediction: &Prediction) -> Vec<[u8; 3]> {
    (0..sample.pc1.len())
        .map(|i| {
            let pred = prediction.pred_static.as_ref().is_none_or(|m| m[i]);
            motion_colour(pred, sample.gt_static.as_ref().map(|g| g[i]))
        })
        .collect()
}

fn motion_panel(sample: &Sample, colours: &[[u8; 3]], view: &BevView) -> Canvas {
    let points: Vec<BevPoint> = sample
        .pc1
        .iter()
        .zip(colours)
        .map(|(p, c)| dot(p[0], p[1], *c, 3.0))
        .collect();
    bev_scatter(&points, &[], view)
}

/// The radar points over the frame-1 camera image; `None` when the log has no image.
fn camera_panel(source: &Path, sample: &Sample, colours: &[[u8; 3]]) -> anyhow::Result<Option<Canvas>> {
    let layout = VodLayout::new(source);
    let image_path = layout.image(sample.info.frame1);
    if !image_path.is_file() {
        return Ok(None);
    }
    let calib = read_calib(&layout.radar_calib(sample.info.frame1))?;
    let img = image::open(&image_path)
        .with_context(|| format!("{}: cannot decode the camera image", image_path.display()))?
        .to_rgb8();
    let points: Vec<ImagePoint> = sample
        .pc1
        .iter()
        .zip(colours)
        .filter_map(|(p, c)| {
            let pos = cmflow_geometry::Vec3::new(p[0].into(), p[1].into(), p[2].into());
            calib.project(&pos).map(|px| ImagePoint {
                u: px.u,
                v: px.v,
                color: *c,
            })
        })
        .collect();
    let radius = f64::from(img.width()) / 300.0;
    Ok(Some(overlay_points(
        img.width(),
        img.height(),
        img.as_raw(),
        &points,
        radius,
    )?))
}

/// Writes the picture of one sample.
pub fn sample_picture(source: &Path, sample: &Sample, prediction: &Prediction, path: &Path) -> anyhow::Result<()> {
    let view = view_of(sample);
    let colours = point_colours(sample, prediction);
    let mut panels = vec![
        flow_panel(sample, prediction, &view),
        motion_panel(sample, &colours, &view),
    ];
    if let Some(camera) = camera_panel(source, sample, &colours)? {
        panels.push(camera);
    }
    hstack(&panels, PANEL_HEIGHT, [0, 0, 0]).write_png(path)?;
    Ok(())
}

/// What the colours mean (for reports and the README).
pub const LEGEND: &str = "Left: bird's-eye view (forward up, grid 10 m), pc2 grey, pc1 blue where the predicted flow is \
                          the ego motion; points the model sees moving are coloured by the direction of their own \
                          motion (flow minus the predicted ego motion; flow colour wheel) with arrows ×5. Middle: \
                          motion segmentation — red moving (correct), yellow predicted moving but static, magenta \
                          missed moving, blue static. Right: the same colours on the camera image.";

pub fn run(args: Args) -> anyhow::Result<()> {
    let store = SampleStore::new(&args.store);
    let source = PathBuf::from(store.read_manifest(args.split)?.source);
    let mut samples = scoring::load_split(&args.store, args.split)?;
    if let Some(id) = &args.sample {
        samples.retain(|s| &s.info.id == id);
        anyhow::ensure!(!samples.is_empty(), "no sample {id} in the {} split", args.split);
    }
    let method = Method::Model {
        run: args.run.clone(),
        checkpoint: None,
    };
    let scored = scoring::score(&method, &samples, "viz")?;
    for (s, p) in samples.iter().zip(&scored.predictions) {
        let path = if args.all {
            args.out.join(format!("{}.png", s.info.id.replace('/', "_")))
        } else {
            args.out.clone()
        };
        sample_picture(&source, s, p, &path)?;
    }
    println!("{} picture(s) in {}\n{LEGEND}", samples.len(), args.out.display());
    Ok(())
}
