//! Point-wise layers shared by the encoder, the cost volume and the heads: batch norm in
//! training and eval mode (fused on flex), linear layers with a fused bias and activation,
//! LeakyReLU, the per-cloud global columns of [`PointInput`], and [`ConvBnRelu`].

use burn::nn::{BatchNorm, Linear};
use burn::prelude::*;
use burn::tensor::activation::relu;

use super::fused::{add_bias_flex, bn_train_flex, linear_flex};
use super::fused_train::linear_train_flex;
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
/// runs as one fused operation (`model::fused`); elsewhere composed from burn operations.
pub fn bn_train_rows(bn: &BatchNorm, x: Tensor<2>, rows: Option<Rows>, then_relu: bool) -> Tensor<2> {
    let [_, c] = x.dims();
    let host_rows = rows.map(|r| (r.host, r.total));
    let (y, mean, var) = match bn_train_flex(&x, &bn.gamma.val(), &bn.beta.val(), host_rows, bn.epsilon, then_relu) {
        Some(out) => (out.y, out.mean.reshape([1, c]), out.var.reshape([1, c])),
        None => bn_train_composed(bn, x, rows, then_relu),
    };
    update_running_statistics(bn, mean, var);
    y
}

/// burn's running-statistics update (momentum, detached) from a batch's `[1, C]` statistics.
pub(super) fn update_running_statistics(bn: &BatchNorm, mean: Tensor<2>, var: Tensor<2>) {
    let [_, c] = mean.dims();
    let m = bn.momentum;
    let rm = bn.running_mean.value_sync();
    let rv = bn.running_var.value_sync();
    bn.running_mean
        .update((rm * (1.0 - m) + mean.detach().reshape([c]) * m).detach());
    bn.running_var
        .update((rv * (1.0 - m) + var.detach().reshape([c]) * m).detach());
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
    if let Some(out) = linear_flex(&x, &w, b.as_ref(), act).or_else(|| linear_train_flex(&x, &w, b.as_ref(), act)) {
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
        Act::Leaky(slope) => leaky_relu(x, slope),
    }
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
            bn_train_rows(&self.bn, linear(x, w, None, Act::None), rows, relu_after)
        } else {
            let [_, c] = w.dims();
            let (a, b) = bn_affine(&self.bn);
            linear(x, w * a.reshape([1, c]), Some(b), Act::relu_if(relu_after))
        }
    }
}

/// LeakyReLU. With autodiff it is `relu(x) + slope·(x − relu(x))`: bit-identical to burn's
/// `max(x, slope·x)` (for x ≥ 0 the second term is exactly 0, for x < 0 the first), built from a
/// ReLU because the backward of burn-flex's `mask_where` (behind `leaky_relu`) is a slow scalar
/// loop; without autodiff burn's own op is the cheaper one.
pub fn leaky_relu(x: Tensor<2>, slope: f32) -> Tensor<2> {
    if x.device().is_autodiff() {
        let r = relu(x.clone());
        r.clone() + (x - r) * slope
    } else {
        burn::tensor::activation::leaky_relu(x, f64::from(slope))
    }
}
