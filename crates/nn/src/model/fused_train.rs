//! burn-flex glue for the training-mode kernels of [`crate::kernels::training`]: four autodiff
//! operations with their own backward, each replacing a chain of burn operations that run one
//! single-threaded pass each (`model::fused` has batch norm):
//! - `act(x·w + b)`: the product straight into a fresh buffer, bias and activation in one pass;
//!   backward `g' = g ⊙ act'(y)`, `dx = g'·wᵀ`, `dw = xᵀ·g'`, `db = Σ g'`;
//! - `act(p[rows_j] ± q[rows_i])` (the set conv's gather − centre, the cost volume's first
//!   layer); backward two gathers over the inverse indices;
//! - the cost volume's `Σ_s w ⊙ x` over neighbour slots, `x` gathered or not;
//! - the max over a grouping's slots (then ReLU), over each centre's contiguous pairs; the
//!   backward finds each maximum's first row again.
//!
//! Tensors on any other backend, without autodiff, or of another float type give `None`, and
//! the caller composes burn's operations, which compute the same function (tested in
//! `model::tests`).

use std::sync::Arc;

use burn::backend::autodiff::checkpoint::base::Checkpointer;
use burn::backend::autodiff::checkpoint::strategy::NoCheckpointing;
use burn::backend::autodiff::grads::Gradients;
use burn::backend::autodiff::ops::{Backward, NodeGuard, Ops, OpsKind};
use burn::backend::flex::FlexTensor;
use burn::backend::{Autodiff, Flex};
use burn::prelude::*;

use super::fused::{contiguous_f32, flex};
use super::grouping::Grouping;
use crate::kernels::training::PairIndex;
use crate::kernels::{self, Act, training};

type Ad = Autodiff<Flex>;

pub(super) fn slice(t: &FlexTensor) -> &[f32] {
    t.as_slice::<f32>().unwrap_or_default()
}

/// The autodiff flex primitive of an f32 tensor, or `return None` (another backend, dtype, or no
/// autodiff). A macro: burn does not name the primitive's type (`AutodiffTensor<Flex>`).
macro_rules! autodiff_parts {
    ($t:expr) => {{
        if $t.dtype() != burn::tensor::DType::F32 {
            return None;
        }
        $t.clone()
            .try_into_primitive::<burn::backend::Autodiff<burn::backend::Flex>>()
            .ok()?
    }};
}
pub(super) use autodiff_parts;

/// Records `y` as the output of the autodiff operation `op` on `parents`, with the backward's
/// state built only when some parent is tracked; the output as a tensor.
pub(super) fn record<const N: usize, const D: usize, B: Backward<Flex, N>>(
    op: B,
    parents: [NodeGuard; N],
    y: FlexTensor,
    state: impl FnOnce(&FlexTensor) -> B::State,
) -> Tensor<D> {
    match op.prepare::<NoCheckpointing>(parents).compute_bound().stateful() {
        OpsKind::Tracked(prep) => {
            let state = state(&y);
            Tensor::from_primitive::<Ad>(prep.finish(state, y))
        }
        OpsKind::UnTracked(prep) => Tensor::from_primitive::<Ad>(prep.finish(y)),
    }
}

// ---- act(x·w + b) -------------------------------------------------------------------------

#[derive(Clone, Debug)]
struct LinearState {
    x: FlexTensor,
    w: FlexTensor,
    /// The output, when the activation's derivative needs it.
    y: Option<FlexTensor>,
    dims: (usize, usize, usize),
    act: Act,
}

impl LinearState {
    /// `(dx, dw, g')` from the output gradient; `dx` only when `want_dx` (an input that needs
    /// no gradient, such as the network's input points, skips one product).
    fn grads(&self, gy: FlexTensor, want_dx: bool) -> (Option<Vec<f32>>, Vec<f32>, FlexTensor) {
        let (m, k, n) = self.dims;
        let gy = contiguous_f32(gy);
        let g = match &self.y {
            Some(y) => flex(training::act_backward(slice(&gy), slice(y), n, self.act), vec![m, n]),
            None => gy,
        };
        let dx = want_dx.then(|| training::matmul_rhs_transposed(slice(&g), slice(&self.w), m, n, k));
        let dw = training::matmul_lhs_transposed(slice(&self.x), slice(&g), m, k, n);
        (dx, dw, g)
    }
}

#[derive(Debug)]
struct LinearBackward;

impl Backward<Flex, 2> for LinearBackward {
    type State = LinearState;

    fn backward(self, ops: Ops<Self::State, 2>, grads: &mut Gradients, _checkpointer: &mut Checkpointer) {
        let s = ops.state;
        let [px, pw] = ops.parents;
        let (dx, dw, _) = s.grads(grads.consume::<Flex>(&ops.node), px.is_some());
        let (m, k, n) = s.dims;
        if let (Some(node), Some(dx)) = (px, dx) {
            grads.register::<Flex>(node.id, flex(dx, vec![m, k]));
        }
        if let Some(node) = pw {
            grads.register::<Flex>(node.id, flex(dw, vec![k, n]));
        }
    }
}

#[derive(Debug)]
struct LinearBiasBackward;

impl Backward<Flex, 3> for LinearBiasBackward {
    type State = LinearState;

    fn backward(self, ops: Ops<Self::State, 3>, grads: &mut Gradients, _checkpointer: &mut Checkpointer) {
        let s = ops.state;
        let [px, pw, pb] = ops.parents;
        let (dx, dw, g) = s.grads(grads.consume::<Flex>(&ops.node), px.is_some());
        let (m, k, n) = s.dims;
        if let (Some(node), Some(dx)) = (px, dx) {
            grads.register::<Flex>(node.id, flex(dx, vec![m, k]));
        }
        if let Some(node) = pw {
            grads.register::<Flex>(node.id, flex(dw, vec![k, n]));
        }
        if let Some(node) = pb {
            grads.register::<Flex>(node.id, flex(training::column_sums(slice(&g), n), vec![n]));
        }
    }
}

/// `act(x·w + b)` for `x`: `[m, k]`, `w`: `[k, n]`, `b`: `[n]`, as one autodiff operation;
/// `None` unless all are f32 on the autodiff flex backend.
pub fn linear_train_flex(x: &Tensor<2>, w: &Tensor<2>, b: Option<&Tensor<1>>, act: Act) -> Option<Tensor<2>> {
    let ([m, k], [kw, n]) = (x.dims(), w.dims());
    if k != kw || b.is_some_and(|b| b.dims() != [n]) || m * k * n == 0 {
        return None;
    }
    let xa = autodiff_parts!(x);
    let wa = autodiff_parts!(w);
    let ba = match b {
        Some(b) => Some(autodiff_parts!(b)),
        None => None,
    };
    let xt = contiguous_f32(xa.primitive().clone());
    let wt = contiguous_f32(wa.primitive().clone());
    let bt = ba.as_ref().map(|b| contiguous_f32(b.primitive().clone()));
    let y = kernels::matmul(slice(&xt), slice(&wt), m, k, n, bt.as_ref().map(slice), act);
    let y = flex(y, vec![m, n]);
    let state = |y: &FlexTensor| LinearState {
        x: xt.clone(),
        w: wt.clone(),
        y: (act != Act::None).then(|| y.clone()),
        dims: (m, k, n),
        act,
    };
    Some(match ba {
        None => record(LinearBackward, [xa.node(), wa.node()], y, state),
        Some(ba) => record(LinearBiasBackward, [xa.node(), wa.node(), ba.node()], y, state),
    })
}

// ---- act(p[rows_j] ± q[rows_i]) -----------------------------------------------------------

#[derive(Clone, Debug)]
struct GatherCombineState {
    pairs: Arc<PairIndex>,
    /// The output, when the activation's derivative needs it.
    y: Option<FlexTensor>,
    c: usize,
    sign: f32,
    act: Act,
}

#[derive(Debug)]
struct GatherCombineBackward;

impl Backward<Flex, 2> for GatherCombineBackward {
    type State = GatherCombineState;

    fn backward(self, ops: Ops<Self::State, 2>, grads: &mut Gradients, _checkpointer: &mut Checkpointer) {
        let s = ops.state;
        let gy = contiguous_f32(grads.consume::<Flex>(&ops.node));
        let activated =
            s.y.as_ref()
                .map(|y| training::act_backward(slice(&gy), slice(y), s.c, s.act));
        let g = activated.as_deref().unwrap_or_else(|| slice(&gy));
        let [pp, pq] = ops.parents;
        let pairs = &s.pairs;
        if let Some(node) = pp {
            let dp = training::scatter_rows(g, s.c, &pairs.inverse_j, 1.0);
            grads.register::<Flex>(node.id, flex(dp, vec![pairs.inverse_j.rows(), s.c]));
        }
        if let Some(node) = pq {
            let dq = training::scatter_rows(g, s.c, &pairs.inverse_i, s.sign);
            grads.register::<Flex>(node.id, flex(dq, vec![pairs.inverse_i.rows(), s.c]));
        }
    }
}

/// `act(p.select(0, rows_j) + sign · q.select(0, rows_i))` as one autodiff operation (`p` and
/// `q` `[·, C]`, with as many rows as the pairs' inverses have targets); `None` off the
/// autodiff flex backend.
pub fn gather_combine_train_flex(
    p: &Tensor<2>,
    q: &Tensor<2>,
    pairs: &Arc<PairIndex>,
    sign: f32,
    act: Act,
) -> Option<Tensor<2>> {
    let ([rp, c], [rq, cq]) = (p.dims(), q.dims());
    if c != cq || pairs.inverse_j.rows() != rp || pairs.inverse_i.rows() != rq || c == 0 {
        return None;
    }
    let pa = autodiff_parts!(p);
    let qa = autodiff_parts!(q);
    let pt = contiguous_f32(pa.primitive().clone());
    let qt = contiguous_f32(qa.primitive().clone());
    let y = training::gather_combine(slice(&pt), slice(&qt), c, (&pairs.rows_j, &pairs.rows_i), sign, act);
    let y = flex(y, vec![pairs.len(), c]);
    Some(record(GatherCombineBackward, [pa.node(), qa.node()], y, |y| {
        GatherCombineState {
            pairs: Arc::clone(pairs),
            y: (act != Act::None).then(|| y.clone()),
            c,
            sign,
            act,
        }
    }))
}

/// The set conv's `p.select(0, rows_j) − q.select(0, rows_i)` of grouping `g` (see
/// [`gather_combine_train_flex`]).
pub fn gather_sub_train_flex(p: &Tensor<2>, q: &Tensor<2>, g: &Grouping) -> Option<Tensor<2>> {
    gather_combine_train_flex(p, q, &g.host.pairs, -1.0, Act::None)
}

// ---- Σ over slots of w ⊙ x ------------------------------------------------------------------

#[derive(Clone, Debug)]
struct SlotSumState {
    w: FlexTensor,
    x: FlexTensor,
    gather: Option<Arc<PairIndex>>,
    c: usize,
    r: usize,
}

#[derive(Debug)]
struct SlotSumBackward;

impl Backward<Flex, 2> for SlotSumBackward {
    type State = SlotSumState;

    fn backward(self, ops: Ops<Self::State, 2>, grads: &mut Gradients, _checkpointer: &mut Checkpointer) {
        let s = ops.state;
        let g = contiguous_f32(grads.consume::<Flex>(&ops.node));
        let [pw, px] = ops.parents;
        let slots = slice(&s.w).len() / s.c;
        let gather = s.gather.as_ref().map(|p| p.rows_j.as_slice());
        if let Some(node) = pw {
            let dw = training::slot_weighted_sum_dw(slice(&g), slice(&s.x), s.c, s.r, slots, gather);
            grads.register::<Flex>(node.id, flex(dw, vec![slots, s.c]));
        }
        if let Some(node) = px {
            let (dx, rows) = match &s.gather {
                Some(pairs) => (
                    training::slot_weighted_sum_dx(slice(&g), slice(&s.w), s.c, s.r, &pairs.inverse_j),
                    pairs.inverse_j.rows(),
                ),
                // The identity: x has the slots' rows, dx[p] = g[p mod R] ⊙ w[p].
                None => (
                    training::slot_weighted_sum_dw(slice(&g), slice(&s.w), s.c, s.r, slots, None),
                    slots,
                ),
            };
            grads.register::<Flex>(node.id, flex(dx, vec![rows, s.c]));
        }
    }
}

/// `Σ_s w[s·R + i] ⊙ x[j(s·R + i)]` over the `k` slots of each of `r` rows (`w`: `[k·R, C]`;
/// `x` gathered by the slot list `gather`, or `[k·R, C]` itself), as one autodiff operation;
/// `None` off the autodiff flex backend.
pub fn slot_weighted_sum_train_flex(
    w: &Tensor<2>,
    x: &Tensor<2>,
    k: usize,
    r: usize,
    gather: Option<&Arc<PairIndex>>,
) -> Option<Tensor<2>> {
    let ([slots, c], [rx, cx]) = (w.dims(), x.dims());
    let rows_ok = match gather {
        Some(pairs) => pairs.len() == slots && pairs.inverse_j.rows() == rx,
        None => rx == slots,
    };
    if c != cx || slots != k * r || !rows_ok || c == 0 {
        return None;
    }
    let wa = autodiff_parts!(w);
    let xa = autodiff_parts!(x);
    let wt = contiguous_f32(wa.primitive().clone());
    let xt = contiguous_f32(xa.primitive().clone());
    let y = training::slot_weighted_sum(slice(&wt), slice(&xt), c, k, r, gather.map(|p| p.rows_j.as_slice()));
    let y = flex(y, vec![r, c]);
    Some(record(SlotSumBackward, [wa.node(), xa.node()], y, |_| SlotSumState {
        w: wt,
        x: xt,
        gather: gather.cloned(),
        c,
        r,
    }))
}

// ---- max over slots -------------------------------------------------------------------------

#[derive(Clone, Debug)]
struct GatherMaxState {
    pairs: Arc<PairIndex>,
    x: FlexTensor,
    /// The maxima before the ReLU.
    max: Arc<[f32]>,
    c: usize,
    relu: bool,
}

#[derive(Debug)]
struct GatherMaxBackward;

impl Backward<Flex, 1> for GatherMaxBackward {
    type State = GatherMaxState;

    fn backward(self, ops: Ops<Self::State, 1>, grads: &mut Gradients, _checkpointer: &mut Checkpointer) {
        let s = ops.state;
        let g = contiguous_f32(grads.consume::<Flex>(&ops.node));
        let [px] = ops.parents;
        if let Some(node) = px {
            let ranges = &s.pairs.inverse_i;
            let dx = training::range_max_backward(slice(&g), &s.max, slice(&s.x), s.c, ranges, s.relu);
            grads.register::<Flex>(node.id, flex(dx, vec![s.pairs.len(), s.c]));
        }
    }
}

/// The max over the slots of grouping `g` of the distinct-pair rows `h` (`[U, C]` → `[R, C]`),
/// then ReLU when `relu`, as one autodiff operation; `None` off the autodiff flex backend.
pub fn gather_max_train_flex(h: &Tensor<2>, g: &Grouping, r: usize, relu: bool) -> Option<Tensor<2>> {
    let [u, c] = h.dims();
    let pairs = &g.host.pairs;
    let ranges = &pairs.inverse_i;
    // The pairs must be stored centre by centre (as `Grouping::new` does).
    let contiguous = ranges.members.iter().enumerate().all(|(p, &m)| m as usize == p);
    if ranges.rows() != r || pairs.len() != u || c == 0 || !contiguous {
        return None;
    }
    let ha = autodiff_parts!(h);
    let ht = contiguous_f32(ha.primitive().clone());
    let max = training::range_max(slice(&ht), c, ranges);
    let y = if relu {
        max.iter().map(|&v| v.max(0.0)).collect()
    } else {
        max.clone()
    };
    let y = flex(y, vec![r, c]);
    Some(record(GatherMaxBackward, [ha.node()], y, |_| GatherMaxState {
        pairs: Arc::clone(pairs),
        x: ht,
        max: max.into(),
        c,
        relu,
    }))
}
