//! The PointPWC-style cost volume (SPEC §2.1 FeatureCorrelator): point-to-patch costs over the
//! k nearest pc2 points, aggregated patch-to-patch over the k nearest pc1 points, each weighted by
//! a WeightNet on the direction vectors. Channel-last `[B·N, C]` layout and slot-major neighbour
//! lists (`[k, R, C]` grouped tensors) as in the encoder.
//!
//! The first layer on `[F1_i ; F2_j ; x2_j − x1_i]` is factorised exactly:
//! `(W₁F1 − W_x x1 + b)_i + (W₂F2 + W_x x2)_j`, so no 1027-channel tensor is built per pair.

use burn::nn::Linear;
use burn::prelude::*;

use super::fused_train::{gather_combine_train_flex, slot_weighted_sum_train_flex};
use super::grouping::SlotList;
use super::init::Init;
use super::layers::{PointInput, leaky_relu, linear};
use super::recompute::Recompute;
use super::windowed_cost::{cost_window, patch_to_patch_windowed, point_to_patch_windowed};
use crate::kernels::Act;

const SLOPE: f32 = 0.1;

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
            x = linear_layer(l, x, Act::Relu);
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

    /// `xyz1`: `[R1, 3]`, `xyz2`: `[R2, 3]`, `f1`: `[R1, F]`, `f2`: `[R2, F]` (global columns may be
    /// kept apart, see [`PointInput`]); `knn12`: `[k·R1]`
    /// rows of pc2, `knn11`: `[k·R1]` rows of pc1, both slot-major. Returns `[R1, C]`.
    #[allow(clippy::too_many_arguments)]
    pub fn forward(
        &self,
        xyz1: Tensor<2>,
        xyz2: Tensor<2>,
        f1: impl Into<PointInput>,
        f2: impl Into<PointInput>,
        knn12: &SlotList,
        knn11: &SlotList,
        k: usize,
        direct: bool,
    ) -> Tensor<2> {
        self.forward_with(
            xyz1,
            xyz2,
            (f1.into(), f2.into()),
            (knn12, knn11),
            k,
            direct,
            Recompute::Auto,
        )
    }

    /// [`Self::forward`], choosing whether training runs the point-to-patch and patch-to-patch
    /// sums in windows that keep nothing of `[k·R1, C]` (`model::windowed_cost`; the same bits
    /// either way).
    #[allow(clippy::too_many_arguments)]
    pub fn forward_with(
        &self,
        xyz1: Tensor<2>,
        xyz2: Tensor<2>,
        (f1, f2): (PointInput, PointInput),
        (knn12, knn11): (&SlotList, &SlotList),
        k: usize,
        direct: bool,
        recompute: Recompute,
    ) -> Tensor<2> {
        let knn12_host = &knn12.host;
        let knn12 = knn12.index.clone();
        let [r1, _] = xyz1.dims();
        let widths: Vec<usize> = self.mlp.iter().map(|l| l.weight.shape().dims::<2>()[1]).collect();
        // Windows of slot rows in training (`model::windowed_cost`), never for the direct form.
        let window = cost_window(recompute, k * r1, &widths).filter(|_| !direct);
        let f = f1.width();
        let first = &self.mlp[0];
        let w = first.weight.val(); // [2F + 3, c0]
        let [_, c0] = w.dims();
        let h = if direct {
            let f1_rep = f1.dense().reshape([1, r1, f]).repeat_dim(0, k).reshape([k * r1, f]); // [k·R1, F]
            let f2_nb = f2.dense().select(0, knn12.clone()); // [k·R1, F]
            let dir = (xyz2.clone().select(0, knn12.clone()).reshape([k, r1, 3]) - xyz1.clone().reshape([1, r1, 3]))
                .reshape([k * r1, 3]); // [k·R1, 3]
            leaky_relu(first.forward(Tensor::cat(vec![f1_rep, f2_nb, dir], 1)), SLOPE) // [k·R1, c0]
        } else {
            let wx = w.clone().slice([2 * f..2 * f + 3, 0..c0]); // [3, c0]
            let mut u = f1.matmul(w.clone().slice([0..f, 0..c0])) - xyz1.clone().matmul(wx.clone()); // [R1, c0]
            if let Some(b) = &first.bias {
                u = u + b.val().reshape([1, c0]);
            }
            let v = f2.matmul(w.slice([f..2 * f, 0..c0])) + xyz2.clone().matmul(wx); // [R2, c0]
            if let Some(window) = window
                && let Some(cost) = point_to_patch_windowed(
                    &self.mlp[1..],
                    &self.weight_net1.layers,
                    (&u, &v),
                    (&xyz1, &xyz2),
                    knn12_host,
                    SLOPE,
                    r1,
                    window,
                )
            {
                return self.patch_to_patch(xyz1, cost, knn11, k, Some(window));
            }
            // [k·R1, c0]: LeakyReLU(v_j + u_i) over the slots, one fused operation in training.
            gather_combine_train_flex(&v, &u, knn12_host, 1.0, Act::Leaky(SLOPE)).unwrap_or_else(|| {
                let h = v.select(0, knn12.clone()).reshape([k, r1, c0]) + u.reshape([1, r1, c0]); // [k, R1, c0]
                leaky_relu(h.reshape([k * r1, c0]), SLOPE)
            })
        };
        let mut h = h;
        for l in &self.mlp[1..] {
            h = linear_layer(l, h, Act::Leaky(SLOPE));
        }

        // Point-to-patch: Σ_j WeightNet1(x2_j − x1_i) ⊙ h_ij.
        let dir12 = (xyz2.select(0, knn12).reshape([k, r1, 3]) - xyz1.clone().reshape([1, r1, 3])).reshape([k * r1, 3]); // [k·R1, 3]
        let w1 = self.weight_net1.forward(dir12); // [k·R1, C]
        let cost = slot_weighted_sum_train_flex(&w1, &h, k, r1, None).unwrap_or_else(|| sum_slots(w1 * h, k, r1)); // [R1, C]
        self.patch_to_patch(xyz1, cost, knn11, k, window)
    }

    /// Patch-to-patch: Σ_j WeightNet2(x1_j − x1_i) ⊙ cost_j over the pc1 neighbours `knn11`, in
    /// windows of `window` slot rows in training when set.
    fn patch_to_patch(
        &self,
        xyz1: Tensor<2>,
        cost: Tensor<2>,
        knn11: &SlotList,
        k: usize,
        window: Option<usize>,
    ) -> Tensor<2> {
        let [r1, _] = xyz1.dims();
        let (knn11_host, knn11) = (&knn11.host, knn11.index.clone());
        if let Some(window) = window
            && let Some(out) = patch_to_patch_windowed(&self.weight_net2.layers, &cost, &xyz1, knn11_host, r1, window)
        {
            return out;
        }
        let dir11 =
            (xyz1.clone().select(0, knn11.clone()).reshape([k, r1, 3]) - xyz1.reshape([1, r1, 3])).reshape([k * r1, 3]); // [k·R1, 3]
        let w2 = self.weight_net2.forward(dir11); // [k·R1, C]
        slot_weighted_sum_train_flex(&w2, &cost, k, r1, Some(knn11_host))
            .unwrap_or_else(|| sum_slots(w2 * cost.select(0, knn11), k, r1)) // [R1, C]
    }
}

/// `act(l(x))` (fused on plain flex, see [`linear`]).
fn linear_layer(l: &Linear, x: Tensor<2>, act: Act) -> Tensor<2> {
    linear(x, l.weight.val(), l.bias.as_ref().map(|b| b.val()), act)
}

/// Sum over the leading axis of a slot-major `[k·R, C]` tensor → `[R, C]`.
fn sum_slots(h: Tensor<2>, k: usize, r: usize) -> Tensor<2> {
    let [_, c] = h.dims();
    h.reshape([k, r * c]).sum_dim(0).reshape([r, c])
}
