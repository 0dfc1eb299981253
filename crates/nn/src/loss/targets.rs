//! Host-side loss targets of one (resampled) batch: density masks and smoothness weights
//! (positions only), the pseudo motion labels of SPEC §3.6 (computed here, on the resampled
//! points, as the official training loop does), ego targets, LiDAR box flow and optical rays.

use burn::prelude::*;
use cmflow_geometry::{Transform3, Vec3};
use cmflow_samples::Sample;
use cmflow_supervision::{Compat, MotionLabelParams, doppler_velocity_static, fuse_with_lidar, motion_labels};
use serde::{Deserialize, Serialize};

use super::Supervision;
use super::doppler_cue::DopplerCue;
use super::self_supervised::neighbors_without_self;
use crate::batch::{tensor2, tensor3, unit, xyz};
use crate::error::NnError;

/// Smoothness neighbours (SPEC §3.1: 9 nearest, self dropped).
pub const SMOOTH_K: usize = 8;

/// The optical-flow cue of one sample (aligned with its pc1): pixel m_i, flow w_i (du, dv),
/// validity. The sample store's keys are `radar_uv`, `opt_flow`, `opt_valid`.
#[derive(Clone, Debug, PartialEq)]
pub struct OptInfo {
    pub uv: Vec<[f32; 2]>,
    pub flow: Vec<[f32; 2]>,
    pub valid: Vec<u8>,
}

/// Pinhole intrinsics and the radar → camera transform used by L_opt (VoD values by default).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct CameraModel {
    pub fx: f64,
    pub fy: f64,
    pub cx: f64,
    pub cy: f64,
    /// Row-major 4×4 `camera_from_radar`.
    pub camera_from_radar: [f64; 16],
}

impl Default for CameraModel {
    fn default() -> Self {
        Self {
            fx: 1495.468642,
            fy: 1495.468642,
            cx: 961.272442,
            cy: 624.89592,
            camera_from_radar: [
                -0.013857,
                -0.9997468,
                0.01772762,
                0.05283124, //
                0.10934269,
                -0.01913807,
                -0.99381983,
                0.98100483, //
                0.99390751,
                -0.01183297,
                0.1095802,
                1.44445002, //
                0.0,
                0.0,
                0.0,
                1.0,
            ],
        }
    }
}

impl CameraModel {
    /// The camera model of a store's source log (the radar calibration of its first train
    /// frame), so that the optical-flow loss projects with the intrinsics the flow was computed
    /// in (the simulator scales P2 with its image size). `None` when the source is not readable.
    pub fn of_store(store: &std::path::Path) -> Option<Self> {
        let manifest = cmflow_samples::SampleStore::new(store)
            .read_manifest(cmflow_vod::Split::Train)
            .ok()?;
        let first = manifest.samples.first()?;
        let layout = cmflow_vod::VodLayout::new(&manifest.source);
        let calib = cmflow_vod::read_calib(&layout.radar_calib(first.frame1)).ok()?;
        Some(Self {
            fx: calib.p2[(0, 0)],
            fy: calib.p2[(1, 1)],
            cx: calib.p2[(0, 2)],
            cy: calib.p2[(1, 2)],
            camera_from_radar: calib.rect_from_sensor().to_row_major(),
        })
    }
}

/// L_opt's tensors.
#[derive(Clone, Debug)]
pub struct OpticalTargets {
    /// `[B, N, 3]` unit rays through the flow end pixels, camera frame
    pub rays: Tensor<3>,
    /// `[B, N]` (1 − S̄) · valid
    pub weight: Tensor<2>,
    /// `[3, 3]`, `[3]`
    pub cam_r: Tensor<2>,
    pub cam_t: Tensor<1>,
}

/// L_ego's target when the Doppler cue supervises the translation alone (see
/// [`super::doppler_cue`]): each sample's two fitted velocities and its interval.
#[derive(Clone, Debug)]
pub struct EgoTranslationTarget {
    /// `[B, 3]` frame-1 and frame-2 sensor velocities, each in its own radar frame
    pub velocity1: Tensor<2>,
    pub velocity2: Tensor<2>,
    /// `[B, 1]` Δt
    pub dt: Tensor<2>,
}

/// Everything the losses need besides the network output.
#[derive(Clone, Debug)]
pub struct LossTargets {
    /// `[B, N]`, `[B, M]` soft-Chamfer density inliers
    pub chamfer_mask1: Tensor<2>,
    pub chamfer_mask2: Tensor<2>,
    /// `[B·N·8]` global rows and `[B·N, 8]` weights of L_ss
    pub smooth_idx: Tensor<1, Int>,
    pub smooth_weights: Tensor<2>,
    /// `[B, N, 3]` line of sight, `[B, N]` v_r·Δt
    pub unit1: Tensor<3>,
    pub radial_target: Tensor<2>,
    /// `[B, N, 3]` T·p (odometer, or the Doppler cue's T)
    pub ego_target: Option<Tensor<3>>,
    /// The Doppler cue without rotation: L_ego on the translation (then `ego_target` is None)
    pub ego_translation: Option<EgoTranslationTarget>,
    /// `[B, N]` 1 where the ego cue holds for the sample, 0 where its Doppler fit failed (L_ego
    /// and L_seg leave it out); None when every sample has its cue
    pub cue_weight: Option<Tensor<2>>,
    /// `[B, N]` pseudo static label S̄ (1 = static): S^v, fused with S^l when LiDAR is used
    pub static_label: Option<Tensor<2>>,
    /// `[B, N]` S^l (1 = moving) and `[B, N, 3]` box flow
    pub lidar_moving: Option<Tensor<2>>,
    pub fg_flow: Option<Tensor<3>>,
    pub optical: Option<OpticalTargets>,
    /// Host copy of S̄ (for logs and tests)
    pub static_label_host: Option<Vec<Vec<f32>>>,
}

/// Soft-Chamfer density inliers of SPEC §3.1 on the unwarped clouds: `[N]` and `[M]`.
///
/// The density is a mean of `exp(−d²/2)` over the other cloud; terms from points farther than
/// [`DENSITY_CUTOFF_M`] (each below `e^−32 ≈ 1.3e-14`) are left out, so the cost grows with the
/// points near each point rather than with N · M. The kept terms are summed in index order as in
/// the full sum; an inlier decision can change only for a density within about 1e-12 of the
/// threshold (tested against the full sum).
pub fn density_masks(p1: &[[f32; 3]], p2: &[[f32; 3]]) -> (Vec<f32>, Vec<f32>) {
    let masks = |queries: &[[f32; 3]], set: &[[f32; 3]]| -> Vec<f32> {
        crate::neighbors::within_radius(queries, set, DENSITY_CUTOFF_M)
            .iter()
            .map(|near| {
                let sum: f64 = near.iter().map(|&(_, d2)| (-(d2 as f64) / 2.0).exp()).sum();
                f32::from(sum / set.len().max(1) as f64 / 2.5 > 0.005)
            })
            .collect()
    };
    (masks(p1, p2), masks(p2, p1))
}

/// Beyond this distance a point adds nothing measurable to the Soft-Chamfer density.
pub const DENSITY_CUTOFF_M: f32 = 8.0;

/// Smoothness neighbours and weights of one cloud (SPEC §3.1): the 9 nearest points sorted by
/// distance with the point itself dropped (the last one when it is not among them), weights
/// `N · softmax_{all i,k}(exp(−d²/0.5))`. Returns local `[N·8]` indices and `[N·8]` weights.
pub fn smooth_neighbors(p: &[[f32; 3]]) -> (Vec<u32>, Vec<f32>) {
    let n = p.len();
    let idx = neighbors_without_self(p, SMOOTH_K);
    let e: Vec<f64> = idx
        .iter()
        .enumerate()
        .map(|(r, &j)| {
            let a = p[r / SMOOTH_K];
            let b = p[j as usize];
            let d2 = ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2) + (a[2] - b[2]).powi(2)) as f64;
            (-d2 / 0.5).exp().exp()
        })
        .collect();
    let total: f64 = e.iter().sum();
    let w = e.iter().map(|v| (n as f64 * v / total) as f32).collect();
    (idx, w)
}

/// The end pixel of a point's optical flow: its pixel plus the stored flow, channel 0 to u and
/// channel 1 to v. The store already holds the flow in the layout `compat` asks for (SPEC §9
/// item 1, `cmflow_supervision::camera_cue`): `(du, dv)` with `fixed`; the official code's
/// swapped `(dv, du)` with `official`, which its loss adds as if it were `(du, dv)`, so the
/// official end pixel is `(u + dv, v + du)`. No second swap here: it would cancel the first.
pub fn flow_end_pixel(uv: [f32; 2], stored_flow: [f32; 2]) -> [f64; 2] {
    [(uv[0] + stored_flow[0]) as f64, (uv[1] + stored_flow[1]) as f64]
}

/// `gt` supervision's targets of one sample: the true flow of every point and the true static
/// mask (1 = static), from the store's `gt_flow` / `gt_static`.
fn ground_truth_targets(s: &Sample, supervision: Supervision) -> Result<(Vec<[f32; 3]>, Vec<f32>), NnError> {
    let missing = |field| NnError::MissingLabel {
        field,
        supervision: supervision.to_string(),
        sample: s.info.id.clone(),
    };
    let flow = s.gt_flow.as_ref().ok_or_else(|| missing("gt_flow"))?;
    let is_static = s.gt_static.as_ref().ok_or_else(|| missing("gt_static"))?;
    Ok((flow.clone(), is_static.iter().map(|&v| f32::from(v != 0)).collect()))
}

fn vec3(p: &[f32; 5]) -> Vec3 {
    Vec3::new(p[0] as f64, p[1] as f64, p[2] as f64)
}

/// Builds the loss targets of a batch of resampled samples (all pc1 of length N, pc2 of M).
/// `opt` holds each sample's optical-flow cue where the store has one; `doppler` each sample's
/// Doppler cue (used only by supervision `d`; may be empty otherwise).
#[allow(clippy::too_many_arguments)]
pub fn build_targets(
    samples: &[Sample],
    opt: &[Option<OptInfo>],
    doppler: &[Option<DopplerCue>],
    supervision: Supervision,
    compat: Compat,
    camera: &CameraModel,
    params: &MotionLabelParams,
    device: &Device,
) -> Result<LossTargets, NnError> {
    let b = samples.len();
    let mut m1s = Vec::with_capacity(b);
    let mut m2s = Vec::with_capacity(b);
    let mut sidx = Vec::new();
    let mut sw = Vec::new();
    let mut units = Vec::with_capacity(b);
    let mut radial = Vec::with_capacity(b);
    let mut ego_t = Vec::with_capacity(b);
    let mut stat = Vec::with_capacity(b);
    let mut lmov = Vec::with_capacity(b);
    let mut ffl = Vec::with_capacity(b);
    let mut rays = Vec::with_capacity(b);
    let mut opt_w = Vec::with_capacity(b);
    let mut any_opt = false;
    let mut cue_w = Vec::with_capacity(b);
    let mut velocities = (Vec::with_capacity(b), Vec::with_capacity(b), Vec::with_capacity(b));
    let mut translation_only = false;
    for (s_i, s) in samples.iter().enumerate() {
        let p1 = xyz(&s.pc1);
        let p2 = xyz(&s.pc2);
        let n = p1.len();
        let (m1, m2) = density_masks(&p1, &p2);
        m1s.push(m1);
        m2s.push(m2);
        let (idx, w) = smooth_neighbors(&p1);
        sidx.extend(idx.into_iter().map(|j| (j as usize + s_i * n) as i64));
        sw.extend(w);
        let dt = match compat {
            Compat::Official => 0.1,
            Compat::Fixed => s.info.dt as f32,
        };
        units.push(p1.iter().map(|&p| unit(p)).collect::<Vec<_>>());
        radial.push(s.pc1.iter().map(|p| p[4] * dt).collect::<Vec<_>>());
        if !supervision.has_ego_cue() && !supervision.ground_truth {
            continue;
        }
        let pts: Vec<Vec3> = s.pc1.iter().map(vec3).collect();
        let cue = if supervision.doppler {
            doppler.get(s_i).and_then(Option::as_ref)
        } else {
            None
        };
        let t = match cue {
            Some(c) => c.transform,
            None if supervision.doppler => Transform3::identity(),
            None => Transform3::from_row_major_f32(&s.radar2_from_radar1)
                .map_err(|e| NnError::Batch(format!("{}: bad radar2_from_radar1: {e}", s.info.id)))?,
        };
        let cue_holds = !supervision.doppler || cue.is_some();
        cue_w.push(vec![f32::from(cue_holds); n]);
        if supervision.doppler {
            let (v1, v2, dt) = cue.map_or((Vec3::zeros(), Vec3::zeros(), s.info.dt), |c| {
                (c.velocity1, c.velocity2, c.dt)
            });
            velocities.0.extend([v1.x, v1.y, v1.z].map(|v| v as f32));
            velocities.1.extend([v2.x, v2.y, v2.z].map(|v| v as f32));
            velocities.2.push(dt as f32);
            translation_only |= cue.is_some_and(|c| c.translation_only);
        }
        ego_t.push(
            pts.iter()
                .map(|p| {
                    let q = t.apply(p);
                    [q.x as f32, q.y as f32, q.z as f32]
                })
                .collect::<Vec<_>>(),
        );
        if supervision.ground_truth {
            let (flow, is_static) = ground_truth_targets(s, supervision)?;
            lmov.push(vec![1.0; n]);
            ffl.push(flow);
            stat.push(is_static);
            continue;
        }
        let v_r: Vec<f64> = s.pc1.iter().map(|p| p[4] as f64).collect();
        let (fg, bf): (Vec<bool>, Vec<Vec3>) = if supervision.lidar {
            let missing = |field| NnError::MissingLabel {
                field,
                supervision: supervision.to_string(),
                sample: s.info.id.clone(),
            };
            let mask = s.fg_mask.as_ref().ok_or_else(|| missing("fg_mask"))?;
            let flow = s.fg_flow.as_ref().ok_or_else(|| missing("fg_flow"))?;
            (
                mask.iter().map(|&m| m != 0).collect(),
                flow.iter()
                    .map(|f| Vec3::new(f[0] as f64, f[1] as f64, f[2] as f64))
                    .collect(),
            )
        } else {
            (Vec::new(), Vec::new())
        };
        let labels = match cue {
            Some(c) => {
                let radial = doppler_velocity_static(&pts, &v_r, &c.velocity1, params.radial_velocity_threshold);
                fuse_with_lidar(radial, &pts, &t, &fg, &bf, params)
            }
            // A failed Doppler fit: all static, and the sample's L_ego and L_seg weigh 0.
            None if supervision.doppler => fuse_with_lidar(vec![true; n], &pts, &t, &[], &[], params),
            None => motion_labels(&pts, &v_r, &t, s.info.dt.max(1e-6), &fg, &bf, params),
        };
        let label = if supervision.lidar {
            &labels.fused_static
        } else {
            &labels.radial_static
        };
        let label: Vec<f32> = label.iter().map(|&v| f32::from(v)).collect();
        if supervision.lidar {
            lmov.push(labels.lidar_moving.iter().map(|&v| f32::from(v)).collect::<Vec<_>>());
            ffl.push(
                s.fg_flow
                    .as_ref()
                    .map(|v| v.to_vec())
                    .unwrap_or_else(|| vec![[0.0; 3]; n]),
            );
        }
        if supervision.camera {
            let cue = opt
                .get(s_i)
                .and_then(Option::as_ref)
                .filter(|o| o.uv.len() == n && o.flow.len() == n && o.valid.len() == n);
            let mut r = vec![[0.0f32; 3]; n];
            let mut w = vec![0.0f32; n];
            if let Some(o) = cue {
                any_opt = true;
                for i in 0..n {
                    let [eu, ev] = flow_end_pixel(o.uv[i], o.flow[i]);
                    let ray = [(eu - camera.cx) / camera.fx, (ev - camera.cy) / camera.fy, 1.0];
                    let len = (ray[0] * ray[0] + ray[1] * ray[1] + 1.0).sqrt();
                    r[i] = ray.map(|v| (v / len) as f32);
                    w[i] = f32::from(o.valid[i] != 0) * (1.0 - label[i]);
                }
            }
            rays.push(r);
            opt_w.push(w);
        }
        stat.push(label);
    }
    let n = samples.first().map_or(0, |s| s.pc1.len());
    let optical = if supervision.camera && any_opt {
        let c = &camera.camera_from_radar;
        let r: Vec<f32> = [c[0], c[1], c[2], c[4], c[5], c[6], c[8], c[9], c[10]]
            .iter()
            .map(|&v| v as f32)
            .collect();
        let t: Vec<f32> = [c[3], c[7], c[11]].iter().map(|&v| v as f32).collect();
        Some(OpticalTargets {
            rays: tensor3(&rays, device),
            weight: tensor2(&opt_w, device),
            cam_r: Tensor::from_data(TensorData::new(r, [3, 3]), device),
            cam_t: Tensor::from_data(TensorData::new(t, [3]), device),
        })
    } else {
        if supervision.camera {
            tracing::debug!("no optical-flow cue in this batch: L_opt skipped");
        }
        None
    };
    let odo = supervision.has_ego_cue() || supervision.ground_truth;
    let flow_targets = supervision.lidar || supervision.ground_truth;
    let ego_translation = translation_only.then(|| EgoTranslationTarget {
        velocity1: Tensor::from_data(TensorData::new(velocities.0, [b, 3]), device),
        velocity2: Tensor::from_data(TensorData::new(velocities.1, [b, 3]), device),
        dt: Tensor::from_data(TensorData::new(velocities.2, [b, 1]), device),
    });
    let some_cue_failed = cue_w.iter().any(|w| w.first() == Some(&0.0));
    Ok(LossTargets {
        chamfer_mask1: tensor2(&m1s, device),
        chamfer_mask2: tensor2(&m2s, device),
        smooth_idx: Tensor::from_data(TensorData::new(sidx, [b * n * SMOOTH_K]), device),
        smooth_weights: Tensor::from_data(TensorData::new(sw, [b * n, SMOOTH_K]), device),
        unit1: tensor3(&units, device),
        radial_target: tensor2(&radial, device),
        ego_target: (odo && ego_translation.is_none()).then(|| tensor3(&ego_t, device)),
        ego_translation,
        cue_weight: some_cue_failed.then(|| tensor2(&cue_w, device)),
        static_label: odo.then(|| tensor2(&stat, device)),
        lidar_moving: flow_targets.then(|| tensor2(&lmov, device)),
        fg_flow: flow_targets.then(|| tensor3(&ffl, device)),
        optical,
        static_label_host: odo.then_some(stat),
    })
}
