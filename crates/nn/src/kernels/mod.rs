//! Hand-written CPU kernels for the passes that dominate the network on burn-flex, which runs
//! its element-wise operations on one thread and one operation at a time:
//! - training-mode batch norm (+ ReLU) and its backward, as two parallel passes each instead of
//!   about five single-threaded ones forward and a dozen backward;
//! - at inference, the set conv's gather − centre term + ReLU, and the gather of padded slots +
//!   max over neighbours, each as one parallel pass; products with bias and activation written
//!   straight into a fresh buffer (burn-flex zero-fills and then copies every product's output).
//!
//! Plain Rust over row-major `[rows, C]` slices, parallel over fixed blocks of rows. Partial sums
//! are accumulated in `f64` per block and combined in block order, so results do not depend on
//! the number of threads or on scheduling (the bit-exact `--resume` relies on that).

use std::mem::MaybeUninit;

use rayon::prelude::*;

/// Runs `body` with `$f` bound to `act` as a closure of its own type, so each activation gets
/// its own copy of the loop, with the activation inlined and the loop vectorised (a `match` on
/// the activation inside the loop keeps it scalar).
macro_rules! with_act {
    ($act:expr, |$f:ident| $body:expr) => {
        match $act {
            Act::None => {
                let $f = |v: f32| v;
                $body
            }
            Act::Relu => {
                let $f = |v: f32| v.max(0.0);
                $body
            }
            Act::Leaky(slope) => {
                let $f = move |v: f32| v.max(slope * v);
                $body
            }
        }
    };
}

/// `with_act!` for the derivative: `$d(y, g)` is the gradient before `act` from the gradient `g`
/// after it and the output `y` (see `Act::grad`).
macro_rules! with_act_grad {
    ($act:expr, |$d:ident| $body:expr) => {
        match $act {
            Act::None => {
                let $d = |_y: f32, g: f32| g;
                $body
            }
            Act::Relu => {
                let $d = |y: f32, g: f32| select(y > 0.0, g, 0.0);
                $body
            }
            Act::Leaky(slope) => {
                let $d = move |y: f32, g: f32| select(y > 0.0, g, slope * g);
                $body
            }
        }
    };
}

/// `if cond { a } else { b }` as bit masks: the compiler turns a float `if` inside a loop into a
/// branch, which keeps the loop scalar; masks vectorise. Exact: the chosen value's bits.
#[inline(always)]
pub(crate) fn select(cond: bool, a: f32, b: f32) -> f32 {
    let mask = 0u32.wrapping_sub(u32::from(cond));
    f32::from_bits((a.to_bits() & mask) | (b.to_bits() & !mask))
}

/// Runs `body` with the const `$r` equal to `relu`, so loops generic over it are specialised.
macro_rules! with_relu {
    ($relu:expr, $r:ident => $body:expr) => {
        if $relu {
            const $r: bool = true;
            $body
        } else {
            const $r: bool = false;
            $body
        }
    };
}

pub mod training;
pub mod windowed;

/// Rows per parallel block. Fixed, so the order of the reductions is too.
const BLOCK_ROWS: usize = 512;

/// Per-channel statistics and the affine map of a training-mode batch norm.
#[derive(Clone, Debug, PartialEq)]
pub struct BnFrame {
    /// Weighted batch mean per channel.
    pub mean: Vec<f32>,
    /// Weighted biased batch variance per channel.
    pub var: Vec<f32>,
    /// `1 / √(var + ε)`.
    pub rstd: Vec<f32>,
    /// `γ · rstd`: the normalised, scaled input is `x·scale + shift`.
    pub scale: Vec<f32>,
    /// `β − mean · scale`.
    pub shift: Vec<f32>,
}

/// Row multiplicities: row `u` stands for `weights[u]` identical rows of a batch of `total`.
#[derive(Clone, Copy, Debug)]
pub struct RowWeights<'a> {
    pub weights: &'a [f32],
    pub total: usize,
}

/// Adds `f(block_index, block_rows)` of each block of rows to `total`, in block order. Adding
/// the blocks of consecutive windows of rows (each a whole number of blocks long) one window
/// after another gives the bits of one call over all the rows.
pub(crate) fn add_block_sums(total: &mut [f64], x: &[f32], c: usize, f: impl Fn(usize, &[f32]) -> Vec<f64> + Sync) {
    let parts: Vec<Vec<f64>> = x
        .par_chunks(BLOCK_ROWS * c.max(1))
        .enumerate()
        .map(|(b, rows)| f(b * BLOCK_ROWS, rows))
        .collect();
    for p in parts {
        for (t, v) in total.iter_mut().zip(p) {
            *t += v;
        }
    }
}

/// Adds the moments `[Σ w·x ; Σ w·x²]` per channel of `x` (`[rows, C]`, each row counted with
/// its weight, or once) to `total` (`[2·C]`), as [`bn_frame`] sums them.
pub(crate) fn add_moments(total: &mut [f64], x: &[f32], c: usize, rows: Option<RowWeights>) {
    assert_rows("add_moments", x.len(), c);
    add_block_sums(total, x, c, |first, block| block_moments(block, c, first, rows));
}

/// One block's weighted sums `[Σ w·x ; Σ w·x²]` per channel (f32 within the block), the rows
/// being rows `first..` of the batch.
pub(crate) fn block_moments(block: &[f32], c: usize, first: usize, rows: Option<RowWeights>) -> Vec<f64> {
    let (mut s1, mut s2) = (vec![0.0f32; c], vec![0.0f32; c]);
    for (i, row) in block.chunks_exact(c).enumerate() {
        let w = rows.map_or(1.0, |r| r.weights[first + i]);
        let (s1, s2, row) = (&mut s1[..c], &mut s2[..c], &row[..c]);
        for ch in 0..c {
            let v = row[ch];
            s1[ch] += w * v;
            s2[ch] += w * v * v;
        }
    }
    s1.iter().chain(&s2).map(|&v| f64::from(v)).collect()
}

/// Batch statistics of `x` (`[rows, C]`, each row counted with its weight, or once) and the
/// affine map they give with `gamma`, `beta`.
pub fn bn_frame(x: &[f32], c: usize, rows: Option<RowWeights>, gamma: &[f32], beta: &[f32], eps: f64) -> BnFrame {
    assert_rows("bn_frame", x.len(), c);
    let n_rows = x.len() / c;
    let total = rows.map_or(n_rows, |r| r.total) as f64;
    // f32 sums within a block (≤ BLOCK_ROWS rows), f64 across blocks.
    let mut sums = vec![0.0f64; 2 * c];
    add_moments(&mut sums, x, c, rows);
    frame_from_sums(&sums, c, total, gamma, beta, eps)
}

/// The batch norm's frame from the moments `[Σ w·x ; Σ w·x²]` of `total` rows.
pub(crate) fn frame_from_sums(sums: &[f64], c: usize, total: f64, gamma: &[f32], beta: &[f32], eps: f64) -> BnFrame {
    let mut frame = BnFrame {
        mean: Vec::with_capacity(c),
        var: Vec::with_capacity(c),
        rstd: Vec::with_capacity(c),
        scale: Vec::with_capacity(c),
        shift: Vec::with_capacity(c),
    };
    for ch in 0..c {
        let mean = if total > 0.0 { sums[ch] / total } else { 0.0 };
        let var = if total > 0.0 {
            (sums[c + ch] / total - mean * mean).max(0.0)
        } else {
            0.0
        };
        let rstd = 1.0 / (var + eps).sqrt();
        let scale = f64::from(gamma[ch]) * rstd;
        frame.mean.push(mean as f32);
        frame.var.push(var as f32);
        frame.rstd.push(rstd as f32);
        frame.scale.push(scale as f32);
        frame.shift.push((f64::from(beta[ch]) - mean * scale) as f32);
    }
    frame
}

/// `y = x·scale + shift` per channel, then ReLU when `relu`.
pub fn bn_apply(x: &[f32], c: usize, frame: &BnFrame, relu: bool) -> Vec<f32> {
    let act = Act::relu_if(relu);
    affine_act(x, c, Some(&frame.scale), &frame.shift, act)
}

/// `act(x·scale + shift)` per channel (`scale` 1 when `None`), one parallel pass.
fn affine_act(x: &[f32], c: usize, scale: Option<&[f32]>, shift: &[f32], act: Act) -> Vec<f32> {
    assert_rows("affine_act", x.len(), c);
    assert!(
        shift.len() >= c && scale.is_none_or(|s| s.len() >= c),
        "affine_act: fewer than {c} channel parameters"
    );
    with_act!(act, |f| {
        // SAFETY: every row of every block is written in full (`o` is one whole row).
        unsafe {
            fill_blocks(x.len(), c, |first, out| {
                let xb = &x[first * c..first * c + out.len()];
                for (o, xr) in out.chunks_exact_mut(c).zip(xb.chunks_exact(c)) {
                    let (o, xr, shift) = (&mut o[..c], &xr[..c], &shift[..c]);
                    match scale {
                        Some(scale) => {
                            let scale = &scale[..c];
                            for ch in 0..c {
                                o[ch].write(f(xr[ch] * scale[ch] + shift[ch]));
                            }
                        }
                        None => {
                            for ch in 0..c {
                                o[ch].write(f(xr[ch] + shift[ch]));
                            }
                        }
                    }
                }
            })
        }
    })
}

/// Panics unless `len` is a whole number of rows of `c ≥ 1` channels: every kernel writes whole
/// rows, so a ragged length would leave its tail unwritten.
fn assert_rows(what: &str, len: usize, c: usize) {
    assert!(
        c > 0 && len.is_multiple_of(c),
        "{what}: {len} values are not whole rows of {c} channels"
    );
}

/// A new `[len]` vector written block by block in parallel by `f(first_row, block)`. Not
/// zero-filled first: the vectors are hundreds of MB, and a fill would be one more
/// single-threaded pass. Refuses (panics) a `len` that is not whole rows of `c`.
///
/// # Safety
/// `f` must write every element of the block it is given. Each block is whole rows (`len` is
/// checked to be a multiple of `c`, blocks are `BLOCK_ROWS` rows), so a closure that writes
/// every row of `block.chunks_exact_mut(c)` in full meets this.
unsafe fn fill_blocks(len: usize, c: usize, f: impl Fn(usize, &mut [MaybeUninit<f32>]) + Sync) -> Vec<f32> {
    assert_rows("fill_blocks", len, c);
    let mut v: Vec<f32> = Vec::with_capacity(len);
    v.spare_capacity_mut()[..len]
        .par_chunks_mut(BLOCK_ROWS * c.max(1))
        .enumerate()
        .for_each(|(b, block)| f(b * BLOCK_ROWS, block));
    // SAFETY: the first `len` elements were all written by `f` (the caller's contract).
    unsafe { v.set_len(len) };
    v
}

/// Gradients of a training-mode batch norm (+ ReLU): `(dx, dγ, dβ)` from the output gradient
/// `gy`, the input `x` and the forward's `frame`.
///
/// With `g` the gradient before the ReLU and `x̂ = (x − μ)·rstd`:
/// `dβ = Σ g`, `dγ = Σ g·x̂`, `dx_u = γ·rstd·(g_u − (w_u/n)·(dβ + x̂_u·dγ))`, where `w_u / n`
/// is `∂μ/∂x_u` (row `u`'s share of the batch; `1/rows` without multiplicities).
pub fn bn_backward(
    gy: &[f32],
    x: &[f32],
    c: usize,
    rows: Option<RowWeights>,
    gamma: &[f32],
    frame: &BnFrame,
    relu: bool,
) -> (Vec<f32>, Vec<f32>, Vec<f32>) {
    // Both steps check the sizes.
    let (dbeta, dgamma) = bn_grad_sums(gy, x, c, frame, relu);
    let dx = bn_input_grad(gy, x, c, rows, gamma, frame, relu, (&dbeta, &dgamma));
    (dx, dgamma, dbeta)
}

/// The input gradient of a training-mode batch norm (+ ReLU) from its sums `(dβ, dγ)` over the
/// whole batch ([`bn_grad_sums`]), for the rows `x` with output gradient `gy`: the rows may be
/// one window of the batch (`rows`' weights then start at the window's first row).
#[allow(clippy::too_many_arguments)]
pub(crate) fn bn_input_grad(
    gy: &[f32],
    x: &[f32],
    c: usize,
    rows: Option<RowWeights>,
    gamma: &[f32],
    frame: &BnFrame,
    relu: bool,
    (dbeta, dgamma): (&[f32], &[f32]),
) -> Vec<f32> {
    assert_rows("bn_backward", x.len(), c);
    assert_eq!(
        gy.len(),
        x.len(),
        "bn_backward: the output gradient and the input differ in length"
    );
    assert!(
        gamma.len() >= c && frame.rstd.len() >= c && dbeta.len() >= c && dgamma.len() >= c,
        "bn_backward: fewer than {c} channel parameters"
    );
    let n_rows = x.len() / c;
    let total = rows.map_or(n_rows, |r| r.total).max(1) as f32;
    let coef: Vec<f32> = (0..c).map(|ch| gamma[ch] * frame.rstd[ch]).collect();
    // SAFETY: `grad_input_row` writes every element of each whole row `dr`.
    unsafe {
        fill_blocks(x.len(), c, |first, dblock| {
            let xb = &x[first * c..first * c + dblock.len()];
            let gb = &gy[first * c..first * c + dblock.len()];
            for (i, ((dr, xr), gr)) in dblock
                .chunks_exact_mut(c)
                .zip(xb.chunks_exact(c))
                .zip(gb.chunks_exact(c))
                .enumerate()
            {
                let share = rows.map_or(1.0, |r| r.weights[first + i]) / total;
                with_relu!(relu, R => grad_input_row::<R>(gr, xr, frame, share, (&coef, dbeta, dgamma), dr));
            }
        })
    }
}

/// `(dβ, dγ) = (Σ g, Σ g·x̂)` per channel of a training-mode batch norm (+ ReLU), `g` being the
/// gradient before the ReLU.
pub(crate) fn bn_grad_sums(gy: &[f32], x: &[f32], c: usize, frame: &BnFrame, relu: bool) -> (Vec<f32>, Vec<f32>) {
    let mut sums = vec![0.0f64; 2 * c];
    add_grad_sums(&mut sums, gy, x, c, frame, relu);
    grad_sums_f32(&sums, c)
}

/// `(dβ, dγ)` in f32 from their f64 sums `[Σ g ; Σ g·x̂]`.
pub(crate) fn grad_sums_f32(sums: &[f64], c: usize) -> (Vec<f32>, Vec<f32>) {
    let dbeta: Vec<f32> = sums[..c].iter().map(|&v| v as f32).collect();
    let dgamma: Vec<f32> = sums[c..2 * c].iter().map(|&v| v as f32).collect();
    (dbeta, dgamma)
}

/// Adds `[Σ g ; Σ g·x̂]` per channel of the rows `x` with output gradient `gy` to `total`, as
/// [`bn_grad_sums`] sums them.
pub(crate) fn add_grad_sums(total: &mut [f64], gy: &[f32], x: &[f32], c: usize, frame: &BnFrame, relu: bool) {
    assert_rows("add_grad_sums", x.len(), c);
    assert_eq!(
        gy.len(),
        x.len(),
        "add_grad_sums: the gradient and the input differ in length"
    );
    add_block_sums(total, gy, c, |first, gb| {
        let xb = &x[first * c..first * c + gb.len()];
        let (mut sg, mut sgx) = (vec![0.0f32; c], vec![0.0f32; c]);
        for (gr, xr) in gb.chunks_exact(c).zip(xb.chunks_exact(c)) {
            with_relu!(relu, R => grad_sums_row::<R>(gr, xr, frame, &mut sg, &mut sgx));
        }
        sg.iter().chain(&sgx).map(|&v| f64::from(v)).collect()
    });
}

/// The gradient before the ReLU: `g` where the pre-activation `v·a + b` is positive (or
/// without ReLU), else 0. A select, not a branch: the sign is unpredictable.
#[inline(always)]
fn before_relu<const RELU: bool>(v: f32, g: f32, a: f32, b: f32) -> f32 {
    if RELU { select(v * a + b <= 0.0, 0.0, g) } else { g }
}

/// Adds one row's `g` and `g·x̂` to the per-channel sums.
#[inline(always)]
fn grad_sums_row<const RELU: bool>(gr: &[f32], xr: &[f32], f: &BnFrame, sg: &mut [f32], sgx: &mut [f32]) {
    let n = gr.len();
    let (xr, sg, sgx) = (&xr[..n], &mut sg[..n], &mut sgx[..n]);
    let (scale, shift, mean, rstd) = (&f.scale[..n], &f.shift[..n], &f.mean[..n], &f.rstd[..n]);
    for i in 0..n {
        let g = before_relu::<RELU>(xr[i], gr[i], scale[i], shift[i]);
        sg[i] += g;
        sgx[i] += g * ((xr[i] - mean[i]) * rstd[i]);
    }
}

/// One row of `dx = γ·rstd·(g − share·(Σg + x̂·Σg·x̂))`; `sums` = (γ·rstd, Σg, Σg·x̂).
#[inline(always)]
pub(crate) fn grad_input_row<const RELU: bool>(
    gr: &[f32],
    xr: &[f32],
    f: &BnFrame,
    share: f32,
    sums: (&[f32], &[f32], &[f32]),
    dr: &mut [MaybeUninit<f32>],
) {
    let n = gr.len();
    let (xr, dr) = (&xr[..n], &mut dr[..n]);
    let (scale, shift, mean, rstd) = (&f.scale[..n], &f.shift[..n], &f.mean[..n], &f.rstd[..n]);
    let (coef, sg, sgx) = (&sums.0[..n], &sums.1[..n], &sums.2[..n]);
    for i in 0..n {
        let g = before_relu::<RELU>(xr[i], gr[i], scale[i], shift[i]);
        let xhat = (xr[i] - mean[i]) * rstd[i];
        dr[i].write(coef[i] * (g - share * (sg[i] + xhat * sgx[i])));
    }
}

/// `out[u] = p[j[u]] − q[i[u]]` (rows of `C`), then ReLU when `relu`. Indices must be rows of
/// `p` and `q`.
pub fn gather_sub(p: &[f32], q: &[f32], c: usize, rows_j: &[u32], rows_i: &[u32], relu: bool) -> Vec<f32> {
    training::gather_combine(p, q, c, (rows_j, rows_i), -1.0, Act::relu_if(relu))
}

/// An activation after a product.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Act {
    None,
    Relu,
    /// `max(x, slope·x)` for `0 ≤ slope ≤ 1`.
    Leaky(f32),
}

impl Act {
    /// `Relu` when `relu`, else `None`.
    pub fn relu_if(relu: bool) -> Self {
        if relu { Act::Relu } else { Act::None }
    }
}

/// `x[r] + b` per channel, then `act`.
pub fn add_bias(x: &[f32], c: usize, b: &[f32], act: Act) -> Vec<f32> {
    affine_act(x, c, None, b, act)
}

/// `y[r] = act(y[r] + b)` in place, in parallel.
fn bias_act_in_place(y: &mut [f32], c: usize, b: Option<&[f32]>, act: Act) {
    if b.is_none() && act == Act::None {
        return;
    }
    with_act!(act, |f| {
        y.par_chunks_mut(BLOCK_ROWS * c.max(1)).for_each(|block| {
            for row in block.chunks_exact_mut(c) {
                let row = &mut row[..c];
                match b {
                    Some(b) => {
                        let b = &b[..c];
                        for ch in 0..c {
                            row[ch] = f(row[ch] + b[ch]);
                        }
                    }
                    None => row.iter_mut().for_each(|v| *v = f(*v)),
                }
            }
        })
    })
}

/// `act(x·w + b)` for row-major `x` (`[m, k]`) and `w` (`[k, n]`): one GEMM into a buffer that
/// is not zero-filled first, then one parallel pass for bias and activation.
pub fn matmul(x: &[f32], w: &[f32], m: usize, k: usize, n: usize, b: Option<&[f32]>, act: Act) -> Vec<f32> {
    assert!(x.len() == m * k && w.len() == k * n && b.is_none_or(|b| b.len() == n));
    let mut y: Vec<f32> = Vec::with_capacity(m * n);
    if k == 0 {
        y.resize(m * n, 0.0);
    } else if m * n * k < 192 * 192 * 192 && m >= 2 * BLOCK_ROWS {
        // Too small for gemm's own threads, but many rows (the study's per-point products):
        // blocks of rows in parallel instead of the whole product on the calling thread. A row's
        // result does not depend on the rows beside it (`a_products_rows_do_not_depend_on_its_other_rows`).
        // SAFETY: each block of whole rows of `n` values is written in full by one product
        // (`gemm_serial` overwrites its destination); `x`'s rows `first..first + rows` and all
        // of `w` are in bounds (sizes asserted above).
        let mut y = unsafe {
            fill_blocks(m * n, n, |first, out| {
                let rows = out.len() / n;
                let lhs = (x.as_ptr().add(first * k), 1, k as isize);
                let rhs = (w.as_ptr(), 1, n as isize);
                training::gemm_serial(rows, n, k, out.as_mut_ptr().cast::<f32>(), lhs, rhs);
            })
        };
        bias_act_in_place(&mut y, n, b, act);
        return y;
    } else if m * n > 0 {
        let parallelism = if m * n * k >= 192 * 192 * 192 {
            gemm::Parallelism::Rayon(0)
        } else {
            gemm::Parallelism::None
        };
        // SAFETY: `y` has capacity for `m·n` values laid out row-major (row stride `n`);
        // with `read_dst = false` gemm only writes it, every element once. `x` and `w` are
        // row-major slices of exactly `m·k` and `k·n` values (asserted above).
        unsafe {
            gemm::gemm(
                m,
                n,
                k,
                y.as_mut_ptr(),
                1,
                n as isize,
                false,
                x.as_ptr(),
                1,
                k as isize,
                w.as_ptr(),
                1,
                n as isize,
                0.0f32,
                1.0f32,
                false,
                false,
                false,
                parallelism,
            );
            y.set_len(m * n);
        }
    }
    bias_act_in_place(&mut y, n, b, act);
    y
}

/// `out[i] = max_s x[slot[s·R + i]]` over the `k` slot-major slots of each of the `R` rows,
/// then ReLU when `relu`. Slots must be rows of `x`.
pub fn gather_max(x: &[f32], c: usize, slots: &[u32], k: usize, relu: bool) -> Vec<f32> {
    let r = slots.len().checked_div(k).unwrap_or(0);
    // SAFETY: every row `o` of every block is written in full (`acc` has `c` values).
    unsafe {
        fill_blocks(r * c, c, |first, out| {
            let mut acc = vec![f32::NEG_INFINITY; c];
            for (n, o) in out.chunks_exact_mut(c).enumerate() {
                let i = first + n;
                acc.fill(f32::NEG_INFINITY);
                for s in 0..k {
                    let j = slots[s * r + i] as usize;
                    let (xr, acc) = (&x[j * c..(j + 1) * c], &mut acc[..c]);
                    for ch in 0..c {
                        acc[ch] = acc[ch].max(xr[ch]);
                    }
                }
                for (o, &v) in o.iter_mut().zip(&acc) {
                    o.write(if relu { v.max(0.0) } else { v });
                }
            }
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_products_rows_do_not_depend_on_its_other_rows() {
        // The windowed chains and the parallel small products compute a product's rows in
        // blocks; they rely on each row's result being the bits of the whole product's row
        // (gemm's blocking of the inner dimension does not depend on the number of rows).
        for (m, k, n) in [
            (4096, 35, 16),
            (4096, 160, 64),
            (1500, 67, 64),
            (2048, 512, 256),
            (8192, 771, 64),
        ] {
            let mut s = 7u64;
            let mut draw = || {
                s = s.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
                ((s >> 40) as f32 / (1u64 << 24) as f32) * 2.0 - 1.0
            };
            let x: Vec<f32> = (0..m * k).map(|_| draw()).collect();
            let w: Vec<f32> = (0..k * n).map(|_| draw()).collect();
            let whole = matmul(&x, &w, m, k, n, None, Act::None);
            let mut rows = Vec::with_capacity(m * n);
            for a in (0..m).step_by(300) {
                let b = (a + 300).min(m);
                rows.extend(matmul(&x[a * k..b * k], &w, b - a, k, n, None, Act::None));
            }
            let bits = |v: &[f32]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
            assert!(
                bits(&whole) == bits(&rows),
                "{m}×{k}×{n}: rows depend on the product's size"
            );
        }
    }

    #[test]
    #[should_panic(expected = "not whole rows")]
    fn bn_apply_refuses_a_ragged_length() {
        let f = bn_frame(&[1.0, 2.0, 3.0, 4.0], 2, None, &[1.0; 2], &[0.0; 2], 1e-5);
        let _ = bn_apply(&[1.0, 2.0, 3.0], 2, &f, true);
    }

    #[test]
    #[should_panic(expected = "not whole rows")]
    fn add_bias_refuses_a_ragged_length() {
        let _ = add_bias(&[1.0; 7], 3, &[0.5; 3], Act::Relu);
    }

    #[test]
    #[should_panic(expected = "not whole rows")]
    fn bn_backward_refuses_a_ragged_length() {
        let f = bn_frame(&[1.0, 2.0, 3.0, 4.0], 2, None, &[1.0; 2], &[0.0; 2], 1e-5);
        let _ = bn_backward(&[1.0; 5], &[1.0; 5], 2, None, &[1.0; 2], &f, false);
    }

    #[test]
    #[should_panic(expected = "not whole rows")]
    fn zero_channels_are_refused() {
        let _ = add_bias(&[], 0, &[], Act::None);
    }

    /// Loss `Σ y ⊙ r` for a fixed random `r`, through the kernels' forward, in f64 by hand.
    fn loss(x: &[f32], c: usize, rows: Option<RowWeights>, gamma: &[f32], beta: &[f32], r: &[f32], relu: bool) -> f64 {
        let f = bn_frame(x, c, rows, gamma, beta, 1e-5);
        bn_apply(x, c, &f, relu)
            .iter()
            .zip(r)
            .map(|(&y, &r)| f64::from(y) * f64::from(r))
            .sum()
    }

    fn lcg(seed: &mut u64) -> f32 {
        *seed = seed.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
        ((*seed >> 40) as f32 / (1u64 << 24) as f32) * 2.0 - 1.0
    }

    #[test]
    fn statistics_count_each_row_with_its_weight() {
        // Rows [1, 10] ×2 and [3, 20] ×1 ≡ the batch {1, 1, 3} / {10, 10, 20}.
        let x = [1.0, 10.0, 3.0, 20.0];
        let w = [2.0, 1.0];
        let rows = RowWeights { weights: &w, total: 3 };
        let f = bn_frame(&x, 2, Some(rows), &[1.0, 1.0], &[0.0, 0.0], 0.0);
        assert!((f.mean[0] - 5.0 / 3.0).abs() < 1e-6 && (f.mean[1] - 40.0 / 3.0).abs() < 1e-5);
        let var0 = (2.0 * (1.0f32 - 5.0 / 3.0).powi(2) + (3.0f32 - 5.0 / 3.0).powi(2)) / 3.0;
        assert!((f.var[0] - var0).abs() < 1e-6, "{} vs {var0}", f.var[0]);
        let y = bn_apply(&x, 2, &f, false);
        assert!((y[0] - (1.0 - f.mean[0]) / var0.sqrt()).abs() < 1e-5);
    }

    #[test]
    fn backward_matches_finite_differences() {
        let (n, c) = (700, 3); // more than one block
        let mut seed = 7u64;
        let x: Vec<f32> = (0..n * c).map(|_| lcg(&mut seed) * 2.0 + 0.5).collect();
        let r: Vec<f32> = (0..n * c).map(|_| lcg(&mut seed)).collect();
        let w: Vec<f32> = (0..n).map(|i| 1.0 + (i % 3) as f32).collect();
        let total = w.iter().sum::<f32>() as usize;
        let gamma = [1.3, -0.7, 0.4];
        let beta = [0.1, 0.2, -0.3];
        for rows in [None, Some(RowWeights { weights: &w, total })] {
            for relu in [false, true] {
                let f = bn_frame(&x, c, rows, &gamma, &beta, 1e-5);
                let (dx, dg, db) = bn_backward(&r, &x, c, rows, &gamma, &f, relu);
                let h = 1e-2f32;
                for &i in &[0usize, 5, 1000, 2099] {
                    let (mut xp, mut xm) = (x.clone(), x.clone());
                    xp[i] += h;
                    xm[i] -= h;
                    let fd = (loss(&xp, c, rows, &gamma, &beta, &r, relu)
                        - loss(&xm, c, rows, &gamma, &beta, &r, relu))
                        / (2.0 * f64::from(h));
                    assert!((fd - f64::from(dx[i])).abs() < 2e-3, "dx[{i}] {fd} vs {}", dx[i]);
                }
                // γ and β move every row of a channel; a finite difference across a ReLU kink
                // is not a derivative, so channels with a pre-activation within the step of 0
                // are left to the dx checks above.
                let h = 1e-3f32;
                let pre = bn_apply(&x, c, &f, false);
                for ch in 0..c {
                    if relu && (0..n).any(|u| pre[u * c + ch].abs() < 4.0 * h) {
                        continue;
                    }
                    let (mut gp, mut gm) = (gamma, gamma);
                    gp[ch] += h;
                    gm[ch] -= h;
                    let fd = (loss(&x, c, rows, &gp, &beta, &r, relu) - loss(&x, c, rows, &gm, &beta, &r, relu))
                        / (2.0 * f64::from(h));
                    assert!(
                        (fd - f64::from(dg[ch])).abs() < 1e-2 * fd.abs().max(1.0),
                        "dγ {fd} vs {}",
                        dg[ch]
                    );
                    let (mut bp, mut bm) = (beta, beta);
                    bp[ch] += h;
                    bm[ch] -= h;
                    let fd = (loss(&x, c, rows, &gamma, &bp, &r, relu) - loss(&x, c, rows, &gamma, &bm, &r, relu))
                        / (2.0 * f64::from(h));
                    assert!(
                        (fd - f64::from(db[ch])).abs() < 1e-2 * fd.abs().max(1.0),
                        "dβ {fd} vs {}",
                        db[ch]
                    );
                }
            }
        }
    }

    #[test]
    fn gathers_match_their_definitions() {
        let (c, rows) = (3, 700);
        let mut seed = 3u64;
        let p: Vec<f32> = (0..rows * c).map(|_| lcg(&mut seed)).collect();
        let q: Vec<f32> = (0..rows * c).map(|_| lcg(&mut seed)).collect();
        let j: Vec<u32> = (0..900).map(|u| (u * 7 % rows) as u32).collect();
        let i: Vec<u32> = (0..900).map(|u| (u * 13 % rows) as u32).collect();
        for relu in [false, true] {
            let out = gather_sub(&p, &q, c, &j, &i, relu);
            for u in [0, 511, 512, 899] {
                for ch in 0..c {
                    let v = p[j[u] as usize * c + ch] - q[i[u] as usize * c + ch];
                    assert_eq!(out[u * c + ch], if relu { v.max(0.0) } else { v });
                }
            }
            let (k, r) = (3, 300);
            let out = gather_max(&p, c, &j, k, relu);
            assert_eq!(out.len(), r * c);
            for n in [0, 299] {
                for ch in 0..c {
                    let m = (0..k)
                        .map(|s| p[j[s * r + n] as usize * c + ch])
                        .fold(f32::NEG_INFINITY, f32::max);
                    assert_eq!(out[n * c + ch], if relu { m.max(0.0) } else { m });
                }
            }
            let act = Act::relu_if(relu);
            let y = add_bias(&p, c, &[1.0, -2.0, 0.5], act);
            let v = p[c + 1] - 2.0;
            assert_eq!(y[c + 1], if relu { v.max(0.0) } else { v });
        }
    }

    #[test]
    fn matmul_with_bias_and_activation() {
        let (m, k, n) = (300, 70, 50); // above the threshold for parallel gemm
        let mut seed = 11u64;
        let x: Vec<f32> = (0..m * k).map(|_| lcg(&mut seed)).collect();
        let w: Vec<f32> = (0..k * n).map(|_| lcg(&mut seed)).collect();
        let b: Vec<f32> = (0..n).map(|_| lcg(&mut seed)).collect();
        for act in [Act::None, Act::Relu, Act::Leaky(0.1)] {
            let y = matmul(&x, &w, m, k, n, Some(&b), act);
            for (i, j) in [(0, 0), (17, 49), (299, 3)] {
                let dot: f64 = (0..k).map(|t| f64::from(x[i * k + t]) * f64::from(w[t * n + j])).sum();
                let v = dot as f32 + b[j];
                let want = match act {
                    Act::None => v,
                    Act::Relu => v.max(0.0),
                    Act::Leaky(s) => v.max(s * v),
                };
                assert!(
                    (y[i * n + j] - want).abs() < 1e-4,
                    "{act:?} ({i}, {j}): {} vs {want}",
                    y[i * n + j]
                );
            }
        }
        assert!(matmul(&[], &[], 0, 0, 4, None, Act::Relu).is_empty());
    }

    #[test]
    fn empty_input_gives_empty_output() {
        let f = bn_frame(&[], 4, None, &[1.0; 4], &[0.0; 4], 1e-5);
        assert!(f.mean.iter().all(|m| m.is_finite()));
        assert!(bn_apply(&[], 4, &f, true).is_empty());
        let (dx, dg, _) = bn_backward(&[], &[], 4, None, &[1.0; 4], &f, true);
        assert!(dx.is_empty() && dg.iter().all(|&g| g == 0.0));
    }
}
