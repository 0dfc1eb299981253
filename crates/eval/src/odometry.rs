//! Long-term odometry (paper Fig. 8): chaining per-frame ego motions into a trajectory and
//! comparing a predicted trajectory with the ground truth.
//!
//! There is no code for this in the official repository (SPEC §5); the chaining follows
//! SPEC's inferred form `P_0 = I`, `P_{k+1} = P_k · T_k⁻¹`.
//!
//! Trajectories are compared **without alignment**: both start at the same pose (radar 0,
//! the identity) by construction, and the figure is about how error accumulates from that
//! shared start when nothing corrects it (no global optimisation). An Umeyama/SE(3) fit
//! would move the predicted path onto the ground truth and hide exactly that drift.

use std::fmt::Write as _;
use std::path::Path;

use nalgebra::UnitQuaternion;
use serde::{Deserialize, Serialize};

use cmflow_geometry::{Transform3, Vec3};

use crate::EvalError;
use crate::ego::{nearest_rotation, transform_from_f32};

/// Segment length of the KITTI-style drift (m).
pub const DRIFT_SEGMENT_M: f64 = 100.0;

/// Poses of radar k in radar-0 coordinates (row-major 4×4, `f64`) from the per-frame
/// transforms `T_k` (frame k → frame k+1 coordinates, row-major `f32`): `P_0 = I`,
/// `P_{k+1} = P_k · T_k⁻¹`. Returns `steps.len() + 1` poses; an invalid step is an error.
pub fn chain(steps: &[[f32; 16]]) -> Result<Vec<[f64; 16]>, EvalError> {
    let mut pose = Transform3::identity();
    let mut poses = Vec::with_capacity(steps.len() + 1);
    poses.push(pose.to_row_major());
    for (index, step) in steps.iter().enumerate() {
        let t = transform_from_f32(step).map_err(|source| EvalError::BadStep { index, source })?;
        pose = pose.compose(&t.inverse());
        poses.push(pose.to_row_major());
    }
    Ok(poses)
}

/// How [`TrajectoryMetrics::drift_percent_per_100m`] was obtained.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum DriftMethod {
    /// KITTI-style: mean translation error of every 100 m segment, in percent of 100 m.
    Segments,
    /// The ground-truth path is shorter than 100 m: final error / path length × 100.
    FinalErrorOverPath,
    /// The ground-truth path has zero length: no drift can be given.
    Undefined,
}

/// A predicted trajectory against the ground truth (same origin, no alignment).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct TrajectoryMetrics {
    /// Number of poses compared.
    pub frames: usize,
    /// RMS of the position errors over all poses (including P_0, whose error is 0) (m).
    pub ate_rmse_m: f64,
    /// Position error of the last pose (m).
    pub final_error_m: f64,
    /// Length of the ground-truth path (m).
    pub path_length_m: f64,
    pub drift_percent_per_100m: Option<f64>,
    pub drift_method: DriftMethod,
    /// Number of 100 m segments averaged (0 unless the method is `Segments`).
    pub drift_segments: usize,
}

fn to_transforms(poses: &[[f64; 16]]) -> Result<Vec<Transform3>, EvalError> {
    poses
        .iter()
        .enumerate()
        .map(|(index, p)| Transform3::from_row_major(p).map_err(|source| EvalError::BadStep { index, source }))
        .collect()
}

/// Cumulative ground-truth path length at each pose.
fn cumulative_distance(poses: &[Transform3]) -> Vec<f64> {
    let mut d = Vec::with_capacity(poses.len());
    let mut total = 0.0;
    let mut last: Option<Vec3> = None;
    for p in poses {
        let t = p.translation();
        total += last.map_or(0.0, |l| (t - l).norm());
        d.push(total);
        last = Some(t);
    }
    d
}

/// KITTI-style drift: for every start pose i, the first pose j at least `segment_m` further
/// along the ground-truth path; the translation of `(P̂_i⁻¹ P̂_j)⁻¹ (P_i⁻¹ P_j)` over
/// `segment_m`, averaged, in percent. Returns the drift and the number of segments.
fn segment_drift(pred: &[Transform3], gt: &[Transform3], dist: &[f64], segment_m: f64) -> (Option<f64>, usize) {
    let mut sum = 0.0;
    let mut count = 0;
    for i in 0..gt.len() {
        let Some(j) = (i + 1..gt.len()).find(|&j| dist[j] - dist[i] >= segment_m) else {
            break;
        };
        let gt_delta = gt[i].inverse().compose(&gt[j]);
        let pred_delta = pred[i].inverse().compose(&pred[j]);
        let error = pred_delta.inverse().compose(&gt_delta);
        sum += error.translation().norm() / segment_m;
        count += 1;
    }
    ((count > 0).then(|| 100.0 * sum / count as f64), count)
}

/// Compares two chained trajectories pose by pose (see the module notes on alignment).
pub fn compare_trajectories(pred: &[[f64; 16]], gt: &[[f64; 16]]) -> Result<TrajectoryMetrics, EvalError> {
    if pred.len() != gt.len() {
        return Err(EvalError::TrajectoryLength {
            predicted: pred.len(),
            ground_truth: gt.len(),
        });
    }
    if gt.is_empty() {
        return Err(EvalError::EmptyTrajectory);
    }
    let (pred, gt) = (to_transforms(pred)?, to_transforms(gt)?);
    let errors: Vec<f64> = pred
        .iter()
        .zip(&gt)
        .map(|(p, g)| (p.translation() - g.translation()).norm())
        .collect();
    let ate = (errors.iter().map(|e| e * e).sum::<f64>() / errors.len() as f64).sqrt();
    let final_error = errors.last().copied().unwrap_or(0.0);
    let dist = cumulative_distance(&gt);
    let path = dist.last().copied().unwrap_or(0.0);
    let (drift, method, segments) = if path >= DRIFT_SEGMENT_M {
        let (drift, segments) = segment_drift(&pred, &gt, &dist, DRIFT_SEGMENT_M);
        (drift, DriftMethod::Segments, segments)
    } else if path > 0.0 {
        (Some(100.0 * final_error / path), DriftMethod::FinalErrorOverPath, 0)
    } else {
        (None, DriftMethod::Undefined, 0)
    };
    Ok(TrajectoryMetrics {
        frames: gt.len(),
        ate_rmse_m: ate,
        final_error_m: final_error,
        path_length_m: path,
        drift_percent_per_100m: drift,
        drift_method: method,
        drift_segments: segments,
    })
}

/// A trajectory as CSV text: header `frame,x,y,z,qw,qx,qy,qz`, one pose per line (position in
/// radar-0 coordinates (m) and the unit quaternion of the nearest rotation, `qw ≥ 0`). Chosen
/// over the 12 numbers of the 3×4 matrix because it plots directly and converts to TUM format
/// by replacing the frame index with a timestamp.
pub fn trajectory_csv(poses: &[[f64; 16]]) -> String {
    let mut out = String::from("frame,x,y,z,qw,qx,qy,qz\n");
    for (k, p) in poses.iter().enumerate() {
        let m = nalgebra::Matrix4::from_row_slice(p);
        let r = nearest_rotation(&m.fixed_view::<3, 3>(0, 0).into_owned());
        let mut q = UnitQuaternion::from_rotation_matrix(&r).into_inner();
        if q.w < 0.0 {
            q = -q;
        }
        // Writing into a String cannot fail.
        let _ = writeln!(out, "{k},{},{},{},{},{},{},{}", p[3], p[7], p[11], q.w, q.i, q.j, q.k);
    }
    out
}

/// Writes [`trajectory_csv`] atomically.
pub fn write_trajectory_csv(path: &Path, poses: &[[f64; 16]]) -> Result<(), EvalError> {
    cmflow_vod::write_atomic(path, trajectory_csv(poses).as_bytes())?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use cmflow_geometry::rot_z;

    /// T_k for a vehicle that moves by `forward` metres along its x and then turns by `yaw`:
    /// the pose increment is D = [R_z(yaw) | (forward, 0, 0)], and T_k = D⁻¹.
    fn step(forward: f64, yaw: f64) -> [f32; 16] {
        let d = Transform3::from_parts(rot_z(yaw), Vec3::new(forward, 0.0, 0.0)).unwrap();
        d.inverse().to_row_major().map(|v| v as f32)
    }

    fn position(p: &[f64; 16]) -> Vec3 {
        Vec3::new(p[3], p[7], p[11])
    }

    #[test]
    fn straight_motion_chains_to_a_line() {
        let poses = chain(&vec![step(1.5, 0.0); 10]).unwrap();
        assert_eq!(poses.len(), 11);
        assert_eq!(poses[0], Transform3::identity().to_row_major());
        for (k, p) in poses.iter().enumerate() {
            assert!(
                (position(p) - Vec3::new(1.5 * k as f64, 0.0, 0.0)).norm() < 1e-5,
                "pose {k}"
            );
        }
    }

    #[test]
    fn constant_turn_chains_to_a_closed_polygon() {
        // 36 steps of 1 m with 10° turns: a regular 36-gon of side 1, turning left.
        let n = 36;
        let yaw = std::f64::consts::TAU / n as f64;
        let poses = chain(&vec![step(1.0, yaw); n]).unwrap();
        let radius = 1.0 / (2.0 * (yaw / 2.0).sin());
        let centre = Vec3::new(0.5, radius * (yaw / 2.0).cos(), 0.0);
        for p in &poses {
            assert!(((position(p) - centre).norm() - radius).abs() < 1e-4);
        }
        assert!(position(&poses[n]).norm() < 1e-4, "loop closes");
        assert!(position(&poses[9]).y > 0.0, "a positive yaw turns left");
    }

    #[test]
    fn identical_trajectories_have_zero_error() {
        let poses = chain(&vec![step(1.0, 0.02); 150]).unwrap();
        let m = compare_trajectories(&poses, &poses).unwrap();
        assert_eq!(m.ate_rmse_m, 0.0);
        assert_eq!(m.final_error_m, 0.0);
        assert_eq!(m.drift_method, DriftMethod::Segments);
        assert!(m.drift_percent_per_100m.unwrap() < 1e-9);
        assert!((m.path_length_m - 150.0).abs() < 1e-3);
    }

    #[test]
    fn constant_scale_error_gives_one_percent_drift() {
        // Ground truth 1 m per frame for 200 frames; prediction 1.01 m per frame. Every 100 m
        // segment is overestimated by 1 m: 1 % drift over 101 segments.
        let gt = chain(&vec![step(1.0, 0.0); 200]).unwrap();
        let pred = chain(&vec![step(1.01, 0.0); 200]).unwrap();
        let m = compare_trajectories(&pred, &gt).unwrap();
        assert_eq!(m.drift_method, DriftMethod::Segments);
        assert_eq!(m.drift_segments, 101);
        assert!((m.drift_percent_per_100m.unwrap() - 1.0).abs() < 1e-4);
        assert!((m.final_error_m - 2.0).abs() < 1e-4);
        // ATE = 0.01·sqrt(mean of k² for k = 0..=200) = 0.01·sqrt(200·401/6).
        let expected = 0.01 * (200.0f64 * 401.0 / 6.0).sqrt();
        assert!((m.ate_rmse_m - expected).abs() < 1e-4, "ATE {}", m.ate_rmse_m);
    }

    #[test]
    fn short_path_uses_final_error_over_length() {
        let gt = chain(&vec![step(1.0, 0.0); 50]).unwrap();
        let pred = chain(&vec![step(1.02, 0.0); 50]).unwrap();
        let m = compare_trajectories(&pred, &gt).unwrap();
        assert_eq!(m.drift_method, DriftMethod::FinalErrorOverPath);
        assert!((m.drift_percent_per_100m.unwrap() - 2.0).abs() < 1e-4);
        let still = chain(&[step(0.0, 0.0)]).unwrap();
        let m = compare_trajectories(&still, &still).unwrap();
        assert_eq!(
            (m.drift_method, m.drift_percent_per_100m),
            (DriftMethod::Undefined, None)
        );
    }

    #[test]
    fn bad_inputs_are_errors() {
        let gt = chain(&[step(1.0, 0.0)]).unwrap();
        assert!(matches!(
            compare_trajectories(&gt[..1], &gt),
            Err(EvalError::TrajectoryLength { .. })
        ));
        assert!(matches!(
            compare_trajectories(&[], &[]),
            Err(EvalError::EmptyTrajectory)
        ));
        let mut bad = step(1.0, 0.0);
        bad[0] = f32::NAN;
        assert!(matches!(
            chain(&[step(1.0, 0.0), bad]),
            Err(EvalError::BadStep { index: 1, .. })
        ));
    }

    #[test]
    fn csv_has_positions_and_unit_quaternions() {
        let poses = chain(&[step(2.0, std::f64::consts::FRAC_PI_2)]).unwrap();
        let csv = trajectory_csv(&poses);
        let lines: Vec<&str> = csv.lines().collect();
        assert_eq!(lines[0], "frame,x,y,z,qw,qx,qy,qz");
        let v: Vec<f64> = lines[2].split(',').map(|c| c.parse().unwrap()).collect();
        assert_eq!(v[0], 1.0);
        assert!((v[1] - 2.0).abs() < 1e-6 && v[2].abs() < 1e-6);
        let h = std::f64::consts::FRAC_1_SQRT_2;
        assert!((v[4] - h).abs() < 1e-6 && (v[7] - h).abs() < 1e-6, "{csv}");
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("traj.csv");
        write_trajectory_csv(&path, &poses).unwrap();
        assert_eq!(std::fs::read_to_string(&path).unwrap(), csv);
    }
}
