//! The losses of SPEC §3, with the `--supervision` switch of the paper's ablations.
//!
//! Every term is a `[1]` tensor. Terms whose support is empty (no moving point, no LiDAR-moving
//! point, no optical-flow point) contribute exactly 0, never NaN (SPEC §11).

pub mod doppler_cue;
pub mod self_supervised;
pub mod targets;

use burn::prelude::*;
use burn::tensor::activation::{log_sigmoid, relu};
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use crate::model::Output;
use crate::model::kabsch::transform_points;
pub use doppler_cue::{DopplerCue, DopplerCueConfig, doppler_cues};
pub use targets::{CameraModel, EgoTranslationTarget, LossTargets, OptInfo, build_targets};

const NORM_EPS: f32 = 1e-12;

/// Which cross-modal cues supervise training: `none` (RaFlow's self-supervised losses only),
/// `o`, `o,l`, `o,c`, `o,l,c` (odometer, LiDAR, camera), or `gt`: a fully supervised reference
/// trained on the store's ground truth (flow of every point, motion mask, ego motion) with the
/// supervised terms only, the upper bound the paper's PV-RAFT plays in its Fig. 6.
///
/// `jgwtf` and `pointpwc` are cue-free like `none`, with another method's self-supervised loss
/// set in place of RaFlow's ([`SelfSupervisedLosses`]): the paper's Table 1 baselines' losses on
/// our network.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct Supervision {
    pub odometer: bool,
    /// `d`: the radar's own Doppler ego motion in the odometer's place (L_ego's target and the
    /// S^v-style label; see [`doppler_cue`]). Exclusive with `odometer`.
    #[serde(default, skip_serializing_if = "std::ops::Not::not")]
    pub doppler: bool,
    pub lidar: bool,
    pub camera: bool,
    /// `gt`: the ground truth instead of any cue (the three above are then false).
    #[serde(default)]
    pub ground_truth: bool,
    /// The self-supervised loss set; absent from a config file = RaFlow's (and not written when
    /// it is RaFlow's, so configs of earlier runs read and compare as before).
    #[serde(default, skip_serializing_if = "SelfSupervisedLosses::is_raflow")]
    pub self_supervised: SelfSupervisedLosses,
}

/// Which self-supervised losses train the flow (see [`self_supervised`]).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum SelfSupervisedLosses {
    /// RaFlow's (SPEC §3.1): soft Chamfer, spatial smoothness, radial displacement.
    #[default]
    Raflow,
    /// Just Go with the Flow (Mittal et al., CVPR 2020): nearest-neighbour + cycle consistency.
    Jgwtf,
    /// PointPWC-Net's (Wu et al., ECCV 2020): Chamfer, smoothness, Laplacian regulariser.
    Pointpwc,
}

impl SelfSupervisedLosses {
    pub fn is_raflow(&self) -> bool {
        *self == Self::Raflow
    }
}

impl Supervision {
    pub const NONE: Self = Self {
        odometer: false,
        doppler: false,
        lidar: false,
        camera: false,
        ground_truth: false,
        self_supervised: SelfSupervisedLosses::Raflow,
    };
    pub const ALL: Self = Self {
        odometer: true,
        doppler: false,
        lidar: true,
        camera: true,
        ground_truth: false,
        self_supervised: SelfSupervisedLosses::Raflow,
    };
    pub const GROUND_TRUTH: Self = Self {
        odometer: false,
        doppler: false,
        lidar: false,
        camera: false,
        ground_truth: true,
        self_supervised: SelfSupervisedLosses::Raflow,
    };
    pub const JGWTF: Self = Self {
        self_supervised: SelfSupervisedLosses::Jgwtf,
        ..Self::NONE
    };
    pub const POINTPWC: Self = Self {
        self_supervised: SelfSupervisedLosses::Pointpwc,
        ..Self::NONE
    };

    /// True when no cross-modal cue or ground truth is used (`none`, `jgwtf`, `pointpwc`).
    pub fn is_self_supervised(&self) -> bool {
        !self.has_ego_cue() && !self.ground_truth
    }

    /// True when an ego-motion cue (the odometer `o` or the radar's Doppler `d`) supervises
    /// L_ego and the motion label.
    pub fn has_ego_cue(&self) -> bool {
        self.odometer || self.doppler
    }

    /// The loss weights training uses: `weights` as given for the cue rows; for `gt` the
    /// self-supervised terms (Chamfer, smoothness, radial) are switched off, so the model learns
    /// from the truth alone (L_ego, L_seg, and L_mot over every point).
    pub fn effective_weights(&self, weights: &LossWeights) -> LossWeights {
        if self.ground_truth {
            LossWeights {
                chamfer: 0.0,
                smooth: 0.0,
                radial: 0.0,
                opt: 0.0,
                ..*weights
            }
        } else {
            *weights
        }
    }
}

impl std::str::FromStr for Supervision {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        let s = s.trim();
        if s == "none" || s.is_empty() {
            return Ok(Self::NONE);
        }
        match s {
            "gt" => return Ok(Self::GROUND_TRUTH),
            "jgwtf" => return Ok(Self::JGWTF),
            "pointpwc" => return Ok(Self::POINTPWC),
            _ => {}
        }
        let mut out = Self::NONE;
        for part in s.split(',') {
            match part.trim() {
                "o" => out.odometer = true,
                "d" => out.doppler = true,
                "l" => out.lidar = true,
                "c" => out.camera = true,
                other => {
                    return Err(format!(
                        "unknown supervision cue {other:?} (o or d, then l, c; or gt, jgwtf, pointpwc alone)"
                    ));
                }
            }
        }
        if out.odometer && out.doppler {
            return Err(format!(
                "supervision {s:?}: o and d are two sources of the same ego-motion cue; give one"
            ));
        }
        if !out.has_ego_cue() {
            return Err(format!(
                "supervision {s:?}: l and c need an ego-motion cue, o or d (none, o, o,l, o,c, o,l,c, d, d,l, …)"
            ));
        }
        Ok(out)
    }
}

impl std::fmt::Display for Supervision {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        if self.ground_truth {
            return write!(f, "gt");
        }
        if !self.has_ego_cue() {
            return match self.self_supervised {
                SelfSupervisedLosses::Raflow => write!(f, "none"),
                SelfSupervisedLosses::Jgwtf => write!(f, "jgwtf"),
                SelfSupervisedLosses::Pointpwc => write!(f, "pointpwc"),
            };
        }
        write!(f, "{}", if self.doppler { "d" } else { "o" })?;
        if self.lidar {
            write!(f, ",l")?;
        }
        if self.camera {
            write!(f, ",c")?;
        }
        Ok(())
    }
}

/// Loss weights (SPEC §3.7).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct LossWeights {
    pub chamfer: f32,
    pub smooth: f32,
    pub radial: f32,
    pub ego: f32,
    pub seg: f32,
    pub opt: f32,
    pub mot: f32,
}

impl Default for LossWeights {
    fn default() -> Self {
        Self {
            chamfer: 1.0,
            smooth: 1.0,
            radial: 1.0,
            ego: 1.0,
            seg: 1.0,
            opt: 0.1,
            mot: 1.0,
        }
    }
}

/// The loss terms of one batch; `None` where the supervision does not use the term.
///
/// `chamfer`, `smooth` and `radial` are the self-supervised loss set's data, smoothness and
/// radial terms: for RaFlow's set the soft Chamfer, L_ss and L_rd; for JGWTF's the
/// nearest-neighbour loss, 0 and 0 (it has neither); for PointPWC's the full Chamfer, its
/// smoothness and 0. `cycle` (JGWTF) and `laplacian` (PointPWC) are those sets' extra terms.
#[derive(Clone, Debug)]
pub struct LossTerms {
    pub total: Tensor<1>,
    pub chamfer: Tensor<1>,
    pub smooth: Tensor<1>,
    pub radial: Tensor<1>,
    pub ego: Option<Tensor<1>>,
    pub seg: Option<Tensor<1>>,
    pub opt: Option<Tensor<1>>,
    pub mot: Option<Tensor<1>>,
    pub cycle: Option<Tensor<1>>,
    pub laplacian: Option<Tensor<1>>,
}

/// Scalar values of [`LossTerms`] (for logs).
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct LossValues {
    pub total: f32,
    pub chamfer: f32,
    pub smooth: f32,
    pub radial: f32,
    pub ego: Option<f32>,
    pub seg: Option<f32>,
    pub opt: Option<f32>,
    pub mot: Option<f32>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub cycle: Option<f32>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub laplacian: Option<f32>,
}

fn scalar(t: &Tensor<1>) -> f32 {
    t.clone().into_scalar::<f32>()
}

impl LossTerms {
    pub fn values(&self) -> LossValues {
        LossValues {
            total: scalar(&self.total),
            chamfer: scalar(&self.chamfer),
            smooth: scalar(&self.smooth),
            radial: scalar(&self.radial),
            ego: self.ego.as_ref().map(scalar),
            seg: self.seg.as_ref().map(scalar),
            opt: self.opt.as_ref().map(scalar),
            mot: self.mot.as_ref().map(scalar),
            cycle: self.cycle.as_ref().map(scalar),
            laplacian: self.laplacian.as_ref().map(scalar),
        }
    }
}

/// `sqrt(Σ_last x² + ε)`: `[.., 3]` → `[..]` without the rank change (keeps the dim).
pub(crate) fn norm_last<const D: usize>(x: Tensor<D>) -> Tensor<D> {
    (x.square().sum_dim(D - 1) + NORM_EPS).sqrt()
}

/// `Σ (x · w) / max(Σ w, 1)`, the masked mean of SPEC §3.4 / §3.5.
fn masked_mean(x: Tensor<2>, w: Tensor<2>) -> Tensor<1> {
    let num = (x * w.clone()).sum();
    let den = w.sum().clamp_min(1.0);
    num / den
}

/// `[B, N, 3]`, `[B, M, 3]` → `[B, N, M]` squared distances between every pair of points: the
/// dense definition [`nearest_squared_distances`] is tested against.
#[cfg(test)]
pub(crate) fn squared_distances(a: Tensor<3>, b: Tensor<3>) -> Tensor<3> {
    let [batch, n, _] = a.dims();
    let [_, m, _] = b.dims();
    (a.unsqueeze_dim::<4>(2) - b.unsqueeze_dim::<4>(1))
        .square()
        .sum_dim(3)
        .reshape([batch, n, m])
}

/// `[B, N]`: every point of `a` (`[B, N, 3]`) to its nearest point of `b` (`[B, M, 3]`),
/// squared — `min_j ‖a_i − b_j‖²` without the dense `[B, N, M]` matrix. The nearest point is
/// found on the host (outside autodiff, as the gradient of a minimum flows through its argmin
/// only) and only that pair enters the graph, so time and memory grow as B · (N + M): the same
/// value and gradient as the dense minimum, ties aside.
pub(crate) fn nearest_squared_distances(a: Tensor<3>, b: Tensor<3>) -> Tensor<2> {
    let [batch, n, _] = a.dims();
    let [_, m, _] = b.dims();
    let (a_host, b_host) = (self_supervised::host_clouds(&a), self_supervised::host_clouds(&b));
    let rows: Vec<i64> = a_host
        .par_iter()
        .zip(&b_host)
        .enumerate()
        .map(|(bi, (qa, qb))| {
            crate::neighbors::knn(qa, qb, 1)
                .into_iter()
                .map(|j| (bi * m + j as usize) as i64)
                .collect::<Vec<_>>()
        })
        .collect::<Vec<_>>()
        .concat();
    let rows = Tensor::<1, Int>::from_data(TensorData::new(rows, [batch * n]), &a.device());
    let nearest = b.reshape([batch * m, 3]).select(0, rows); // [B·N, 3]
    (a.reshape([batch * n, 3]) - nearest)
        .square()
        .sum_dim(1)
        .reshape([batch, n])
}

/// Soft Chamfer L_sc (SPEC §3.1). `warped`: `[B, N, 3]`, `pos2`: `[B, M, 3]`, masks `[B, N]`,
/// `[B, M]` (density inliers of the unwarped clouds).
pub fn chamfer(warped: Tensor<3>, pos2: Tensor<3>, mask1: Tensor<2>, mask2: Tensor<2>) -> Tensor<1> {
    let d1 = nearest_squared_distances(warped.clone(), pos2.clone()); // [B, N]
    let d2 = nearest_squared_distances(pos2, warped); // [B, M]
    (relu(d1 - 0.01) * mask1).mean() + (relu(d2 - 0.01) * mask2).mean()
}

/// Spatial smoothness L_ss (SPEC §3.1). `flow`: `[B, N, 3]`; `idx`: `[B·N·k]` global rows;
/// `weights`: `[B·N, k]` (N · softmax, computed on the host).
pub fn smoothness(flow: Tensor<3>, idx: Tensor<1, Int>, weights: Tensor<2>) -> Tensor<1> {
    let [b, n, _] = flow.dims();
    let [_, k] = weights.dims();
    let f = flow.reshape([b * n, 3]); // [B·N, 3]
    let diff = f.clone().select(0, idx).reshape([b * n, k, 3]) - f.reshape([b * n, 1, 3]); // [B·N, k, 3]
    let dist = norm_last(diff).reshape([b * n, k]); // [B·N, k]
    (dist * weights).sum_dim(1).mean()
}

/// Radial displacement L_rd (SPEC §3.1). `target`: `[B, N]` = v_r · Δt; `unit1`: `[B, N, 3]`.
pub fn radial(flow: Tensor<3>, unit1: Tensor<3>, target: Tensor<2>) -> Tensor<1> {
    let [b, n, _] = flow.dims();
    let proj = (flow * unit1).sum_dim(2).reshape([b, n]); // [B, N]
    (target - proj).abs().mean()
}

/// Ego-motion loss L_ego (SPEC §3.2). `target`: `[B, N, 3]` = T·p with the odometry T.
pub fn ego(rotation: Tensor<3>, translation: Tensor<2>, pos1: Tensor<3>, target: Tensor<3>) -> Tensor<1> {
    norm_last(transform_points(rotation, translation, pos1) - target).mean()
}

/// L_ego of the Doppler cue without rotation (see [`doppler_cue`]): `‖t̂ − t_d‖` per sample,
/// `t_d = −R̂ · ½Δt (v₁ + R̂ᵀ v₂)` with the network's rotation `R̂` detached; weighted by
/// `weight` (`[B]`, 1 = the sample's cue holds) when given.
pub fn ego_translation(
    rotation: Tensor<3>,
    translation: Tensor<2>,
    target: &EgoTranslationTarget,
    weight: Option<Tensor<2>>,
) -> Tensor<1> {
    let [b, _, _] = rotation.dims();
    let r = rotation.detach(); // [B, 3, 3], R̂ = rotation of radar2_from_radar1
    let v2_in_1 = r
        .clone()
        .swap_dims(1, 2)
        .matmul(target.velocity2.clone().reshape([b, 3, 1]))
        .reshape([b, 3]);
    let travelled = (target.velocity1.clone() + v2_in_1) * target.dt.clone() * 0.5; // [B, 3], frame 1
    let t_d = r.matmul(travelled.reshape([b, 3, 1])).reshape([b, 3]).neg(); // [B, 3]
    let error = norm_last(translation - t_d); // [B, 1]
    match weight {
        Some(w) => masked_mean(error, w),
        None => error.mean(),
    }
}

/// [`ego`] over the points whose `weight` (`[B, N]`) is 1: samples whose cue failed are left
/// out.
pub fn ego_weighted(
    rotation: Tensor<3>,
    translation: Tensor<2>,
    pos1: Tensor<3>,
    target: Tensor<3>,
    weight: Tensor<2>,
) -> Tensor<1> {
    let [b, n, _] = pos1.dims();
    let error = norm_last(transform_points(rotation, translation, pos1) - target).reshape([b, n]);
    masked_mean(error, weight)
}

/// [`segmentation`] over the points whose `weight` (`[B, N]`) is 1.
pub fn segmentation_weighted(logit: Tensor<2>, static_label: Tensor<2>, weight: Tensor<2>) -> Tensor<1> {
    let is_static = static_label * weight.clone();
    let moving = weight - is_static.clone();
    balanced_bce(logit, is_static, moving)
}

/// Class-balanced BCE L_seg (SPEC §3.3) on static logits `[B, N]` against the pseudo static
/// label `[B, N]` (1 = static). Logs are clamped at −100 like PyTorch's BCELoss; an empty class
/// contributes 0.
pub fn segmentation(logit: Tensor<2>, static_label: Tensor<2>) -> Tensor<1> {
    let moving = static_label.clone().neg() + 1.0;
    balanced_bce(logit, static_label, moving)
}

/// The mean of `−log ŝ` over the `is_static` mask and of `−log(1 − ŝ)` over the `moving` mask,
/// averaged: each class weighs half, whatever its size.
fn balanced_bce(logit: Tensor<2>, is_static: Tensor<2>, moving: Tensor<2>) -> Tensor<1> {
    let nll_static = log_sigmoid(logit.clone()).clamp_min(-100.0).neg(); // −log ŝ
    let nll_moving = log_sigmoid(logit.neg()).clamp_min(-100.0).neg(); // −log(1 − ŝ)
    (masked_mean(nll_moving, moving) + masked_mean(nll_static, is_static)) * 0.5
}

/// LiDAR flow loss L_mot (SPEC §3.4). `lidar_moving`: `[B, N]` (1 = S^l moving); `fg_flow`:
/// `[B, N, 3]`.
pub fn lidar_flow(flow: Tensor<3>, fg_flow: Tensor<3>, lidar_moving: Tensor<2>) -> Tensor<1> {
    let [b, n, _] = flow.dims();
    masked_mean(norm_last(fg_flow - flow).reshape([b, n]), lidar_moving)
}

/// Optical-flow loss L_opt (SPEC §3.5). `rays`: `[B, N, 3]` unit rays of the flow end pixels
/// in camera coordinates; `weight`: `[B, N]` = (1 − S̄)·valid; `cam_r`: `[3, 3]`, `cam_t`:
/// `[3]` the camera_from_radar transform.
pub fn optical(
    pos1: Tensor<3>,
    flow: Tensor<3>,
    rays: Tensor<3>,
    weight: Tensor<2>,
    cam_r: Tensor<2>,
    cam_t: Tensor<1>,
) -> Tensor<1> {
    let [b, n, _] = pos1.dims();
    let q = (pos1 + flow).matmul(cam_r.transpose().unsqueeze_dim::<3>(0)) + cam_t.reshape([1, 1, 3]); // [B, N, 3]
    let c = |t: &Tensor<3>, i: usize| t.clone().slice([0..b, 0..n, i..i + 1]); // [B, N, 1]
    let (rx, ry, rz) = (c(&rays, 0), c(&rays, 1), c(&rays, 2));
    let (qx, qy, qz) = (c(&q, 0), c(&q, 1), c(&q, 2));
    let cross = Tensor::cat(
        vec![
            ry.clone() * qz.clone() - rz.clone() * qy.clone(),
            rz * qx.clone() - rx.clone() * qz,
            rx * qy - ry * qx,
        ],
        2,
    ); // [B, N, 3]
    let d = norm_last(cross).reshape([b, n]); // [B, N]
    masked_mean(relu(d - 0.25), weight)
}

/// The total loss of SPEC §3.7 for the chosen supervision.
pub fn total_loss(
    out: &Output,
    pos1: &Tensor<3>,
    pos2: &Tensor<3>,
    targets: &LossTargets,
    weights: &LossWeights,
) -> LossTerms {
    let warped = pos1.clone() + out.flow.clone();
    let l_sc = chamfer(
        warped,
        pos2.clone(),
        targets.chamfer_mask1.clone(),
        targets.chamfer_mask2.clone(),
    );
    let l_ss = smoothness(
        out.flow.clone(),
        targets.smooth_idx.clone(),
        targets.smooth_weights.clone(),
    );
    let l_rd = radial(out.flow.clone(), targets.unit1.clone(), targets.radial_target.clone());
    let mut total = l_sc.clone() * weights.chamfer + l_ss.clone() * weights.smooth + l_rd.clone() * weights.radial;
    // One weight per sample for the translation-only term: the first column of `cue_weight`.
    let sample_weight = targets.cue_weight.as_ref().map(|w| {
        let [b, _] = w.dims();
        w.clone().slice([0..b, 0..1])
    });
    let ego_term = match (&targets.ego_target, &targets.ego_translation) {
        (_, Some(t)) => Some(ego_translation(
            out.rotation.clone(),
            out.translation.clone(),
            t,
            sample_weight,
        )),
        (Some(t), None) => Some(match &targets.cue_weight {
            Some(w) => ego_weighted(
                out.rotation.clone(),
                out.translation.clone(),
                pos1.clone(),
                t.clone(),
                w.clone(),
            ),
            None => ego(out.rotation.clone(), out.translation.clone(), pos1.clone(), t.clone()),
        }),
        (None, None) => None,
    };
    if let Some(t) = &ego_term {
        total = total + t.clone() * weights.ego;
    }
    let seg_term = match (&out.static_logit, &targets.static_label, &targets.cue_weight) {
        (Some(logit), Some(label), Some(w)) => Some(segmentation_weighted(logit.clone(), label.clone(), w.clone())),
        (Some(logit), Some(label), None) => Some(segmentation(logit.clone(), label.clone())),
        _ => None,
    };
    if let Some(t) = &seg_term {
        total = total + t.clone() * weights.seg;
    }
    let mot_term = match (&targets.lidar_moving, &targets.fg_flow) {
        (Some(mv), Some(ff)) => Some(lidar_flow(out.flow.clone(), ff.clone(), mv.clone())),
        _ => None,
    };
    if let Some(t) = &mot_term {
        total = total + t.clone() * weights.mot;
    }
    let opt_term = targets.optical.as_ref().map(|o| {
        optical(
            pos1.clone(),
            out.flow.clone(),
            o.rays.clone(),
            o.weight.clone(),
            o.cam_r.clone(),
            o.cam_t.clone(),
        )
    });
    if let Some(t) = &opt_term {
        total = total + t.clone() * weights.opt;
    }
    LossTerms {
        total,
        chamfer: l_sc,
        smooth: l_ss,
        radial: l_rd,
        ego: ego_term,
        seg: seg_term,
        opt: opt_term,
        mot: mot_term,
        cycle: None,
        laplacian: None,
    }
}

#[cfg(test)]
mod tests;
