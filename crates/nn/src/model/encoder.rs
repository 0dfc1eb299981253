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

use burn::nn::{BatchNorm, Linear};
use burn::prelude::*;
use burn::tensor::activation::relu;

use super::fused::{add_bias_flex, bn_train_flex, gather_max_flex, gather_sub_flex, linear_flex};
use super::init::Init;
use crate::kernels::Act;

/// Whether `bn` normalises with batch statistics (autodiff device and training flag on), as
/// burn's `BatchNorm::forward` decides.
pub fn bn_is_training(bn: &BatchNorm, device: &Device) -> bool {
    device.is_autodiff() && bn.training.is_enabled()
}

/// Eval-mode batch norm as `x·a + b` per channel: `a = γ/√(σ² + ε)`, `b = β − μ·a`.
pub fn bn_affine(bn: &BatchNorm) -> (Tensor<1>, Tensor<1>) {
    let mean = bn.running_mean.value();
    let var = bn.running_var.value();
    let a = bn.gamma.val() / (var + bn.epsilon).sqrt();
    let b = bn.beta.val() - mean * a.clone();
    (a, b)
}

/// Training-mode batch norm of `[R, C]` with the biased batch variance, updating the running
/// statistics like burn's `BatchNorm` (momentum, detached).
pub fn bn_train(bn: &BatchNorm, x: Tensor<2>) -> Tensor<2> {
    bn_train_rows(bn, x, None, false)
}

/// Row multiplicities of a de-duplicated batch: row `u` stands for `weight[u]` identical rows of
/// a full batch of `total` rows.
#[derive(Clone, Copy, Debug)]
pub struct Rows<'a> {
    /// `[1, U]` on the device.
    pub weight: &'a Tensor<2>,
    /// The same values on the host.
    pub host: &'a std::sync::Arc<[f32]>,
    pub total: usize,
}

/// [`bn_train`] where, with `rows`, row `u` stands for `w[u]` identical rows of the full batch
/// (the statistics are those of the full batch), followed by a ReLU when `then_relu`. On burn-flex it
/// runs as one fused operation ([`super::fused`]); elsewhere composed from burn operations.
pub fn bn_train_rows(bn: &BatchNorm, x: Tensor<2>, rows: Option<Rows>, then_relu: bool) -> Tensor<2> {
    let [_, c] = x.dims();
    let host_rows = rows.map(|r| (r.host, r.total));
    let (y, mean, var) = match bn_train_flex(&x, &bn.gamma.val(), &bn.beta.val(), host_rows, bn.epsilon, then_relu) {
        Some(out) => (out.y, out.mean.reshape([1, c]), out.var.reshape([1, c])),
        None => bn_train_composed(bn, x, rows, then_relu),
    };
    let m = bn.momentum;
    let rm = bn.running_mean.value_sync();
    let rv = bn.running_var.value_sync();
    bn.running_mean
        .update((rm * (1.0 - m) + mean.detach().reshape([c]) * m).detach());
    bn.running_var
        .update((rv * (1.0 - m) + var.detach().reshape([c]) * m).detach());
    y
}

/// [`bn_train_rows`] from burn operations: `(y, mean [1, C], variance [1, C])`.
pub fn bn_train_composed(
    bn: &BatchNorm,
    x: Tensor<2>,
    rows: Option<Rows>,
    then_relu: bool,
) -> (Tensor<2>, Tensor<2>, Tensor<2>) {
    let [_, c] = x.dims();
    let mean_of = |t: Tensor<2>| match rows {
        Some(r) => r.weight.clone().matmul(t) / r.total as f32,
        None => t.mean_dim(0),
    };
    let mean = mean_of(x.clone()); // [1, C]
    let centred = x - mean.clone(); // [R, C]
    let var = mean_of(centred.clone().square()); // [1, C]
    let scale = bn.gamma.val().reshape([1, c]) / (var.clone() + bn.epsilon).sqrt(); // [1, C]
    let y = centred * scale + bn.beta.val().reshape([1, c]);
    (activate(y, Act::relu_if(then_relu)), mean, var)
}

/// `act(y + b)` per channel (one fused pass on plain flex).
fn add_bias(y: Tensor<2>, b: Tensor<1>, act: Act) -> Tensor<2> {
    if let Some(out) = add_bias_flex(&y, &b, act) {
        return out;
    }
    let [_, c] = y.dims();
    activate(y + b.reshape([1, c]), act)
}

/// `act(x·w + b)`: on plain flex the product goes straight into a fresh buffer and bias and
/// activation follow in one pass; elsewhere burn's operations.
pub fn linear(x: Tensor<2>, w: Tensor<2>, b: Option<Tensor<1>>, act: Act) -> Tensor<2> {
    if let Some(out) = linear_flex(&x, &w, b.as_ref(), act) {
        return out;
    }
    let [_, c] = w.dims();
    let y = x.matmul(w);
    let y = match b {
        Some(b) => y + b.reshape([1, c]),
        None => y,
    };
    activate(y, act)
}

/// `act(x)` with burn's operations.
pub fn activate(x: Tensor<2>, act: Act) -> Tensor<2> {
    match act {
        Act::None => x,
        Act::Relu => relu(x),
        Act::Leaky(slope) => super::cost_volume::leaky_relu(x, slope),
    }
}

/// The max over each row's `k` slots of the distinct-pair rows `h` (`[U, C]` → `[R, C]`), then
/// ReLU when `then_relu`; one fused gather + max on plain flex.
fn max_of_slots(h: Tensor<2>, g: &Grouping, r: usize, then_relu: bool) -> Tensor<2> {
    if let Some(out) = gather_max_flex(&h, g, r, then_relu) {
        return out;
    }
    activate(max_slots(h.select(0, g.pad.clone()), g.k, r), Act::relu_if(then_relu))
}

/// Batch norm of `[R, C]` in whichever mode `bn` is in.
pub fn batch_norm(bn: &BatchNorm, x: Tensor<2>) -> Tensor<2> {
    if bn_is_training(bn, &x.device()) {
        bn_train(bn, x)
    } else {
        let [_, c] = x.dims();
        let (a, b) = bn_affine(bn);
        add_bias(x * a.reshape([1, c]), b, Act::None)
    }
}

/// The rows `[B·R, C]` of a point-wise layer's input where, optionally, the columns
/// `at..at + G` hold per-cloud global features (the same for all R points of a cloud). Those are
/// kept as `[B, G]` and multiplied once per cloud: `x·W = x_local·W_local + (g·W_g)` broadcast
/// over the cloud's rows, exactly, without materialising the repeated columns.
#[derive(Clone, Debug)]
pub struct PointInput {
    /// `[B·R, C − G]`: the columns other than the global ones, in order.
    pub local: Tensor<2>,
    /// `([B, G], at)`: the global columns and their position in the full row.
    pub global: Option<(Tensor<2>, usize)>,
}

impl From<Tensor<2>> for PointInput {
    fn from(local: Tensor<2>) -> Self {
        Self { local, global: None }
    }
}

impl PointInput {
    /// Columns of the full row.
    pub fn width(&self) -> usize {
        self.local.dims()[1] + self.global.as_ref().map_or(0, |(g, _)| g.dims()[1])
    }

    /// `x·W` for `W`: `[C, D]`.
    pub fn matmul(&self, w: Tensor<2>) -> Tensor<2> {
        let Some((global, at)) = &self.global else {
            return linear(self.local.clone(), w, None, Act::None);
        };
        let [c, d] = w.dims();
        let [br, _] = self.local.dims();
        let [b, g] = global.dims();
        let at = *at;
        let rows = |a: usize, z: usize| w.clone().slice([a..z, 0..d]);
        let w_local = match (at, at + g) {
            (0, _) => rows(g, c),
            (_, end) if end == c => rows(0, at),
            (_, end) => Tensor::cat(vec![rows(0, at), rows(end, c)], 0),
        };
        let y = linear(self.local.clone(), w_local, None, Act::None); // [B·R, D]
        let yg = global.clone().matmul(rows(at, at + g)); // [B, D]
        (y.reshape([b, br / b, d]) + yg.reshape([b, 1, d])).reshape([br, d])
    }

    /// `act(x·W + b)` for `W`: `[C, D]`, `b`: `[D]`, the ReLU when `relu` (fused on plain flex
    /// when there are no global columns).
    pub fn matmul_bias(&self, w: Tensor<2>, b: Tensor<1>, relu_after: bool) -> Tensor<2> {
        let act = Act::relu_if(relu_after);
        if self.global.is_none() {
            return linear(self.local.clone(), w, Some(b), act);
        }
        add_bias(self.matmul(w), b, act)
    }

    /// The full `[B·R, C]` rows (global columns repeated), for the direct formulation.
    pub fn dense(&self) -> Tensor<2> {
        let Some((global, at)) = &self.global else {
            return self.local.clone();
        };
        let [br, cl] = self.local.dims();
        let [b, g] = global.dims();
        let rep = global.clone().reshape([b, 1, g]).repeat_dim(1, br / b).reshape([br, g]);
        let mut parts = Vec::new();
        if *at > 0 {
            parts.push(self.local.clone().slice([0..br, 0..*at]));
        }
        parts.push(rep);
        if *at < cl {
            parts.push(self.local.clone().slice([0..br, *at..cl]));
        }
        Tensor::cat(parts, 1)
    }
}

/// 1×1 conv (no bias) → batch norm → ReLU, on `[R, C]`.
#[derive(Module, Debug)]
pub struct ConvBnRelu {
    pub linear: Linear,
    pub bn: BatchNorm,
}

impl ConvBnRelu {
    pub fn new(init: &mut Init, d_in: usize, d_out: usize) -> Self {
        Self {
            linear: init.linear(d_in, d_out, false),
            bn: init.batch_norm(d_out),
        }
    }

    pub fn forward(&self, x: Tensor<2>) -> Tensor<2> {
        self.forward_rows(x, None, true)
    }

    /// Linear + batch norm, without the ReLU. In eval mode the batch norm is folded into the
    /// weight: `x·(W·diag(a)) + b`.
    pub fn forward_pre(&self, x: Tensor<2>) -> Tensor<2> {
        self.forward_rows(x, None, false)
    }

    /// [`Self::forward`] on a [`PointInput`] (global columns multiplied once per cloud).
    pub fn forward_input(&self, x: &PointInput) -> Tensor<2> {
        let w = self.linear.weight.val();
        if bn_is_training(&self.bn, &x.local.device()) {
            bn_train_rows(&self.bn, x.matmul(w), None, true)
        } else {
            let [_, c] = w.dims();
            let (a, b) = bn_affine(&self.bn);
            x.matmul_bias(w * a.reshape([1, c]), b, true)
        }
    }

    /// Linear + batch norm on de-duplicated rows (see [`bn_train_rows`]), ReLU when `relu_after`.
    pub fn forward_rows(&self, x: Tensor<2>, rows: Option<Rows>, relu_after: bool) -> Tensor<2> {
        let w = self.linear.weight.val();
        if bn_is_training(&self.bn, &x.device()) {
            bn_train_rows(&self.bn, x.matmul(w), rows, relu_after)
        } else {
            let [_, c] = w.dims();
            let (a, b) = bn_affine(&self.bn);
            linear(x, w * a.reshape([1, c]), Some(b), Act::relu_if(relu_after))
        }
    }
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
            let grouped = per_point.select(0, g.rows_j.clone()) - centre.select(0, g.rows_i.clone()); // [U, c0]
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

    fn post(&self, mut y: Tensor<2>) -> Tensor<2> {
        for layer in &self.mlp2 {
            y = layer.forward(y);
        }
        y
    }
}

/// One scale's neighbour lists for a batch of clouds of `R` points in total, on the device.
#[derive(Clone, Debug)]
pub struct Grouping {
    /// Neighbours per centre.
    pub k: usize,
    /// `[k·R]` slot-major neighbour rows (entry `s·R + i` is the `s`-th neighbour of row `i`).
    pub slots: Tensor<1, Int>,
    /// `[U]` the neighbour row of each distinct (centre, neighbour) pair.
    pub rows_j: Tensor<1, Int>,
    /// `[U]` the centre row of each pair.
    pub rows_i: Tensor<1, Int>,
    /// `[1, U]` how many of the `k` slots each pair fills.
    pub weight: Tensor<2>,
    /// The same multiplicities on the host.
    pub weight_host: std::sync::Arc<[f32]>,
    /// `rows_j`, `rows_i` and `pad` on the host, for the fused inference kernels.
    pub host: std::sync::Arc<HostGrouping>,
    /// `[k·R]` slot-major: the pair (row of `U`) each slot holds.
    pub pad: Tensor<1, Int>,
}

impl Grouping {
    /// From query-major lists `[R·k]` (row `i`'s k neighbours together).
    pub fn new(query_major: &[u32], k: usize, device: &Device) -> Self {
        let r = query_major.len().checked_div(k).unwrap_or(0);
        let mut slots = vec![0i64; r * k];
        let mut pad = vec![0i64; r * k];
        let (mut rows_j, mut rows_i, mut weight) = (Vec::new(), Vec::new(), Vec::new());
        // first[i·k + s]: the pair of slot (i, s), or the slot that first held the same row.
        let mut pair_of = vec![usize::MAX; r * k];
        // Pairs in slot-major order of first occurrence.
        for s in 0..k {
            for i in 0..r {
                let list = &query_major[i * k..(i + 1) * k];
                let j = list[s];
                slots[s * r + i] = i64::from(j);
                let pair = match list[..s].iter().position(|&p| p == j) {
                    Some(t) => pair_of[i * k + t],
                    None => {
                        rows_j.push(i64::from(j));
                        rows_i.push(i as i64);
                        weight.push(0.0f32);
                        rows_j.len() - 1
                    }
                };
                pair_of[i * k + s] = pair;
                weight[pair] += 1.0;
                pad[s * r + i] = pair as i64;
            }
        }
        let u = rows_j.len();
        let host = |v: &[i64]| v.iter().map(|&i| i as u32).collect::<Vec<u32>>();
        let host = std::sync::Arc::new(HostGrouping {
            rows_j: host(&rows_j),
            rows_i: host(&rows_i),
            pad: host(&pad),
        });
        let int = |v: Vec<i64>| {
            let n = v.len();
            Tensor::<1, Int>::from_data(TensorData::new(v, [n]), device)
        };
        Self {
            k,
            slots: int(slots),
            rows_j: int(rows_j),
            rows_i: int(rows_i),
            weight: Tensor::from_data(TensorData::new(weight.clone(), [1, u]), device),
            weight_host: weight.into(),
            host,
            pad: int(pad),
        }
    }

    /// Distinct (centre, neighbour) pairs.
    pub fn pairs(&self) -> usize {
        self.rows_j.dims()[0]
    }
}

/// [`Grouping`]'s index lists on the host (row numbers fit in `u32`: a batch has at most a few
/// hundred thousand rows).
#[derive(Debug, Default)]
pub struct HostGrouping {
    pub rows_j: Vec<u32>,
    pub rows_i: Vec<u32>,
    pub pad: Vec<u32>,
}

/// Max over the leading axis of a slot-major `[k·R, C]` tensor → `[R, C]`.
///
/// Without autodiff it halves the slot axis with element-wise maxima (contiguous halves; 2–4×
/// faster than burn-flex's `max_dim`, which reduces a leading axis one element at a time); with
/// autodiff it uses `max_dim`, whose backward is cheaper than that of `max_pair`.
pub fn max_slots(h: Tensor<2>, k: usize, r: usize) -> Tensor<2> {
    let [_, c] = h.dims();
    let rc = r * c;
    let mut x = h.reshape([k, rc]);
    if x.device().is_autodiff() {
        return x.max_dim(0).reshape([r, c]);
    }
    let mut k = k;
    while k > 1 {
        let half = k / 2;
        let mut m = x
            .clone()
            .slice([0..half, 0..rc])
            .max_pair(x.clone().slice([half..2 * half, 0..rc]));
        if k % 2 == 1 {
            // The odd slot joins every row (max is idempotent).
            m = m.max_pair(x.clone().slice([k - 1..k, 0..rc]));
        }
        x = m;
        k = half;
    }
    x.reshape([r, c])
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
