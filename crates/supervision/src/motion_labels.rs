//! Pseudo motion labels of SPEC §3.6, computed on whatever points the caller has (the training
//! loop recomputes them on the resampled 256 points, as the official code does):
//!
//! - **S^v** (odometer): a point is static when its radial velocity agrees with the one the ego
//!   motion induces, with a bias-compensated threshold: `res_i − mean(res) < 0.3 m/s`;
//! - **S^l** (LiDAR): a foreground point (inside a tracked box) moves when its box flow differs
//!   from the rigid flow by more than 0.05 m (the moving rule of [`crate::moves_beyond_rigid`]);
//! - **S** (fused): moving when S^l or S^v says moving.

use cmflow_geometry::{Transform3, Vec3};

use crate::{MOVING_THRESHOLD_M, moves_beyond_rigid, rigid_flow};

/// Thresholds of the pseudo labels (SPEC's values by default).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct MotionLabelParams {
    /// Radial-velocity residual above the frame's mean residual that makes a point moving (m/s).
    pub radial_velocity_threshold: f64,
    /// Non-rigid box displacement that makes a foreground point moving (m per frame pair).
    pub lidar_threshold: f64,
}

impl Default for MotionLabelParams {
    fn default() -> Self {
        Self {
            radial_velocity_threshold: 0.3,
            lidar_threshold: MOVING_THRESHOLD_M,
        }
    }
}

/// Per-point labels; `true` = static (the code's convention, 1 = static).
#[derive(Clone, Debug, PartialEq)]
pub struct MotionLabels {
    /// S^v as static flags.
    pub radial_static: Vec<bool>,
    /// S^l: true where the LiDAR says *moving* (it feeds L_mot).
    pub lidar_moving: Vec<bool>,
    /// S̄: static where S^v is static and S^l is not moving.
    pub fused_static: Vec<bool>,
}

/// Radial velocity the ego motion induces at each point: the rigid flow projected on the
/// line of sight, divided by the frame interval. Points at the sensor origin get 0.
pub fn ego_radial_velocity(points: &[Vec3], radar2_from_radar1: &Transform3, dt: f64) -> Vec<f64> {
    rigid_flow(points, radar2_from_radar1)
        .iter()
        .zip(points)
        .map(|(f, p)| radial_speed(p, f, dt))
        .collect()
}

/// Radial speed (m/s) that a displacement `flow` of the point `p` over `dt` seconds shows to a
/// radar at the origin; 0 at the origin.
pub(crate) fn radial_speed(p: &Vec3, flow: &Vec3, dt: f64) -> f64 {
    let r = p.norm();
    if r > 0.0 { flow.dot(p) / r / dt } else { 0.0 }
}

/// S^v: static where `|v_r − v_ego| − mean < threshold`.
pub fn radial_velocity_static(
    points: &[Vec3],
    v_r: &[f64],
    radar2_from_radar1: &Transform3,
    dt: f64,
    threshold: f64,
) -> Vec<bool> {
    let residuals: Vec<f64> = ego_radial_velocity(points, radar2_from_radar1, dt)
        .iter()
        .zip(v_r)
        .map(|(ego, measured)| (measured - ego).abs())
        .collect();
    static_by_residual(&residuals, threshold)
}

/// S^v's rule on absolute radial-velocity residuals: static where `residual − mean < threshold`.
fn static_by_residual(residuals: &[f64], threshold: f64) -> Vec<bool> {
    if residuals.is_empty() {
        return Vec::new();
    }
    let mean = residuals.iter().sum::<f64>() / residuals.len() as f64;
    residuals.iter().map(|r| r - mean < threshold).collect()
}

/// The Doppler cue's S^v: S^v's rule with the radial velocity a static point shows to a sensor
/// moving at `sensor_velocity` (the frame's Doppler ego-velocity fit, radar frame) in place of
/// the odometer's finite-difference one. The rotation does not enter: it adds no radial
/// velocity.
pub fn doppler_velocity_static(points: &[Vec3], v_r: &[f64], sensor_velocity: &Vec3, threshold: f64) -> Vec<bool> {
    let residuals: Vec<f64> = points
        .iter()
        .zip(v_r)
        .map(|(p, measured)| {
            let ego = cmflow_geometry::static_radial_velocity(p, sensor_velocity).unwrap_or(0.0);
            (measured - ego).abs()
        })
        .collect();
    static_by_residual(&residuals, threshold)
}

/// S^l: moving where the point is foreground and its box flow moves beyond the rigid flow
/// ([`moves_beyond_rigid`]: `‖f_box − f_r‖ > threshold`; the official code's `≥` differs only
/// on a set of measure zero).
pub fn lidar_moving(
    points: &[Vec3],
    radar2_from_radar1: &Transform3,
    foreground: &[bool],
    box_flow: &[Vec3],
    threshold: f64,
) -> Vec<bool> {
    rigid_flow(points, radar2_from_radar1)
        .iter()
        .zip(foreground.iter().zip(box_flow))
        .map(|(f_r, (fg, f_box))| *fg && moves_beyond_rigid(f_box, f_r, threshold))
        .collect()
}

/// All three labels at once. `foreground`/`box_flow` may be empty (no LiDAR cue): S^l is then
/// all static and S = S^v.
pub fn motion_labels(
    points: &[Vec3],
    v_r: &[f64],
    radar2_from_radar1: &Transform3,
    dt: f64,
    foreground: &[bool],
    box_flow: &[Vec3],
    params: &MotionLabelParams,
) -> MotionLabels {
    let radial_static = radial_velocity_static(points, v_r, radar2_from_radar1, dt, params.radial_velocity_threshold);
    fuse_with_lidar(radial_static, points, radar2_from_radar1, foreground, box_flow, params)
}

/// S^l from the box flow against `radar2_from_radar1`'s rigid flow, and S̄ = S^v static and
/// S^l not moving, for a given S^v (the odometer's, or the Doppler cue's). Empty
/// `foreground`/`box_flow`: S^l all static.
pub fn fuse_with_lidar(
    radial_static: Vec<bool>,
    points: &[Vec3],
    radar2_from_radar1: &Transform3,
    foreground: &[bool],
    box_flow: &[Vec3],
    params: &MotionLabelParams,
) -> MotionLabels {
    let lidar_moving = if foreground.len() == points.len() && box_flow.len() == points.len() {
        lidar_moving(points, radar2_from_radar1, foreground, box_flow, params.lidar_threshold)
    } else {
        vec![false; points.len()]
    };
    let fused_static = radial_static
        .iter()
        .zip(&lidar_moving)
        .map(|(s, m)| *s && !*m)
        .collect();
    MotionLabels {
        radial_static,
        lidar_moving,
        fused_static,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::test_support::ego;

    #[test]
    fn radial_velocity_label_finds_the_moving_target() {
        let points: Vec<Vec3> = (0..20)
            .map(|i| Vec3::new(10.0 + i as f64, (i as f64 - 10.0) * 0.8, 0.5))
            .collect();
        let mut v_r = ego_radial_velocity(&points, &ego(), 0.1);
        // Point 7 moves away at 3 m/s radially on top of the ego-induced velocity.
        v_r[7] += 3.0;
        let stat = radial_velocity_static(&points, &v_r, &ego(), 0.1, 0.3);
        for (i, s) in stat.iter().enumerate() {
            assert_eq!(*s, i != 7, "point {i}");
        }
        // Static points ahead of a forward-moving radar approach it: negative v_r.
        assert!(ego_radial_velocity(&points[..1], &ego(), 0.1)[0] < -3.0);
    }

    #[test]
    fn lidar_label_ignores_a_parked_car() {
        let points = [
            Vec3::new(10.0, 2.0, 0.0),
            Vec3::new(12.0, -3.0, 0.0),
            Vec3::new(30.0, 0.0, 0.0),
        ];
        let rigid = rigid_flow(&points, &ego());
        // Point 0: parked car (box flow = rigid flow); point 1: car moving 0.8 m; point 2: background.
        let box_flow = [rigid[0], rigid[1] + Vec3::new(0.8, 0.0, 0.0), Vec3::zeros()];
        let moving = lidar_moving(&points, &ego(), &[true, true, false], &box_flow, 0.05);
        assert_eq!(moving, [false, true, false]);
    }

    #[test]
    fn fusion_truth_table() {
        // Four points: (S^v static?, S^l moving?) = (s, no), (s, yes), (moving, no), (moving, yes).
        let points = [
            Vec3::new(10.0, 0.0, 0.0),
            Vec3::new(11.0, 1.0, 0.0),
            Vec3::new(12.0, -1.0, 0.0),
            Vec3::new(13.0, 2.0, 0.0),
        ];
        let mut v_r = ego_radial_velocity(&points, &ego(), 0.1);
        v_r[2] += 5.0;
        v_r[3] += 5.0;
        let rigid = rigid_flow(&points, &ego());
        let box_flow = [
            rigid[0],
            rigid[1] + Vec3::new(0.0, 0.5, 0.0),
            rigid[2],
            rigid[3] + Vec3::new(0.5, 0.0, 0.0),
        ];
        let labels = motion_labels(
            &points,
            &v_r,
            &ego(),
            0.1,
            &[true; 4],
            &box_flow,
            &MotionLabelParams::default(),
        );
        assert_eq!(labels.radial_static, [true, true, false, false]);
        assert_eq!(labels.lidar_moving, [false, true, false, true]);
        assert_eq!(labels.fused_static, [true, false, false, false]);
        let no_lidar = motion_labels(&points, &v_r, &ego(), 0.1, &[], &[], &MotionLabelParams::default());
        assert_eq!(no_lidar.fused_static, no_lidar.radial_static);
    }
}
