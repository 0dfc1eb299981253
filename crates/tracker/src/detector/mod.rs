//! A classical LiDAR object detector, the default source of boxes when neither detections
//! nor tracks are given: ground removal → voxel downsampling → Euclidean clustering →
//! L-shape box fitting → size-based class guess and score → camera-frame detections.
//!
//! Input is a LiDAR scan in its own frame (VoD: x forward, y left, z up). Boxes are upright
//! in that frame, as VoD's labels are (SPEC §7.6: `yaw_lidar = −(rotation_y + π/2)`).

mod classify;
mod cluster;
mod fit;
mod ground;
mod partial;
mod voxel;

use std::collections::HashSet;

use cmflow_geometry::{Calibration, Mat3, OrientedBox, Vec3, rot_z};
use cmflow_vod::{LidarPoint, ObjectClass};
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

pub use classify::{SizePrior, classify, default_priors};
pub use cluster::euclidean_clusters;
pub use fit::{Rectangle, fit_rectangle};
pub use ground::{GroundConfig, GroundPlane, fit_ground};
pub use voxel::voxel_downsample;

use crate::detection::{Detection, wrap_angle};

/// Detector parameters (all lengths in metres).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct DetectorConfig {
    /// Objects farther than this (BEV distance from the LiDAR) are dropped; VoD annotates
    /// within 50 m.
    pub max_range: f64,
    /// Keep only objects whose centre projects into the camera image (VoD annotates the
    /// camera FoV only). Needs the calibration, so only [`detect`] applies it.
    pub camera_fov_only: bool,
    pub image_width: u32,
    pub image_height: u32,
    pub ground: GroundConfig,
    /// Points higher than this above the ground (trees, bridges) are ignored.
    pub max_height_above_ground: f64,
    /// Points in a bird's-eye cell (of `tall_cell_size`) where something stands on the
    /// ground (a point below 1 m) and also reaches from `tall_structure_height` up to 0.7 m
    /// higher belong to a wall, pole or trunk, none of them an object: they are dropped
    /// before clustering, so that a pedestrian walking past a façade or a tree is not merged
    /// into it (and discarded with it). 0 keeps every point.
    pub tall_structure_height: f64,
    pub tall_cell_size: f64,
    /// Margin added to every side and the top of a fitted box, metres (default 0.2: the
    /// points are on the object's surfaces, annotated boxes enclose them with some room,
    /// and radar points, whose elevation is uncertain by a few tenths of a metre at 30 m,
    /// must fall inside the box of their object).
    pub box_margin: f64,
    /// Voxel edge for downsampling before clustering.
    pub voxel_size: f64,
    /// Largest gap between two points of one object.
    pub cluster_tolerance: f64,
    /// Cluster size limits, in voxels.
    pub min_cluster_voxels: usize,
    pub max_cluster_voxels: usize,
    /// Orientation search step of the L-shape fit, degrees.
    pub angle_step_deg: f64,
    /// Voxel count at which the point-support factor of the score is ½.
    pub support_half: f64,
    /// Detections scoring below this are dropped.
    pub min_score: f64,
    pub classes: Vec<SizePrior>,
}

impl Default for DetectorConfig {
    fn default() -> Self {
        Self {
            max_range: 50.0,
            camera_fov_only: true,
            image_width: 1936,
            image_height: 1216,
            ground: GroundConfig::default(),
            max_height_above_ground: 3.0,
            tall_structure_height: 2.1,
            tall_cell_size: 0.2,
            box_margin: 0.2,
            voxel_size: 0.15,
            cluster_tolerance: 0.5,
            min_cluster_voxels: 6,
            max_cluster_voxels: 4000,
            angle_step_deg: 1.0,
            support_half: 10.0,
            min_score: 0.05,
            classes: default_priors(),
        }
    }
}

/// An object found in the LiDAR frame.
#[derive(Clone, Debug, PartialEq)]
pub struct LidarObject {
    pub class: ObjectClass,
    /// Upright box in the LiDAR frame; extent is `(length, width, height)`.
    pub lidar_box: OrientedBox,
    /// Heading of the length axis about LiDAR z, in (−π/2, π/2] (front and back are not
    /// distinguished).
    pub yaw: f64,
    pub score: f64,
    /// Voxels in the cluster.
    pub voxels: usize,
}

/// Extra slack around `max_range` and the image when pre-filtering points, so an object on
/// the border keeps all its points; objects are filtered exactly by their centres later.
const RANGE_SLACK: f64 = 4.0;
const IMAGE_SLACK_FRACTION: f64 = 0.25;

/// The ground plane used for this scan (fitted, or the configured fallback).
fn ground_of(points: &[Vec3], config: &GroundConfig) -> GroundPlane {
    match fit_ground(points, config) {
        Some(plane) => {
            tracing::debug!(
                "ground plane: normal {:?}, sensor {:.2} m above",
                plane.normal.as_slice(),
                plane.offset
            );
            plane
        }
        None => {
            tracing::warn!(
                "no ground plane could be fitted; assuming flat ground {} m below the sensor",
                config.fallback_sensor_height
            );
            GroundPlane::horizontal(config.fallback_sensor_height)
        }
    }
}

/// Runs the detector on points already converted and pre-filtered.
fn detect_in(points: &[Vec3], config: &DetectorConfig) -> Vec<LidarObject> {
    if points.is_empty() {
        tracing::info!("no LiDAR points: no detections");
        return Vec::new();
    }
    let ground = ground_of(points, &config.ground);
    let tall = tall_cells(points, &ground, config);
    let obstacles: Vec<Vec3> = points
        .par_iter()
        .filter(|p| {
            let h = ground.height_of(p);
            h > config.ground.clearance
                && h <= config.max_height_above_ground
                && !tall.contains(&cell_of(p, config.tall_cell_size))
        })
        .copied()
        .collect();
    let voxels = voxel_downsample(&obstacles, config.voxel_size);
    let centroids: Vec<Vec3> = voxels.iter().map(|v| v.0).collect();
    let clusters = euclidean_clusters(
        &centroids,
        config.cluster_tolerance,
        config.min_cluster_voxels,
        config.max_cluster_voxels,
    );
    tracing::debug!(
        "{} points, {} obstacle points, {} voxels, {} clusters",
        points.len(),
        obstacles.len(),
        centroids.len(),
        clusters.len()
    );
    let angle_step = config.angle_step_deg.max(0.05).to_radians();
    clusters
        .par_iter()
        .filter_map(|members| {
            let bev: Vec<[f64; 2]> = members.iter().map(|&i| [centroids[i].x, centroids[i].y]).collect();
            let mut rect = fit_rectangle(&bev, angle_step)?;
            let top = members
                .iter()
                .map(|&i| centroids[i].z)
                .fold(f64::NEG_INFINITY, f64::max);
            // LiDAR points lie on surfaces, and so do voxel centroids of surface points: no
            // padding. The ground was cut away below `clearance`, so the bottom is the
            // ground plane under the box, not the lowest point.
            let bottom = ground.z_at(rect.centre[0], rect.centre[1]);
            let height = top - bottom;
            let car = config.classes.iter().find(|p| p.class == "Car");
            let face: Vec<[f64; 2]> = members
                .iter()
                .map(|&i| {
                    [
                        partial::along(&rect, bev_of(&centroids[i])),
                        ground.height_of(&centroids[i]),
                    ]
                })
                .collect();
            let (class, score) = match car {
                Some(prior) if partial::is_car_face(&rect, &face, [prior.min[1], prior.max[1]]) => {
                    rect = partial::face_to_car(&rect);
                    let completed = [rect.length.max(prior.mean[0]), rect.width, height];
                    classify(
                        &completed,
                        members.len(),
                        config.support_half,
                        std::slice::from_ref(prior),
                    )?
                }
                _ => classify(
                    &[rect.length, rect.width, height],
                    members.len(),
                    config.support_half,
                    &config.classes,
                )?,
            };
            if let (ObjectClass::Car, Some(prior)) = (&class, car) {
                rect = partial::complete_partial_view(&rect, prior);
            }
            // Boxes as annotators draw them: a little looser than the surfaces (centroids of
            // surface points), on every side and above the top.
            let m = config.box_margin;
            let (height, size) = (height + m, [rect.length + 2.0 * m, rect.width + 2.0 * m, height + m]);
            if score < config.min_score {
                return None;
            }
            let range = rect.centre[0].hypot(rect.centre[1]);
            if range > config.max_range {
                return None;
            }
            Some(LidarObject {
                class,
                lidar_box: OrientedBox {
                    centre: Vec3::new(rect.centre[0], rect.centre[1], bottom + height / 2.0),
                    rotation: rot_z(rect.yaw),
                    extent: Vec3::new(size[0], size[1], size[2]),
                },
                yaw: rect.yaw,
                score,
                voxels: members.len(),
            })
        })
        .collect()
}

/// The bird's-eye cells holding a structure that stands on the ground and rises above
/// `tall_structure_height` (see [`DetectorConfig::tall_structure_height`]).
fn tall_cells(points: &[Vec3], ground: &GroundPlane, config: &DetectorConfig) -> HashSet<(i64, i64)> {
    let top = config.tall_structure_height;
    if top <= 0.0 {
        return HashSet::new();
    }
    let mut low = HashSet::new();
    let mut high = HashSet::new();
    for p in points {
        let h = ground.height_of(p);
        let cell = cell_of(p, config.tall_cell_size);
        if h > config.ground.clearance && h < TALL_BASE_M {
            low.insert(cell);
        } else if h >= top && h <= top + TALL_BAND_M {
            high.insert(cell);
        }
    }
    low.intersection(&high).copied().collect()
}

/// A tall structure has points below this height above the ground, metres.
const TALL_BASE_M: f64 = 1.0;
/// … and within this band above `tall_structure_height` (a canopy higher up does not count).
const TALL_BAND_M: f64 = 0.7;

fn cell_of(p: &Vec3, size: f64) -> (i64, i64) {
    let s = size.max(1e-3);
    ((p.x / s).floor() as i64, (p.y / s).floor() as i64)
}

fn bev_of(p: &Vec3) -> [f64; 2] {
    [p.x, p.y]
}

fn finite_within(p: &LidarPoint, range: f64) -> Option<Vec3> {
    let v = Vec3::new(f64::from(p.x), f64::from(p.y), f64::from(p.z));
    (v.iter().all(|c| c.is_finite()) && v.x.hypot(v.y) <= range).then_some(v)
}

/// Detects objects in a LiDAR scan, in the LiDAR frame, without any FoV restriction.
pub fn detect_lidar(points: &[LidarPoint], config: &DetectorConfig) -> Vec<LidarObject> {
    let range = config.max_range + RANGE_SLACK;
    let pts: Vec<Vec3> = points.par_iter().filter_map(|p| finite_within(p, range)).collect();
    let mut objects = detect_in(&pts, config);
    sort_objects(&mut objects);
    objects
}

fn sort_objects(objects: &mut [LidarObject]) {
    // Deterministic output order (clusters are fitted in parallel): by range, then bearing.
    let key = |o: &LidarObject| (o.lidar_box.centre.x.hypot(o.lidar_box.centre.y), o.lidar_box.centre.y);
    objects.sort_by(|a, b| {
        let (ka, kb) = (key(a), key(b));
        ka.0.total_cmp(&kb.0).then(ka.1.total_cmp(&kb.1))
    });
}

/// Detects objects in a LiDAR scan and returns them as KITTI camera-frame detections, using
/// the LiDAR calibration (`camera_from_sensor` = LiDAR → camera). With `camera_fov_only`, the
/// points are pre-filtered to (a margin around) the image and objects whose centre does not
/// project into it are dropped.
pub fn detect(points: &[LidarPoint], calib: &Calibration, config: &DetectorConfig) -> Vec<Detection> {
    let range = config.max_range + RANGE_SLACK;
    let (w, h) = (f64::from(config.image_width), f64::from(config.image_height));
    let in_image = |p: &Vec3, slack: f64| match calib.project(p) {
        Some(px) => px.u >= -slack * w && px.u <= w * (1.0 + slack) && px.v >= -slack * h && px.v <= h * (1.0 + slack),
        None => false,
    };
    let pts: Vec<Vec3> = points
        .par_iter()
        .filter_map(|p| finite_within(p, range))
        .filter(|p| !config.camera_fov_only || in_image(p, IMAGE_SLACK_FRACTION))
        .collect();
    let mut objects = detect_in(&pts, config);
    if config.camera_fov_only {
        objects.retain(|o| in_image(&o.lidar_box.centre, 0.0));
    }
    sort_objects(&mut objects);
    let camera_from_lidar = calib.rect_from_sensor();
    objects
        .into_iter()
        .filter_map(|o| {
            // Upright in the LiDAR frame, so sensor_from_lidar_rotation is the identity.
            let mut camera_box = o.lidar_box.to_camera_label(&camera_from_lidar, &Mat3::identity())?;
            camera_box.rotation_y = wrap_angle(camera_box.rotation_y);
            Some(Detection {
                class: o.class,
                camera_box,
                score: o.score,
            })
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::synthetic::{ScanSettings, SceneBox, lidar_scene};
    use std::f64::consts::PI;

    /// The real VoD LiDAR calibration (SPEC §7.4).
    fn vod_lidar_calib() -> Calibration {
        cmflow_vod::rig::lidar_calibration()
    }

    fn scene() -> Vec<(SceneBox, ObjectClass)> {
        vec![
            (
                SceneBox {
                    centre: [15.0, 2.0],
                    yaw: 0.4,
                    size: [4.2, 1.8, 1.5],
                },
                ObjectClass::Car,
            ),
            (
                SceneBox {
                    centre: [10.0, -3.0],
                    yaw: 0.0,
                    size: [0.6, 0.5, 1.75],
                },
                ObjectClass::Pedestrian,
            ),
            (
                SceneBox {
                    centre: [20.0, -5.0],
                    yaw: -0.3,
                    size: [1.8, 0.6, 1.7],
                },
                ObjectClass::Cyclist,
            ),
            // Behind the sensor: outside the camera FoV.
            (
                SceneBox {
                    centre: [-12.0, 1.0],
                    yaw: 0.1,
                    size: [4.0, 1.8, 1.5],
                },
                ObjectClass::Car,
            ),
        ]
    }

    fn angle_error(a: f64, b: f64) -> f64 {
        let d = (a - b).rem_euclid(PI);
        d.min(PI - d)
    }

    #[test]
    fn finds_synthetic_boxes_in_lidar_frame() {
        let truth = scene();
        let boxes: Vec<SceneBox> = truth.iter().map(|t| t.0).collect();
        let cloud = lidar_scene(&boxes, &ScanSettings::default());
        let found = detect_lidar(&cloud, &DetectorConfig::default());
        assert_eq!(found.len(), truth.len(), "{found:#?}");
        for (b, class) in &truth {
            let o = found
                .iter()
                .find(|o| (o.lidar_box.centre.x - b.centre[0]).hypot(o.lidar_box.centre.y - b.centre[1]) < 0.3)
                .unwrap_or_else(|| panic!("no detection near {b:?}: {found:#?}"));
            assert_eq!(&o.class, class);
            // The fitted surfaces plus the annotation-style margin on every side and the top.
            let m = DetectorConfig::default().box_margin;
            let e = o.lidar_box.extent;
            assert!(
                (e.x - b.size[0] - 2.0 * m).abs() < 0.2 && (e.y - b.size[1] - 2.0 * m).abs() < 0.2,
                "{o:?}"
            );
            assert!((e.z - b.size[2] - m).abs() < 0.1, "{o:?}");
            let bottom = -1.9 + 0.01 * b.centre[0];
            assert!((o.lidar_box.centre.z - (bottom + (b.size[2] + m) / 2.0)).abs() < 0.1);
            if b.size[0] > 1.0 {
                assert!(angle_error(o.yaw, b.yaw) < 3f64.to_radians(), "{o:?}");
            }
            assert!(o.score > 0.0 && o.score <= 1.0);
        }
    }

    #[test]
    fn camera_detections_follow_the_kitti_convention() {
        let calib = vod_lidar_calib();
        let truth = scene();
        let boxes: Vec<SceneBox> = truth.iter().map(|t| t.0).collect();
        let cloud = lidar_scene(&boxes, &ScanSettings::default());
        let dets = detect(&cloud, &calib, &DetectorConfig::default());
        // The car behind the sensor is outside the camera FoV.
        assert_eq!(dets.len(), 3, "{dets:#?}");
        let car = dets.iter().find(|d| d.class == ObjectClass::Car).unwrap();
        // Back to the LiDAR frame the way SPEC §1.4 does it.
        let lidar = OrientedBox::from_camera_label(
            &car.camera_box,
            &calib.rect_from_sensor().inverse(),
            &Mat3::identity(),
            cmflow_geometry::BoxCentre::BottomCentre,
        );
        assert!((lidar.centre.x - 15.0).abs() < 0.3 && (lidar.centre.y - 2.0).abs() < 0.3);
        let m = DetectorConfig::default().box_margin;
        assert!(
            (lidar.centre.z - (-1.9 + 0.15 + (1.5 + m) / 2.0)).abs() < 0.1,
            "{lidar:?}"
        );
        // rotation_y = −yaw − π/2 (mod π: the detector does not know front from back).
        assert!(angle_error(car.camera_box.rotation_y, -0.4 - PI / 2.0) < 3f64.to_radians());
        assert!(car.camera_box.rotation_y > -PI && car.camera_box.rotation_y <= PI);
        // KITTI camera: the car is ahead (z ≈ 15) and the bottom is below the camera (y > 0).
        assert!(car.camera_box.location.z > 13.0 && car.camera_box.location.y > 0.5);
    }

    #[test]
    fn empty_and_degenerate_clouds_give_nothing() {
        let calib = vod_lidar_calib();
        assert!(detect(&[], &calib, &DetectorConfig::default()).is_empty());
        let nan = LidarPoint {
            x: f32::NAN,
            y: 0.0,
            z: 0.0,
            reflectance: 0.0,
        };
        assert!(detect_lidar(&[nan; 10], &DetectorConfig::default()).is_empty());
    }
}
