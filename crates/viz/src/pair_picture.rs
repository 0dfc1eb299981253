//! The picture of one predicted frame pair, side by side: (1) bird's-eye view of pc1 and pc2
//! with the predicted object motion (flow beyond the predicted ego motion) as arrows in the flow
//! colour wheel; (2) predicted vs true motion; (3) the radar points on the camera image,
//! coloured by predicted motion, when there is an image. The same [`SceneLook`] feeds the rerun
//! recording (`rerun` feature). Inputs are plain slices: reading samples, predicting and
//! projecting onto the image are the caller's job.

use std::path::{Path, PathBuf};

use crate::{Arrow, BevPoint, BevView, Canvas, ImagePoint, VizError, bev_scatter, flow_color, hstack, overlay_points};

const PANEL_HEIGHT: u32 = 640;
const PC1: [u8; 3] = [70, 130, 255];
const PC2: [u8; 3] = [120, 120, 130];
const TRUE_MOVING: [u8; 3] = [255, 60, 40];
const FALSE_MOVING: [u8; 3] = [255, 190, 0];
const MISSED_MOVING: [u8; 3] = [220, 0, 255];
const TRUE_STATIC: [u8; 3] = [60, 140, 255];
/// Arrows are drawn this many times longer than the motion, so that 0.1 m shows.
const ARROW_GAIN: f32 = 5.0;
/// Object motion below this (m per frame) is drawn as static.
const MOTION_FLOOR: f32 = 0.05;

/// What the colours mean (for reports and the README).
pub const LEGEND: &str = "Left: bird's-eye view (forward up, grid 10 m), pc2 grey, pc1 blue where the predicted flow is \
                          the ego motion; points the model sees moving are coloured by the direction of their own \
                          motion (flow minus the predicted ego motion; flow colour wheel) with arrows ×5. Middle: \
                          motion segmentation — red moving (correct), yellow predicted moving but static, magenta \
                          missed moving, blue static. Right: the same colours on the camera image.";

/// One predicted frame pair (radar frame coordinates, metres).
#[derive(Clone, Copy, Debug)]
pub struct PairScene<'a> {
    pub pc1: &'a [[f32; 3]],
    pub pc2: &'a [[f32; 3]],
    /// Per pc1 point: the predicted flow minus the predicted ego motion's rigid flow (the whole
    /// flow for a method without an ego motion).
    pub object_motion: &'a [[f32; 3]],
    /// Per pc1 point, `true` = predicted static; `None`: the method predicts no mask (all
    /// static).
    pub pred_static: Option<&'a [bool]>,
    /// Per pc1 point, 1 = truly static; `None` without ground truth.
    pub gt_static: Option<&'a [u8]>,
}

/// The frame-1 camera image and the radar points projected on it.
#[derive(Clone, Debug)]
pub struct CameraView {
    pub image_path: PathBuf,
    pub points: Vec<ImagePoint>,
}

/// What a pair's pictures show, worked out once for the PNG panels and the rerun recording.
#[derive(Clone, Debug, PartialEq)]
pub struct SceneLook {
    /// The points seen moving: (pc1 index, own motion, wheel colour).
    pub moving: Vec<(usize, [f32; 3], [u8; 3])>,
    /// Colour of each pc1 point by predicted vs true motion.
    pub motion_colours: Vec<[u8; 3]>,
}

impl SceneLook {
    pub fn of(scene: &PairScene) -> Self {
        let motion = scene.object_motion;
        let max = motion.iter().map(|f| f[0].hypot(f[1])).fold(0.1f32, f32::max);
        let moving = motion
            .iter()
            .enumerate()
            .filter(|(_, m)| m[0].hypot(m[1]) >= MOTION_FLOOR)
            // Wheel colour of the BEV motion: screen right = −y, screen down = −x.
            .map(|(i, m)| (i, *m, flow_color(-m[1], -m[0], max)))
            .collect();
        let motion_colours = (0..scene.pc1.len())
            .map(|i| {
                let pred = scene.pred_static.is_none_or(|m| m[i]);
                motion_colour(pred, scene.gt_static.map(|g| g[i]))
            })
            .collect();
        Self { moving, motion_colours }
    }

    /// Colour of each of `n` pc1 points in the flow view: `PC1`, or the wheel colour of a moving
    /// point.
    pub fn flow_colours(&self, n: usize) -> Vec<[u8; 3]> {
        let mut colours = vec![PC1; n];
        for (i, _, c) in &self.moving {
            colours[*i] = *c;
        }
        colours
    }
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

/// A view that holds both clouds with a 3 m margin.
fn view_of(scene: &PairScene) -> BevView {
    let (mut x1, mut y) = (10.0f64, 5.0f64);
    for p in scene.pc1.iter().chain(scene.pc2) {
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

fn dot(p: &[f32; 3], color: [u8; 3], radius: f64) -> BevPoint {
    BevPoint {
        x: f64::from(p[0]),
        y: f64::from(p[1]),
        color,
        radius,
    }
}

fn flow_panel(scene: &PairScene, look: &SceneLook, view: &BevView) -> Canvas {
    let mut points: Vec<BevPoint> = scene.pc2.iter().map(|p| dot(p, PC2, 2.0)).collect();
    points.extend(scene.pc1.iter().map(|p| dot(p, PC1, 2.0)));
    // The moving points on top, larger, in their wheel colour (covering their blue dot).
    points.extend(look.moving.iter().map(|(i, _, c)| dot(&scene.pc1[*i], *c, 3.0)));
    let arrows: Vec<Arrow> = look
        .moving
        .iter()
        .map(|(i, m, colour)| {
            let p = scene.pc1[*i];
            Arrow {
                from: (f64::from(p[0]), f64::from(p[1])),
                to: (f64::from(p[0] + ARROW_GAIN * m[0]), f64::from(p[1] + ARROW_GAIN * m[1])),
                color: *colour,
            }
        })
        .collect();
    bev_scatter(&points, &arrows, view)
}

fn motion_panel(scene: &PairScene, colours: &[[u8; 3]], view: &BevView) -> Canvas {
    let points: Vec<BevPoint> = scene.pc1.iter().zip(colours).map(|(p, c)| dot(p, *c, 3.0)).collect();
    bev_scatter(&points, &[], view)
}

fn camera_panel(camera: &CameraView) -> Result<Canvas, VizError> {
    let img = image::open(&camera.image_path)
        .map_err(|e| VizError::Decode {
            path: camera.image_path.clone(),
            message: e.to_string(),
        })?
        .to_rgb8();
    let radius = f64::from(img.width()) / 300.0;
    overlay_points(img.width(), img.height(), img.as_raw(), &camera.points, radius)
}

/// The panels of one pair side by side.
pub fn pair_picture(scene: &PairScene, look: &SceneLook, camera: Option<&CameraView>) -> Result<Canvas, VizError> {
    let view = view_of(scene);
    let mut panels = vec![
        flow_panel(scene, look, &view),
        motion_panel(scene, &look.motion_colours, &view),
    ];
    if let Some(camera) = camera {
        panels.push(camera_panel(camera)?);
    }
    Ok(hstack(&panels, PANEL_HEIGHT, [0, 0, 0]))
}

/// [`pair_picture`] written as a PNG (atomically).
pub fn write_pair_picture(
    scene: &PairScene,
    look: &SceneLook,
    camera: Option<&CameraView>,
    path: &Path,
) -> Result<(), VizError> {
    pair_picture(scene, look, camera)?.write_png(path)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn moving_points_and_motion_colours() {
        let pc1 = [[10.0, 0.0, 0.0], [12.0, 1.0, 0.0], [14.0, -1.0, 0.0]];
        let motion = [[0.0, 0.0, 0.0], [0.3, 0.0, 0.0], [0.01, 0.0, 0.0]];
        let scene = PairScene {
            pc1: &pc1,
            pc2: &pc1,
            object_motion: &motion,
            pred_static: Some(&[true, false, false]),
            gt_static: Some(&[0, 0, 1]),
        };
        let look = SceneLook::of(&scene);
        assert_eq!(look.moving.len(), 1, "only point 1 moves beyond the floor");
        assert_eq!(look.moving[0].0, 1);
        assert_eq!(look.motion_colours, [MISSED_MOVING, TRUE_MOVING, FALSE_MOVING]);
        let colours = look.flow_colours(3);
        assert_eq!((colours[0], colours[2]), (PC1, PC1));
        let picture = pair_picture(&scene, &look, None).unwrap();
        assert_eq!(picture.height(), PANEL_HEIGHT);
    }
}
