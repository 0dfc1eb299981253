//! The camera: renders the scene by casting one ray per pixel, and computes the exact dense
//! optical flow to the next frame by moving each pixel's surface point with its owner and
//! projecting it into the next camera.

use cmflow_geometry::Transform3;
use rayon::prelude::*;

use crate::rig::Rig;
use crate::scene::{Snapshot, TileIndex};
use crate::texture::{shade, sky, to_u8};

/// Flow value marking "unknown" in a `.flo` file (Middlebury: magnitude above 1e9).
pub const UNKNOWN_FLOW: f32 = 1e10;

/// A rendered frame.
pub struct CameraImage {
    pub width: u32,
    pub height: u32,
    /// RGB, row-major.
    pub rgb: Vec<u8>,
    /// `(du, dv)` per pixel to the next frame, when requested.
    pub flow: Option<Vec<f32>>,
}

const TILE: u32 = 16;

/// Renders the camera at `world_from_camera`; with `next_camera_from_world`, also the
/// optical flow into that camera.
pub fn render(
    snap: &Snapshot,
    rig: &Rig,
    world_from_camera: &Transform3,
    next_camera_from_world: Option<&Transform3>,
) -> CameraImage {
    let (w, h) = (rig.image_width, rig.image_height);
    let camera_from_world = world_from_camera.inverse();
    let index = TileIndex::build(&snap.prims, w, h, TILE, &camera_from_world, |q| rig.project_camera(q));
    let origin = world_from_camera.translation();
    let rot = world_from_camera.rotation();
    let want_flow = next_camera_from_world.is_some();
    let rows: Vec<(Vec<u8>, Vec<f32>)> = (0..h)
        .into_par_iter()
        .map(|y| {
            let mut rgb = Vec::with_capacity(w as usize * 3);
            let mut flow = Vec::with_capacity(if want_flow { w as usize * 2 } else { 0 });
            for x in 0..w {
                let (u, v) = (f64::from(x), f64::from(y));
                let d = rot * rig.pixel_ray(u, v);
                let hit = snap.cast(index.candidates(x, y), &origin, &d, 0.05, 1000.0);
                let color = match &hit {
                    Some(hit) => shade(hit, &d),
                    None => sky(&d),
                };
                rgb.extend(color.map(to_u8));
                if let Some(next) = next_camera_from_world {
                    let q = match &hit {
                        Some(hit) => Some(next.apply(&snap.point_next(hit.owner, &hit.point))),
                        // The sky is at infinity: only the camera's rotation moves it.
                        None => Some(next.rotation() * d),
                    };
                    match q.and_then(|q| rig.project_camera(&q)) {
                        Some((u2, v2)) => {
                            flow.push((u2 - u) as f32);
                            flow.push((v2 - v) as f32);
                        }
                        None => {
                            flow.push(UNKNOWN_FLOW);
                            flow.push(UNKNOWN_FLOW);
                        }
                    }
                }
            }
            (rgb, flow)
        })
        .collect();
    let mut rgb = Vec::with_capacity(w as usize * h as usize * 3);
    let mut flow = Vec::with_capacity(if want_flow { w as usize * h as usize * 2 } else { 0 });
    for (r, f) in rows {
        rgb.extend_from_slice(&r);
        flow.extend_from_slice(&f);
    }
    CameraImage {
        width: w,
        height: h,
        rgb,
        flow: want_flow.then_some(flow),
    }
}
