//! The PointPWC-style cost volume (SPEC §2.1 FeatureCorrelator): point-to-patch costs over the
//! k nearest pc2 points, aggregated patch-to-patch over the k nearest pc1 points, each weighted by
//! a WeightNet on the direction vectors. Channel-last `[B·N, C]` layout as in the encoder.
//!
//! The first layer on `[F1_i ; F2_j ; x2_j − x1_i]` is factorised exactly:
//! `(W₁F1 − W_x x1 + b)_i + (W₂F2 + W_x x2)_j`, so no 1027-channel tensor is built per pair.

use burn::nn::Linear;
use burn::prelude::*;
use burn::tensor::activation::{leaky_relu, relu};

use super::init::Init;

const SLOPE: f64 = 0.1;

/// 3 → hidden… → C, each a 1×1 conv with bias followed by ReLU (the last one included).
#[derive(Module, Debug)]
pub struct WeightNet {
    pub layers: Vec<Linear>,
}

impl WeightNet {
    pub fn new(init: &mut Init, hidden: &[usize], c_out: usize) -> Self {
        let mut layers = Vec::new();
        let mut c = 3;
        for &w in hidden.iter().chain(std::iter::once(&c_out)) {
            layers.push(init.linear(c, w, true));
            c = w;
        }
        Self { layers }
    }

    /// `[R, 3]` → `[R, C]`.
    pub fn forward(&self, mut x: Tensor<2>) -> Tensor<2> {
        for l in &self.layers {
            x = relu(l.forward(x));
        }
        x
    }
}

#[derive(Module, Debug)]
pub struct CostVolume {
    /// 1×1 convs with bias; the first takes `[F1 (F) ; F2 (F) ; xyz (3)]`.
    pub mlp: Vec<Linear>,
    pub weight_net1: WeightNet,
    pub weight_net2: WeightNet,
}

impl CostVolume {
    pub fn new(init: &mut Init, f: usize, mlp: &[usize], weight_hidden: &[usize]) -> Self {
        let mut layers = Vec::new();
        let mut c = 2 * f + 3;
        for &w in mlp {
            layers.push(init.linear(c, w, true));
            c = w;
        }
        Self {
            mlp: layers,
            weight_net1: WeightNet::new(init, weight_hidden, c),
            weight_net2: WeightNet::new(init, weight_hidden, c),
        }
    }

    pub fn out_channels(&self) -> usize {
        self.mlp[self.mlp.len() - 1].weight.shape().dims::<2>()[1]
    }

    /// `xyz1`: `[R1, 3]`, `xyz2`: `[R2, 3]`, `f1`: `[R1, F]`, `f2`: `[R2, F]`; `knn12`: `[R1·k]`
    /// rows of pc2, `knn11`: `[R1·k]` rows of pc1. Returns `[R1, C]`.
    #[allow(clippy::too_many_arguments)]
    pub fn forward(
        &self,
        xyz1: Tensor<2>,
        xyz2: Tensor<2>,
        f1: Tensor<2>,
        f2: Tensor<2>,
        knn12: Tensor<1, Int>,
        knn11: Tensor<1, Int>,
        k: usize,
        direct: bool,
    ) -> Tensor<2> {
        let [r1, f] = f1.dims();
        let first = &self.mlp[0];
        let w = first.weight.val(); // [2F + 3, c0]
        let [_, c0] = w.dims();
        let h = if direct {
            let f1_rep = f1.reshape([r1, 1, f]).repeat_dim(1, k).reshape([r1 * k, f]); // [R1·k, F]
            let f2_nb = f2.select(0, knn12.clone()); // [R1·k, F]
            let dir = (xyz2.clone().select(0, knn12.clone()).reshape([r1, k, 3]) - xyz1.clone().reshape([r1, 1, 3]))
                .reshape([r1 * k, 3]); // [R1·k, 3]
            leaky_relu(first.forward(Tensor::cat(vec![f1_rep, f2_nb, dir], 1)), SLOPE) // [R1·k, c0]
        } else {
            let wx = w.clone().slice([2 * f..2 * f + 3, 0..c0]); // [3, c0]
            let mut u = f1.matmul(w.clone().slice([0..f, 0..c0])) - xyz1.clone().matmul(wx.clone()); // [R1, c0]
            if let Some(b) = &first.bias {
                u = u + b.val().reshape([1, c0]);
            }
            let v = f2.matmul(w.slice([f..2 * f, 0..c0])) + xyz2.clone().matmul(wx); // [R2, c0]
            let h = v.select(0, knn12.clone()).reshape([r1, k, c0]) + u.reshape([r1, 1, c0]); // [R1, k, c0]
            leaky_relu(h.reshape([r1 * k, c0]), SLOPE)
        };
        let mut h = h;
        for l in &self.mlp[1..] {
            h = leaky_relu(l.forward(h), SLOPE);
        }
        let [_, c] = h.dims();
        // Point-to-patch: Σ_j WeightNet1(x2_j − x1_i) ⊙ h_ij.
        let dir12 = (xyz2.select(0, knn12).reshape([r1, k, 3]) - xyz1.clone().reshape([r1, 1, 3])).reshape([r1 * k, 3]); // [R1·k, 3]
        let w1 = self.weight_net1.forward(dir12); // [R1·k, C]
        let cost = (w1 * h).reshape([r1, k, c]).sum_dim(1).reshape([r1, c]); // [R1, C]
        // Patch-to-patch: Σ_j WeightNet2(x1_j − x1_i) ⊙ cost_j over pc1 neighbours.
        let dir11 =
            (xyz1.clone().select(0, knn11.clone()).reshape([r1, k, 3]) - xyz1.reshape([r1, 1, 3])).reshape([r1 * k, 3]); // [R1·k, 3]
        let w2 = self.weight_net2.forward(dir11); // [R1·k, C]
        (w2 * cost.select(0, knn11))
            .reshape([r1, k, c])
            .sum_dim(1)
            .reshape([r1, c]) // [R1, C]
    }
}
