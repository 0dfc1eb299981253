//! Closed-form weighted Kabsch (least-squares rigid alignment), in `f64`.

use crate::{Mat3, Transform3, Vec3};

/// Why no alignment can be computed.
#[derive(Debug, thiserror::Error, PartialEq)]
pub enum KabschError {
    #[error("point sets differ in length: {src} source, {dst} target, {weights} weights")]
    LengthMismatch { src: usize, dst: usize, weights: usize },
    #[error("no points to align")]
    Empty,
    #[error("weights must be finite and non-negative with a positive sum")]
    BadWeights,
    #[error("non-finite coordinates")]
    NonFinite,
    #[error("singular value decomposition did not converge")]
    NoSvd,
}

/// The rotation `R` and translation `t` minimising `Σ wᵢ ‖R·srcᵢ + t − dstᵢ‖²`, returned as
/// `dst_from_src`. Reflections are fixed the textbook way: when `det(V·Uᵀ) < 0` the last
/// column of `V` (the one of the smallest singular value) is negated (SPEC §11, item 5).
///
/// Degenerate inputs (one point, collinear points) still give a proper rotation: the SVD
/// picks some rotation among the equally good ones; the translation is exact.
pub fn weighted_kabsch(src: &[Vec3], dst: &[Vec3], weights: &[f64]) -> Result<Transform3, KabschError> {
    if src.len() != dst.len() || src.len() != weights.len() {
        return Err(KabschError::LengthMismatch {
            src: src.len(),
            dst: dst.len(),
            weights: weights.len(),
        });
    }
    if src.is_empty() {
        return Err(KabschError::Empty);
    }
    let total: f64 = weights.iter().sum();
    if weights.iter().any(|w| !w.is_finite() || *w < 0.0) || total.is_nan() || total <= 0.0 || !total.is_finite() {
        return Err(KabschError::BadWeights);
    }
    if src.iter().chain(dst).any(|p| !p.iter().all(|v| v.is_finite())) {
        return Err(KabschError::NonFinite);
    }
    let centroid = |pts: &[Vec3]| pts.iter().zip(weights).fold(Vec3::zeros(), |acc, (p, w)| acc + p * *w) / total;
    let (cs, cd) = (centroid(src), centroid(dst));
    let mut h = Mat3::zeros();
    for ((s, d), w) in src.iter().zip(dst).zip(weights) {
        h += (s - cs) * (d - cd).transpose() * *w;
    }
    let svd = nalgebra::SVD::try_new(h, true, true, 1e-15, 200).ok_or(KabschError::NoSvd)?;
    let (u, v_t) = match (svd.u, svd.v_t) {
        (Some(u), Some(v_t)) => (u, v_t),
        _ => return Err(KabschError::NoSvd),
    };
    let mut v = v_t.transpose();
    if (v * u.transpose()).determinant() < 0.0 {
        // nalgebra sorts singular values in descending order, so column 2 is the smallest.
        let flipped = -v.column(2);
        v.set_column(2, &flipped);
    }
    let rotation = v * u.transpose();
    let translation = cd - rotation * cs;
    Transform3::from_parts(rotation, translation).map_err(|_| KabschError::NonFinite)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::rot_z;
    use nalgebra::Rotation3;

    fn cloud() -> Vec<Vec3> {
        (0..20)
            .map(|i| {
                let f = i as f64;
                Vec3::new((f * 0.7).sin() * 5.0, (f * 1.3).cos() * 3.0, (f * 0.37).sin())
            })
            .collect()
    }

    #[test]
    fn recovers_a_known_motion() {
        let r = Rotation3::from_euler_angles(0.1, -0.2, 0.7).into_inner();
        let t = Vec3::new(1.0, -2.0, 0.3);
        let src = cloud();
        let dst: Vec<Vec3> = src.iter().map(|p| r * p + t).collect();
        let w = vec![1.0; src.len()];
        let est = weighted_kabsch(&src, &dst, &w).unwrap();
        assert!((est.rotation() - r).abs().max() < 1e-10);
        assert!((est.translation() - t).norm() < 1e-10);
    }

    #[test]
    fn weights_select_inliers() {
        let src = cloud();
        let mut dst: Vec<Vec3> = src.iter().map(|p| rot_z(0.3) * p).collect();
        let mut w = vec![1.0; src.len()];
        dst[3] += Vec3::new(10.0, 0.0, 0.0);
        w[3] = 0.0;
        let est = weighted_kabsch(&src, &dst, &w).unwrap();
        assert!((est.rotation() - rot_z(0.3)).abs().max() < 1e-10);
    }

    #[test]
    fn planar_mirror_gives_a_rotation_not_a_reflection() {
        // A planar set mapped by a mirror: the best proper rotation has det +1.
        let src: Vec<Vec3> = cloud().iter().map(|p| Vec3::new(p.x, p.y, 0.0)).collect();
        let dst: Vec<Vec3> = src.iter().map(|p| Vec3::new(p.x, -p.y, 0.0)).collect();
        let est = weighted_kabsch(&src, &dst, &vec![1.0; src.len()]).unwrap();
        assert!((est.rotation().determinant() - 1.0).abs() < 1e-10);
        assert!(est.orthonormality_error() < 1e-10);
    }

    #[test]
    fn degenerate_and_bad_inputs() {
        let one = [Vec3::new(1.0, 2.0, 3.0)];
        let est = weighted_kabsch(&one, &[Vec3::new(2.0, 2.0, 3.0)], &[1.0]).unwrap();
        assert!((est.apply(&one[0]) - Vec3::new(2.0, 2.0, 3.0)).norm() < 1e-12);
        assert_eq!(weighted_kabsch(&[], &[], &[]), Err(KabschError::Empty));
        assert_eq!(weighted_kabsch(&one, &one, &[0.0]), Err(KabschError::BadWeights));
        assert!(matches!(
            weighted_kabsch(&one, &[], &[1.0]),
            Err(KabschError::LengthMismatch { .. })
        ));
        let nan = [Vec3::new(f64::NAN, 0.0, 0.0)];
        assert_eq!(weighted_kabsch(&nan, &one, &[1.0]), Err(KabschError::NonFinite));
    }
}
