//! Non-learned baselines: point-to-point ICP between the two radar clouds (the paper's
//! non-learned comparison) and the ego-motion oracle (the recorded transform), both of which
//! predict a purely rigid flow and an all-static mask. They bound what ego motion alone
//! explains: every moving point's flow is wrong by its own motion.

use cmflow_geometry::{PointIndex, Transform3, Vec3, weighted_kabsch};
use cmflow_samples::Sample;

use crate::EvalError;
use crate::ego::rotation_angle;
use crate::prediction::{Prediction, rigid_flow_f32, sample_points};

/// Settings of [`icp`].
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct IcpConfig {
    /// Pairs farther apart than this (after the current estimate) are rejected (m). Radar
    /// points are sparse and noisy, so this is generous; it also bounds the motion ICP can
    /// recover from the identity start (about 1.4 m per frame at 14 m/s and 10 Hz).
    pub max_correspondence_m: f64,
    pub max_iterations: usize,
    /// Stop when an update moves the estimate by less than this translation (m) ...
    pub translation_tolerance_m: f64,
    /// ... and less than this rotation (rad).
    pub rotation_tolerance_rad: f64,
}

impl Default for IcpConfig {
    fn default() -> Self {
        Self {
            max_correspondence_m: 2.0,
            max_iterations: 50,
            translation_tolerance_m: 1e-6,
            rotation_tolerance_rad: 1e-7,
        }
    }
}

/// The outcome of [`icp`].
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct IcpResult {
    /// Frame-1 → frame-2 transform, row-major 4×4 (the convention of `radar2_from_radar1`).
    pub transform: [f32; 16],
    /// Updates made.
    pub iterations: usize,
    /// True when the last update was below both tolerances.
    pub converged: bool,
    /// Source points with a target within `max_correspondence_m` under the final transform.
    pub inliers: usize,
    /// RMS distance of those pairs (m).
    pub inlier_rmse_m: f64,
}

/// Fewest pairs that define a rotation.
const MIN_PAIRS: usize = 3;

/// A baseline's input cloud in f64, refusing non-finite points by name.
pub(crate) fn finite_points(
    method: &'static str,
    cloud: &'static str,
    points: &[[f32; 3]],
) -> Result<Vec<Vec3>, EvalError> {
    points
        .iter()
        .enumerate()
        .map(|(index, p)| {
            if p.iter().all(|v| v.is_finite()) {
                Ok(Vec3::new(p[0].into(), p[1].into(), p[2].into()))
            } else {
                Err(EvalError::BaselineNonFinite { method, cloud, index })
            }
        })
        .collect()
}

/// Source points paired with their nearest target under `t`, when within `max_distance`.
/// Returns (sources, targets, squared distances).
fn correspondences(
    src: &[Vec3],
    dst: &[Vec3],
    index: &PointIndex,
    t: &Transform3,
    max_distance: f64,
) -> (Vec<Vec3>, Vec<Vec3>, Vec<f64>) {
    let mut pairs = (Vec::new(), Vec::new(), Vec::new());
    for s in src {
        if let Some(nn) = index.nearest(&t.apply(s)).filter(|nn| nn.distance <= max_distance) {
            pairs.0.push(*s);
            pairs.1.push(dst[nn.index]);
            pairs.2.push(nn.distance * nn.distance);
        }
    }
    pairs
}

fn check_config(config: &IcpConfig) -> Result<(), EvalError> {
    let ok = config.max_correspondence_m.is_finite()
        && config.max_correspondence_m > 0.0
        && config.max_iterations > 0
        && config.translation_tolerance_m >= 0.0
        && config.rotation_tolerance_rad >= 0.0;
    if ok {
        Ok(())
    } else {
        Err(EvalError::IcpConfig(format!("{config:?}")))
    }
}

/// Point-to-point ICP aligning `source` (pc1) onto `target` (pc2): identity start, nearest
/// neighbours with a distance cut, closed-form update by (unit-weight) Kabsch on the original
/// source points. Fewer than 3 points in a cloud, a non-finite point, or fewer than 3 pairs
/// at the start are errors; running out of pairs later stops early with `converged = false`.
pub fn icp(source: &[[f32; 3]], target: &[[f32; 3]], config: &IcpConfig) -> Result<IcpResult, EvalError> {
    check_config(config)?;
    if source.len() < MIN_PAIRS || target.len() < MIN_PAIRS {
        return Err(EvalError::IcpTooFewPoints {
            source_points: source.len(),
            target_points: target.len(),
        });
    }
    let (src, dst) = (
        finite_points("ICP", "source", source)?,
        finite_points("ICP", "target", target)?,
    );
    let index = PointIndex::new(&dst)?;
    let mut t = Transform3::identity();
    let (mut iterations, mut converged) = (0, false);
    while iterations < config.max_iterations {
        let (s, d, _) = correspondences(&src, &dst, &index, &t, config.max_correspondence_m);
        if s.len() < MIN_PAIRS {
            if iterations == 0 {
                return Err(EvalError::IcpNoOverlap {
                    inliers: s.len(),
                    max_distance_m: config.max_correspondence_m,
                });
            }
            tracing::warn!(
                "ICP: only {} pairs left after {iterations} iterations; stopping",
                s.len()
            );
            break;
        }
        let next = weighted_kabsch(&s, &d, &vec![1.0; s.len()])?;
        let update = next.compose(&t.inverse());
        t = next;
        iterations += 1;
        let moved = update.translation().norm();
        let turned = rotation_angle(&update.rotation());
        tracing::trace!(
            "ICP iteration {iterations}: {} pairs, moved {moved:.2e} m, {turned:.2e} rad",
            s.len()
        );
        if moved <= config.translation_tolerance_m && turned <= config.rotation_tolerance_rad {
            converged = true;
            break;
        }
    }
    let (_, _, sq) = correspondences(&src, &dst, &index, &t, config.max_correspondence_m);
    let rmse = if sq.is_empty() {
        f64::INFINITY
    } else {
        (sq.iter().sum::<f64>() / sq.len() as f64).sqrt()
    };
    if !converged {
        tracing::debug!("ICP did not converge in {iterations} iterations");
    }
    Ok(IcpResult {
        transform: t.to_row_major().map(|v| v as f32),
        iterations,
        converged,
        inliers: sq.len(),
        inlier_rmse_m: rmse,
    })
}

/// A rigid prediction: the transform's flow and an all-static mask.
fn rigid_prediction(points: &[[f32; 3]], transform: [f32; 16]) -> Prediction {
    Prediction {
        flow: rigid_flow_f32(points, &transform),
        pred_static: Some(vec![true; points.len()]),
        transform: Some(transform),
    }
}

/// The ICP baseline on a sample: ICP from pc1 to pc2, its rigid flow, all static.
pub fn icp_baseline(sample: &Sample, config: &IcpConfig) -> Result<(Prediction, IcpResult), EvalError> {
    let (p1, p2) = (sample_points(sample), xyz(&sample.pc2));
    let result = icp(&p1, &p2, config)?;
    Ok((rigid_prediction(&p1, result.transform), result))
}

/// The ego-motion oracle: the recorded `radar2_from_radar1`, its rigid flow, all static. Its
/// errors are exactly what the scene's own motion adds on top of perfect odometry.
pub fn ego_oracle(sample: &Sample) -> Prediction {
    rigid_prediction(&sample_points(sample), sample.radar2_from_radar1)
}

use cmflow_samples::cloud_xyz as xyz;

#[cfg(test)]
mod tests {
    use super::*;
    use cmflow_geometry::rot_z;

    #[test]
    fn rigid_flow_of_a_translation_and_a_rotation() {
        let mut t = [0.0f32; 16];
        for (i, v) in rot_z(std::f64::consts::FRAC_PI_2).iter().enumerate() {
            // nalgebra iterates column-major.
            t[4 * (i % 3) + i / 3] = *v as f32;
        }
        t[3] = 1.0;
        t[15] = 1.0;
        let f = rigid_flow_f32(&[[2.0, 0.0, 0.5]], &t);
        // R·(2,0,0.5) = (0,2,0.5), + (1,0,0) = (1,2,0.5); minus p = (−1, 2, 0).
        assert!((f[0][0] + 1.0).abs() < 1e-6 && (f[0][1] - 2.0).abs() < 1e-6 && f[0][2].abs() < 1e-6);
    }

    #[test]
    fn degenerate_clouds_are_errors() {
        let c = IcpConfig::default();
        let three = [[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]];
        assert!(matches!(icp(&[], &three, &c), Err(EvalError::IcpTooFewPoints { .. })));
        assert!(matches!(icp(&three, &[], &c), Err(EvalError::IcpTooFewPoints { .. })));
        assert!(matches!(
            icp(&three[..2], &three, &c),
            Err(EvalError::IcpTooFewPoints { .. })
        ));
        let far: Vec<[f32; 3]> = three.iter().map(|p| [p[0] + 50.0, p[1], p[2]]).collect();
        let err = icp(&three, &far, &c).unwrap_err();
        assert!(matches!(err, EvalError::IcpNoOverlap { inliers: 0, .. }), "{err}");
        let bad = [[0.0, 0.0, 0.0], [f32::NAN, 0.0, 0.0], [0.0, 1.0, 0.0]];
        assert!(matches!(
            icp(&bad, &three, &c),
            Err(EvalError::BaselineNonFinite {
                method: "ICP",
                cloud: "source",
                index: 1
            })
        ));
        let zero_iter = IcpConfig { max_iterations: 0, ..c };
        assert!(matches!(icp(&three, &three, &zero_iter), Err(EvalError::IcpConfig(_))));
    }
}
