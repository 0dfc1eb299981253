//! Pictures of a method's predictions on samples (`cmflow viz`'s PNGs and the demo report's):
//! a sample's clouds and predicted object motion as a `cmflow_viz` scene, with the frame-1
//! camera image of the source log when it has one.

use std::path::Path;

use cmflow_eval::Prediction;
use cmflow_samples::{Sample, cloud_xyz};
use cmflow_viz::{CameraView, ImagePoint, PairScene, SceneLook, VizError, write_pair_picture};
use cmflow_vod::{VodError, VodLayout, read_calib};

/// Why a picture could not be made.
#[derive(Debug, thiserror::Error)]
pub enum PictureError {
    #[error("camera view: {0}")]
    Calibration(#[from] VodError),
    #[error(transparent)]
    Draw(#[from] VizError),
}

/// Flow beyond the predicted ego motion (the objects' own motion), when the method predicts an
/// ego transform; the whole flow otherwise.
fn object_flow(sample: &Sample, prediction: &Prediction) -> Vec<[f32; 3]> {
    let xyz = cmflow_eval::sample_points(sample);
    let rigid = prediction
        .transform
        .map_or_else(|| vec![[0.0; 3]; xyz.len()], |t| cmflow_eval::rigid_flow_f32(&xyz, &t));
    prediction
        .flow
        .iter()
        .zip(&rigid)
        .map(|(f, r)| [f[0] - r[0], f[1] - r[1], f[2] - r[2]])
        .collect()
}

/// A sample and its prediction as the plain slices `cmflow_viz` draws.
pub struct SampleScene {
    pub pc1: Vec<[f32; 3]>,
    pub pc2: Vec<[f32; 3]>,
    pub object_motion: Vec<[f32; 3]>,
}

impl SampleScene {
    pub fn new(sample: &Sample, prediction: &Prediction) -> Self {
        Self {
            pc1: cloud_xyz(&sample.pc1),
            pc2: cloud_xyz(&sample.pc2),
            object_motion: object_flow(sample, prediction),
        }
    }

    pub fn scene<'a>(&'a self, sample: &'a Sample, prediction: &'a Prediction) -> PairScene<'a> {
        PairScene {
            pc1: &self.pc1,
            pc2: &self.pc2,
            object_motion: &self.object_motion,
            pred_static: prediction.pred_static.as_deref(),
            gt_static: sample.gt_static.as_deref(),
        }
    }
}

/// The frame-1 camera image of a sample and its radar points projected on it, coloured by
/// motion; `None` when the log in `source` has no image.
pub fn camera_view(source: &Path, sample: &Sample, colours: &[[u8; 3]]) -> Result<Option<CameraView>, PictureError> {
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

/// Writes the picture of one sample (bird's-eye views and, when the log has it, the camera).
pub fn sample_picture(
    source: &Path,
    sample: &Sample,
    prediction: &Prediction,
    path: &Path,
) -> Result<(), PictureError> {
    let parts = SampleScene::new(sample, prediction);
    let scene = parts.scene(sample, prediction);
    let look = SceneLook::of(&scene);
    let camera = camera_view(source, sample, &look.motion_colours)?;
    write_pair_picture(&scene, &look, camera.as_ref(), path)?;
    Ok(())
}
