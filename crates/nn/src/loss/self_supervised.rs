//! Two other methods' self-supervised loss sets, on our networks, so that they compare with
//! RaFlow's losses (SPEC §3.1) on the same backbone and data: `--supervision jgwtf` and
//! `--supervision pointpwc`. They are the loss sets only, not those methods' networks.
//!
//! Written from the papers' descriptions:
//!
//! - **JGWTF** (Mittal et al., "Just Go with the Flow", CVPR 2020): a nearest-neighbour loss,
//!   the squared distance of every warped source point to its nearest target point, and a cycle
//!   consistency loss: the network is run a second time, backwards, from *anchored* points (the
//!   mean of each warped point and its nearest target point, which keeps the cycle from
//!   collapsing onto a degenerate flow) to the source cloud, and the squared distance between
//!   where that backward flow lands and the point it started from is penalised. Weights 1 : 1.
//! - **PointPWC-Net** (Wu et al., ECCV 2020): the full (two-sided, squared, untruncated) Chamfer
//!   distance, a smoothness term (the mean squared flow difference to the 8 nearest source
//!   points) and a Laplacian regulariser: the Laplacian vector of every warped point (the mean
//!   offset to its 9 nearest warped neighbours) against the target cloud's Laplacian,
//!   interpolated at the warped point from its 5 nearest target points with inverse-distance
//!   weights. Weights 1 : 1 : 0.3, the paper's. PointPWC applies these at every pyramid level;
//!   our networks output one full-resolution flow, so they apply once.
//!
//! Both methods sum over points; we average, like the rest of our losses. That scales every
//! term of a set by the same factor (N = M after resampling), which Adam does not see.
//!
//! Neighbour searches run on the host, as every neighbour list of this crate does: the
//! anchored points, the warped cloud's Laplacian neighbours and the interpolation weights are
//! constants of the step. The gradient still reaches the flow through every position the terms
//! use (the warped points in the anchored term, the gathered warped neighbours), only not
//! through which points are neighbours, which is piecewise constant anyway.

use burn::prelude::*;

use super::{LossTerms, nearest_squared_distances};
use crate::batch::tensor3;
use crate::model::Output;
use crate::neighbors::knn;

/// JGWTF: the anchored point is `λ · warped + (1 − λ) · nearest target point`.
pub const JGWTF_ANCHOR: f32 = 0.5;
/// JGWTF's weight of the cycle-consistency term (the nearest-neighbour term weighs 1).
pub const JGWTF_CYCLE_WEIGHT: f32 = 1.0;
/// PointPWC's weights: Chamfer, smoothness, Laplacian.
pub const POINTPWC_WEIGHTS: [f32; 3] = [1.0, 1.0, 0.3];
/// PointPWC's smoothness neighbours (9 nearest with the point itself, i.e. 8 others).
pub const POINTPWC_SMOOTH_K: usize = 8;
/// PointPWC's Laplacian neighbours (10 nearest with the point itself).
pub const POINTPWC_LAPLACIAN_K: usize = 9;
/// PointPWC's interpolation of the target Laplacian: nearest target points per warped point.
pub const POINTPWC_INTERPOLATION_K: usize = 5;

/// A `[B, N, 3]` tensor as B host clouds.
pub fn host_clouds(t: &Tensor<3>) -> Vec<Vec<[f32; 3]>> {
    let [b, n, _] = t.dims();
    // Our tensors are f32; `convert` makes that hold for any float backend element.
    let data: Vec<f32> = t
        .clone()
        .into_data()
        .convert::<f32>()
        .try_to_vec::<f32>()
        .expect("a converted f32 tensor reads back as f32");
    (0..b)
        .map(|bi| {
            (0..n)
                .map(|i| {
                    let o = (bi * n + i) * 3;
                    [data[o], data[o + 1], data[o + 2]]
                })
                .collect()
        })
        .collect()
}

/// The nearest point of `reference` for every query point (`reference` non-empty).
pub fn nearest_points(queries: &[[f32; 3]], reference: &[[f32; 3]]) -> Vec<[f32; 3]> {
    knn(queries, reference, 1)
        .into_iter()
        .map(|j| reference[j as usize])
        .collect()
}

/// JGWTF's anchored points: `λ · w + (1 − λ) · NN(w)` per warped point `w`.
pub fn anchored_points(warped: &[[f32; 3]], target: &[[f32; 3]]) -> Vec<[f32; 3]> {
    let nearest = nearest_points(warped, target);
    warped
        .iter()
        .zip(&nearest)
        .map(|(w, q)| std::array::from_fn(|c| JGWTF_ANCHOR * w[c] + (1.0 - JGWTF_ANCHOR) * q[c]))
        .collect()
}

/// The `k` nearest other points of every point (itself dropped; the farthest of `k + 1` when
/// duplicates push it out), as `[N · k]` local indices.
pub fn neighbors_without_self(points: &[[f32; 3]], k: usize) -> Vec<u32> {
    let nn = knn(points, points, k + 1);
    let mut out = Vec::with_capacity(points.len() * k);
    for (i, row) in nn.chunks(k + 1).enumerate() {
        let mut row = row.to_vec();
        match row.iter().position(|&j| j as usize == i) {
            Some(pos) => {
                row.remove(pos);
            }
            None => {
                row.pop();
            }
        }
        out.extend(row);
    }
    out
}

/// The Laplacian vector of every point: the mean offset to its neighbours `idx` (`[N · k]`).
pub fn laplacian_vectors(points: &[[f32; 3]], idx: &[u32], k: usize) -> Vec<[f32; 3]> {
    points
        .iter()
        .zip(idx.chunks(k))
        .map(|(p, row)| {
            let mut l = [0.0f32; 3];
            for &j in row {
                let q = points[j as usize];
                for c in 0..3 {
                    l[c] += (q[c] - p[c]) / k as f32;
                }
            }
            l
        })
        .collect()
}

/// The target cloud's Laplacian (over its own [`POINTPWC_LAPLACIAN_K`] neighbours) interpolated
/// at every query point from its [`POINTPWC_INTERPOLATION_K`] nearest target points, weights
/// `1 / distance` normalised (a query on a target point takes that point's Laplacian).
pub fn interpolated_laplacian(queries: &[[f32; 3]], target: &[[f32; 3]]) -> Vec<[f32; 3]> {
    let k = POINTPWC_LAPLACIAN_K;
    let lap = laplacian_vectors(target, &neighbors_without_self(target, k), k);
    let near = knn(queries, target, POINTPWC_INTERPOLATION_K);
    queries
        .iter()
        .zip(near.chunks(POINTPWC_INTERPOLATION_K))
        .map(|(q, row)| {
            let w: Vec<f32> = row
                .iter()
                .map(|&j| {
                    let p = target[j as usize];
                    let d = ((q[0] - p[0]).powi(2) + (q[1] - p[1]).powi(2) + (q[2] - p[2]).powi(2)).sqrt();
                    1.0 / d.max(1e-6)
                })
                .collect();
            let total: f32 = w.iter().sum();
            let mut out = [0.0f32; 3];
            for (&j, wj) in row.iter().zip(&w) {
                for c in 0..3 {
                    out[c] += wj / total * lap[j as usize][c];
                }
            }
            out
        })
        .collect()
}

/// `mean_i min_j ‖w_i − q_j‖²`: JGWTF's nearest-neighbour loss (`[B, N, 3]`, `[B, M, 3]`).
pub fn nearest_neighbor_loss(warped: Tensor<3>, pos2: Tensor<3>) -> Tensor<1> {
    nearest_squared_distances(warped, pos2).mean()
}

/// `mean ‖a_i + g_i − p_i‖²`: JGWTF's cycle loss, with `anchored` a, the backward flow g from
/// the anchored points and the source points p (all `[B, N, 3]`).
pub fn cycle_loss(anchored: Tensor<3>, backward_flow: Tensor<3>, pos1: Tensor<3>) -> Tensor<1> {
    (anchored + backward_flow - pos1).square().sum_dim(2).mean()
}

/// PointPWC's Chamfer: `mean_i min_j d² + mean_j min_i d²`, squared, both ways, untruncated.
pub fn full_chamfer(warped: Tensor<3>, pos2: Tensor<3>) -> Tensor<1> {
    nearest_squared_distances(warped.clone(), pos2.clone()).mean() + nearest_squared_distances(pos2, warped).mean()
}

/// `mean_{i, k} ‖f_{j(i,k)} − f_i‖²` over `idx` (`[B·N·k]` global rows): PointPWC's smoothness.
pub fn squared_smoothness(flow: Tensor<3>, idx: Tensor<1, Int>, k: usize) -> Tensor<1> {
    let [b, n, _] = flow.dims();
    let f = flow.reshape([b * n, 3]);
    let diff = f.clone().select(0, idx).reshape([b * n, k, 3]) - f.reshape([b * n, 1, 3]);
    diff.square().sum_dim(2).mean()
}

/// `mean_i ‖L(w)_i − target_i‖²`, with `L(w)_i` the mean offset of warped point i to its
/// neighbours `idx` (`[B·N·k]` global rows): PointPWC's Laplacian regulariser.
pub fn laplacian_loss(warped: Tensor<3>, idx: Tensor<1, Int>, k: usize, target: Tensor<3>) -> Tensor<1> {
    let [b, n, _] = warped.dims();
    let w = warped.reshape([b * n, 3]);
    let mean = w
        .clone()
        .select(0, idx)
        .reshape([b * n, k, 3])
        .mean_dim(1)
        .reshape([b * n, 3]);
    let lap = (mean - w).reshape([b, n, 3]);
    (lap - target).square().sum_dim(2).mean()
}

/// Global `[B·N·k]` rows from per-cloud local neighbour lists.
fn global_rows(lists: &[Vec<u32>], n: usize, device: &Device) -> Tensor<1, Int> {
    let rows: Vec<i64> = lists
        .iter()
        .enumerate()
        .flat_map(|(b, l)| l.iter().map(move |&j| (b * n + j as usize) as i64))
        .collect();
    let len = rows.len();
    Tensor::from_data(TensorData::new(rows, [len]), device)
}

fn zero(device: &Device) -> Tensor<1> {
    Tensor::zeros([1], device)
}

/// PointPWC's loss set on `out.flow` for the pair `pos1` → `pos2`.
pub fn pointpwc_loss(out: &Output, pos1: &Tensor<3>, pos2: &Tensor<3>) -> LossTerms {
    let device = pos1.device();
    let [_, n, _] = pos1.dims();
    let warped = pos1.clone() + out.flow.clone();
    let p1 = host_clouds(pos1);
    let w_host = host_clouds(&warped);
    let p2 = host_clouds(pos2);
    let smooth_idx: Vec<Vec<u32>> = p1
        .iter()
        .map(|c| neighbors_without_self(c, POINTPWC_SMOOTH_K))
        .collect();
    let lap_idx: Vec<Vec<u32>> = w_host
        .iter()
        .map(|c| neighbors_without_self(c, POINTPWC_LAPLACIAN_K))
        .collect();
    let target: Vec<Vec<[f32; 3]>> = w_host
        .iter()
        .zip(&p2)
        .map(|(w, q)| interpolated_laplacian(w, q))
        .collect();
    let chamfer = full_chamfer(warped.clone(), pos2.clone());
    let smooth = squared_smoothness(
        out.flow.clone(),
        global_rows(&smooth_idx, n, &device),
        POINTPWC_SMOOTH_K,
    );
    let laplacian = laplacian_loss(
        warped,
        global_rows(&lap_idx, n, &device),
        POINTPWC_LAPLACIAN_K,
        tensor3(&target, &device),
    );
    let [wc, ws, wl] = POINTPWC_WEIGHTS;
    LossTerms {
        total: chamfer.clone() * wc + smooth.clone() * ws + laplacian.clone() * wl,
        chamfer,
        smooth,
        radial: zero(&device),
        ego: None,
        seg: None,
        opt: None,
        mot: None,
        cycle: None,
        laplacian: Some(laplacian),
    }
}

/// JGWTF's loss set: `forward` is the pass pos1 → pos2, `backward_flow` the flow of the pass
/// from `anchored` (the host anchored points of `forward`'s warped cloud, see
/// [`anchored_points`]) back to pos1. The anchored term is rebuilt here from the warped tensor,
/// so the cycle loss reaches the forward flow too.
pub fn jgwtf_loss(
    forward: &Output,
    pos1: &Tensor<3>,
    pos2: &Tensor<3>,
    anchored: &[Vec<[f32; 3]>],
    backward_flow: Tensor<3>,
) -> LossTerms {
    let device = pos1.device();
    let warped = pos1.clone() + forward.flow.clone();
    // a = λ w + (1 − λ) q  ⇒  (1 − λ) q = a_host − λ w_host, a constant of the step.
    let w_host = host_clouds(&warped);
    let offsets: Vec<Vec<[f32; 3]>> = anchored
        .iter()
        .zip(&w_host)
        .map(|(a, w)| {
            a.iter()
                .zip(w)
                .map(|(a, w)| std::array::from_fn(|c| a[c] - JGWTF_ANCHOR * w[c]))
                .collect()
        })
        .collect();
    let anchored_t = warped.clone() * JGWTF_ANCHOR + tensor3(&offsets, &device);
    let nn = nearest_neighbor_loss(warped, pos2.clone());
    let cycle = cycle_loss(anchored_t, backward_flow, pos1.clone());
    LossTerms {
        total: nn.clone() + cycle.clone() * JGWTF_CYCLE_WEIGHT,
        chamfer: nn,
        smooth: zero(&device),
        radial: zero(&device),
        ego: None,
        seg: None,
        opt: None,
        mot: None,
        cycle: Some(cycle),
        laplacian: None,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::batch::tensor3;
    use crate::loss::tests::{close, dev, v};

    #[test]
    fn nearest_neighbor_and_chamfer_hand_computed() {
        let d = dev();
        let w = tensor3(&[vec![[0.0, 0.0, 0.0], [1.0, 0.0, 0.0]]], &d);
        let q = tensor3(&[vec![[0.0, 0.0, 0.5], [3.0, 0.0, 0.0]]], &d);
        // w → q: 0.25, 1.25; q → w: 0.25, 4.
        close(v(nearest_neighbor_loss(w.clone(), q.clone())), 0.75);
        close(v(full_chamfer(w, q)), 0.75 + 2.125);
    }

    #[test]
    fn cycle_is_zero_when_the_backward_flow_returns() {
        let d = dev();
        let p = tensor3(&[vec![[1.0, 2.0, 3.0], [0.0, 0.0, 1.0]]], &d);
        let a = tensor3(&[vec![[1.5, 2.0, 3.0], [0.0, 1.0, 1.0]]], &d);
        close(v(cycle_loss(a.clone(), p.clone() - a.clone(), p.clone())), 0.0);
        // Backward flow 0: mean of 0.25 and 1.
        close(v(cycle_loss(a, Tensor::zeros([1, 2, 3], &d), p)), 0.625);
    }

    #[test]
    fn smoothness_and_laplacian_hand_computed() {
        let d = dev();
        let flow = tensor3(&[vec![[0.0, 0.0, 0.0], [3.0, 4.0, 0.0]]], &d);
        let idx = Tensor::<1, Int>::from_data(TensorData::new(vec![1i64, 0], [2]), &d);
        close(v(squared_smoothness(flow, idx.clone(), 1)), 25.0);
        // Two points 2 apart: Laplacians (2,0,0) and (−2,0,0); target 0 → mean of 4 and 4.
        let w = tensor3(&[vec![[0.0, 0.0, 0.0], [2.0, 0.0, 0.0]]], &d);
        close(
            v(laplacian_loss(w.clone(), idx.clone(), 1, Tensor::zeros([1, 2, 3], &d))),
            4.0,
        );
        let target = tensor3(&[vec![[2.0, 0.0, 0.0], [-2.0, 0.0, 0.0]]], &d);
        close(v(laplacian_loss(w, idx, 1, target)), 0.0);
    }

    #[test]
    fn host_geometry() {
        let pts = [[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [3.0, 0.0, 0.0]];
        assert_eq!(neighbors_without_self(&pts, 1), vec![1, 0, 1]);
        assert_eq!(nearest_points(&[[2.9, 0.0, 0.0]], &pts), vec![[3.0, 0.0, 0.0]]);
        assert_eq!(
            anchored_points(&[[2.0, 0.0, 0.0]], &[[3.0, 0.0, 0.0]]),
            vec![[2.5, 0.0, 0.0]]
        );
        let lap = laplacian_vectors(&pts, &neighbors_without_self(&pts, 2), 2);
        assert_eq!(lap, vec![[2.0, 0.0, 0.0], [0.5, 0.0, 0.0], [-2.5, 0.0, 0.0]]);
        // A rigidly shifted copy has the same Laplacian everywhere: the interpolation at its
        // own points returns each point's Laplacian.
        let grid: Vec<[f32; 3]> = (0..4)
            .flat_map(|i| (0..4).map(move |j| [i as f32, j as f32, 0.0]))
            .collect();
        let own = laplacian_vectors(
            &grid,
            &neighbors_without_self(&grid, POINTPWC_LAPLACIAN_K),
            POINTPWC_LAPLACIAN_K,
        );
        let at = interpolated_laplacian(&grid, &grid);
        for (a, b) in own.iter().zip(&at) {
            for c in 0..3 {
                assert!((a[c] - b[c]).abs() < 1e-3, "{a:?} vs {b:?}");
            }
        }
    }

    #[test]
    fn host_clouds_round_trip() {
        let d = dev();
        let clouds = vec![
            vec![[1.0, 2.0, 3.0], [4.0, 5.0, 6.0]],
            vec![[7.0, 8.0, 9.0], [0.0, 0.0, 1.0]],
        ];
        assert_eq!(host_clouds(&tensor3(&clouds, &d)), clouds);
    }
}
