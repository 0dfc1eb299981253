//! Differentiable weighted Kabsch (SPEC §2.3), built from basic tensor ops so that burn's
//! autodiff differentiates it.
//!
//! The rotation is found with Horn's quaternion method: the best proper rotation is the
//! quaternion of the largest eigenvalue of a symmetric 4×4 matrix built linearly from the
//! weighted cross-covariance. The eigenvector comes from repeated squaring of the shifted,
//! normalised matrix (a power iteration of 2^k steps in k matrix products). The quaternion always
//! gives a proper rotation: this *is* the textbook reflection fix (negate V's last column when
//! det(V·Uᵀ) < 0), without an SVD. Degenerate inputs (all weight on one point, collinear
//! points, zero covariance) give a valid rotation (identity for zero covariance) and finite
//! gradients: every division and square root carries an ε.

use burn::prelude::*;

/// Squarings of the power iteration: 2^16 effective steps.
pub const DEFAULT_SQUARINGS: usize = 16;
const EPS: f32 = 1e-12;

/// `[9, 16]`: Horn's N (row-major 4×4) from the cross-covariance S_kl = Σ w a_k b_l (row-major).
fn horn_coefficients() -> Vec<f32> {
    // N in terms of S entries (index k·3 + l), from Horn (1987), eq. for N.
    let (xx, xy, xz, yx, yy, yz, zx, zy, zz) = (0, 1, 2, 3, 4, 5, 6, 7, 8);
    let entries: [[(usize, f32); 3]; 16] = [
        [(xx, 1.0), (yy, 1.0), (zz, 1.0)],
        [(yz, 1.0), (zy, -1.0), (0, 0.0)],
        [(zx, 1.0), (xz, -1.0), (0, 0.0)],
        [(xy, 1.0), (yx, -1.0), (0, 0.0)],
        [(yz, 1.0), (zy, -1.0), (0, 0.0)],
        [(xx, 1.0), (yy, -1.0), (zz, -1.0)],
        [(xy, 1.0), (yx, 1.0), (0, 0.0)],
        [(zx, 1.0), (xz, 1.0), (0, 0.0)],
        [(zx, 1.0), (xz, -1.0), (0, 0.0)],
        [(xy, 1.0), (yx, 1.0), (0, 0.0)],
        [(xx, -1.0), (yy, 1.0), (zz, -1.0)],
        [(yz, 1.0), (zy, 1.0), (0, 0.0)],
        [(xy, 1.0), (yx, -1.0), (0, 0.0)],
        [(zx, 1.0), (xz, 1.0), (0, 0.0)],
        [(yz, 1.0), (zy, 1.0), (0, 0.0)],
        [(xx, -1.0), (yy, -1.0), (zz, 1.0)],
    ];
    let mut c = vec![0.0f32; 9 * 16];
    for (n, terms) in entries.iter().enumerate() {
        for &(s, v) in terms {
            c[s * 16 + n] += v;
        }
    }
    c
}

/// `[16, 9]`: the rotation matrix (row-major) from the outer product q·qᵀ, q = (w, x, y, z).
fn rotation_coefficients() -> Vec<f32> {
    let (w, x, y, z) = (0usize, 1usize, 2usize, 3usize);
    let qq = |a: usize, b: usize| a * 4 + b;
    let entries: [Vec<(usize, f32)>; 9] = [
        vec![(qq(w, w), 1.0), (qq(x, x), 1.0), (qq(y, y), -1.0), (qq(z, z), -1.0)],
        vec![(qq(x, y), 2.0), (qq(w, z), -2.0)],
        vec![(qq(x, z), 2.0), (qq(w, y), 2.0)],
        vec![(qq(x, y), 2.0), (qq(w, z), 2.0)],
        vec![(qq(w, w), 1.0), (qq(x, x), -1.0), (qq(y, y), 1.0), (qq(z, z), -1.0)],
        vec![(qq(y, z), 2.0), (qq(w, x), -2.0)],
        vec![(qq(x, z), 2.0), (qq(w, y), -2.0)],
        vec![(qq(y, z), 2.0), (qq(w, x), 2.0)],
        vec![(qq(w, w), 1.0), (qq(x, x), -1.0), (qq(y, y), -1.0), (qq(z, z), 1.0)],
    ];
    let mut c = vec![0.0f32; 16 * 9];
    for (r, terms) in entries.iter().enumerate() {
        for &(q, v) in terms {
            c[q * 9 + r] += v;
        }
    }
    c
}

/// The rigid transform `b ≈ R·a + t` minimising `Σ w_cov,i ‖R(a_i − c_a) − (b_i − c_b)‖²` with
/// centroids `c = Σ w_centroid,i · x_i`.
///
/// - `a`, `b`: `[B, N, 3]`; `w_centroid`, `w_cov`: `[B, N]`.
/// - For the textbook weighted Kabsch pass the same normalised weights (Σ = 1) twice; RaFlow's
///   official masked variant passes `mask / N` as centroid weights (SPEC §9 item 6).
///
/// Returns `(R [B, 3, 3], t [B, 3])`.
pub fn weighted_kabsch(
    a: Tensor<3>,
    b: Tensor<3>,
    w_centroid: Tensor<2>,
    w_cov: Tensor<2>,
    squarings: usize,
) -> (Tensor<3>, Tensor<2>) {
    let [bs, _, _] = a.dims();
    let device = a.device();
    let wc = w_centroid.unsqueeze_dim::<3>(2); // [B, N, 1]
    let ca = (a.clone() * wc.clone()).sum_dim(1); // [B, 1, 3]
    let cb = (b.clone() * wc).sum_dim(1); // [B, 1, 3]
    let ac = a - ca.clone(); // [B, N, 3]
    let bc = b - cb.clone(); // [B, N, 3]
    let s = (ac * w_cov.unsqueeze_dim::<3>(2)).swap_dims(1, 2).matmul(bc); // [B, 3, 3]
    let horn = Tensor::<2>::from_data(TensorData::new(horn_coefficients(), [9, 16]), &device);
    let n = s.reshape([bs, 9]).matmul(horn); // [B, 16]
    let norm = (n.clone().square().sum_dim(1) + EPS).sqrt(); // [B, 1]
    let eye = Tensor::<2>::eye(4, &device).reshape([1, 16]); // [1, 16]
    // Shift by the Frobenius norm (≥ spectral radius): eigenvalues in [0, 2], the largest on top.
    let mut p = (n / norm + eye).reshape([bs, 4, 4]); // [B, 4, 4]
    for _ in 0..squarings {
        p = p.clone().matmul(p);
        let f = (p.clone().square().sum_dim(1).sum_dim(2) + EPS).sqrt(); // [B, 1, 1]
        p = p / f;
    }
    // P ≈ q·qᵀ: take its column of largest norm as the eigenvector.
    let col_norm = p.clone().square().sum_dim(1); // [B, 1, 4]
    let pick = col_norm.argmax(2).expand([bs, 4, 1]); // [B, 4, 1]
    let q = p.gather(2, pick); // [B, 4, 1]
    let q = q.clone() / (q.square().sum_dim(1) + EPS).sqrt(); // [B, 4, 1]
    let qq = q.clone().matmul(q.swap_dims(1, 2)).reshape([bs, 16]); // [B, 16]
    let rot = Tensor::<2>::from_data(TensorData::new(rotation_coefficients(), [16, 9]), &device);
    let r = qq.matmul(rot).reshape([bs, 3, 3]); // [B, 3, 3]
    let t = cb - ca.matmul(r.clone().swap_dims(1, 2)); // [B, 1, 3]
    (r, t.reshape([bs, 3]))
}

/// Applies `(R, t)` to points: `[B, N, 3]` → `[B, N, 3]`.
pub fn transform_points(r: Tensor<3>, t: Tensor<2>, p: Tensor<3>) -> Tensor<3> {
    let [bs, _] = t.dims();
    p.matmul(r.swap_dims(1, 2)) + t.reshape([bs, 1, 3])
}

#[cfg(test)]
mod tests {
    use super::*;
    use cmflow_geometry::{Mat3, Vec3};
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    fn rotation(axis: Vec3, angle: f64) -> Mat3 {
        *nalgebra::Rotation3::from_axis_angle(&nalgebra::Unit::new_normalize(axis), angle).matrix()
    }

    fn cloud(rng: &mut ChaCha8Rng, n: usize) -> Vec<Vec3> {
        (0..n)
            .map(|_| {
                Vec3::new(
                    rng.random_range(0.0..40.0),
                    rng.random_range(-15.0..15.0),
                    rng.random_range(-2.0..2.0),
                )
            })
            .collect()
    }

    fn t3(pts: &[Vec3], dev: &Device) -> Tensor<3> {
        let d: Vec<f32> = pts.iter().flat_map(|p| [p.x as f32, p.y as f32, p.z as f32]).collect();
        Tensor::from_data(TensorData::new(d, [1, pts.len(), 3]), dev)
    }

    fn t2(w: &[f64], dev: &Device) -> Tensor<2> {
        let d: Vec<f32> = w.iter().map(|&v| v as f32).collect();
        Tensor::from_data(TensorData::new(d, [1, w.len()]), dev)
    }

    fn solve(a: &[Vec3], b: &[Vec3], w: &[f64]) -> (Mat3, Vec3) {
        let dev = Device::flex();
        let total: f64 = w.iter().sum();
        let wn: Vec<f64> = w.iter().map(|v| v / total).collect();
        let (r, t) = weighted_kabsch(
            t3(a, &dev),
            t3(b, &dev),
            t2(&wn, &dev),
            t2(&wn, &dev),
            DEFAULT_SQUARINGS,
        );
        let r = r.into_data().try_to_vec::<f32>().unwrap();
        let t = t.into_data().try_to_vec::<f32>().unwrap();
        let r = Mat3::from_row_slice(&r.iter().map(|&v| v as f64).collect::<Vec<_>>());
        (r, Vec3::new(t[0] as f64, t[1] as f64, t[2] as f64))
    }

    fn angle_between(a: &Mat3, b: &Mat3) -> f64 {
        2.0 * ((a - b).norm() / (2.0 * 2f64.sqrt())).min(1.0).asin()
    }

    #[test]
    fn recovers_random_rigid_transforms_exactly() {
        let mut rng = ChaCha8Rng::seed_from_u64(1);
        for case in 0..20 {
            let axis = Vec3::new(
                rng.random_range(-1.0..1.0),
                rng.random_range(-1.0..1.0),
                rng.random_range(-1.0..1.0),
            );
            let angle = if case < 10 {
                rng.random_range(0.0..0.2)
            } else {
                rng.random_range(0.0..3.1)
            };
            let r = rotation(axis, angle);
            let t = Vec3::new(
                rng.random_range(-2.0..2.0),
                rng.random_range(-1.0..1.0),
                rng.random_range(-0.3..0.3),
            );
            let a = cloud(&mut rng, 64);
            let b: Vec<Vec3> = a.iter().map(|p| r * p + t).collect();
            let w: Vec<f64> = (0..64).map(|_| rng.random_range(0.1..1.0)).collect();
            let (rh, th) = solve(&a, &b, &w);
            assert!(angle_between(&rh, &r) < 1e-4, "case {case}: {}", angle_between(&rh, &r));
            assert!((th - t).norm() < 1e-3, "case {case}: t error {}", (th - t).norm());
            assert!((rh.determinant() - 1.0).abs() < 1e-5);
        }
    }

    #[test]
    fn matches_closed_form_reference_on_noisy_and_reflected_data() {
        let mut rng = ChaCha8Rng::seed_from_u64(2);
        for case in 0..10 {
            let r = rotation(Vec3::new(0.1, 0.2, 1.0), 0.05 * case as f64);
            let a = cloud(&mut rng, 40);
            let mut b: Vec<Vec3> = a
                .iter()
                .map(|p| {
                    r * p
                        + Vec3::new(0.5, 0.1, 0.0)
                        + 0.05
                            * Vec3::new(
                                rng.random_range(-1.0..1.0),
                                rng.random_range(-1.0..1.0),
                                rng.random_range(-1.0..1.0),
                            )
                })
                .collect();
            if case % 3 == 2 {
                // A mirrored target: the best *proper* rotation is wanted (textbook fix).
                for p in &mut b {
                    p.z = -p.z;
                }
            }
            let w: Vec<f64> = (0..40).map(|_| rng.random_range(0.0..1.0)).collect();
            let reference = cmflow_geometry::weighted_kabsch(&a, &b, &w).unwrap();
            let (rh, th) = solve(&a, &b, &w);
            let err = angle_between(&rh, &reference.rotation());
            assert!(err < 2e-4, "case {case}: {err}");
            assert!((th - reference.translation()).norm() < 5e-3, "case {case}");
            assert!((rh.determinant() - 1.0).abs() < 1e-5);
        }
    }

    #[test]
    fn degenerate_inputs_stay_finite() {
        let dev = Device::flex().autodiff();
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        let a = cloud(&mut rng, 10);
        let collinear: Vec<Vec3> = (0..10).map(|i| Vec3::new(i as f64, 2.0 * i as f64, 0.0)).collect();
        let mut one_hot = vec![0.0; 10];
        one_hot[3] = 1.0;
        let cases: Vec<(Vec<Vec3>, Vec<f64>)> = vec![
            (a.clone(), one_hot.clone()),                        // all weight on one point
            (collinear.clone(), vec![0.1; 10]),                  // collinear points
            (vec![Vec3::new(1.0, 2.0, 3.0); 10], vec![0.1; 10]), // coincident points
            (a.clone(), vec![0.0; 10]),                          // zero weights
        ];
        for (i, (pts, w)) in cases.iter().enumerate() {
            let src = t3(pts, &dev).require_grad();
            let dst = (t3(pts, &dev) + 0.5).require_grad();
            let (r, t) = weighted_kabsch(src.clone(), dst.clone(), t2(w, &dev), t2(w, &dev), DEFAULT_SQUARINGS);
            let loss = r.clone().sum() + t.clone().sum();
            let grads = loss.backward();
            let vals = r.into_data().try_to_vec::<f32>().unwrap();
            assert!(vals.iter().all(|v| v.is_finite()), "case {i}: R {vals:?}");
            let g = dst.grad(&grads).unwrap().into_data().try_to_vec::<f32>().unwrap();
            assert!(g.iter().all(|v| v.is_finite()), "case {i}: grad {g:?}");
            let g = src.grad(&grads).unwrap().into_data().try_to_vec::<f32>().unwrap();
            assert!(g.iter().all(|v| v.is_finite()), "case {i}: grad {g:?}");
        }
        // One point: the translation maps it exactly.
        let (_, t) = solve(
            &a,
            &a.iter().map(|p| p + Vec3::new(1.0, -2.0, 0.5)).collect::<Vec<_>>(),
            &one_hot,
        );
        assert!((t - Vec3::new(1.0, -2.0, 0.5)).norm() < 1e-3);
    }

    #[test]
    fn gradient_matches_finite_differences() {
        let dev = Device::flex().autodiff();
        let mut rng = ChaCha8Rng::seed_from_u64(4);
        let n = 12;
        let a = cloud(&mut rng, n);
        let r0 = rotation(Vec3::new(0.3, -0.2, 1.0), 0.3);
        let b: Vec<Vec3> = a
            .iter()
            .map(|p| r0 * p + Vec3::new(0.1 * rng.random_range(-1.0..1.0), 0.2, 0.0))
            .collect();
        let w = vec![1.0 / n as f64; n];
        let coef_r: Vec<f32> = (0..9).map(|_| rng.random_range(-1.0..1.0)).collect();
        let coef_t: Vec<f32> = (0..3).map(|_| rng.random_range(-1.0..1.0)).collect();
        let objective = |bt: Tensor<3>| {
            let (r, t) = weighted_kabsch(t3(&a, &dev), bt, t2(&w, &dev), t2(&w, &dev), DEFAULT_SQUARINGS);
            let cr = Tensor::<3>::from_data(TensorData::new(coef_r.clone(), [1, 3, 3]), &dev);
            let ct = Tensor::<2>::from_data(TensorData::new(coef_t.clone(), [1, 3]), &dev);
            (r * cr).sum() + (t * ct).sum()
        };
        let bt = t3(&b, &dev).require_grad();
        let grads = objective(bt.clone()).backward();
        let g = bt.grad(&grads).unwrap().into_data().try_to_vec::<f32>().unwrap();
        let base: Vec<f32> = t3(&b, &dev).into_data().try_to_vec::<f32>().unwrap();
        let h = 1e-2f32;
        let mut max_err = 0.0f32;
        let scale = g.iter().fold(0.0f32, |m, v| m.max(v.abs()));
        for k in 0..base.len() {
            let eval = |delta: f32| {
                let mut v = base.clone();
                v[k] += delta;
                objective(Tensor::from_data(TensorData::new(v, [1, n, 3]), &dev)).into_scalar::<f32>()
            };
            let fd = (eval(h) - eval(-h)) / (2.0 * h);
            max_err = max_err.max((fd - g[k]).abs());
        }
        assert!(scale > 1e-3);
        assert!(max_err / scale < 2e-2, "max error {max_err}, scale {scale}");
    }
}
