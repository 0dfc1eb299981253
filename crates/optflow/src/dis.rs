//! Dense Inverse Search (Kroeger et al., ECCV 2016) on one pyramid level:
//!
//! 1. **Patch inverse search.** A grid of square patches of the first image; each patch's
//!    displacement is refined from the coarser level's flow by inverse-compositional
//!    Gauss–Newton on the sum of squared differences. "Inverse" means the linearisation
//!    uses the *template's* gradients, so the 2×2 Hessian is built once per patch and each
//!    iteration only warps the second image and forms a 2-vector.
//! 2. **Densification.** Every pixel's flow is the average of the displacements of the
//!    patches covering it, each weighted by `1 / max(1, |I1(x + u) − I0(x)|)`: a patch
//!    whose displacement does not explain this pixel (an occlusion, another object) counts
//!    less.

use rayon::prelude::*;

use crate::image::GrayF32;
use crate::params::FlowParams;
use crate::planes::FlowPlanes;

/// Patch origins along one axis of length `len`: every `stride` pixels from 0, plus a last
/// patch flush with the far border so that every pixel is covered. Needs `len ≥ patch`.
pub(crate) fn patch_origins(len: usize, patch: usize, stride: usize) -> Vec<usize> {
    let last = len - patch;
    let mut origins: Vec<usize> = (0..=last).step_by(stride).collect();
    if origins.last() != Some(&last) {
        origins.push(last);
    }
    origins
}

/// One displacement per patch, row-major over the grid `ys × xs`.
pub(crate) struct PatchFlows {
    pub xs: Vec<usize>,
    pub ys: Vec<usize>,
    pub flow: Vec<[f32; 2]>,
}

/// Per-thread scratch for one patch: template values and gradients.
struct PatchScratch {
    template: Vec<f32>,
    grad_x: Vec<f32>,
    grad_y: Vec<f32>,
    /// `(Σ ∂x T, Σ ∂y T)`, needed for mean normalisation.
    grad_sum: [f32; 2],
}

/// Runs the inverse search for all patches of `i0`, starting from `init` (same size as
/// `i0`). `grad_x/grad_y` are the gradients of `i0`.
pub(crate) fn patch_inverse_search(
    i0: &GrayF32,
    grad_x: &GrayF32,
    grad_y: &GrayF32,
    i1: &GrayF32,
    init: &FlowPlanes,
    params: &FlowParams,
) -> PatchFlows {
    let p = params.patch_size;
    let xs = patch_origins(i0.width(), p, params.patch_stride);
    let ys = patch_origins(i0.height(), p, params.patch_stride);
    let mut flow = vec![[0.0f32; 2]; xs.len() * ys.len()];
    let new_scratch = || PatchScratch {
        template: vec![0.0; p * p],
        grad_x: vec![0.0; p * p],
        grad_y: vec![0.0; p * p],
        grad_sum: [0.0; 2],
    };
    flow.par_chunks_mut(xs.len())
        .zip(ys.par_iter())
        .for_each_init(new_scratch, |scratch, (row, &y0)| {
            for (out, &x0) in row.iter_mut().zip(&xs) {
                // The patch centre, in pixel coordinates, is where the coarse flow is read.
                let centre = (x0 as f32 + 0.5 * (p as f32 - 1.0), y0 as f32 + 0.5 * (p as f32 - 1.0));
                let start = [
                    init.u.sample_clamped(centre.0, centre.1),
                    init.v.sample_clamped(centre.0, centre.1),
                ];
                *out = search_one_patch(i0, grad_x, grad_y, i1, x0, y0, start, params, scratch);
            }
        });
    PatchFlows { xs, ys, flow }
}

/// Inverse-compositional search for one patch with origin `(x0, y0)`.
#[allow(clippy::too_many_arguments)]
fn search_one_patch(
    i0: &GrayF32,
    grad_x: &GrayF32,
    grad_y: &GrayF32,
    i1: &GrayF32,
    x0: usize,
    y0: usize,
    start: [f32; 2],
    params: &FlowParams,
    scratch: &mut PatchScratch,
) -> [f32; 2] {
    let p = params.patch_size;
    let n = (p * p) as f32;
    let (mut hxx, mut hxy, mut hyy) = (0.0f32, 0.0f32, 0.0f32);
    let (mut sum_gx, mut sum_gy) = (0.0f32, 0.0f32);
    for j in 0..p {
        let row = (y0 + j) * i0.width() + x0;
        let t = &i0.data()[row..row + p];
        let gx = &grad_x.data()[row..row + p];
        let gy = &grad_y.data()[row..row + p];
        for i in 0..p {
            let k = j * p + i;
            scratch.template[k] = t[i];
            scratch.grad_x[k] = gx[i];
            scratch.grad_y[k] = gy[i];
            hxx += gx[i] * gx[i];
            hxy += gx[i] * gy[i];
            hyy += gy[i] * gy[i];
            sum_gx += gx[i];
            sum_gy += gy[i];
        }
    }
    if params.mean_normalization {
        // Eliminating an unknown brightness offset from the least-squares problem removes
        // the gradient means' outer product from the Hessian.
        hxx -= sum_gx * sum_gx / n;
        hxy -= sum_gx * sum_gy / n;
        hyy -= sum_gy * sum_gy / n;
    }
    scratch.grad_sum = [sum_gx, sum_gy];
    let det = hxx * hyy - hxy * hxy;
    // A flat or one-directional patch (aperture problem) cannot be located: keep the
    // coarse estimate and let densification and refinement fill in from neighbours.
    let trace = hxx + hyy;
    if det.is_nan() || det <= 1e-4 * trace * trace || trace < 1e-3 * n {
        return start;
    }
    let inv = [hyy / det, -hxy / det, hxx / det];

    let mut flow = start;
    let mut best = start;
    let mut best_cost = f32::INFINITY;
    for iteration in 0..=params.gradient_descent_iterations {
        let (cost, bx, by) = patch_residual(i1, x0, y0, flow, scratch, params);
        if cost < best_cost {
            best_cost = cost;
            best = flow;
        }
        if iteration == params.gradient_descent_iterations {
            break;
        }
        let step = [inv[0] * bx + inv[1] * by, inv[1] * bx + inv[2] * by];
        flow[0] -= step[0];
        flow[1] -= step[1];
        if step[0] * step[0] + step[1] * step[1] < 1e-4 {
            // Converged; `best` already holds the previous point, evaluate this one too.
            let (cost, _, _) = patch_residual(i1, x0, y0, flow, scratch, params);
            if cost < best_cost {
                best = flow;
            }
            break;
        }
    }
    // A patch that wandered further than its own size has locked onto something else.
    let moved = ((best[0] - start[0]).powi(2) + (best[1] - start[1]).powi(2)).sqrt();
    if moved > p as f32 || !best[0].is_finite() || !best[1].is_finite() {
        return start;
    }
    best
}

/// Sum of squared residuals of the patch warped by `flow`, and the right-hand side
/// `Σ ∇T · r` of the Gauss–Newton step (with the brightness offset removed when asked).
#[inline]
fn patch_residual(
    i1: &GrayF32,
    x0: usize,
    y0: usize,
    flow: [f32; 2],
    scratch: &PatchScratch,
    params: &FlowParams,
) -> (f32, f32, f32) {
    let p = params.patch_size;
    let n = (p * p) as f32;
    let w = i1.width();
    let h = i1.height();
    // All pixels of a translated patch share one sub-pixel offset: compute it once.
    let fx = x0 as f32 + flow[0];
    let fy = y0 as f32 + flow[1];
    let ix = fx.floor();
    let iy = fy.floor();
    let (ax, ay) = (fx - ix, fy - iy);
    let (ix, iy) = (ix as isize, iy as isize);
    let inside = ix >= 0 && iy >= 0 && ix as usize + p < w && iy as usize + p < h;
    let data = i1.data();
    let (mut sum_r, mut sum_r2, mut bx, mut by) = (0.0f32, 0.0f32, 0.0f32, 0.0f32);
    for j in 0..p {
        for i in 0..p {
            let warped = if inside {
                let base = (iy as usize + j) * w + ix as usize + i;
                let top = data[base] + ax * (data[base + 1] - data[base]);
                let bottom = data[base + w] + ax * (data[base + w + 1] - data[base + w]);
                top + ay * (bottom - top)
            } else {
                i1.sample_clamped(fx + i as f32, fy + j as f32)
            };
            let k = j * p + i;
            let r = warped - scratch.template[k];
            sum_r += r;
            sum_r2 += r * r;
            bx += scratch.grad_x[k] * r;
            by += scratch.grad_y[k] * r;
        }
    }
    if params.mean_normalization {
        // Residuals of zero-mean patches are r − mean(r): subtract the means' share.
        let mean_r = sum_r / n;
        sum_r2 -= sum_r * mean_r;
        bx -= scratch.grad_sum[0] * mean_r;
        by -= scratch.grad_sum[1] * mean_r;
    }
    (sum_r2, bx, by)
}

/// Dense flow from the patch displacements, by weighted averaging (see the module docs).
pub(crate) fn densify(i0: &GrayF32, i1: &GrayF32, patches: &PatchFlows, patch: usize) -> FlowPlanes {
    let (w, h) = (i0.width(), i0.height());
    let mut out = FlowPlanes::zeros(w, h);
    let n_cols = patches.xs.len();
    out.u
        .data_mut()
        .par_chunks_mut(w)
        .zip(out.v.data_mut().par_chunks_mut(w))
        .enumerate()
        .for_each_init(
            || vec![0.0f32; w],
            |weights, (y, (row_u, row_v))| {
                weights.fill(0.0);
                // Patch rows covering this image row: origins in (y − patch, y].
                let first = patches.ys.partition_point(|&oy| oy + patch <= y);
                let end = patches.ys.partition_point(|&oy| oy <= y);
                let i0_row = &i0.data()[y * w..(y + 1) * w];
                for r in first..end {
                    for (c, &ox) in patches.xs.iter().enumerate() {
                        let [pu, pv] = patches.flow[r * n_cols + c];
                        accumulate_patch_row(i0_row, i1, ox, patch, y, [pu, pv], weights, row_u, row_v);
                    }
                }
                for x in 0..w {
                    // Every pixel is covered by at least one patch (see `patch_origins`).
                    let inv = 1.0 / weights[x].max(f32::MIN_POSITIVE);
                    row_u[x] *= inv;
                    row_v[x] *= inv;
                }
            },
        );
    out
}

/// Adds one patch's vote to the pixels `ox..ox + patch` of row `y`.
#[allow(clippy::too_many_arguments)]
#[inline]
fn accumulate_patch_row(
    i0_row: &[f32],
    i1: &GrayF32,
    ox: usize,
    patch: usize,
    y: usize,
    [pu, pv]: [f32; 2],
    weights: &mut [f32],
    row_u: &mut [f32],
    row_v: &mut [f32],
) {
    let (w, h) = (i1.width(), i1.height());
    let fx = ox as f32 + pu;
    let fy = y as f32 + pv;
    let (bx, by) = (fx.floor(), fy.floor());
    let (ax, ay) = (fx - bx, fy - by);
    let mut vote = |x: usize, warped: f32| {
        let weight = 1.0 / (warped - i0_row[x]).abs().max(1.0);
        weights[x] += weight;
        row_u[x] += weight * pu;
        row_v[x] += weight * pv;
    };
    if bx >= 0.0 && by >= 0.0 && (bx as usize) + patch < w && (by as usize) + 1 < h {
        // The whole translated row segment is inside: one sub-pixel offset for all.
        let top = &i1.data()[by as usize * w + bx as usize..][..patch + 1];
        let bottom = &i1.data()[(by as usize + 1) * w + bx as usize..][..patch + 1];
        for i in 0..patch {
            let t = top[i] + ax * (top[i + 1] - top[i]);
            let b = bottom[i] + ax * (bottom[i + 1] - bottom[i]);
            vote(ox + i, t + ay * (b - t));
        }
    } else {
        for i in 0..patch {
            vote(ox + i, i1.sample_clamped(fx + i as f32, fy));
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn patch_grid_covers_the_axis() {
        assert_eq!(patch_origins(20, 8, 4), vec![0, 4, 8, 12]);
        assert_eq!(patch_origins(21, 8, 4), vec![0, 4, 8, 12, 13]);
        assert_eq!(patch_origins(8, 8, 4), vec![0]);
    }
}
