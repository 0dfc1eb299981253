//! The set conv's grouped chain as one autodiff operation that saves only its inputs and
//! recomputes the chain in the backward pass (activation checkpointing, issue "dense clouds").
//!
//! In training the chain is gather − centre → batch norm + ReLU → (product, batch norm [+ ReLU])*
//! → max over slots [+ ReLU], on `[U, C]` tensors of up to k·B·N rows. Composed from the
//! operations of `model::fused_train`, every step saves its input or output for the backward:
//! about six `[U, C]` tensors a scale, the bulk of a training step's memory on dense clouds
//! (0.16 MB a point for the small network, so 10 GiB at B = 16, N = 4096). Here the forward keeps
//! only the two `[R, c₀]` inputs, and the backward reruns the chain to get back the batch norms'
//! inputs, one scale at a time.
//!
//! The recomputation runs the same kernels on the same values as the forward, and the backward
//! calls the same kernels the composed operations' backwards call, in the same order, so outputs
//! and gradients are bit-identical to the composed chain (tested in `model::tests`). It costs one
//! more forward of the chain; [`recompute_pays`] turns it on only where a scale's saved
//! activations would be large. Where even one of the chain's `[U, C]` tensors would be large
//! ([`windows_pay`]), the recomputed chain runs in windows of pairs (`model::windowed_chain`),
//! the same bits again.

use std::sync::Arc;

use burn::backend::Flex;
use burn::backend::autodiff::checkpoint::base::Checkpointer;
use burn::backend::autodiff::grads::Gradients;
use burn::backend::autodiff::ops::{Backward, Ops};
use burn::nn::BatchNorm;
use burn::prelude::*;

use super::chain_state::{ChainGrads, ChainState, LayerParams};
use super::fused::{contiguous_f32, flex};
use super::fused_train::{autodiff_parts, record, slice};
use super::grouping::Grouping;
use super::layers::{ConvBnRelu, update_running_statistics};
pub use super::windowed_chain::{WINDOW_ABOVE_BYTES, WINDOW_PAIRS, windows_pay};
use super::windowed_chain::{forward_windowed, gradients_windowed};
use crate::kernels::training;
use crate::kernels::{self, Act, BnFrame};

/// Above this many bytes of saved activations in one scale's chain, the chain is recomputed in
/// the backward pass instead. At batch 16 × 256 points no scale reaches it (the largest chain,
/// the paper network's second encoder at k = 32, saves about 830 MiB; recomputing it cost 12 %
/// of the step for 12 % of its memory), so training at the paper's and the study's sizes keeps
/// its speed; the small network at B = 16, N = 4096 recomputes both encoders' k = 32 chains and
/// the second encoder's k = 16.
pub const RECOMPUTE_ABOVE_BYTES: usize = 900 << 20;

/// The environment variable that overrides [`recompute_pays`] and [`windows_pay`] for every
/// scale and the cost volume: `always` (recompute every chain, in windows by size), `never`
/// (compose everything), `windows` (every chain and the cost volume in windows) or `auto` (the
/// default, by size). Outputs are the same bits every way; it is there to measure the time and
/// memory of each choice.
pub const RECOMPUTE_ENV: &str = "CMFLOW_RECOMPUTE";

/// Whether the chain of a scale with `pairs` distinct pairs and layer widths `widths` would save
/// more than [`RECOMPUTE_ABOVE_BYTES`] (about two `[U, C]` tensors a layer) when composed.
pub fn recompute_pays(pairs: usize, widths: &[usize]) -> bool {
    let floats = pairs.saturating_mul(2 * widths.iter().sum::<usize>());
    floats.saturating_mul(4) > RECOMPUTE_ABOVE_BYTES
}

/// Whether a training-mode scale recomputes its grouped chain in the backward pass instead of
/// saving its activations, and whether it then runs in windows of pairs
/// (`model::windowed_chain`); the results are the same bits every way.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Recompute {
    /// Where the chain's saved activations would exceed [`RECOMPUTE_ABOVE_BYTES`], in windows
    /// where one of its tensors would exceed [`WINDOW_ABOVE_BYTES`], unless [`RECOMPUTE_ENV`]
    /// says otherwise.
    Auto,
    /// Every chain, in windows where [`WINDOW_ABOVE_BYTES`] says so.
    Always,
    Never,
    /// Every chain, in windows of this many pairs (a multiple of
    /// `kernels::training::REDUCTION_ALIGN`, 2048); `windows` in [`RECOMPUTE_ENV`] is
    /// [`WINDOW_PAIRS`].
    InWindows(usize),
}

impl Recompute {
    /// `always`, `never`, `windows` or `auto` (any case; empty is `auto`).
    pub fn parse(value: &str) -> Option<Self> {
        match value.trim().to_ascii_lowercase().as_str() {
            "always" => Some(Self::Always),
            "never" => Some(Self::Never),
            "windows" => Some(Self::InWindows(WINDOW_PAIRS)),
            "auto" | "" => Some(Self::Auto),
            _ => None,
        }
    }

    /// `Auto` replaced by [`RECOMPUTE_ENV`]'s choice.
    pub fn resolved(self) -> Self {
        match self {
            Self::Auto => environment_choice(),
            chosen => chosen,
        }
    }

    /// Whether a chain of `pairs` distinct pairs and layer widths `widths` is recomputed.
    pub fn decide(self, pairs: usize, widths: &[usize]) -> bool {
        self.plan(pairs, widths).is_some()
    }

    /// `None` when the chain saves its activations, else `Some(window)`: recomputed, in
    /// windows of that many pairs when `window` is set.
    pub fn plan(self, pairs: usize, widths: &[usize]) -> Option<Option<usize>> {
        let by_size = || windows_pay(pairs, widths).then_some(WINDOW_PAIRS);
        match self {
            Self::Always => Some(by_size()),
            Self::Never => None,
            Self::InWindows(window) => Some(Some(window)),
            Self::Auto => match environment_choice() {
                Self::Auto => recompute_pays(pairs, widths).then(by_size),
                forced => forced.plan(pairs, widths),
            },
        }
    }
}

/// Says once per process that training runs some operations in windows of rows (slower, the
/// same results), and how to turn it off.
pub(super) fn note_windows() {
    static NOTED: std::sync::Once = std::sync::Once::new();
    NOTED.call_once(|| {
        tracing::info!(
            "large clouds: the largest set-conv chains and cost-volume sums run in windows of {WINDOW_PAIRS} rows \
             to bound memory (the same results, more time; {RECOMPUTE_ENV}=never turns it off)"
        );
    });
}

/// [`RECOMPUTE_ENV`]'s choice, read once; an unknown value is logged and ignored.
fn environment_choice() -> Recompute {
    static CHOICE: std::sync::OnceLock<Recompute> = std::sync::OnceLock::new();
    *CHOICE.get_or_init(|| {
        let Ok(value) = std::env::var(RECOMPUTE_ENV) else {
            return Recompute::Auto;
        };
        match Recompute::parse(&value) {
            Some(choice) => {
                tracing::info!("{RECOMPUTE_ENV}={value}: grouped chains recomputed: {choice:?}");
                choice
            }
            None => {
                tracing::warn!("{RECOMPUTE_ENV}={value:?} is not always, never, windows or auto; recomputing by size");
                Recompute::Auto
            }
        }
    })
}

/// One run of the chain's forward.
struct ChainPass {
    frames: Vec<BnFrame>,
    /// Every batch norm's input, when kept for the backward (else empty).
    bn_inputs: Vec<Vec<f32>>,
    /// The last batch norm's output (the max's input), when kept.
    last: Vec<f32>,
    /// The max over slots, before its ReLU.
    max: Vec<f32>,
}

/// The chain's forward on the host, the same kernels as the composed operations; with `keep`
/// the intermediates the backward needs are kept, otherwise each is dropped when used.
fn run_chain(s: &ChainState, keep: bool) -> ChainPass {
    let (pairs, rows) = (&s.pairs, s.rows());
    let c0 = s.layers[0].c;
    let mut x = training::gather_combine(
        slice(&s.per_point),
        slice(&s.centre),
        c0,
        (&pairs.rows_j, &pairs.rows_i),
        -1.0,
        Act::None,
    );
    let (mut frames, mut bn_inputs) = (Vec::new(), Vec::new());
    let mut h = Vec::new();
    for (l, layer) in s.layers.iter().enumerate() {
        if l > 0 {
            let w = layer.w.as_deref().unwrap_or_default();
            x = kernels::matmul(&h, w, pairs.len(), layer.c_in, layer.c, None, Act::None);
        }
        let frame = kernels::bn_frame(&x, layer.c, Some(rows), &layer.gamma, &layer.beta, layer.eps);
        h = kernels::bn_apply(&x, layer.c, &frame, layer.relu);
        frames.push(frame);
        if keep {
            bn_inputs.push(std::mem::take(&mut x));
        }
    }
    let c_last = s.layers.last().map_or(c0, |l| l.c);
    let max = training::range_max(&h, c_last, &pairs.inverse_i);
    ChainPass {
        frames,
        bn_inputs,
        last: if keep { h } else { Vec::new() },
        max,
    }
}

#[derive(Debug)]
struct ChainBackward;

impl Backward<Flex, 3> for ChainBackward {
    type State = ChainState;

    fn backward(self, ops: Ops<Self::State, 3>, grads: &mut Gradients, _checkpointer: &mut Checkpointer) {
        let s = ops.state;
        let gy = contiguous_f32(grads.consume::<Flex>(&ops.node));
        let [pp, pq, pparams] = ops.parents;
        let want_inputs = pp.is_some() || pq.is_some();
        let ChainGrads {
            per_point: dp,
            centre: dq,
            params: dparams,
        } = match &s.windowed {
            Some(fwd) => gradients_windowed(&s, fwd, slice(&gy), want_inputs),
            None => chain_gradients(&s, slice(&gy), want_inputs),
        };
        let c0 = s.layers[0].c;
        if let (Some(node), Some(dp)) = (pp, dp) {
            grads.register::<Flex>(node.id, flex(dp, vec![s.pairs.inverse_j.rows(), c0]));
        }
        if let (Some(node), Some(dq)) = (pq, dq) {
            grads.register::<Flex>(node.id, flex(dq, vec![s.pairs.inverse_i.rows(), c0]));
        }
        if let Some(node) = pparams {
            let n = dparams.len();
            grads.register::<Flex>(node.id, flex(dparams, vec![n]));
        }
    }
}

/// The gradients from the output gradient `gy`: the chain is run again, then each step's
/// backward in reverse, as the composed operations do it.
fn chain_gradients(s: &ChainState, gy: &[f32], want_inputs: bool) -> ChainGrads {
    let ChainPass {
        frames,
        mut bn_inputs,
        last,
        max,
    } = run_chain(s, true);
    let (pairs, rows) = (&s.pairs, s.rows());
    let n = s.layers.len();
    let mut g = training::range_max_backward(gy, &max, &last, s.layers[n - 1].c, &pairs.inverse_i, s.max_relu);
    drop(last);
    let offsets = s.packed_offsets();
    let mut dparams = vec![0.0f32; s.packed_len()];
    for l in (0..n).rev() {
        let layer = &s.layers[l];
        let x = bn_inputs.pop().unwrap_or_default();
        let (dz, dgamma, dbeta) =
            kernels::bn_backward(&g, &x, layer.c, Some(rows), &layer.gamma, &frames[l], layer.relu);
        drop(x);
        let mut at = offsets[l];
        if let Some(w) = &layer.w {
            // The product's input is the previous batch norm's output, recomputed from its input.
            let prev = &s.layers[l - 1];
            let h = kernels::bn_apply(&bn_inputs[l - 1], prev.c, &frames[l - 1], prev.relu);
            let dw = training::matmul_lhs_transposed(&h, &dz, pairs.len(), layer.c_in, layer.c);
            drop(h);
            dparams[at..at + dw.len()].copy_from_slice(&dw);
            at += dw.len();
            g = training::matmul_rhs_transposed(&dz, w, pairs.len(), layer.c, layer.c_in);
        } else {
            g = dz;
        }
        dparams[at..at + layer.c].copy_from_slice(&dgamma);
        dparams[at + layer.c..at + 2 * layer.c].copy_from_slice(&dbeta);
    }
    let c0 = s.layers[0].c;
    ChainGrads {
        per_point: want_inputs.then(|| training::scatter_rows(&g, c0, &pairs.inverse_j, 1.0)),
        centre: want_inputs.then(|| training::scatter_rows(&g, c0, &pairs.inverse_i, -1.0)),
        params: dparams,
    }
}

fn host_values(t: Tensor<1>) -> Vec<f32> {
    t.into_data().try_to_vec::<f32>().unwrap_or_default()
}

/// The training-mode grouped chain of a set conv scale — `first_bn` on the gather
/// `per_point[j] − centre[i]` of grouping `g`'s pairs with ReLU, then the layers `mlp`, then
/// the max over each of the `r` centres' slots (ReLU after it when `mlp` is not empty) — as one
/// autodiff operation recomputed in the backward pass, in windows of `window` pairs when set;
/// the batch norms' running statistics are updated as the composed chain updates them. `None`
/// off the autodiff flex backend or for tensors of another type, and the caller composes the
/// chain.
pub(crate) fn grouped_chain_recomputed(
    first_bn: &BatchNorm,
    mlp: &[ConvBnRelu],
    per_point: &Tensor<2>,
    centre: &Tensor<2>,
    g: &Grouping,
    (r, window): (usize, Option<usize>),
) -> Option<Tensor<2>> {
    let pairs = &g.host.pairs;
    let ranges = &pairs.inverse_i;
    let contiguous = ranges.members.iter().enumerate().all(|(p, &m)| m as usize == p);
    let ([rp, c0], [rq, cq]) = (per_point.dims(), centre.dims());
    if c0 != cq || pairs.inverse_j.rows() != rp || rq != r || ranges.rows() != r || !contiguous || pairs.is_empty() {
        return None;
    }
    let pa = autodiff_parts!(per_point);
    let qa = autodiff_parts!(centre);
    let bns: Vec<&BatchNorm> = std::iter::once(first_bn).chain(mlp.iter().map(|l| &l.bn)).collect();
    let mut packed_parts = Vec::new();
    let mut layers = Vec::new();
    let mut c_in = c0;
    for (l, bn) in bns.iter().enumerate() {
        let w = (l > 0).then(|| mlp[l - 1].linear.weight.val());
        let c = match &w {
            Some(w) => {
                let [k, n] = w.dims();
                if k != c_in {
                    return None;
                }
                packed_parts.push(w.clone().reshape([k * n]));
                n
            }
            None => c0,
        };
        let (gamma, beta) = (bn.gamma.val(), bn.beta.val());
        packed_parts.push(gamma.clone());
        packed_parts.push(beta.clone());
        layers.push(LayerParams {
            w: w.map(|w| host_values(w.reshape([c_in * c]))),
            c_in,
            c,
            gamma: host_values(gamma),
            beta: host_values(beta),
            eps: bn.epsilon,
            relu: l + 1 < bns.len() || bns.len() == 1,
        });
        c_in = c;
    }
    let packed = Tensor::cat(packed_parts, 0);
    let params = autodiff_parts!(packed);
    let mut state = ChainState {
        per_point: contiguous_f32(pa.primitive().clone()),
        centre: contiguous_f32(qa.primitive().clone()),
        pairs: Arc::clone(pairs),
        weights: Arc::clone(&g.weight_host),
        total: g.k * r,
        layers,
        max_relu: bns.len() > 1,
        windowed: None,
    };
    let (frames, max) = match window {
        Some(window) => {
            note_windows();
            let fwd = forward_windowed(&state, window);
            let out = (fwd.frames.clone(), fwd.max.clone());
            state.windowed = Some(fwd);
            out
        }
        None => {
            let pass = run_chain(&state, false);
            (pass.frames, pass.max)
        }
    };
    let device = per_point.device();
    for (bn, frame) in bns.iter().zip(&frames) {
        let c = frame.mean.len();
        let stat = |v: &[f32]| Tensor::<2>::from_data(TensorData::new(v.to_vec(), [1, c]), &device);
        update_running_statistics(bn, stat(&frame.mean), stat(&frame.var));
    }
    let y = if state.max_relu {
        max.iter().map(|&v| v.max(0.0)).collect()
    } else {
        max
    };
    let c_last = state.layers.last().map_or(c0, |l| l.c);
    let y = flex(y, vec![r, c_last]);
    Some(record(ChainBackward, [pa.node(), qa.node(), params.node()], y, |_| {
        state
    }))
}
