//! Per-frame scene-flow metrics of SPEC §5 (EPE, AccS, AccR, RNE, MRNE, SRNE, 50-50 RNE, SAS,
//! RAS) and the Argoverse 2 three-way EPE.
//!
//! The functions here take slices that [`crate::evaluate_frame`] has already checked (same
//! length, at least one point, finite values); they panic on a length mismatch, which is a
//! programming error, never a data error.

use serde::{Deserialize, Serialize};

use crate::resolution::rho_f32;

/// Added inside each square root, as the official code does, so that a zero vector has a
/// tiny positive norm and the relative error `e / g` is finite.
pub const NORM_EPS: f64 = 1e-20;

/// Speed separating foreground-static from foreground-dynamic in the three-way EPE (m/s)
/// (Argoverse 2's threshold).
pub const DYNAMIC_SPEED_MPS: f64 = 0.5;

/// Per-point errors shared by all flow metrics.
#[derive(Clone, Debug, PartialEq)]
pub struct PointErrors {
    /// e_i = ‖f̂_i − f_i‖ (m) (with [`NORM_EPS`]).
    pub epe: Vec<f64>,
    /// g_i = ‖f_i‖ (m) (with [`NORM_EPS`]).
    pub gt_norm: Vec<f64>,
    /// ρ_i at the pc1 point.
    pub rho: Vec<f64>,
}

fn norm_eps(v: [f64; 3]) -> f64 {
    (v[0] * v[0] + v[1] * v[1] + v[2] * v[2] + NORM_EPS).sqrt()
}

impl PointErrors {
    /// Computes e, g and ρ for every point. Panics if the slices differ in length.
    pub fn new(points: &[[f32; 3]], pred: &[[f32; 3]], gt: &[[f32; 3]]) -> Self {
        assert_eq!(points.len(), pred.len(), "points and predicted flow differ in length");
        assert_eq!(points.len(), gt.len(), "points and ground-truth flow differ in length");
        let epe = pred
            .iter()
            .zip(gt)
            .map(|(p, g)| norm_eps([0, 1, 2].map(|k| f64::from(p[k]) - f64::from(g[k]))))
            .collect();
        let gt_norm = gt.iter().map(|g| norm_eps(g.map(f64::from))).collect();
        let rho = points.iter().map(rho_f32).collect();
        Self { epe, gt_norm, rho }
    }

    /// Number of points.
    pub fn len(&self) -> usize {
        self.epe.len()
    }

    /// True when there are no points.
    pub fn is_empty(&self) -> bool {
        self.epe.is_empty()
    }
}

/// Scene-flow metrics of one frame. `None` where a metric's support is empty.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct FlowMetrics {
    /// Mean end-point error (m).
    pub epe: f64,
    /// Fraction with e ≤ 0.05 m or e/g ≤ 0.05.
    pub acc_s: f64,
    /// Fraction with e ≤ 0.10 m or e/g ≤ 0.10.
    pub acc_r: f64,
    /// Mean of e/ρ (m).
    pub rne: f64,
    /// Mean of e/ρ over moving points (gt_static == 0); `None` without moving points.
    pub mrne: Option<f64>,
    /// Mean of e/ρ over static points; `None` without static points.
    pub srne: Option<f64>,
    /// (MRNE + SRNE)/2; `None` unless the frame has both classes.
    pub rne_50_50: Option<f64>,
    /// Fraction with e/ρ ≤ 0.10 or (e/ρ)/g ≤ 0.10.
    pub sas: f64,
    /// Fraction with e/ρ ≤ 0.20 or (e/ρ)/g ≤ 0.20.
    pub ras: f64,
    /// Points with gt_static == 0.
    pub n_moving: usize,
    /// Points with gt_static == 1.
    pub n_static: usize,
}

/// True when an error passes a threshold by the absolute **or** the relative condition
/// (SPEC §5: both AccS/AccR and SAS/RAS use the "or" rule).
pub fn passes(error: f64, gt_norm: f64, threshold: f64) -> bool {
    error <= threshold || error / gt_norm <= threshold
}

fn fraction(errors: &PointErrors, threshold: f64, normalised: bool) -> f64 {
    let hits = (0..errors.len())
        .filter(|&i| {
            let e = if normalised {
                errors.epe[i] / errors.rho[i]
            } else {
                errors.epe[i]
            };
            passes(e, errors.gt_norm[i], threshold)
        })
        .count();
    hits as f64 / errors.len() as f64
}

fn mean_where(values: impl Iterator<Item = f64>) -> Option<f64> {
    let (sum, n) = values.fold((0.0, 0usize), |(s, n), v| (s + v, n + 1));
    (n > 0).then(|| sum / n as f64)
}

/// All flow metrics of a frame. `gt_static` is 1 for static, 0 for moving. Panics if
/// `gt_static` and `errors` differ in length or `errors` is empty.
pub fn flow_metrics(errors: &PointErrors, gt_static: &[u8]) -> FlowMetrics {
    assert!(!errors.is_empty(), "flow metrics of an empty frame");
    assert_eq!(errors.len(), gt_static.len(), "errors and gt_static differ in length");
    let n = errors.len() as f64;
    let rne_i: Vec<f64> = errors.epe.iter().zip(&errors.rho).map(|(e, r)| e / r).collect();
    let class = |moving: bool| {
        mean_where(
            rne_i
                .iter()
                .zip(gt_static)
                .filter(move |(_, s)| (**s == 0) == moving)
                .map(|(v, _)| *v),
        )
    };
    let (mrne, srne) = (class(true), class(false));
    let n_moving = gt_static.iter().filter(|s| **s == 0).count();
    FlowMetrics {
        epe: errors.epe.iter().sum::<f64>() / n,
        acc_s: fraction(errors, 0.05, false),
        acc_r: fraction(errors, 0.10, false),
        rne: rne_i.iter().sum::<f64>() / n,
        mrne,
        srne,
        rne_50_50: mrne.zip(srne).map(|(m, s)| 0.5 * (m + s)),
        sas: fraction(errors, 0.10, true),
        ras: fraction(errors, 0.20, true),
        n_moving,
        n_static: gt_static.len() - n_moving,
    }
}

/// Argoverse 2's three-way EPE of one frame: the mean EPE of each class, `None` for an empty
/// class, and their average over the non-empty classes.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct ThreeWayEpe {
    /// Points outside every annotated box (gt_fg == 0), whatever their flow.
    pub background_static: Option<f64>,
    /// Points inside a box whose ground-truth speed is below [`DYNAMIC_SPEED_MPS`].
    pub foreground_static: Option<f64>,
    /// Points inside a box moving at [`DYNAMIC_SPEED_MPS`] or faster.
    pub foreground_dynamic: Option<f64>,
    /// Mean of the non-empty classes' EPEs (never `None`, as a frame has at least one point).
    pub mean: f64,
    pub n_background_static: usize,
    pub n_foreground_static: usize,
    pub n_foreground_dynamic: usize,
}

/// The three-way class of each point: 0 background, 1 foreground-static, 2 foreground-dynamic.
/// Speed is the object's own motion (the ego-compensated flow over `dt`), as in Argoverse 2.
fn three_way_class(object_flow: &[f32; 3], fg: u8, dt: f64) -> usize {
    if fg == 0 {
        return 0;
    }
    let speed = object_flow.iter().map(|v| f64::from(*v).powi(2)).sum::<f64>().sqrt() / dt;
    if speed < DYNAMIC_SPEED_MPS { 1 } else { 2 }
}

/// Three-way EPE from per-point errors `epe`, the ground-truth object flow (scene flow minus
/// the ego motion's rigid flow), the in-box mask and the frame interval `dt` (s) (speed =
/// ‖object flow‖ / dt). Panics on a length mismatch, an empty frame or a non-positive `dt`
/// (callers validate first, as [`crate::evaluate_frame`] does).
pub fn three_way_epe(epe: &[f64], object_flow: &[[f32; 3]], gt_fg: &[u8], dt: f64) -> ThreeWayEpe {
    assert!(!epe.is_empty(), "three-way EPE of an empty frame");
    assert_eq!(epe.len(), object_flow.len(), "epe and object_flow differ in length");
    assert_eq!(epe.len(), gt_fg.len(), "epe and gt_fg differ in length");
    assert!(dt > 0.0, "dt must be positive");
    let mut sum = [0.0f64; 3];
    let mut count = [0usize; 3];
    for ((e, f), fg) in epe.iter().zip(object_flow).zip(gt_fg) {
        let c = three_way_class(f, *fg, dt);
        sum[c] += e;
        count[c] += 1;
    }
    let class_mean = |c: usize| (count[c] > 0).then(|| sum[c] / count[c] as f64);
    let means = [class_mean(0), class_mean(1), class_mean(2)];
    let present: Vec<f64> = means.iter().flatten().copied().collect();
    ThreeWayEpe {
        background_static: means[0],
        foreground_static: means[1],
        foreground_dynamic: means[2],
        mean: present.iter().sum::<f64>() / present.len() as f64,
        n_background_static: count[0],
        n_foreground_static: count[1],
        n_foreground_dynamic: count[2],
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::resolution::resolution_ratio;

    const EPS: f64 = 1e-9;

    #[test]
    fn accuracy_uses_the_or_rule() {
        // Point 0: e = 0.08 m fails 0.05 absolute, but g = 2 m gives e/g = 0.04 ≤ 0.05: AccS
        //          passes only by the relative condition.
        // Point 1: e = 0.04 m passes absolute; g = 0.1 m gives e/g = 0.4: only absolute.
        // Point 2: e = 0.3 m, g = 1 m: fails both at 0.05 and 0.10.
        // Point 3: e = 0.09 m, g = 0.5 m (rel 0.18): AccR by absolute only, AccS fails.
        let pts = [[10.0, 0.0, 0.0]; 4];
        let gt = [[2.0, 0.0, 0.0], [0.1, 0.0, 0.0], [1.0, 0.0, 0.0], [0.5, 0.0, 0.0]];
        let pred = [[2.08, 0.0, 0.0], [0.1, 0.04, 0.0], [1.0, 0.0, 0.3], [0.5, 0.09, 0.0]];
        let errors = PointErrors::new(&pts, &pred, &gt);
        let m = flow_metrics(&errors, &[1, 1, 1, 1]);
        assert!((m.epe - (0.08 + 0.04 + 0.3 + 0.09) / 4.0).abs() < 1e-7);
        assert!((m.acc_s - 0.5).abs() < EPS, "AccS {}", m.acc_s);
        assert!((m.acc_r - 0.75).abs() < EPS, "AccR {}", m.acc_r);
        assert!(passes(0.08, 2.0, 0.05) && !passes(0.08, 1.0, 0.05));
    }

    #[test]
    fn sas_and_ras_divide_by_rho_then_by_g() {
        let p = [10.0f32, 0.0, 0.0];
        let rho = resolution_ratio([10.0, 0.0, 0.0]);
        // Point 0: e/ρ = 0.15 fails 0.10 absolute; g = 3 → (e/ρ)/g = 0.05: SAS by relative only.
        // Point 1: e/ρ = 0.05 passes absolute; g = 0.05 → relative 1.0: SAS by absolute only.
        // Point 2: e/ρ = 0.18, g = 0.5 (rel 0.36): RAS by absolute only, SAS fails.
        // Point 3: e/ρ = 0.5, g = 1: fails both.
        let e = [0.15 * rho, 0.05 * rho, 0.18 * rho, 0.5 * rho];
        let g = [3.0, 0.05, 0.5, 1.0];
        let pts = [p; 4];
        let gt: Vec<[f32; 3]> = g.iter().map(|g| [*g as f32, 0.0, 0.0]).collect();
        let pred: Vec<[f32; 3]> = g.iter().zip(&e).map(|(g, e)| [*g as f32, *e as f32, 0.0]).collect();
        let m = flow_metrics(&PointErrors::new(&pts, &pred, &gt), &[0, 1, 0, 1]);
        assert!((m.sas - 0.5).abs() < EPS, "SAS {}", m.sas);
        assert!((m.ras - 0.75).abs() < EPS, "RAS {}", m.ras);
        assert!((m.rne - (0.15 + 0.05 + 0.18 + 0.5) / 4.0).abs() < 1e-6);
        assert!((m.mrne.unwrap() - (0.15 + 0.18) / 2.0).abs() < 1e-6);
        assert!((m.srne.unwrap() - (0.05 + 0.5) / 2.0).abs() < 1e-6);
        assert!((m.rne_50_50.unwrap() - 0.5 * (0.165 + 0.275)).abs() < 1e-6);
        assert_eq!((m.n_moving, m.n_static), (2, 2));
    }

    #[test]
    fn no_moving_points_gives_no_mrne() {
        let pts = [[5.0, 1.0, 0.0]; 2];
        let gt = [[0.1, 0.0, 0.0]; 2];
        let m = flow_metrics(&PointErrors::new(&pts, &gt, &gt), &[1, 1]);
        assert_eq!(m.mrne, None);
        assert_eq!(m.rne_50_50, None);
        assert!(m.srne.unwrap() < 1e-9);
        assert_eq!(m.acc_s, 1.0);
    }

    #[test]
    fn three_way_epe_on_all_classes_and_an_empty_one() {
        // dt and the flows are exact in binary, so the 0.5 m/s boundary case is exact.
        let dt = 0.125;
        // Background (fg 0) even with a fast flow; fg at 0.24 m/s (static); fg at exactly
        // 0.5 m/s and at 1.6 m/s (dynamic: the threshold is inclusive for dynamic).
        let gt_flow = [
            [0.5, 0.0, 0.0],
            [0.0, 0.0, 0.0],
            [0.03, 0.0, 0.0],
            [0.0625, 0.0, 0.0],
            [0.2, 0.0, 0.0],
        ];
        let fg = [0, 0, 1, 1, 1];
        let epe = [0.1, 0.3, 0.2, 0.4, 0.6];
        let t = three_way_epe(&epe, &gt_flow, &fg, dt);
        assert!((t.background_static.unwrap() - 0.2).abs() < EPS);
        assert!((t.foreground_static.unwrap() - 0.2).abs() < EPS);
        assert!((t.foreground_dynamic.unwrap() - 0.5).abs() < EPS);
        assert!((t.mean - 0.3).abs() < EPS);
        assert_eq!(
            (t.n_background_static, t.n_foreground_static, t.n_foreground_dynamic),
            (2, 1, 2)
        );
        // No foreground at all: both foreground classes are None, the mean is background's.
        let t = three_way_epe(&epe[..2], &gt_flow[..2], &fg[..2], dt);
        assert_eq!((t.foreground_static, t.foreground_dynamic), (None, None));
        assert!((t.mean - 0.2).abs() < EPS);
    }
}
