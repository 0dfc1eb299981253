//! A label-free check of an ego motion on any radar: a static return shows the radial velocity
//! the ego motion implies (the rigid flow on its line of sight over the frame interval, the
//! convention of S^v), so its measured `v_r` says how far off the ego motion is. Every return
//! is compared, not only those a model calls static (a barely trained model may call none
//! static, and the check should not depend on the model's mask): in a driving scene most
//! returns are static, so the median residual measures the ego motion's error and the inlier
//! share estimates the static share. No labels, poses or other sensors are needed, so
//! `cmflow infer` reports it on every pair.

use cmflow_geometry::{DopplerFitConfig, Transform3, Vec3, rigid_flow};
use serde::{Deserialize, Serialize};

/// A static return agrees when its residual is within this (m/s): the Doppler ego-velocity
/// fit's own inlier threshold ([`DopplerFitConfig::inlier_threshold_mps`]).
pub fn agreement_threshold_mps() -> f64 {
    DopplerFitConfig::default().inlier_threshold_mps
}

/// How one pair's ego motion agrees with its frame-1 Doppler.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct DopplerAgreement {
    /// Returns compared (nearer than the Doppler fit's minimum range are left out: their
    /// direction is unreliable).
    pub points: usize,
    /// Median |measured `v_r` − implied `v_r`| over them (m/s).
    pub median_residual_mps: f64,
    /// Share of them within [`agreement_threshold_mps`].
    pub inlier_share: f64,
}

/// The agreement of `radar2_from_radar1` (row-major, frame 1 → frame 2, over `dt` seconds) with
/// the Doppler of `pc1`'s returns (`x y z RCS v_r`). `None` when no return is usable or the
/// transform is not a rigid motion.
pub fn doppler_agreement(pc1: &[[f32; 5]], radar2_from_radar1: &[f32; 16], dt: f64) -> Option<DopplerAgreement> {
    let transform = Transform3::from_row_major_f32(radar2_from_radar1).ok()?;
    if !(dt.is_finite() && dt > 0.0) {
        return None;
    }
    let min_range = DopplerFitConfig::default().min_range_m;
    let (points, measured): (Vec<Vec3>, Vec<f64>) = pc1
        .iter()
        .map(|p| {
            (
                Vec3::new(f64::from(p[0]), f64::from(p[1]), f64::from(p[2])),
                f64::from(p[4]),
            )
        })
        .filter(|(p, v)| p.norm() >= min_range && v.is_finite())
        .unzip();
    let residuals: Vec<f64> = rigid_flow(&points, &transform)
        .iter()
        .zip(&points)
        .zip(&measured)
        .map(|((flow, p), v_r)| (v_r - flow.dot(p) / p.norm() / dt).abs())
        .filter(|r| r.is_finite())
        .collect();
    if residuals.is_empty() {
        return None;
    }
    let threshold = agreement_threshold_mps();
    let inliers = residuals.iter().filter(|r| **r <= threshold).count();
    let points = residuals.len();
    Some(DopplerAgreement {
        points,
        median_residual_mps: crate::stats::median(residuals)?,
        inlier_share: inliers as f64 / points as f64,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A radar driving forward at 10 m/s for 0.1 s: a static return straight ahead closes at
    /// 10 m/s (v_r = −10), one to the side shows nothing radially.
    fn forward_by_one_metre() -> [f32; 16] {
        // radar2_from_radar1 moves static points 1 m backwards.
        [1., 0., 0., -1., 0., 1., 0., 0., 0., 0., 1., 0., 0., 0., 0., 1.]
    }

    #[test]
    fn agrees_with_the_doppler_the_motion_implies_and_counts_what_does_not() {
        let pc1 = [
            [20.0, 0.0, 0.0, 1.0, -10.0],       // ahead, static: agrees
            [0.0, 15.0, 0.0, 1.0, 0.0],         // to the left, static: agrees
            [14.142, 14.142, 0.0, 1.0, -7.071], // 45°, static: agrees
            [20.0, 0.0, 0.0, 1.0, -9.0],        // 1 m/s off: a mover
            [0.1, 0.0, 0.0, 1.0, -10.0],        // too near: left out
        ];
        let a = doppler_agreement(&pc1, &forward_by_one_metre(), 0.1).unwrap();
        assert_eq!(a.points, 4);
        assert!((a.inlier_share - 0.75).abs() < 1e-12, "{a:?}");
        // Residuals ≈ {0, 0, 0, 1}: the median is the mean of the middle two, ≈ 0.
        assert!(a.median_residual_mps < 1e-3, "{a:?}");
        // Standing still instead: only the return to the left agrees.
        let still = [1., 0., 0., 0., 0., 1., 0., 0., 0., 0., 1., 0., 0., 0., 0., 1.];
        let b = doppler_agreement(&pc1, &still, 0.1).unwrap();
        assert!(
            (b.inlier_share - 0.25).abs() < 1e-12 && b.median_residual_mps > 7.0,
            "{b:?}"
        );
    }

    #[test]
    fn nothing_to_compare_gives_none() {
        let pc1 = [[20.0, 0.0, 0.0, 1.0, -10.0]];
        assert_eq!(
            doppler_agreement(&[[0.1, 0.0, 0.0, 1.0, -10.0]], &forward_by_one_metre(), 0.1),
            None
        );
        assert_eq!(doppler_agreement(&pc1, &[f32::NAN; 16], 0.1), None);
        assert_eq!(doppler_agreement(&pc1, &forward_by_one_metre(), 0.0), None);
        assert_eq!(doppler_agreement(&[], &forward_by_one_metre(), 0.1), None);
    }
}
