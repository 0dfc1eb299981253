//! burn-flex glue for the parallel kernels of [`crate::kernels`]: training-mode batch norm
//! (+ ReLU) as one autodiff operation with its own backward, and, without autodiff, the set
//! conv's fused gathers and products with bias and activation.
//!
//! burn composes batch norm from about five element-wise operations forward and a dozen
//! backward, each a single-threaded pass over a `[rows, C]` tensor of up to ~250k × 512 values;
//! that was about 40 % of a paper-size training step. Here it is two parallel passes each way.
//! Tensors on any other backend (wgpu), on the wrong side of autodiff or of another float type
//! give `None`, and the caller uses the composed burn operations, which compute the same
//! function.

use burn::backend::autodiff::checkpoint::base::Checkpointer;
use burn::backend::autodiff::grads::Gradients;
use burn::backend::autodiff::ops::{Backward, Ops, OpsKind};
use burn::backend::flex::FlexTensor;
use burn::backend::{Autodiff, DispatchDevice, Flex};
use std::sync::Arc;

use burn::prelude::*;
use burn::tensor::DType;

use super::grouping::Grouping;
use crate::kernels::{self, Act, BnFrame, RowWeights};

type Ad = Autodiff<Flex>;

/// The batch norm's output and its batch statistics (`[C]` mean, biased variance), the latter
/// plain values for the running-statistics update.
pub struct BnOutput {
    pub y: Tensor<2>,
    pub mean: Tensor<1>,
    pub var: Tensor<1>,
}

/// Row multiplicities owned by the backward state.
#[derive(Clone, Debug)]
struct OwnedRows {
    weights: Arc<[f32]>,
    total: usize,
}

impl OwnedRows {
    fn view(&self) -> RowWeights<'_> {
        RowWeights {
            weights: &self.weights,
            total: self.total,
        }
    }
}

#[derive(Clone, Debug)]
struct BnState {
    x: FlexTensor,
    c: usize,
    rows: Option<OwnedRows>,
    gamma: Vec<f32>,
    frame: BnFrame,
    relu: bool,
}

#[derive(Debug)]
struct BnReluBackward;

impl Backward<Flex, 3> for BnReluBackward {
    type State = BnState;

    fn backward(self, ops: Ops<Self::State, 3>, grads: &mut Gradients, _checkpointer: &mut Checkpointer) {
        let s = ops.state;
        let gy = contiguous_f32(grads.consume::<Flex>(&ops.node));
        let x = s.x.as_slice::<f32>().unwrap_or_default();
        let gyv = gy.as_slice::<f32>().unwrap_or_default();
        let (dx, dgamma, dbeta) = kernels::bn_backward(
            gyv,
            x,
            s.c,
            s.rows.as_ref().map(OwnedRows::view),
            &s.gamma,
            &s.frame,
            s.relu,
        );
        let [px, pg, pb] = ops.parents;
        let rows = x.len() / s.c.max(1);
        if let Some(node) = px {
            grads.register::<Flex>(node.id, flex(dx, vec![rows, s.c]));
        }
        if let Some(node) = pg {
            grads.register::<Flex>(node.id, flex(dgamma, vec![s.c]));
        }
        if let Some(node) = pb {
            grads.register::<Flex>(node.id, flex(dbeta, vec![s.c]));
        }
    }
}

pub(super) fn flex(values: Vec<f32>, shape: Vec<usize>) -> FlexTensor {
    FlexTensor::from_data(TensorData::new(values, shape))
}

pub(super) fn contiguous_f32(t: FlexTensor) -> FlexTensor {
    if t.as_slice::<f32>().is_some() {
        t
    } else {
        t.to_contiguous()
    }
}

fn values(t: &FlexTensor) -> Vec<f32> {
    contiguous_f32(t.clone()).as_slice::<f32>().unwrap_or_default().to_vec()
}

/// Training-mode batch norm of `x` (`[U, C]`; with `rows = (w, n)` row `u` stands for `w[u]`
/// identical rows of a batch of `n`) with `gamma`, `beta`, `eps`, then ReLU when `relu`; `None`
/// unless all three tensors are f32 on the autodiff flex backend.
pub fn bn_train_flex(
    x: &Tensor<2>,
    gamma: &Tensor<1>,
    beta: &Tensor<1>,
    rows: Option<(&Arc<[f32]>, usize)>,
    eps: f64,
    relu: bool,
) -> Option<BnOutput> {
    let rows = rows.map(|(weights, total)| OwnedRows {
        weights: Arc::clone(weights),
        total,
    });
    if [x.dtype(), gamma.dtype(), beta.dtype()]
        .iter()
        .any(|d| *d != DType::F32)
    {
        return None;
    }
    let xa = x.clone().try_into_primitive::<Ad>().ok()?;
    let ga = gamma.clone().try_into_primitive::<Ad>().ok()?;
    let ba = beta.clone().try_into_primitive::<Ad>().ok()?;
    let [u, c] = x.dims();
    if rows.as_ref().is_some_and(|r| r.weights.len() != u) {
        return None;
    }
    let xt = contiguous_f32(xa.primitive().clone());
    let gamma_v = values(ga.primitive());
    let beta_v = values(ba.primitive());
    let xv = xt.as_slice::<f32>()?;
    let frame = kernels::bn_frame(xv, c, rows.as_ref().map(OwnedRows::view), &gamma_v, &beta_v, eps);
    let y = flex(kernels::bn_apply(xv, c, &frame, relu), vec![u, c]);
    let device = x.device();
    let mean = Tensor::<1>::from_data(TensorData::new(frame.mean.clone(), [c]), &device);
    let var = Tensor::<1>::from_data(TensorData::new(frame.var.clone(), [c]), &device);
    let out = match BnReluBackward
        .prepare::<burn::backend::autodiff::checkpoint::strategy::NoCheckpointing>([xa.node(), ga.node(), ba.node()])
        .compute_bound()
        .stateful()
    {
        OpsKind::Tracked(prep) => {
            let state = BnState {
                x: xt,
                c,
                rows,
                gamma: gamma_v,
                frame,
                relu,
            };
            prep.finish(state, y)
        }
        OpsKind::UnTracked(prep) => prep.finish(y),
    };
    Some(BnOutput {
        y: Tensor::from_primitive::<Ad>(out),
        mean,
        var,
    })
}

/// The tensor's f32 values when it lives on the plain (no autodiff) flex backend.
fn plain_flex(t: &Tensor<2>) -> Option<FlexTensor> {
    if t.dtype() != DType::F32 || !matches!(t.device().as_dispatch(), DispatchDevice::Flex(_)) {
        return None;
    }
    t.clone().try_into_primitive::<Flex>().ok().map(contiguous_f32)
}

fn plain_tensor(values: Vec<f32>, shape: [usize; 2]) -> Tensor<2> {
    Tensor::from_primitive::<Flex>(flex(values, shape.to_vec()))
}

/// `p.select(0, rows_j) − q.select(0, rows_i)` (then ReLU) in one pass, at inference.
pub fn gather_sub_flex(p: &Tensor<2>, q: &Tensor<2>, g: &Grouping, relu: bool) -> Option<Tensor<2>> {
    let [rp, c] = p.dims();
    let [rq, cq] = q.dims();
    let h = &g.host;
    let in_range = |idx: &[u32], rows: usize| idx.iter().all(|&i| (i as usize) < rows);
    if c != cq || !in_range(&h.pairs.rows_j, rp) || !in_range(&h.pairs.rows_i, rq) {
        return None;
    }
    let (pv, qv) = (plain_flex(p)?, plain_flex(q)?);
    let out = kernels::gather_sub(
        pv.as_slice()?,
        qv.as_slice()?,
        c,
        &h.pairs.rows_j,
        &h.pairs.rows_i,
        relu,
    );
    Some(plain_tensor(out, [h.pairs.rows_j.len(), c]))
}

/// `max over slots of x.select(0, pad)` (then ReLU) for `r` rows in one pass, at inference.
pub fn gather_max_flex(x: &Tensor<2>, g: &Grouping, r: usize, relu: bool) -> Option<Tensor<2>> {
    let [rows, c] = x.dims();
    let pad = &g.host.pad;
    if pad.len() != g.k * r || pad.iter().any(|&i| i as usize >= rows) {
        return None;
    }
    let xv = plain_flex(x)?;
    Some(plain_tensor(
        kernels::gather_max(xv.as_slice()?, c, pad, g.k, relu),
        [r, c],
    ))
}

/// `act(y + b)` in one pass, at inference.
pub fn add_bias_flex(y: &Tensor<2>, b: &Tensor<1>, act: Act) -> Option<Tensor<2>> {
    let [rows, c] = y.dims();
    if b.dims() != [c] {
        return None;
    }
    let (yv, bv) = (plain_flex(y)?, plain_flex(&b.clone().reshape([1, c]))?);
    Some(plain_tensor(
        kernels::add_bias(yv.as_slice()?, c, bv.as_slice()?, act),
        [rows, c],
    ))
}

/// `act(x·w + b)` at inference: the product written once, bias and activation in one pass.
pub fn linear_flex(x: &Tensor<2>, w: &Tensor<2>, b: Option<&Tensor<1>>, act: Act) -> Option<Tensor<2>> {
    let ([m, k], [kw, n]) = (x.dims(), w.dims());
    if k != kw || b.is_some_and(|b| b.dims() != [n]) {
        return None;
    }
    let (xv, wv) = (plain_flex(x)?, plain_flex(w)?);
    let bv = match b {
        Some(b) => Some(plain_flex(&b.clone().reshape([1, n]))?),
        None => None,
    };
    let bs = match &bv {
        Some(t) => Some(t.as_slice::<f32>()?),
        None => None,
    };
    Some(plain_tensor(
        kernels::matmul(xv.as_slice()?, wv.as_slice()?, m, k, n, bs, act),
        [m, n],
    ))
}
