//! Ego-motion errors of SPEC §5: RTE and RAE of the residual `T_gt⁻¹ · T̂`, where both are
//! frame-1 → frame-2 radar transforms (row-major 4×4, as `Sample::radar2_from_radar1`).

use nalgebra::{Rotation3, UnitQuaternion};
use serde::{Deserialize, Serialize};

use cmflow_geometry::{Mat3, Transform3, TransformError};

/// Translation and rotation error of one predicted ego motion.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct EgoErrors {
    /// ‖translation of T_gt⁻¹ T̂‖ (m).
    pub rte_m: f64,
    /// Rotation angle of T_gt⁻¹ T̂ (°).
    pub rae_deg: f64,
}

/// A transform from 16 row-major `f32` numbers ([`Transform3::from_row_major_f32`]).
pub fn transform_from_f32(values: &[f32; 16]) -> Result<Transform3, TransformError> {
    Transform3::from_row_major_f32(values)
}

/// The rotation closest to `m` (polar decomposition by SVD, with the reflection removed), so
/// that a slightly non-orthonormal `f32` matrix still has a well-defined angle.
pub fn nearest_rotation(m: &Mat3) -> Rotation3<f64> {
    let svd = m.svd(true, true);
    match (svd.u, svd.v_t) {
        (Some(u), Some(v_t)) => {
            let d = (u * v_t).determinant().signum();
            let fix = Mat3::from_diagonal(&nalgebra::Vector3::new(1.0, 1.0, d));
            Rotation3::from_matrix_unchecked(u * fix * v_t)
        }
        // nalgebra's SVD always returns U and Vᵀ when asked; fall back to the iterative
        // projection rather than panic.
        _ => Rotation3::from_matrix(m),
    }
}

/// Rotation angle of `m` in radians, in [0, π]: `2·atan2(‖q_xyz‖, |q_w|)` of the unit
/// quaternion of the nearest rotation. This is the norm of SciPy's `as_rotvec` (what the
/// official code reports) and, unlike `acos((trace − 1)/2)`, it stays accurate for the
/// sub-degree errors a good method makes.
pub fn rotation_angle(m: &Mat3) -> f64 {
    let q = UnitQuaternion::from_rotation_matrix(&nearest_rotation(m));
    2.0 * q.imag().norm().atan2(q.w.abs())
}

/// RTE and RAE of a predicted against a ground-truth transform.
pub fn ego_errors(predicted: &Transform3, ground_truth: &Transform3) -> EgoErrors {
    let residual = ground_truth.inverse().compose(predicted);
    EgoErrors {
        rte_m: residual.translation().norm(),
        rae_deg: rotation_angle(&residual.rotation()).to_degrees(),
    }
}

/// [`ego_errors`] on row-major `f32` transforms.
pub fn ego_errors_f32(predicted: &[f32; 16], ground_truth: &[f32; 16]) -> Result<EgoErrors, TransformError> {
    Ok(ego_errors(
        &transform_from_f32(predicted)?,
        &transform_from_f32(ground_truth)?,
    ))
}

#[cfg(test)]
mod tests {
    use super::*;
    use cmflow_geometry::{Vec3, rot_z};
    use nalgebra::Unit;

    fn row_major_f32(t: &Transform3) -> [f32; 16] {
        t.to_row_major().map(|v| v as f32)
    }

    #[test]
    fn ten_degrees_about_z() {
        let gt = Transform3::from_parts(rot_z(0.05), Vec3::new(1.0, 0.2, 0.0)).unwrap();
        let delta = Transform3::from_parts(rot_z(10f64.to_radians()), Vec3::zeros()).unwrap();
        let e = ego_errors(&gt.compose(&delta), &gt);
        assert!((e.rae_deg - 10.0).abs() < 1e-9, "RAE {}", e.rae_deg);
        assert!(e.rte_m < 1e-12);
    }

    #[test]
    fn ninety_degrees_about_an_arbitrary_axis_in_f32() {
        let axis = Unit::new_normalize(Vec3::new(1.0, -2.0, 0.5));
        let r = Rotation3::from_axis_angle(&axis, std::f64::consts::FRAC_PI_2).into_inner();
        let gt = Transform3::from_parts(rot_z(-0.3), Vec3::new(0.5, 0.0, 0.1)).unwrap();
        let pred = gt.compose(&Transform3::from_parts(r, Vec3::zeros()).unwrap());
        let e = ego_errors_f32(&row_major_f32(&pred), &row_major_f32(&gt)).unwrap();
        assert!((e.rae_deg - 90.0).abs() < 1e-4, "RAE {}", e.rae_deg);
        assert!(e.rte_m < 1e-6);
    }

    #[test]
    fn known_translation_error() {
        // RTE is measured in the ground truth's frame-2: ‖R_gtᵀ (t̂ − t)‖ = ‖t̂ − t‖.
        let gt = Transform3::from_parts(rot_z(0.4), Vec3::new(1.2, 0.0, 0.0)).unwrap();
        let pred = Transform3::from_parts(rot_z(0.4), Vec3::new(1.5, 0.4, 0.0)).unwrap();
        let e = ego_errors(&pred, &gt);
        assert!((e.rte_m - 0.5).abs() < 1e-12, "RTE {}", e.rte_m);
        assert!(e.rae_deg < 1e-9);
    }

    #[test]
    fn tiny_and_half_turn_angles() {
        let tiny = rot_z(1e-7);
        assert!((rotation_angle(&tiny) - 1e-7).abs() < 1e-15);
        let half = rot_z(std::f64::consts::PI);
        assert!((rotation_angle(&half) - std::f64::consts::PI).abs() < 1e-9);
        // A slightly scaled matrix (not orthonormal) still gives the angle of its rotation.
        let scaled = rot_z(0.2) * 1.001;
        assert!((rotation_angle(&scaled) - 0.2).abs() < 1e-9);
    }

    #[test]
    fn bad_transform_is_an_error() {
        let mut m = row_major_f32(&Transform3::identity());
        m[15] = 2.0;
        assert!(ego_errors_f32(&m, &row_major_f32(&Transform3::identity())).is_err());
    }
}
