//! Variational refinement of a dense flow on one pyramid level (the last stage of DIS, in
//! the spirit of Brox et al. 2004 and Zimmer et al. 2011).
//!
//! The flow `w + dw` minimises, summed over pixels,
//!
//! ```text
//! δ Ψ(ρ_b²) + γ Ψ(ρ_gx² + ρ_gy²) + α Ψ(|∇(u + du)|² + |∇(v + dv)|²),   Ψ(s²) = √(s² + ε²)
//! ```
//!
//! where `ρ_b` is the brightness-constancy residual `I1(x + w) − I0(x)` and `ρ_g*` the
//! gradient-constancy residuals, all linearised in `dw` around the current flow `w` and
//! divided by the local gradient magnitude (so strongly textured pixels do not dominate).
//! The Euler–Lagrange equations are solved by lagged nonlinearity: each outer iteration
//! fixes the robust weights `Ψ'` and the linear system is relaxed by red–black SOR.
//!
//! The SOR works on a checkerboard layout: the pixels with `(x + y)` even ("red") and odd
//! ("black") live in separate arrays, each with its own packed coefficients. All four
//! neighbours of a pixel have the other colour, so a half sweep updates one array in
//! place while only reading the other: Gauss–Seidel, parallel over rows, and each half
//! sweep streams only the memory it needs.

use rayon::prelude::*;

use crate::image::{GrayF32, central_gradients};
use crate::params::VariationalParams;
use crate::planes::FlowPlanes;

/// Charbonnier ε of both the data and smoothness penalties.
const EPSILON: f32 = 1e-3;

/// Image derivatives used by the data terms.
struct Derivatives {
    x: GrayF32,
    y: GrayF32,
    xx: GrayF32,
    xy: GrayF32,
    yy: GrayF32,
}

impl Derivatives {
    fn of(image: &GrayF32) -> Self {
        let (x, y) = central_gradients(image);
        let (xx, xy) = central_gradients(&x);
        let (_, yy) = central_gradients(&y);
        Self { x, y, xx, xy, yy }
    }
}

/// The three normalised linearised residuals of a pixel, each `c[0]·du + c[1]·dv + c[2]`.
#[derive(Clone, Copy, Default)]
struct DataTerm {
    brightness: [f32; 3],
    grad_x: [f32; 3],
    grad_y: [f32; 3],
}

/// What one SOR update of a pixel needs, fixed for an outer iteration:
/// the coupling `a12`, the right-hand side `b1, b2` (for the total flow), the inverse
/// diagonals `1 / (a11 + Σw)`, `1 / (a22 + Σw)`, and the smoothness weights towards the
/// left, right, upper and lower neighbour (0 across the border).
#[derive(Clone, Copy, Default)]
struct PixelCoefficients {
    a12: f32,
    b: [f32; 2],
    inv_diag: [f32; 2],
    neighbour_weights: [f32; 4],
}

/// Index arithmetic of the red/black layout.
#[derive(Clone, Copy)]
struct Checkerboard {
    width: usize,
    height: usize,
    /// Slots per row in each colour array.
    half: usize,
}

impl Checkerboard {
    fn new(width: usize, height: usize) -> Self {
        Self {
            width,
            height,
            half: width.div_ceil(2),
        }
    }

    fn len(&self) -> usize {
        self.half * self.height
    }

    /// Colour of a pixel and its slot in that colour's array.
    #[inline]
    fn slot(&self, x: usize, y: usize) -> (usize, usize) {
        ((x + y) & 1, y * self.half + x / 2)
    }

    /// First x of `colour` in row `y`, and how many pixels of that colour the row holds.
    #[inline]
    fn row_span(&self, colour: usize, y: usize) -> (usize, usize) {
        let first = (y + colour) & 1;
        (first, (self.width - first).div_ceil(2))
    }
}

/// Refines `flow` in place. `i0`, `i1` and `flow` are on the same level.
pub(crate) fn refine(i0: &GrayF32, i1: &GrayF32, flow: &mut FlowPlanes, params: &VariationalParams) {
    if params.outer_iterations == 0 || params.inner_iterations == 0 {
        return;
    }
    let (w, h) = (i0.width(), i0.height());
    let board = Checkerboard::new(w, h);
    let (d0, d1) = rayon::join(|| Derivatives::of(i0), || Derivatives::of(i1));
    let data = linearise(i0, &d0, i1, &d1, flow, params.zeta);
    drop((d0, d1));
    let base: Vec<[f32; 2]> = flow.u.data().iter().zip(flow.v.data()).map(|(&u, &v)| [u, v]).collect();
    let mut colours = [vec![[0.0f32; 2]; board.len()], vec![[0.0f32; 2]; board.len()]];
    for (k, value) in base.iter().enumerate() {
        let (c, slot) = board.slot(k % w, k / w);
        colours[c][slot] = *value;
    }
    let mut current = base.clone();
    let mut coefficients = [
        vec![PixelCoefficients::default(); board.len()],
        vec![PixelCoefficients::default(); board.len()],
    ];
    let mut diffusivity = vec![0.0f32; w * h];

    for outer in 0..params.outer_iterations {
        if outer > 0 {
            gather(&board, &colours, &mut current);
        }
        smoothness_diffusivity(&current, w, &mut diffusivity);
        for (colour, coefs) in coefficients.iter_mut().enumerate() {
            assemble(&board, colour, &data, &base, &current, &diffusivity, params, coefs);
        }
        for _ in 0..params.inner_iterations {
            let [red, black] = &mut colours;
            sor_half_sweep(&board, 0, red, black, &coefficients[0], params.omega);
            sor_half_sweep(&board, 1, black, red, &coefficients[1], params.omega);
        }
    }
    gather(&board, &colours, &mut current);
    for ((u, v), [cu, cv]) in flow
        .u
        .data_mut()
        .iter_mut()
        .zip(flow.v.data_mut().iter_mut())
        .zip(current)
    {
        // A diverged pixel (it should not happen with ω < 2) keeps its input flow.
        if cu.is_finite() && cv.is_finite() {
            *u = cu;
            *v = cv;
        }
    }
}

/// Copies the two colour arrays back into one row-major array.
fn gather(board: &Checkerboard, colours: &[Vec<[f32; 2]>; 2], out: &mut [[f32; 2]]) {
    out.par_chunks_mut(board.width).enumerate().for_each(|(y, row)| {
        for (x, value) in row.iter_mut().enumerate() {
            let (c, slot) = board.slot(x, y);
            *value = colours[c][slot];
        }
    });
}

/// Warps the second image's derivatives by the current flow and forms the normalised
/// residuals. Pixels warped out of the image get no data term: only smoothness fills them.
fn linearise(
    i0: &GrayF32,
    d0: &Derivatives,
    i1: &GrayF32,
    d1: &Derivatives,
    flow: &FlowPlanes,
    zeta: f32,
) -> Vec<DataTerm> {
    let (w, h) = (i0.width(), i0.height());
    let (max_x, max_y) = ((w - 1) as f32, (h - 1) as f32);
    let zeta2 = zeta * zeta;
    let mut terms = vec![DataTerm::default(); w * h];
    terms.par_chunks_mut(w).enumerate().for_each(|(y, row)| {
        for (x, term) in row.iter_mut().enumerate() {
            let k = y * w + x;
            let px = x as f32 + flow.u.data()[k];
            let py = y as f32 + flow.v.data()[k];
            if !(px >= 0.0 && px <= max_x && py >= 0.0 && py <= max_y) {
                continue;
            }
            let tap = i1.bilinear_tap(px, py);
            let (w1x, w1y) = (tap.read(&d1.x), tap.read(&d1.y));
            // Derivatives averaged over both images are a better linearisation point than
            // either alone (the flow's end point is between them in a Taylor sense).
            let ix = 0.5 * (w1x + d0.x.data()[k]);
            let iy = 0.5 * (w1y + d0.y.data()[k]);
            let iz = tap.read(i1) - i0.data()[k];
            let ixx = 0.5 * (tap.read(&d1.xx) + d0.xx.data()[k]);
            let ixy = 0.5 * (tap.read(&d1.xy) + d0.xy.data()[k]);
            let iyy = 0.5 * (tap.read(&d1.yy) + d0.yy.data()[k]);
            let ixz = w1x - d0.x.data()[k];
            let iyz = w1y - d0.y.data()[k];
            let nb = 1.0 / (ix * ix + iy * iy + zeta2).sqrt();
            let ngx = 1.0 / (ixx * ixx + ixy * ixy + zeta2).sqrt();
            let ngy = 1.0 / (ixy * ixy + iyy * iyy + zeta2).sqrt();
            *term = DataTerm {
                brightness: [ix * nb, iy * nb, iz * nb],
                grad_x: [ixx * ngx, ixy * ngx, ixz * ngx],
                grad_y: [ixy * ngy, iyy * ngy, iyz * ngy],
            };
        }
    });
    terms
}

/// Per-pixel smoothness diffusivity `Ψ'(|∇u|² + |∇v|²)` by forward differences.
fn smoothness_diffusivity(flow: &[[f32; 2]], w: usize, diffusivity: &mut [f32]) {
    let h = flow.len() / w;
    diffusivity.par_chunks_mut(w).enumerate().for_each(|(y, row)| {
        for (x, out) in row.iter_mut().enumerate() {
            let k = y * w + x;
            let right = if x + 1 < w { flow[k + 1] } else { flow[k] };
            let down = if y + 1 < h { flow[k + w] } else { flow[k] };
            let c = flow[k];
            let g2 = (right[0] - c[0]).powi(2)
                + (down[0] - c[0]).powi(2)
                + (right[1] - c[1]).powi(2)
                + (down[1] - c[1]).powi(2);
            *out = 1.0 / (g2 + EPSILON * EPSILON).sqrt();
        }
    });
}

/// Robust data weights at the current estimate and the resulting per-pixel equations of
/// one colour, rewritten for the total flow: with `dw = W − W0`, `A dw + b = A W + (b − A W0)`.
#[allow(clippy::too_many_arguments)]
fn assemble(
    board: &Checkerboard,
    colour: usize,
    data: &[DataTerm],
    base: &[[f32; 2]],
    current: &[[f32; 2]],
    diffusivity: &[f32],
    params: &VariationalParams,
    out: &mut [PixelCoefficients],
) {
    let (w, h) = (board.width, board.height);
    let edge = |a: usize, b: usize| 0.5 * params.alpha * (diffusivity[a] + diffusivity[b]);
    out.par_chunks_mut(board.half).enumerate().for_each(|(y, row)| {
        let (first, count) = board.row_span(colour, y);
        for (j, coef) in row.iter_mut().take(count).enumerate() {
            let x = first + 2 * j;
            let k = y * w + x;
            let (d, w0, wc) = (&data[k], base[k], current[k]);
            let du = wc[0] - w0[0];
            let dv = wc[1] - w0[1];
            let res = |c: &[f32; 3]| c[0] * du + c[1] * dv + c[2];
            let rb = res(&d.brightness);
            let (rgx, rgy) = (res(&d.grad_x), res(&d.grad_y));
            let wb = params.delta / (rb * rb + EPSILON * EPSILON).sqrt();
            let wg = params.gamma / (rgx * rgx + rgy * rgy + EPSILON * EPSILON).sqrt();
            let (b, gx, gy) = (&d.brightness, &d.grad_x, &d.grad_y);
            let quad = |i: usize, j: usize| wb * b[i] * b[j] + wg * (gx[i] * gx[j] + gy[i] * gy[j]);
            let (a11, a12, a22) = (quad(0, 0), quad(0, 1), quad(1, 1));
            let neighbour_weights = [
                if x > 0 { edge(k, k - 1) } else { 0.0 },
                if x + 1 < w { edge(k, k + 1) } else { 0.0 },
                if y > 0 { edge(k, k - w) } else { 0.0 },
                if y + 1 < h { edge(k, k + w) } else { 0.0 },
            ];
            let sum_w: f32 = neighbour_weights.iter().sum();
            *coef = PixelCoefficients {
                a12,
                b: [
                    quad(0, 2) - a11 * w0[0] - a12 * w0[1],
                    quad(1, 2) - a12 * w0[0] - a22 * w0[1],
                ],
                inv_diag: [1.0 / (a11 + sum_w).max(1e-12), 1.0 / (a22 + sum_w).max(1e-12)],
                neighbour_weights,
            };
        }
    });
}

/// One SOR half sweep: updates every pixel of `colour` (in `own`) from its neighbours,
/// which all have the other colour (in `other`).
fn sor_half_sweep(
    board: &Checkerboard,
    colour: usize,
    own: &mut [[f32; 2]],
    other: &[[f32; 2]],
    coefficients: &[PixelCoefficients],
    omega: f32,
) {
    let (half, h) = (board.half, board.height);
    own.par_chunks_mut(half)
        .zip(coefficients.par_chunks(half))
        .enumerate()
        .for_each(|(y, (row, coefs))| {
            let (first, count) = board.row_span(colour, y);
            let same_row = &other[y * half..(y + 1) * half];
            // Border rows point at their own row; their vertical weights are 0.
            let up_row = &other[y.saturating_sub(1) * half..][..half];
            let down_row = &other[(y + 1).min(h - 1) * half..][..half];
            for j in 0..count {
                let x = first + 2 * j;
                let c = &coefs[j];
                let [wl, wr, wu, wd] = c.neighbour_weights;
                // Left and right neighbours, x − 1 and x + 1, sit at slots (x − 1) / 2 and
                // (x + 1) / 2 = ⌈x / 2⌉ of the other colour's row; clamped at the border,
                // where their weight is 0 anyway.
                let left = same_row[x.saturating_sub(1) / 2];
                let right = same_row[x.div_ceil(2).min(half - 1)];
                let (up, down) = (up_row[x / 2], down_row[x / 2]);
                let sum_u = wl * left[0] + wr * right[0] + wu * up[0] + wd * down[0];
                let sum_v = wl * left[1] + wr * right[1] + wu * up[1] + wd * down[1];
                let [u, v] = row[j];
                let u_gs = (sum_u - c.b[0] - c.a12 * v) * c.inv_diag[0];
                let u_new = u + omega * (u_gs - u);
                let v_gs = (sum_v - c.b[1] - c.a12 * u_new) * c.inv_diag[1];
                let v_new = v + omega * (v_gs - v);
                row[j] = [u_new, v_new];
            }
        });
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn checkerboard_slots_are_unique_and_neighbours_alternate() {
        for (w, h) in [(5, 3), (4, 4), (1, 3)] {
            let board = Checkerboard::new(w, h);
            let mut seen = std::collections::HashSet::new();
            for y in 0..h {
                for x in 0..w {
                    let (c, slot) = board.slot(x, y);
                    assert!(slot < board.len());
                    assert!(seen.insert((c, slot)));
                    if x + 1 < w {
                        assert_ne!(board.slot(x + 1, y).0, c);
                        // The right neighbour's slot is the one the sweep reads.
                        assert_eq!(board.slot(x + 1, y).1, y * board.half + x.div_ceil(2));
                    }
                }
                for colour in 0..2 {
                    let (first, count) = board.row_span(colour, y);
                    let xs: Vec<usize> = (0..count).map(|j| first + 2 * j).collect();
                    assert!(xs.iter().all(|&x| x < w && board.slot(x, y).0 == colour));
                    let expected = (0..w).filter(|x| (x + y) % 2 == colour).count();
                    assert_eq!(count, expected);
                }
            }
        }
    }
}
