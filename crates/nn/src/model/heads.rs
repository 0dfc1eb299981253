//! Point-wise heads (SPEC §2.1 FlowHead / MotionHead) and the GRU cell of CMFlow(T) (§2.5).

use burn::nn::Linear;
use burn::prelude::*;
use burn::tensor::activation::{sigmoid, tanh};

use super::init::Init;
use super::layers::{ConvBnRelu, PointInput};

/// `mlp` blocks of 1×1 conv (no bias) + BN + ReLU, then a 1×1 conv (no bias) to `c_out`.
#[derive(Module, Debug)]
pub struct Head {
    pub layers: Vec<ConvBnRelu>,
    pub out: Linear,
}

impl Head {
    pub fn new(init: &mut Init, c_in: usize, mlp: &[usize], c_out: usize) -> Self {
        let mut layers = Vec::new();
        let mut c = c_in;
        for &w in mlp {
            layers.push(ConvBnRelu::new(init, c, w));
            c = w;
        }
        Self {
            layers,
            out: init.linear(c, c_out, false),
        }
    }

    /// `[R, C_in]` → `[R, C_out]` (no activation on the output).
    pub fn forward(&self, x: impl Into<PointInput>) -> Tensor<2> {
        let x: PointInput = x.into();
        let mut layers = self.layers.iter();
        let mut h = match layers.next() {
            Some(first) => first.forward_input(&x),
            None => x.dense(),
        };
        for l in layers {
            h = l.forward(h);
        }
        self.out.forward(h)
    }
}

/// One GRU step with PyTorch's equations and gate order (r, z, n); both transforms carry a
/// bias, so the parameter count is PyTorch's `3·(2·H·H + 2·H)` for input size H.
#[derive(Module, Debug)]
pub struct GruCell {
    /// `[H_in, 3H]`
    pub input: Linear,
    /// `[H, 3H]`
    pub hidden: Linear,
}

impl GruCell {
    /// Initialised U(±1/√H) like `torch.nn.GRU`.
    pub fn new(init: &mut Init, d_in: usize, d_hidden: usize) -> Self {
        // Init::linear draws U(±1/√fan_in); for the GRU the bound is 1/√hidden for both parts.
        assert_eq!(
            d_in, d_hidden,
            "the GRU's bound 1/√H matches fan_in only when input = hidden"
        );
        Self {
            input: init.linear(d_in, 3 * d_hidden, true),
            hidden: init.linear(d_hidden, 3 * d_hidden, true),
        }
    }

    /// `x`: `[B, H_in]`, `h`: `[B, H]` → `[B, H]`.
    pub fn forward(&self, x: Tensor<2>, h: Tensor<2>) -> Tensor<2> {
        let [b, h3] = self.hidden.weight.dims();
        let hd = h3 / 3;
        let _ = b;
        let gi = self.input.forward(x); // [B, 3H]
        let gh = self.hidden.forward(h.clone()); // [B, 3H]
        let [bs, _] = gi.dims();
        let part = |t: &Tensor<2>, k: usize| t.clone().slice([0..bs, k * hd..(k + 1) * hd]);
        let r = sigmoid(part(&gi, 0) + part(&gh, 0));
        let z = sigmoid(part(&gi, 1) + part(&gh, 1));
        let n = tanh(part(&gi, 2) + r * part(&gh, 2));
        (z.clone().neg() + 1.0) * n + z * h
    }
}
