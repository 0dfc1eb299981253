//! The multi-scale "set conv" encoder (SPEC §2.1 PointLocalFeature / MultiScaleEncoder).
//!
//! Tensors are channel-last and flattened over (batch, point): a cloud of B clouds × N points
//! with C channels is `[B·N, C]`. Neighbour lists are global row indices in **slot-major**
//! order, `[k · B·N]` (all first neighbours, then all second neighbours, …), so that grouped
//! tensors are `[k, R, C]` and the max over neighbours reduces the leading axis.
//!
//! The first 1×1 convolution of each scale acts on `[x_j − x_i ; f_j]`. It is computed in the
//! exactly factorised form `W·[x_j − x_i ; f_j] = (W·[x ; f])_j − (W_x·x)_i`: the
//! per-point part runs once per point and is gathered, the centre term is subtracted by
//! broadcasting. The per-neighbour MLP runs once per *distinct* (centre, neighbour) pair
//! ([`Grouping`]): the ball query pads short lists with repeats of the first neighbour, whose
//! rows are identical, so they change neither the max nor — counted with their multiplicity —
//! the batch statistics. [`SetConvScale::forward_direct`] keeps the grouped formulation over
//! every slot for tests and benchmarks.
//!
//! Batch norm: in training mode it normalises with the batch statistics over all rows (the
//! same function as burn's `BatchNorm`, computed with row reductions instead of transposed
//! copies); otherwise (running statistics) it is an affine map folded into the preceding
//! weights.

use burn::prelude::*;
use burn::tensor::activation::relu;

use super::fused::{gather_max_flex, gather_sub_flex};
use super::fused_train::{gather_max_train_flex, gather_sub_train_flex};
use super::grouping::{Grouping, max_slots};
use super::init::Init;
use super::layers::{ConvBnRelu, PointInput, Rows, activate, bn_affine, bn_is_training, bn_train_rows};
pub use super::recompute::Recompute;
use super::recompute::grouped_chain_recomputed;
use crate::kernels::Act;

/// The max over each row's `k` slots of the distinct-pair rows `h` (`[U, C]` → `[R, C]`), then
/// ReLU when `then_relu`; one fused gather + max on plain flex.
fn max_of_slots(h: Tensor<2>, g: &Grouping, r: usize, then_relu: bool) -> Tensor<2> {
    if let Some(out) = gather_max_flex(&h, g, r, then_relu).or_else(|| gather_max_train_flex(&h, g, r, then_relu)) {
        return out;
    }
    activate(max_slots(h.select(0, g.pad.clone()), g.k, r), Act::relu_if(then_relu))
}

/// One scale: group (r, k) → MLP `mlp` → max over neighbours → MLP `mlp2`.
#[derive(Module, Debug)]
pub struct SetConvScale {
    /// The first layer on `[x_j − x_i ; f_j]`: weight `[3 + C_in, mlp[0]]`, no bias.
    pub first: ConvBnRelu,
    pub mlp: Vec<ConvBnRelu>,
    pub mlp2: Vec<ConvBnRelu>,
}

impl SetConvScale {
    pub fn new(init: &mut Init, c_in: usize, mlp: &[usize], mlp2: &[usize]) -> Self {
        let first = ConvBnRelu::new(init, 3 + c_in, mlp[0]);
        let mut rest = Vec::new();
        for w in mlp.windows(2) {
            rest.push(ConvBnRelu::new(init, w[0], w[1]));
        }
        let mut post = Vec::new();
        let mut c = mlp[mlp.len() - 1];
        for &w in mlp2 {
            post.push(ConvBnRelu::new(init, c, w));
            c = w;
        }
        Self {
            first,
            mlp: rest,
            mlp2: post,
        }
    }

    /// Output channels.
    pub fn out_channels(&self) -> usize {
        match self.mlp2.last() {
            Some(l) => l.linear.weight.shape().dims::<2>()[1],
            None => match self.mlp.last() {
                Some(l) => l.linear.weight.shape().dims::<2>()[1],
                None => self.first.linear.weight.shape().dims::<2>()[1],
            },
        }
    }

    /// Factorised forward. `xyz`: `[R, 3]`, `xyz_feat`: `[R, 3 + C]` (xyz then features; global
    /// columns may be kept apart, see [`PointInput`]),
    /// `g`: the scale's grouping. Returns `[R, C_out]`.
    ///
    /// The per-neighbour MLP runs once per *distinct* (centre, neighbour) pair: the ball query
    /// pads short lists with repeats, whose rows are identical and change neither the max nor
    /// (counted with their multiplicity) the batch statistics.
    pub fn forward(&self, xyz: Tensor<2>, xyz_feat: impl Into<PointInput>, g: &Grouping) -> Tensor<2> {
        self.forward_with(xyz, xyz_feat, g, Recompute::Auto)
    }

    /// [`Self::forward`], choosing whether training recomputes the grouped chain.
    pub fn forward_with(
        &self,
        xyz: Tensor<2>,
        xyz_feat: impl Into<PointInput>,
        g: &Grouping,
        recompute: Recompute,
    ) -> Tensor<2> {
        let xyz_feat: PointInput = xyz_feat.into();
        let [r, _] = xyz.dims();
        let w = self.first.linear.weight.val(); // [3 + C, c0]
        let [_, c0] = w.dims();
        let training = bn_is_training(&self.first.bn, &xyz.device());
        let rows = training.then_some(Rows {
            weight: &g.weight,
            host: &g.weight_host,
            total: g.k * r,
        });
        let h = if training {
            let per_point = xyz_feat.matmul(w.clone()); // [R, c0]
            let centre = xyz.matmul(w.slice([0..3, 0..c0])); // [R, c0]
            if let Some(window) = self.recompute_plan(recompute, g.pairs())
                && let Some(y) =
                    grouped_chain_recomputed(&self.first.bn, &self.mlp, &per_point, &centre, g, (r, window))
            {
                return self.post(y);
            }
            let grouped = gather_sub_train_flex(&per_point, &centre, g)
                .unwrap_or_else(|| per_point.select(0, g.rows_j.clone()) - centre.select(0, g.rows_i.clone())); // [U, c0]
            bn_train_rows(&self.first.bn, grouped, rows, true) // [U, c0]
        } else {
            // Batch norm folded: W' = W·diag(a); the shift b joins the centre term.
            let (a, b) = bn_affine(&self.first.bn);
            let w = w * a.reshape([1, c0]);
            let per_point = xyz_feat.matmul(w.clone()); // [R, c0]
            let centre = xyz.matmul(w.slice([0..3, 0..c0])) - b.reshape([1, c0]); // [R, c0]
            gather_sub_flex(&per_point, &centre, g, true)
                .unwrap_or_else(|| relu(per_point.select(0, g.rows_j.clone()) - centre.select(0, g.rows_i.clone()))) // [U, c0]
        };
        let mut h = h;
        let y = match self.mlp.split_last() {
            Some((last, rest)) => {
                for layer in rest {
                    h = layer.forward_rows(h, rows, true);
                }
                // ReLU is monotone: max_k relu(x) = relu(max_k x), on k× fewer values.
                let pre = last.forward_rows(h, rows, false); // [U, c]
                max_of_slots(pre, g, r, true)
            }
            None => max_of_slots(h, g, r, false),
        };
        self.post(y)
    }

    /// Direct forward on the explicitly grouped `[x_j − x_i ; f_j]` of every slot (the official
    /// formulation, padded repeats included).
    pub fn forward_direct(&self, xyz: Tensor<2>, feat: Tensor<2>, g: &Grouping) -> Tensor<2> {
        let [r, _] = xyz.dims();
        let (k, idx) = (g.k, g.slots.clone());
        let offsets =
            (xyz.clone().select(0, idx.clone()).reshape([k, r, 3]) - xyz.reshape([1, r, 3])).reshape([k * r, 3]); // [k·R, 3]
        let grouped = Tensor::cat(vec![offsets, feat.select(0, idx)], 1); // [k·R, 3 + C]
        let mut h = self.first.forward(grouped); // [k·R, c0]
        for layer in &self.mlp {
            h = layer.forward(h);
        }
        self.post(max_slots(h, k, r))
    }

    /// Whether the grouped chain of `pairs` distinct pairs is recomputed in the backward pass
    /// (`Some`), and in windows of how many pairs (see [`Recompute::plan`]).
    fn recompute_plan(&self, mode: Recompute, pairs: usize) -> Option<Option<usize>> {
        let widths: Vec<usize> = std::iter::once(&self.first)
            .chain(&self.mlp)
            .map(|l| l.linear.weight.shape().dims::<2>()[1])
            .collect();
        mode.plan(pairs, &widths)
    }

    fn post(&self, mut y: Tensor<2>) -> Tensor<2> {
        for layer in &self.mlp2 {
            y = layer.forward(y);
        }
        y
    }
}

/// Scales run in parallel on the same cloud and are concatenated in scale order.
#[derive(Module, Debug)]
pub struct MultiScaleEncoder {
    pub scales: Vec<SetConvScale>,
}

impl MultiScaleEncoder {
    pub fn new(init: &mut Init, n_scales: usize, c_in: usize, mlp: &[usize], mlp2: &[usize]) -> Self {
        Self {
            scales: (0..n_scales)
                .map(|_| SetConvScale::new(init, c_in, mlp, mlp2))
                .collect(),
        }
    }

    pub fn out_channels(&self) -> usize {
        self.scales.iter().map(SetConvScale::out_channels).sum()
    }

    /// `xyz`: `[R, 3]`, `feat`: `[R, C]`, one [`Grouping`] per scale. Returns `[R, Σ C_out]`.
    pub fn forward(&self, xyz: Tensor<2>, feat: impl Into<PointInput>, groups: &[Grouping], direct: bool) -> Tensor<2> {
        let feat: PointInput = feat.into();
        let xyz_feat = PointInput {
            local: Tensor::cat(vec![xyz.clone(), feat.local.clone()], 1), // [R, 3 + C − G]
            global: feat.global.clone().map(|(g, at)| (g, at + 3)),
        };
        let feat = if direct { feat.dense() } else { feat.local };
        let outs = self
            .scales
            .iter()
            .zip(groups)
            .map(|(scale, g)| {
                if direct {
                    scale.forward_direct(xyz.clone(), feat.clone(), g)
                } else {
                    scale.forward(xyz.clone(), xyz_feat.clone(), g)
                }
            })
            .collect();
        Tensor::cat(outs, 1)
    }
}
