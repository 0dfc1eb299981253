//! `cmflow viz`: pictures of a model's predictions on samples of a store. Per sample, side by
//! side: (1) bird's-eye view of pc1 and pc2 with the predicted object motion (flow beyond the
//! predicted ego motion) as arrows in the flow colour wheel; (2) predicted vs ground-truth motion; (3) the radar points on the
//! camera image, coloured by predicted motion, when the source log has the image.

use std::path::{Path, PathBuf};

#[cfg(feature = "rerun")]
use cmflow_eval::Prediction;
use cmflow_samples::{Sample, SampleStore};
use cmflow_study::pictures::{SampleScene, camera_view};
#[cfg(feature = "rerun")]
use cmflow_viz::CameraView;
use cmflow_viz::{LEGEND, SceneLook, write_pair_picture};
use cmflow_vod::Split;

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
        doppler_ego: None,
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
        let parts = SampleScene::new(s, p);
        let scene = parts.scene(s, p);
        let look = SceneLook::of(&scene);
        let camera = camera_view(&source, s, &look.motion_colours)?;
        if let Some(target) = &target {
            write_pair_picture(&scene, &look, camera.as_ref(), &target.picture_of(s))?;
        }
        #[cfg(feature = "rerun")]
        if let Some(recording) = &recording {
            let flow_colours = look.flow_colours(s.pc1.len());
            recording.log_scene(&rerun_scene(s, &parts, &flow_colours, p, &look, camera.as_ref()))?;
        }
    }
    let trajectories = cmflow_eval::clip_trajectories(&samples, &scored.predictions)?;
    if let Some(Target::Folder(dir)) = &target {
        cmflow_viz::trajectory_pictures(dir, &super::scoring::recorded_and(&trajectories, "predicted"))?;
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
    parts: &'a SampleScene,
    flow_colours: &'a [[u8; 3]],
    prediction: &'a Prediction,
    look: &'a SceneLook,
    camera: Option<&'a CameraView>,
) -> cmflow_viz::RadarScene<'a> {
    cmflow_viz::RadarScene {
        frame: i64::from(sample.info.frame1),
        title: &sample.info.id,
        pc1: &parts.pc1,
        pc2: &parts.pc2,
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
