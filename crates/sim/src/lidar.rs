//! The LiDAR (Velodyne HDL-64 geometry): beams spread over the vertical field of view,
//! a full revolution of azimuth steps, first-return ray casting with range noise, dropouts
//! and a reflectance from material and incidence. VoD's scans are ego-motion compensated,
//! so one instant per scan is right.

use cmflow_geometry::{Transform3, Vec3};
use cmflow_vod::LidarPoint;
use rand::Rng;

use crate::config::LidarConfig;
use crate::rng::RngExt;
use crate::scene::{Snapshot, SphericalIndex};

/// Closest range the LiDAR reports (its own vehicle is not modelled), metres.
const MIN_RANGE_M: f64 = 1.5;

pub fn scan(
    snap: &Snapshot,
    cfg: &LidarConfig,
    world_from_lidar: &Transform3,
    heading: f64,
    rng: &mut impl Rng,
) -> Vec<LidarPoint> {
    let origin = world_from_lidar.translation();
    let rot = world_from_lidar.rotation();
    let pi = std::f64::consts::PI;
    let (el0, el1) = (
        cfg.vertical_fov_deg[0].to_radians(),
        cfg.vertical_fov_deg[1].to_radians(),
    );
    let index = SphericalIndex::build(
        &snap.prims,
        origin,
        heading,
        (-pi, pi),
        (el0 - 0.02, el1 + 0.02),
        1f64.to_radians(),
        cfg.max_range_m,
    );
    let beams: Vec<f64> = (0..cfg.beams)
        .map(|b| {
            if cfg.beams == 1 {
                (el0 + el1) / 2.0
            } else {
                el0 + (el1 - el0) * b as f64 / (cfg.beams - 1) as f64
            }
        })
        .collect();
    let mut points = Vec::with_capacity(cfg.beams * cfg.azimuth_steps / 2);
    for j in 0..cfg.azimuth_steps {
        let az = -pi + (j as f64 + 0.5) * std::f64::consts::TAU / cfg.azimuth_steps as f64;
        let (sa, ca) = az.sin_cos();
        for &el in &beams {
            let (se, ce) = el.sin_cos();
            let dir = Vec3::new(ce * ca, ce * sa, se);
            let d = rot * dir;
            let Some(hit) = snap.cast(index.candidates_at(az, el), &origin, &d, MIN_RANGE_M, cfg.max_range_m) else {
                continue;
            };
            if rng.chance(cfg.dropout) {
                continue;
            }
            let r = hit.t + rng.gauss(cfg.range_noise_m);
            let p = dir * r;
            let cos_inc = hit.normal.dot(&d).abs();
            let reflectance =
                (hit.material.lidar_reflectance() * (0.3 + 0.7 * cos_inc) + rng.gauss(0.02)).clamp(0.0, 1.0);
            points.push(LidarPoint {
                x: p.x as f32,
                y: p.y as f32,
                z: p.z as f32,
                reflectance: reflectance as f32,
            });
        }
    }
    points
}
