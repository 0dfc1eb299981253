//! The 4D radar. A fan of probing rays samples the surfaces in view; each surface patch is
//! detected with a probability that grows with its RCS (material, incidence, fluctuation)
//! and falls with range. Rays continue through foliage, fences and under cars with a
//! material-dependent probability, so the radar sees partly behind them, as real radars do.
//! One detection is kept per resolution cell. Detections get range, azimuth and (larger)
//! elevation noise, a radial velocity relative to the sensor with noise, and the
//! ego-compensated radial velocity. Multipath ghosts (mirrored behind a façade) and clutter
//! are added at configurable rates.

use std::collections::HashMap;

use cmflow_geometry::{Transform3, Vec3};
use cmflow_supervision::{MOVING_THRESHOLD_M, moves_beyond_rigid};
use cmflow_vod::RadarPoint;
use rand::Rng;

use crate::agents::{Agent, AgentClass};
use crate::config::RadarConfig;
use crate::gt::PointGt;
use crate::rng::RngExt;
use crate::scene::{Snapshot, SphericalIndex};
use crate::shapes::Owner;

/// Everything the radar model needs about one frame.
pub struct RadarFrame<'a> {
    pub snap: &'a Snapshot,
    pub cfg: &'a RadarConfig,
    pub world_from_radar: &'a Transform3,
    /// True `radar2_from_radar1` (`radar_next_from_world · world_from_radar`).
    pub radar2_from_radar1: &'a Transform3,
    pub radar_next_from_world: &'a Transform3,
    /// World velocity of the radar's origin.
    pub sensor_velocity: Vec3,
    /// Ego heading (yaw of the level vehicle frame), for the view index.
    pub heading: f64,
    /// Track id of each frame agent.
    pub track_ids: &'a [i64],
    /// Each frame agent (its class and size say which parts show micro-Doppler).
    pub agents: &'a [&'a Agent],
}

/// One scan with its per-point ground truth (same order).
pub struct RadarScan {
    pub points: Vec<RadarPoint>,
    pub gt: Vec<PointGt>,
}

/// Spacing of the resolution cells in which at most one detection survives.
const CELL_AZIMUTH_DEG: f64 = 1.0;
const CELL_ELEVATION_DEG: f64 = 2.5;
const CELL_RANGE_M: f64 = 0.35;
/// Most range cells one probing ray's footprint may cover.
const MAX_CELLS_PER_RAY: f64 = 40.0;

struct Detection {
    point: Vec3,
    owner: Owner,
    rcs: f64,
}

pub fn scan(f: &RadarFrame, rng: &mut impl Rng) -> RadarScan {
    let cfg = f.cfg;
    let origin = f.world_from_radar.translation();
    let rot = f.world_from_radar.rotation();
    let margin = 6f64.to_radians();
    let fov = cfg.azimuth_fov_deg.to_radians();
    let (el_lo, el_hi) = (
        cfg.elevation_fov_deg[0].to_radians(),
        cfg.elevation_fov_deg[1].to_radians(),
    );
    let index = SphericalIndex::build(
        &f.snap.prims,
        origin,
        f.heading,
        (-fov - margin, fov + margin),
        (el_lo - margin, el_hi + margin),
        1f64.to_radians(),
        cfg.max_range_m,
    );

    // Probe the field of view, keeping the strongest detection per resolution cell.
    let mut detections: Vec<Detection> = Vec::new();
    let mut cells: HashMap<(i64, i64, i64), usize> = HashMap::new();
    let n_az = ((2.0 * cfg.azimuth_fov_deg / cfg.azimuth_step_deg).floor() as usize).max(1);
    let az_step = cfg.azimuth_step_deg.to_radians();
    let el_edge = el_lo.abs().max(el_hi.abs()).max(1e-3);
    let el_step = cfg.elevation_step_deg.to_radians();
    let n_el =
        (((cfg.elevation_fov_deg[1] - cfg.elevation_fov_deg[0]) / cfg.elevation_step_deg).floor() as usize).max(1);
    for ie in 0..n_el {
        let el = (cfg.elevation_fov_deg[0] + (ie as f64 + 0.5) * cfg.elevation_step_deg).to_radians();
        for ia in 0..n_az {
            let az = (-cfg.azimuth_fov_deg + (ia as f64 + 0.5) * cfg.azimuth_step_deg).to_radians();
            // Two-way antenna pattern: the gain falls towards the edges of the field of view.
            let antenna_loss = cfg.antenna_edge_loss_db * ((az / fov).powi(2) + (el / el_edge).powi(2));
            let dir_radar = Vec3::new(el.cos() * az.cos(), el.cos() * az.sin(), el.sin());
            let d = (rot * dir_radar).normalize();
            let candidates = index.candidates(&d);
            let mut t_min = 0.3;
            for _bounce in 0..3 {
                let Some(hit) = f.snap.cast(candidates, &origin, &d, t_min, cfg.max_range_m) else {
                    break;
                };
                let response = hit.material.radar();
                let cos_inc = hit.normal.dot(&d).abs().clamp(0.0, 1.0);
                let incidence_db = -25.0 * response.specularity * (1.0 - cos_inc);
                // Each object has its own strength (shape details the primitives lack).
                let object_db = ((hit.tint % 1000) as f64 / 1000.0 - 0.5) * 4.0;
                let rcs = response.rcs_dbsm + incidence_db + object_db + rng.gauss(cfg.rcs_noise_db);
                let loss = cfg.range_loss_db_per_decade * (hit.t.max(1.0) / 10.0).log10() + antenna_loss;
                let margin_db = rcs - loss - cfg.detection_threshold_db;
                let pd = cfg.max_detection_probability / (1.0 + (-margin_db / cfg.detection_softness_db).exp());
                // A surface seen obliquely spreads over several range cells within one
                // probing ray's footprint, and each cell can yield its own detection: this
                // is what makes façades along a street show up far down the road.
                let steep = hit.normal.z.abs();
                let footprint_angle = az_step * (1.0 - steep) + el_step * steep;
                let tan_inc = (1.0 - cos_inc * cos_inc).sqrt() / cos_inc.max(0.02);
                let spread = hit.t * footprint_angle * tan_inc;
                let n_cells = (spread / CELL_RANGE_M).clamp(1.0, MAX_CELLS_PER_RAY);
                let tangent = {
                    let t = d - hit.normal * d.dot(&hit.normal);
                    let n = t.norm();
                    if n > 1e-6 { t / n } else { Vec3::zeros() }
                };
                let along = tangent.dot(&d).abs().max(0.05);
                let count = rng.poisson(pd * n_cells);
                for _ in 0..count {
                    // Spread the detections over the footprint on the surface itself.
                    let shift = rng.uniform(-0.5, 0.5) * spread / along;
                    let aim = hit.point + tangent * shift - origin;
                    // Land the detection on whatever surface is really there (the shifted
                    // aim may run off the edge of a small object).
                    let t0 = t_min / aim.norm().max(1e-6);
                    let Some(spot) = f.snap.cast(index.candidates(&aim), &origin, &aim, t0, 1.5) else {
                        continue;
                    };
                    let (point, owner) = (spot.point, spot.owner);
                    let range = (point - origin).norm();
                    if range > cfg.max_range_m {
                        continue;
                    }
                    let key = (
                        (az.to_degrees() / CELL_AZIMUTH_DEG).floor() as i64,
                        (el.to_degrees() / CELL_ELEVATION_DEG).floor() as i64,
                        (range / CELL_RANGE_M).floor() as i64,
                    );
                    let rcs = rcs + rng.gauss(cfg.rcs_report_noise_db);
                    let det = Detection { point, owner, rcs };
                    match cells.get(&key) {
                        Some(&i) if detections[i].rcs >= rcs => {}
                        Some(&i) => detections[i] = det,
                        None => {
                            cells.insert(key, detections.len());
                            detections.push(det);
                        }
                    }
                }
                if !rng.chance(response.penetration * cfg.penetration_scale) {
                    break;
                }
                t_min = hit.t + 0.3;
            }
        }
    }

    let mut points = Vec::with_capacity(detections.len() + 8);
    let mut gt = Vec::with_capacity(detections.len() + 8);
    for det in &detections {
        let (point, truth) = measure(f, det, rng);
        points.push(point);
        gt.push(truth);
    }
    let real = points.len();
    let n_ghosts = if real > 0 {
        rng.poisson(cfg.ghost_rate * real as f64)
    } else {
        0
    };
    for _ in 0..n_ghosts {
        let src = rng.random_range(0..real);
        if let Some((point, truth)) = ghost(f, &detections[src], &points[src], rng) {
            points.push(point);
            gt.push(truth);
        }
    }
    let n_clutter = if real > 0 {
        rng.poisson(cfg.clutter_rate * real as f64)
    } else {
        0
    };
    for _ in 0..n_clutter {
        let (point, truth) = clutter(f, rng);
        points.push(point);
        gt.push(truth);
    }

    // Real radars report detections in no meaningful order; shuffle so that ghosts are not
    // always last.
    for i in (1..points.len()).rev() {
        let j = rng.random_range(0..=i);
        points.swap(i, j);
        gt.swap(i, j);
    }
    RadarScan { points, gt }
}

/// A measured real detection: noise in range, azimuth and elevation; the radial velocity of
/// the scatterer with a precise Gaussian error, or (rarely) a heavy-tailed one; wheels,
/// pedals and limbs add their own motion (micro-Doppler).
fn measure(f: &RadarFrame, det: &Detection, rng: &mut impl Rng) -> (RadarPoint, PointGt) {
    let cfg = f.cfg;
    let origin = f.world_from_radar.translation();
    let p_true = f.world_from_radar.inverse().apply(&det.point);
    let r = p_true.norm();
    let az = p_true.y.atan2(p_true.x);
    let el = (p_true.z / r).clamp(-1.0, 1.0).asin();
    let r_m = (r + rng.gauss(cfg.range_noise_m)).max(0.2);
    let az_m = az + rng.gauss(cfg.azimuth_noise_deg.to_radians());
    let el_m = el + rng.gauss(cfg.elevation_noise_deg.to_radians());
    // Rounded to what the .bin stores, so the ground truth is exact for the file's points.
    let p =
        (Vec3::new(el_m.cos() * az_m.cos(), el_m.cos() * az_m.sin(), el_m.sin()) * r_m).map(|v| f64::from(v as f32));
    // Radial velocity of the true scatterer relative to the sensor (positive: receding).
    let u = (det.point - origin).normalize();
    let v_point = f.snap.point_velocity(det.owner, &det.point);
    let micro = micro_doppler(f, det, &v_point, &u, rng);
    let outlier = rng.chance(cfg.doppler_outlier_rate);
    let error = if outlier {
        rng.laplace(cfg.doppler_outlier_scale_mps)
    } else {
        rng.gauss(cfg.velocity_noise_mps)
    };
    let v_r = (v_point - f.sensor_velocity).dot(&u) + micro.unwrap_or(0.0) + error;
    // Ground truth for the measured point, as a point of the surface it came from.
    let p_world = f.world_from_radar.apply(&p);
    let next = f.snap.point_next(det.owner, &p_world);
    let flow = f.radar_next_from_world.apply(&next) - p;
    let moving = moves_beyond_rigid(&flow, &(f.radar2_from_radar1.apply(&p) - p), MOVING_THRESHOLD_M);
    let object_id = match det.owner {
        Owner::Static => -1,
        Owner::Agent(k) => f.track_ids[k as usize] as i32,
    };
    let point = radar_point(&p, det.rcs + cfg.rcs_offset_db, v_r, f.sensor_velocity.dot(&u));
    let truth = PointGt {
        flow: [flow.x as f32, flow.y as f32, flow.z as f32],
        object_id,
        moving,
        ghost: false,
        clutter: false,
        doppler_outlier: outlier,
        micro_doppler: micro.is_some(),
    };
    (point, truth)
}

fn radar_point(p: &Vec3, rcs: f64, v_r: f64, v_ego: f64) -> RadarPoint {
    RadarPoint {
        x: p.x as f32,
        y: p.y as f32,
        z: p.z as f32,
        rcs: rcs as f32,
        v_r: v_r as f32,
        v_r_compensated: (v_r + v_ego) as f32,
        time: 0.0,
    }
}

/// Extra radial velocity of a return from a moving part of an agent, `None` elsewhere. The
/// part moves along the body's heading relative to the body at up to the body's speed
/// (a wheel's rim runs from 0 to twice the car's speed; a foot or pedal swings through a
/// similar range), so its Doppler spreads over `(1 ± scale) ·` the body's radial velocity.
fn micro_doppler(f: &RadarFrame, det: &Detection, v_point: &Vec3, u: &Vec3, rng: &mut impl Rng) -> Option<f64> {
    let Owner::Agent(k) = det.owner else { return None };
    let scale = f.cfg.micro_doppler_scale;
    let local = f
        .snap
        .agents
        .get(k as usize)?
        .world_from_object
        .inverse()
        .apply(&det.point);
    let body = f.agents.get(k as usize)?;
    let in_part = match body.class {
        // Wheel arches: low, within 0.45 m of an axle (at ±1/3 of the length, see `parts`).
        AgentClass::Car => local.z < 0.6 && (local.x.abs() - 0.33 * body.size.x).abs() < 0.45,
        // Wheels, cranks and legs below the saddle.
        AgentClass::Cyclist => local.z < 0.95,
        // Legs.
        AgentClass::Pedestrian => local.z < 0.9,
    };
    (scale > 0.0 && in_part && v_point.norm() > 0.2).then(|| rng.uniform(-scale, scale) * v_point.dot(u))
}

/// A multipath ghost of a real detection, reflected by a façade plane beside the street.
/// Two paths: the double bounce (radar → wall → target → wall → radar) images the target in
/// the wall, with the mirrored target's Doppler, so a static target's ghost looks static at
/// the wrong place; the mixed path (radar → target → wall → radar) arrives from the wall
/// side at the mean of the two path lengths and carries the mean of the two Dopplers, which
/// for a static target is `½ v_ego · (u_mirror − u_direct)`: large off-box Doppler.
fn ghost(f: &RadarFrame, det: &Detection, src: &RadarPoint, rng: &mut impl Rng) -> Option<(RadarPoint, PointGt)> {
    let cfg = f.cfg;
    let origin = f.world_from_radar.translation();
    let rot = f.world_from_radar.rotation();
    let s = Vec3::new(f64::from(src.x), f64::from(src.y), f64::from(src.z));
    let side = if s.y >= 0.0 { 1.0 } else { -1.0 };
    let wall = side * (s.y.abs() + rng.uniform(2.0, 8.0));
    let mirror = |v: Vec3| Vec3::new(v.x, -v.y, v.z);
    let g = Vec3::new(s.x, 2.0 * wall - s.y, s.z);
    let v_s = f.snap.point_velocity(det.owner, &det.point);
    // Mirror the target's world velocity in the (radar-frame) wall plane.
    let v_g = rot * mirror(rot.transpose() * v_s);
    let u_s = rot * s.normalize();
    let u_g = rot * g.normalize();
    let mixed = rng.chance(cfg.ghost_mixed_path_fraction);
    let (p, v_r) = if mixed {
        let range = 0.5 * (s.norm() + g.norm());
        let v_r = 0.5 * ((v_s - f.sensor_velocity).dot(&u_s) + (v_g - f.sensor_velocity).dot(&u_g));
        (g.normalize() * range, v_r)
    } else {
        (g, (v_g - f.sensor_velocity).dot(&u_g))
    };
    let p = p.map(|v| f64::from(v as f32));
    if p.norm() > cfg.max_range_m {
        return None;
    }
    let u = (f.world_from_radar.apply(&p) - origin).normalize();
    let v_r = v_r + rng.gauss(cfg.velocity_noise_mps);
    let rcs = f64::from(src.rcs) - rng.uniform(6.0, 15.0);
    let point = radar_point(&p, rcs, v_r, f.sensor_velocity.dot(&u));
    Some((point, ghost_gt(f.radar2_from_radar1.apply(&p) - p, false)))
}

/// Clutter: a weak false alarm anywhere in the field of view. Most clutter sits at the
/// Doppler of the static world (sidelobes of strong static returns); a share carries a
/// Doppler of its own (swaying foliage, rain, spurious range–Doppler cells).
fn clutter(f: &RadarFrame, rng: &mut impl Rng) -> (RadarPoint, PointGt) {
    let cfg = f.cfg;
    let fov = cfg.azimuth_fov_deg.to_radians();
    let (el_lo, el_hi) = (
        cfg.elevation_fov_deg[0].to_radians(),
        cfg.elevation_fov_deg[1].to_radians(),
    );
    let az = rng.uniform(-fov, fov);
    let el = rng.uniform(el_lo, el_hi * 0.5);
    let r = rng.uniform(2.0, cfg.max_range_m);
    let p = (Vec3::new(el.cos() * az.cos(), el.cos() * az.sin(), el.sin()) * r).map(|v| f64::from(v as f32));
    let u = (f.world_from_radar.apply(&p) - f.world_from_radar.translation()).normalize();
    let v_ego = f.sensor_velocity.dot(&u);
    let own = if rng.chance(cfg.clutter_doppler_fraction) {
        rng.uniform(-cfg.clutter_doppler_max_mps, cfg.clutter_doppler_max_mps)
    } else {
        rng.gauss(cfg.velocity_noise_mps)
    };
    let point = radar_point(&p, rng.uniform(-30.0, -10.0), own - v_ego, v_ego);
    (point, ghost_gt(f.radar2_from_radar1.apply(&p) - p, true))
}

fn ghost_gt(flow: Vec3, clutter: bool) -> PointGt {
    PointGt {
        flow: [flow.x as f32, flow.y as f32, flow.z as f32],
        object_id: -1,
        moving: false,
        ghost: true,
        clutter,
        doppler_outlier: false,
        micro_doppler: false,
    }
}
