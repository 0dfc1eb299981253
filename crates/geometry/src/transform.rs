//! Invertible affine 4×4 transforms (rigid in practice: poses and extrinsics).

use crate::{Mat3, Mat4, Vec3};

/// Why a matrix is not accepted as a transform.
#[derive(Debug, thiserror::Error, PartialEq)]
pub enum TransformError {
    #[error("transform has a non-finite entry")]
    NonFinite,
    #[error("transform's last row is {0:?}, expected [0, 0, 0, 1]")]
    BadLastRow([f64; 4]),
    #[error("transform's 3×3 part is singular (determinant {0:e})")]
    Singular(f64),
    #[error("expected {expected} numbers for a transform, got {got}")]
    WrongLength { expected: usize, got: usize },
}

/// An invertible affine transform `a_from_b`, stored with its inverse so that inverting
/// never fails after construction. Calibration extrinsics are only approximately
/// orthonormal, so this is a general affine map rather than a strict SE(3) element; the
/// inverse is exact for it (as `numpy.linalg.inv` is in the official code).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Transform3 {
    matrix: Mat4,
    inverse: Mat4,
}

/// The flow of points that move rigidly with `t` (a static point under the ego motion):
/// `T·p − p`. The one definition of the rigid flow in cmflow; `cmflow_eval::rigid_flow_f32` is
/// its form for the `f32` clouds and row-major matrices of samples and predictions.
pub fn rigid_flow(points: &[Vec3], t: &Transform3) -> Vec<Vec3> {
    points.iter().map(|p| t.apply(p) - p).collect()
}

impl Transform3 {
    /// The identity transform.
    pub fn identity() -> Self {
        Self {
            matrix: Mat4::identity(),
            inverse: Mat4::identity(),
        }
    }

    /// Accepts a 4×4 matrix whose last row is `[0 0 0 1]` and whose 3×3 block is invertible.
    pub fn from_matrix(matrix: Mat4) -> Result<Self, TransformError> {
        if matrix.iter().any(|v| !v.is_finite()) {
            return Err(TransformError::NonFinite);
        }
        let last = [matrix[(3, 0)], matrix[(3, 1)], matrix[(3, 2)], matrix[(3, 3)]];
        if last != [0.0, 0.0, 0.0, 1.0] {
            return Err(TransformError::BadLastRow(last));
        }
        let linear: Mat3 = matrix.fixed_view::<3, 3>(0, 0).into_owned();
        let det = linear.determinant();
        let inv_linear = match linear.try_inverse() {
            Some(inv) if det.abs() > 1e-9 => inv,
            _ => return Err(TransformError::Singular(det)),
        };
        let translation: Vec3 = matrix.fixed_view::<3, 1>(0, 3).into_owned();
        Ok(Self {
            matrix,
            inverse: compose_affine(&inv_linear, &(-(inv_linear * translation))),
        })
    }

    /// Builds from a rotation (or any invertible linear part) and a translation.
    pub fn from_parts(linear: Mat3, translation: Vec3) -> Result<Self, TransformError> {
        Self::from_matrix(compose_affine(&linear, &translation))
    }

    /// Builds from 16 numbers in row-major order.
    pub fn from_row_major(values: &[f64]) -> Result<Self, TransformError> {
        if values.len() != 16 {
            return Err(TransformError::WrongLength {
                expected: 16,
                got: values.len(),
            });
        }
        Self::from_matrix(Mat4::from_row_slice(values))
    }

    /// [`Self::from_row_major`] of 16 `f32` numbers (how samples and predictions store a
    /// transform), widened to `f64` first.
    pub fn from_row_major_f32(values: &[f32; 16]) -> Result<Self, TransformError> {
        Self::from_row_major(&values.map(f64::from))
    }

    /// Builds from the 12 numbers of a KITTI `3×4` matrix line (row-major), adding `[0 0 0 1]`.
    pub fn from_row_major_3x4(values: &[f64]) -> Result<Self, TransformError> {
        if values.len() != 12 {
            return Err(TransformError::WrongLength {
                expected: 12,
                got: values.len(),
            });
        }
        let mut full = values.to_vec();
        full.extend_from_slice(&[0.0, 0.0, 0.0, 1.0]);
        Self::from_row_major(&full)
    }

    /// The 4×4 matrix.
    pub fn matrix(&self) -> &Mat4 {
        &self.matrix
    }

    /// Row-major entries, 16 values.
    pub fn to_row_major(&self) -> [f64; 16] {
        let mut out = [0.0; 16];
        for r in 0..4 {
            for c in 0..4 {
                out[r * 4 + c] = self.matrix[(r, c)];
            }
        }
        out
    }

    /// The inverse transform (`b_from_a` for `a_from_b`).
    pub fn inverse(&self) -> Self {
        Self {
            matrix: self.inverse,
            inverse: self.matrix,
        }
    }

    /// The 3×3 linear (rotation) block.
    pub fn rotation(&self) -> Mat3 {
        self.matrix.fixed_view::<3, 3>(0, 0).into_owned()
    }

    /// The translation column.
    pub fn translation(&self) -> Vec3 {
        self.matrix.fixed_view::<3, 1>(0, 3).into_owned()
    }

    /// Maps a point.
    pub fn apply(&self, p: &Vec3) -> Vec3 {
        self.rotation() * p + self.translation()
    }

    /// Maps a direction (no translation).
    pub fn apply_vector(&self, v: &Vec3) -> Vec3 {
        self.rotation() * v
    }

    /// `self ∘ other`: for `a_from_b.then_from(b_from_c)` gives `a_from_c`.
    pub fn compose(&self, other: &Transform3) -> Transform3 {
        Self {
            matrix: self.matrix * other.matrix,
            inverse: other.inverse * self.inverse,
        }
    }

    /// Largest deviation of `RᵀR` from the identity: 0 for a perfect rotation.
    pub fn orthonormality_error(&self) -> f64 {
        let r = self.rotation();
        (r.transpose() * r - Mat3::identity()).abs().max()
    }
}

impl std::ops::Mul for Transform3 {
    type Output = Transform3;
    fn mul(self, rhs: Transform3) -> Transform3 {
        self.compose(&rhs)
    }
}

fn compose_affine(linear: &Mat3, translation: &Vec3) -> Mat4 {
    let mut m = Mat4::identity();
    m.fixed_view_mut::<3, 3>(0, 0).copy_from(linear);
    m.fixed_view_mut::<3, 1>(0, 3).copy_from(translation);
    m
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::rot_z;

    #[test]
    fn inverse_round_trips() {
        let t = Transform3::from_parts(rot_z(0.3), Vec3::new(1.0, -2.0, 0.5)).unwrap();
        let p = Vec3::new(3.0, 4.0, 5.0);
        let back = t.inverse().apply(&t.apply(&p));
        assert!((back - p).norm() < 1e-12);
        assert!((t.compose(&t.inverse()).matrix() - Mat4::identity()).abs().max() < 1e-12);
    }

    #[test]
    fn rejects_bad_matrices() {
        let mut m = Mat4::identity();
        m[(3, 0)] = 1.0;
        assert!(matches!(Transform3::from_matrix(m), Err(TransformError::BadLastRow(_))));
        let mut m = Mat4::identity();
        m[(1, 1)] = 0.0;
        assert!(matches!(Transform3::from_matrix(m), Err(TransformError::Singular(_))));
        let mut m = Mat4::identity();
        m[(0, 3)] = f64::NAN;
        assert_eq!(Transform3::from_matrix(m), Err(TransformError::NonFinite));
        assert!(Transform3::from_row_major(&[1.0; 5]).is_err());
    }

    #[test]
    fn row_major_order() {
        let vals: Vec<f64> = (0..12).map(|i| i as f64).collect();
        let mut v = vals.clone();
        v[0] = 1.0;
        v[5] = 1.0;
        v[10] = 1.0;
        v[1] = 0.0;
        v[2] = 0.0;
        v[4] = 0.0;
        v[6] = 0.0;
        v[8] = 0.0;
        v[9] = 0.0;
        let t = Transform3::from_row_major_3x4(&v).unwrap();
        assert_eq!(t.translation(), Vec3::new(3.0, 7.0, 11.0));
        assert_eq!(&t.to_row_major()[..12], &v[..]);
    }
}
