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
    /// PNG file (with --sample) or folder (with --all: one picture per sample and a trajectory
    /// plot per clip).
    #[arg(long, required_unless_present = "rerun")]
    out: Option<PathBuf>,
    /// Also (or instead) write the same scenes, and the trajectories, as one rerun recording
    /// (`.rrd`, open with `rerun FILE.rrd`); needs a build with `--features rerun`.
    #[arg(long)]
    rerun: Option<PathBuf>,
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

/// What a sample's pictures show, worked out once for the PNG panels and the rerun recording.
struct SceneLook {
    /// The points seen moving: (pc1 index, own motion, wheel colour).
    moving: Vec<(usize, [f32; 3], [u8; 3])>,
    /// Colour of each pc1 point by predicted vs true motion.
    motion_colours: Vec<[u8; 3]>,
}

fn scene_look(sample: &Sample, prediction: &Prediction) -> SceneLook {
    let motion = object_flow(sample, prediction);
    let max = motion.iter().map(|f| f[0].hypot(f[1])).fold(0.1f32, f32::max);
    let mut moving = Vec::new();
    for (i, m) in motion.iter().enumerate() {
        if m[0].hypot(m[1]) < MOTION_FLOOR {
            continue;
        }
        // Wheel colour of the BEV motion: screen right = −y, screen down = −x.
        let colour = flow_color(-m[1], -m[0], max);
        moving.push((i, *m, colour));
    }
    SceneLook {
        moving,
        motion_colours: point_colours(sample, prediction),
    }
}

impl SceneLook {
    /// Colour of each of `n` pc1 points in the flow view: `PC1`, or the wheel colour of a moving
    /// point.
    #[cfg(feature = "rerun")]
    fn flow_colours(&self, n: usize) -> Vec<[u8; 3]> {
        let mut colours = vec![PC1; n];
        for (i, _, c) in &self.moving {
            colours[*i] = *c;
        }
        colours
    }
}

fn flow_panel(sample: &Sample, look: &SceneLook, view: &BevView) -> Canvas {
    let mut points: Vec<BevPoint> = sample.pc2.iter().map(|p| dot(p[0], p[1], PC2, 2.0)).collect();
    points.extend(sample.pc1.iter().map(|p| dot(p[0], p[1], PC1, 2.0)));
    // The moving points on top, larger, in their wheel colour (covering their blue dot).
    points.extend(look.moving.iter().map(|(i, _, c)| {
        let p = sample.pc1[*i];
        dot(p[0], p[1], *c, 3.0)
    }));
    let arrows: Vec<Arrow> = look
        .moving
        .iter()
        .map(|(i, m, colour)| {
            let p = sample.pc1[*i];
            Arrow {
                from: (f64::from(p[0]), f64::from(p[1])),
                to: (f64::from(p[0] + ARROW_GAIN * m[0]), f64::from(p[1] + ARROW_GAIN * m[1])),
                color: *colour,
            }
        })
        .collect();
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

/// The frame-1 camera image of a sample and its radar points projected on it, coloured by
/// motion; `None` when the log has no image.
struct CameraView {
    image_path: PathBuf,
    points: Vec<ImagePoint>,
}

fn camera_view(source: &Path, sample: &Sample, colours: &[[u8; 3]]) -> anyhow::Result<Option<CameraView>> {
    let layout = VodLayout::new(source);
    let image_path = layout.image(sample.info.frame1);
    if !image_path.is_file() {
        return Ok(None);
    }
    let calib = read_calib(&layout.radar_calib(sample.info.frame1))?;
    let points = sample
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
    Ok(Some(CameraView { image_path, points }))
}

fn camera_panel(camera: &CameraView) -> anyhow::Result<Canvas> {
    let img = image::open(&camera.image_path)
        .with_context(|| format!("{}: cannot decode the camera image", camera.image_path.display()))?
        .to_rgb8();
    let radius = f64::from(img.width()) / 300.0;
    Ok(overlay_points(
        img.width(),
        img.height(),
        img.as_raw(),
        &camera.points,
        radius,
    )?)
}

/// Writes the picture of one sample.
pub fn sample_picture(source: &Path, sample: &Sample, prediction: &Prediction, path: &Path) -> anyhow::Result<()> {
    let look = scene_look(sample, prediction);
    let camera = camera_view(source, sample, &look.motion_colours)?;
    write_picture(sample, &look, camera.as_ref(), path)
}

fn write_picture(sample: &Sample, look: &SceneLook, camera: Option<&CameraView>, path: &Path) -> anyhow::Result<()> {
    let view = view_of(sample);
    let mut panels = vec![
        flow_panel(sample, look, &view),
        motion_panel(sample, &look.motion_colours, &view),
    ];
    if let Some(camera) = camera {
        panels.push(camera_panel(camera)?);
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

/// Where the pictures of a run go.
enum Target<'a> {
    /// `--sample` with `--out FILE.png`.
    File(&'a Path),
    /// `--all` with `--out DIR`.
    Folder(&'a Path),
}

impl Target<'_> {
    fn picture_of(&self, sample: &Sample) -> PathBuf {
        match self {
            Self::File(path) => path.to_path_buf(),
            Self::Folder(dir) => dir.join(format!("{}.png", sample.info.id.replace('/', "_"))),
        }
    }
}

pub fn run(args: Args) -> anyhow::Result<()> {
    #[cfg(not(feature = "rerun"))]
    if args.rerun.is_some() {
        anyhow::bail!(
            "--rerun: this cmflow was built without the `rerun` feature; rebuild with \
             `cargo build --release --features rerun` (adds about 8 minutes to a clean build)"
        );
    }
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
    let target = args.out.as_deref().map(|out| {
        if args.all {
            Target::Folder(out)
        } else {
            Target::File(out)
        }
    });
    #[cfg(feature = "rerun")]
    let recording = args
        .rerun
        .as_deref()
        .map(|path| cmflow_viz::Recording::create(path, "cmflow"))
        .transpose()?;
    for (s, p) in samples.iter().zip(&scored.predictions) {
        let look = scene_look(s, p);
        let camera = camera_view(&source, s, &look.motion_colours)?;
        if let Some(target) = &target {
            write_picture(s, &look, camera.as_ref(), &target.picture_of(s))?;
        }
        #[cfg(feature = "rerun")]
        if let Some(recording) = &recording {
            let xyz = |cloud: &[[f32; 5]]| -> Vec<[f32; 3]> { cloud.iter().map(|p| [p[0], p[1], p[2]]).collect() };
            let clouds = [xyz(&s.pc1), xyz(&s.pc2)];
            let flow_colours = look.flow_colours(s.pc1.len());
            recording.log_scene(&rerun_scene(s, &clouds, &flow_colours, p, &look, camera.as_ref()))?;
        }
    }
    let trajectories = scoring::clip_trajectories(&samples, &scored.predictions)?;
    if let Some(Target::Folder(dir)) = &target {
        for t in &trajectories {
            let path = dir.join(format!("trajectory_{}.png", t.clip.replace('/', "_")));
            scoring::plot_trajectory(
                &path,
                &t.clip,
                &[("recorded", &t.recorded), ("predicted", &t.predicted)],
            )?;
        }
        println!(
            "{} picture(s) and {} trajectory plot(s) in {}",
            samples.len(),
            trajectories.len(),
            dir.display()
        );
    }
    if let Some(Target::File(path)) = &target {
        println!("picture: {}", path.display());
    }
    #[cfg(feature = "rerun")]
    if let Some(recording) = recording {
        for t in &trajectories {
            recording.log_trajectory(&t.clip, "recorded", &positions(&t.recorded), [200, 200, 200])?;
            recording.log_trajectory(&t.clip, "predicted", &positions(&t.predicted), [255, 140, 0])?;
        }
        let path = recording.finish()?;
        println!(
            "rerun recording of {} sample(s): {} (open with `rerun {}`)",
            samples.len(),
            path.display(),
            path.display()
        );
    }
    println!("{LEGEND}");
    Ok(())
}

/// The translation of each pose (row-major 4×4), metres.
#[cfg(feature = "rerun")]
fn positions(poses: &[[f64; 16]]) -> Vec<[f32; 3]> {
    poses.iter().map(|p| [p[3] as f32, p[7] as f32, p[11] as f32]).collect()
}

#[cfg(feature = "rerun")]
fn rerun_scene<'a>(
    sample: &'a Sample,
    clouds: &'a [Vec<[f32; 3]>; 2],
    flow_colours: &'a [[u8; 3]],
    prediction: &'a Prediction,
    look: &'a SceneLook,
    camera: Option<&'a CameraView>,
) -> cmflow_viz::RadarScene<'a> {
    cmflow_viz::RadarScene {
        frame: i64::from(sample.info.frame1),
        title: &sample.info.id,
        pc1: &clouds[0],
        pc2: &clouds[1],
        flow: &prediction.flow,
        flow_colours,
        motion_arrows: &look.moving,
        motion_colours: &look.motion_colours,
        legend: RERUN_LEGEND,
        camera: camera.map(|c| cmflow_viz::CameraScene {
            image_file: &c.image_path,
            points: &c.points,
        }),
    }
}

/// The recording's colour key (its entities are listed in `cmflow_viz::Recording`'s docs).
#[cfg(feature = "rerun")]
const RERUN_LEGEND: &str = "world/pc1: blue where the predicted flow is the ego motion, else the flow-wheel colour of \
                            the point's own motion (arrows in world/object_motion, true length). world/pc2 grey, \
                            world/warped_pc1 green (pc1 + predicted flow). world/motion and camera/image/radar: red \
                            moving (correct), yellow predicted moving but static, magenta missed moving, blue static.";
