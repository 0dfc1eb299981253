//! The recomputed grouped chain (`model::recompute`) evaluated in windows of pairs, so that no
//! `[U, C]` tensor of the chain exists whole: at B = 16, N = 4096 the paper network's second
//! encoder has U ≈ 2·10⁶ pairs a scale and 512 channels, 4 GiB a tensor.
//!
//! A batch norm needs the statistics of all rows before it can normalise one, so the forward
//! takes one pass over the windows per batch norm (pass `l` recomputes the chain up to layer
//! `l`'s input and adds its moments) and one more for the max over slots. The backward likewise
//! needs each batch norm's sums `(Σ g, Σ g·x̂)` over all rows before any row's input gradient:
//! pass `l`, from the last layer down, recomputes the chain of each window, runs the backward
//! of the layers above `l` with their sums (known from earlier passes), adds the weight
//! gradient of layer `l + 1` and the sums of layer `l`; a last pass takes the first layer's
//! input gradient and scatters it onto the chain's two inputs.
//!
//! Every window but the last is a whole number of the kernels' reduction blocks long
//! (`REDUCTION_ALIGN`, 2048 rows), and the reductions are accumulated window by window in block
//! order, so outputs, gradients and statistics are the bits of the one-pass chain (tested in
//! `model::tests`). It costs about three forwards of the chain more than the one-pass
//! recomputation.

use std::ops::Range;

use super::chain_state::{ChainGrads, ChainState, WindowedForward};
use crate::kernels::training::{self, REDUCTION_ALIGN};
use crate::kernels::windowed::{RowScatter, range_max_backward_window, range_max_window};
use crate::kernels::{self, Act, BnFrame, RowWeights};

/// Pairs per window when a chain runs in windows (a multiple of `REDUCTION_ALIGN`, 2048):
/// 128 MiB a 512-channel tensor, enough rows for every thread.
pub const WINDOW_PAIRS: usize = 64 * 1024;

/// A chain whose largest `[U, C]` tensor would exceed this many bytes runs in windows. The
/// paper network at the paper's 16 × 256 training stays below it (256 MiB), and so does the
/// small network at 16 × 4096 (512 MiB).
pub const WINDOW_ABOVE_BYTES: usize = 512 << 20;

/// Whether a chain of `pairs` pairs and layer widths `widths` runs in windows.
pub fn windows_pay(pairs: usize, widths: &[usize]) -> bool {
    let widest = widths.iter().copied().max().unwrap_or(0);
    pairs.saturating_mul(widest).saturating_mul(4) > WINDOW_ABOVE_BYTES
}

/// The windows of `total` pairs, `window` long (the last shorter).
pub(super) fn windows(total: usize, window: usize) -> impl Iterator<Item = Range<usize>> {
    (0..total)
        .step_by(window.max(1))
        .map(move |a| a..(a + window).min(total))
}

impl ChainState {
    fn rows_in(&self, range: &Range<usize>) -> RowWeights<'_> {
        RowWeights {
            weights: &self.weights[range.clone()],
            total: self.total,
        }
    }

    /// The batch norms' inputs `x₀ ..= x_depth` of the pairs `range`, from the frames of the
    /// layers below `depth`.
    fn inputs_in(&self, frames: &[BnFrame], range: &Range<usize>, depth: usize) -> Vec<Vec<f32>> {
        let p = &self.pairs;
        let c0 = self.layers[0].c;
        let mut xs = Vec::with_capacity(depth + 1);
        xs.push(training::gather_combine(
            super::fused_train::slice(&self.per_point),
            super::fused_train::slice(&self.centre),
            c0,
            (&p.rows_j[range.clone()], &p.rows_i[range.clone()]),
            -1.0,
            Act::None,
        ));
        for l in 1..=depth {
            let (prev, layer) = (&self.layers[l - 1], &self.layers[l]);
            let h = kernels::bn_apply(&xs[l - 1], prev.c, &frames[l - 1], prev.relu);
            let w = layer.w.as_deref().unwrap_or_default();
            xs.push(kernels::matmul(
                &h,
                w,
                range.len(),
                layer.c_in,
                layer.c,
                None,
                Act::None,
            ));
        }
        xs
    }
}

/// The chain's forward in windows of `window` pairs: the frames and the max over slots.
pub(super) fn forward_windowed(s: &ChainState, window: usize) -> WindowedForward {
    assert!(
        window.is_multiple_of(REDUCTION_ALIGN),
        "chain windows must be whole reduction blocks"
    );
    let n = s.layers.len();
    let mut frames = Vec::with_capacity(n);
    for (l, layer) in s.layers.iter().enumerate() {
        let mut sums = vec![0.0f64; 2 * layer.c];
        for range in windows(s.pairs.len(), window) {
            let x = s.inputs_in(&frames, &range, l).pop().unwrap_or_default();
            kernels::add_moments(&mut sums, &x, layer.c, Some(s.rows_in(&range)));
        }
        frames.push(kernels::frame_from_sums(
            &sums,
            layer.c,
            s.total as f64,
            &layer.gamma,
            &layer.beta,
            layer.eps,
        ));
    }
    let last = &s.layers[n - 1];
    let mut max = vec![f32::NEG_INFINITY; s.pairs.inverse_i.rows() * last.c];
    for range in windows(s.pairs.len(), window) {
        let x = s.inputs_in(&frames, &range, n - 1).pop().unwrap_or_default();
        let h = kernels::bn_apply(&x, last.c, &frames[n - 1], last.relu);
        range_max_window(&h, last.c, &s.pairs.inverse_i, range.start, &mut max);
    }
    WindowedForward { window, frames, max }
}

/// The chain's gradients from the output gradient `gy`, in windows (see the module notes):
/// pass `p` (the last layer first, then down to the first, then the inputs' pass) adds layer
/// `p`'s sums `(Σ g, Σ g·x̂)` and layer `p + 1`'s weight gradient.
pub(super) fn gradients_windowed(s: &ChainState, fwd: &WindowedForward, gy: &[f32], want_inputs: bool) -> ChainGrads {
    let (pairs, n) = (&s.pairs, s.layers.len());
    let (c0, c_last) = (s.layers[0].c, s.layers[n - 1].c);
    let offsets = s.packed_offsets();
    let mut dparams = vec![0.0f32; s.packed_len()];
    let mut sums: Vec<(Vec<f32>, Vec<f32>)> = vec![(Vec::new(), Vec::new()); n];
    let mut scatter = want_inputs.then(|| {
        (
            RowScatter::new(&pairs.inverse_j, c0),
            RowScatter::new(&pairs.inverse_i, c0),
        )
    });
    // p = n − 1, …, 0: layer p's sums; p = −1 (None): the inputs.
    for p in (0..n).rev().map(Some).chain(std::iter::once(None)) {
        if p.is_none() && scatter.is_none() {
            break; // the inputs' pass, with no input wanting a gradient
        }
        let above = p.map_or(0, |p| p + 1); // layers whose backward runs in this pass: above..n
        let mut acc = p.map(|p| vec![0.0f64; 2 * s.layers[p].c]);
        let mut dw = s
            .layers
            .get(above)
            .and_then(|l| l.w.as_ref())
            .map(|_| vec![0.0f32; s.layers[above].c_in * s.layers[above].c]);
        let mut found = vec![0u8; pairs.inverse_i.rows() * c_last];
        for range in windows(pairs.len(), fwd.window) {
            let xs = s.inputs_in(&fwd.frames, &range, n - 1);
            let last = kernels::bn_apply(&xs[n - 1], c_last, &fwd.frames[n - 1], s.layers[n - 1].relu);
            let mut g = range_max_backward_window(
                (gy, &fwd.max),
                &last,
                c_last,
                &pairs.inverse_i,
                range.start,
                s.max_relu,
                &mut found,
            );
            drop(last);
            for m in (above..n).rev() {
                let layer = &s.layers[m];
                let (dbeta, dgamma) = &sums[m];
                let dz = kernels::bn_input_grad(
                    &g,
                    &xs[m],
                    layer.c,
                    Some(s.rows_in(&range)),
                    &layer.gamma,
                    &fwd.frames[m],
                    layer.relu,
                    (dbeta, dgamma),
                );
                match &layer.w {
                    Some(w) => {
                        if m == above
                            && let Some(dw) = dw.as_mut()
                        {
                            let prev = &s.layers[m - 1];
                            let h = kernels::bn_apply(&xs[m - 1], prev.c, &fwd.frames[m - 1], prev.relu);
                            training::add_matmul_lhs_transposed(dw, &h, &dz, range.len(), layer.c_in, layer.c);
                        }
                        g = training::matmul_rhs_transposed(&dz, w, range.len(), layer.c, layer.c_in);
                    }
                    None => g = dz,
                }
            }
            match (p, scatter.as_mut()) {
                (Some(p), _) => {
                    let layer = &s.layers[p];
                    if let Some(acc) = acc.as_mut() {
                        kernels::add_grad_sums(acc, &g, &xs[p], layer.c, &fwd.frames[p], layer.relu);
                    }
                }
                (None, Some((sj, si))) => {
                    sj.add(&g, &pairs.inverse_j, range.start);
                    si.add(&g, &pairs.inverse_i, range.start);
                }
                (None, None) => {}
            }
        }
        if let (Some(dw), Some(layer)) = (dw, s.layers.get(above)) {
            let at = offsets[above];
            dparams[at..at + dw.len()].copy_from_slice(&dw);
            debug_assert_eq!(dw.len(), layer.c_in * layer.c);
        }
        if let (Some(p), Some(acc)) = (p, acc) {
            let c = s.layers[p].c;
            let (dbeta, dgamma) = kernels::grad_sums_f32(&acc, c);
            let at = offsets[p] + s.layers[p].w.as_ref().map_or(0, Vec::len);
            dparams[at..at + c].copy_from_slice(&dgamma);
            dparams[at + c..at + 2 * c].copy_from_slice(&dbeta);
            sums[p] = (dbeta, dgamma);
        }
    }
    let (per_point, centre) = match scatter {
        Some((sj, si)) => (Some(sj.finish(1.0)), Some(si.finish(-1.0))),
        None => (None, None),
    };
    ChainGrads {
        per_point,
        centre,
        params: dparams,
    }
}
