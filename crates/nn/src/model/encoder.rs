//! The multi-scale "set conv" encoder (SPEC §2.1 PointLocalFeature / MultiScaleEncoder).
//!
//! Tensors are channel-last and flattened over (batch, point): a cloud of B clouds × N points
//! with C channels is `[B·N, C]`; neighbour lists are global row indices `[B·N·k]`.
//!
//! The first 1×1 convolution of each scale acts on `[x_j − x_i ; f_j]`. It is computed in the
//! exactly factorised form `W·[x_j − x_i ; f_j] = (W·[x ; f])_j − (W_x·x)_i`: the
//! per-point part runs once per point and is gathered, the centre term is subtracted by
//! broadcasting. [`SetConvScale::forward_direct`] keeps the grouped formulation for tests and
//! benchmarks.

use burn::nn::{BatchNorm, Linear};
use burn::prelude::*;
use burn::tensor::activation::relu;

use super::init::Init;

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
        relu(self.bn.forward(self.linear.forward(x)))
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

    /// Factorised forward. `xyz`: `[R, 3]`, `xyz_feat`: `[R, 3 + C]` (xyz then features),
    /// `idx`: `[R·k]` global neighbour rows. Returns `[R, C_out]`.
    pub fn forward(&self, xyz: Tensor<2>, xyz_feat: Tensor<2>, idx: Tensor<1, Int>, k: usize) -> Tensor<2> {
        let [r, _] = xyz.dims();
        let w = self.first.linear.weight.val(); // [3 + C, c0]
        let [_, c0] = w.dims();
        let per_point = xyz_feat.matmul(w.clone()); // [R, c0]
        let centre = xyz.matmul(w.slice([0..3, 0..c0])); // [R, c0]
        let grouped = per_point.select(0, idx).reshape([r, k, c0]) - centre.reshape([r, 1, c0]); // [R, k, c0]
        let h = relu(self.first.bn.forward(grouped.reshape([r * k, c0]))); // [R·k, c0]
        self.tail(h, r, k)
    }

    /// Direct forward on the explicitly grouped `[x_j − x_i ; f_j]` (the official formulation).
    pub fn forward_direct(&self, xyz: Tensor<2>, feat: Tensor<2>, idx: Tensor<1, Int>, k: usize) -> Tensor<2> {
        let [r, _] = xyz.dims();
        let offsets =
            (xyz.clone().select(0, idx.clone()).reshape([r, k, 3]) - xyz.reshape([r, 1, 3])).reshape([r * k, 3]); // [R·k, 3]
        let grouped = Tensor::cat(vec![offsets, feat.select(0, idx)], 1); // [R·k, 3 + C]
        let h = self.first.forward(grouped); // [R·k, c0]
        self.tail(h, r, k)
    }

    fn tail(&self, mut h: Tensor<2>, r: usize, k: usize) -> Tensor<2> {
        for layer in &self.mlp {
            h = layer.forward(h);
        }
        let [_, c] = h.dims();
        let mut y = h.reshape([r, k, c]).max_dim(1).reshape([r, c]); // [R, c]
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

    /// `xyz`: `[R, 3]`, `feat`: `[R, C]`, one `[R·k_s]` index tensor per scale. Returns
    /// `[R, Σ C_out]`.
    pub fn forward(
        &self,
        xyz: Tensor<2>,
        feat: Tensor<2>,
        idx: &[Tensor<1, Int>],
        ks: &[usize],
        direct: bool,
    ) -> Tensor<2> {
        let xyz_feat = Tensor::cat(vec![xyz.clone(), feat.clone()], 1); // [R, 3 + C]
        let outs = self
            .scales
            .iter()
            .zip(idx.iter().zip(ks))
            .map(|(scale, (i, &k))| {
                if direct {
                    scale.forward_direct(xyz.clone(), feat.clone(), i.clone(), k)
                } else {
                    scale.forward(xyz.clone(), xyz_feat.clone(), i.clone(), k)
                }
            })
            .collect();
        Tensor::cat(outs, 1)
    }
}
