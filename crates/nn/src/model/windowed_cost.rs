//! The cost volume's two weighted sums over neighbour slots in training, each as one autodiff
//! operation that keeps only its inputs and runs in windows of slot rows, forward and backward
//! (issue "dense clouds"):
//! - point-to-patch, `Σ_s WeightNet₁(x2_j − x1_i) ⊙ MLP(v_j + u_i)`;
//! - patch-to-patch, `Σ_s WeightNet₂(x1_j − x1_i) ⊙ cost_j`.
//!
//! Composed from the operations of `model::fused_train`, they save five `[k·R, C]` tensors (the
//! MLP's three outputs and the two weights), 1 GiB each for the paper network at B = 16,
//! N = 4096. Here nothing of that size exists whole: each window of slot rows recomputes its
//! MLP and WeightNet rows, adds its products to the per-centre sums, and in the backward adds
//! its weight gradients and scatters its input gradients.
//!
//! There is no batch norm in the cost volume, so one pass each way suffices. Every window but
//! the last is a whole number of the kernels' reduction blocks long, and every sum runs in the
//! order of the one-pass operations, so outputs and gradients are the same bits as the composed
//! operations' (tested in `model::tests`).

use std::sync::Arc;

use burn::backend::Flex;
use burn::backend::autodiff::checkpoint::base::Checkpointer;
use burn::backend::autodiff::grads::Gradients;
use burn::backend::autodiff::ops::{Backward, Ops};
use burn::backend::flex::FlexTensor;
use burn::nn::Linear;
use burn::prelude::*;

use super::fused::{contiguous_f32, flex};
use super::fused_train::{autodiff_parts, record, slice};
use super::recompute::{Recompute, note_windows, recompute_pays};
use super::windowed_chain::{WINDOW_PAIRS, windows, windows_pay};
use crate::kernels::training::{self, PairIndex, REDUCTION_ALIGN};
use crate::kernels::windowed::{RowScatter, slot_product_window, slot_weighted_sum_window};
use crate::kernels::{self, Act};

/// One 1×1 convolution with bias, on the host.
#[derive(Clone, Debug)]
struct HostLinear {
    /// `[c_in, c]`, row-major.
    w: Vec<f32>,
    b: Vec<f32>,
    c_in: usize,
    c: usize,
}

/// The rows the weights multiply, per slot `p` (neighbour `j`, centre `i`).
#[derive(Clone, Debug)]
enum Features {
    /// `MLP(LeakyReLU(v[j] + u[i]))`, each layer followed by LeakyReLU(`slope`): `u` `[R1, c₀]`
    /// is the centres' part of the first layer, `v` `[R2, c₀]` the neighbours'.
    Mlp {
        u: FlexTensor,
        v: FlexTensor,
        mlp: Vec<HostLinear>,
        slope: f32,
    },
    /// `x[j]`, `x` `[R2, C]`.
    Gathered { x: FlexTensor },
}

/// What the backward needs: the inputs, the parameters and the slot lists.
#[derive(Clone, Debug)]
struct CostState {
    features: Features,
    /// The slots: neighbour rows and centre rows (`p mod R1`).
    pairs: Arc<PairIndex>,
    /// `[k·R1, 3]`: x_j − x1_i per slot.
    dir: Arc<[f32]>,
    net: Vec<HostLinear>,
    r: usize,
    window: usize,
}

/// The gradients of one operation: of its feature inputs (`u` and `v`, or `x`) when wanted,
/// and of its packed parameters.
struct CostGrads {
    inputs: Vec<Vec<f32>>,
    params: Vec<f32>,
}

/// One window's recomputed rows: the MLP's outputs (the first layer's included) and the
/// WeightNet's.
struct WindowRows {
    h: Vec<Vec<f32>>,
    a: Vec<Vec<f32>>,
}

impl CostState {
    fn c0(&self) -> usize {
        match &self.features {
            Features::Mlp { mlp, .. } => mlp.first().map_or(self.c_out(), |l| l.c_in),
            Features::Gathered { .. } => self.c_out(),
        }
    }

    fn c_out(&self) -> usize {
        self.net.last().map_or(0, |l| l.c)
    }

    fn mlp(&self) -> &[HostLinear] {
        match &self.features {
            Features::Mlp { mlp, .. } => mlp,
            Features::Gathered { .. } => &[],
        }
    }

    fn rows(&self, range: &std::ops::Range<usize>) -> WindowRows {
        let len = range.len();
        let (c0, rows_j) = (self.c0(), &self.pairs.rows_j[range.clone()]);
        let mut h = Vec::new();
        match &self.features {
            Features::Mlp { u, v, mlp, slope } => {
                let leaky = Act::Leaky(*slope);
                let rows_i = &self.pairs.rows_i[range.clone()];
                h.push(training::gather_combine(
                    slice(v),
                    slice(u),
                    c0,
                    (rows_j, rows_i),
                    1.0,
                    leaky,
                ));
                for l in mlp {
                    let x = h.last().map(Vec::as_slice).unwrap_or_default();
                    let y = kernels::matmul(x, &l.w, len, l.c_in, l.c, Some(&l.b), leaky);
                    h.push(y);
                }
            }
            Features::Gathered { x } => {
                let x = slice(x);
                h.push(
                    rows_j
                        .iter()
                        .flat_map(|&j| &x[j as usize * c0..(j as usize + 1) * c0])
                        .copied()
                        .collect(),
                );
            }
        }
        let mut a: Vec<Vec<f32>> = Vec::with_capacity(self.net.len());
        for l in &self.net {
            let x = a
                .last()
                .map_or(&self.dir[range.start * 3..range.end * 3], Vec::as_slice);
            let y = kernels::matmul(x, &l.w, len, l.c_in, l.c, Some(&l.b), Act::Relu);
            a.push(y);
        }
        WindowRows { h, a }
    }

    fn forward(&self) -> Vec<f32> {
        let c = self.c_out();
        let mut cost = vec![0.0f32; self.r * c];
        for range in windows(self.pairs.len(), self.window) {
            let rows = self.rows(&range);
            let (w, h) = (rows.a.last(), rows.h.last());
            if let (Some(w), Some(h)) = (w, h) {
                slot_weighted_sum_window(&mut cost, w, h, c, self.r, range.start);
            }
        }
        cost
    }

    /// The gradients from the output gradient `gy` (`[R1, C]`).
    fn gradients(&self, gy: &[f32], want_inputs: bool) -> CostGrads {
        let (c, c0) = (self.c_out(), self.c0());
        let layers: Vec<&HostLinear> = self.mlp().iter().chain(&self.net).collect();
        let mut dw: Vec<Vec<f32>> = layers.iter().map(|l| vec![0.0; l.w.len()]).collect();
        let mut db: Vec<Vec<f64>> = layers.iter().map(|l| vec![0.0; 2 * l.c]).collect();
        // The centres' (MLP only) and the neighbours' input gradients.
        let mut scatter = want_inputs.then(|| {
            (
                matches!(self.features, Features::Mlp { .. }).then(|| RowScatter::new(&self.pairs.inverse_i, c0)),
                RowScatter::new(&self.pairs.inverse_j, c0),
            )
        });
        let n_mlp = self.mlp().len();
        for range in windows(self.pairs.len(), self.window) {
            let (len, start) = (range.len(), range.start);
            let WindowRows { h, a } = self.rows(&range);
            let (Some(h_last), Some(a_last)) = (h.last(), a.last()) else {
                continue;
            };
            // The WeightNet, from the products' gradient with respect to its output.
            let mut g = slot_product_window(gy, h_last, c, self.r, start);
            for l in (0..self.net.len()).rev() {
                let layer = &self.net[l];
                let gz = training::act_backward(&g, &a[l], layer.c, Act::Relu);
                let x = if l == 0 {
                    &self.dir[start * 3..range.end * 3]
                } else {
                    &a[l - 1][..]
                };
                training::add_matmul_lhs_transposed(&mut dw[n_mlp + l], x, &gz, len, layer.c_in, layer.c);
                training::add_column_sums(&mut db[n_mlp + l], &gz, layer.c);
                if l > 0 {
                    g = training::matmul_rhs_transposed(&gz, &layer.w, len, layer.c, layer.c_in);
                }
            }
            // The features, from the products' gradient with respect to them.
            let mut g = slot_product_window(gy, a_last, c, self.r, start);
            if let Features::Mlp { slope, .. } = &self.features {
                let leaky = Act::Leaky(*slope);
                for l in (0..n_mlp).rev() {
                    let layer = &self.mlp()[l];
                    let gz = training::act_backward(&g, &h[l + 1], layer.c, leaky);
                    training::add_matmul_lhs_transposed(&mut dw[l], &h[l], &gz, len, layer.c_in, layer.c);
                    training::add_column_sums(&mut db[l], &gz, layer.c);
                    g = training::matmul_rhs_transposed(&gz, &layer.w, len, layer.c, layer.c_in);
                }
                g = training::act_backward(&g, &h[0], c0, leaky);
            }
            if let Some((su, sv)) = scatter.as_mut() {
                if let Some(su) = su.as_mut() {
                    su.add(&g, &self.pairs.inverse_i, start);
                }
                sv.add(&g, &self.pairs.inverse_j, start);
            }
        }
        let mut packed = Vec::new();
        for ((w, b), l) in dw.into_iter().zip(db).zip(&layers) {
            packed.extend(w);
            packed.extend(b[..l.c].iter().map(|&v| v as f32));
        }
        let inputs = match scatter {
            Some((su, sv)) => su.into_iter().chain([sv]).map(|s| s.finish(1.0)).collect(),
            None => Vec::new(),
        };
        CostGrads { inputs, params: packed }
    }

    /// Registers the gradients of the feature inputs `nodes` (`u`, `v` or `x`) and of the
    /// packed parameters.
    fn register(
        &self,
        gy: FlexTensor,
        nodes: Vec<Option<burn::backend::autodiff::NodeId>>,
        params: Option<burn::backend::autodiff::NodeId>,
        grads: &mut Gradients,
    ) {
        let gy = contiguous_f32(gy);
        let CostGrads {
            inputs,
            params: dparams,
        } = self.gradients(slice(&gy), nodes.iter().any(Option::is_some));
        let c0 = self.c0();
        let rows = match &self.features {
            Features::Mlp { .. } => vec![self.pairs.inverse_i.rows(), self.pairs.inverse_j.rows()],
            Features::Gathered { .. } => vec![self.pairs.inverse_j.rows()],
        };
        for ((node, d), rows) in nodes.into_iter().zip(inputs).zip(rows) {
            if let Some(id) = node {
                grads.register::<Flex>(id, flex(d, vec![rows, c0]));
            }
        }
        if let Some(id) = params {
            let n = dparams.len();
            grads.register::<Flex>(id, flex(dparams, vec![n]));
        }
    }
}

#[derive(Debug)]
struct CostBackward;

impl Backward<Flex, 3> for CostBackward {
    type State = CostState;

    fn backward(self, ops: Ops<Self::State, 3>, grads: &mut Gradients, _checkpointer: &mut Checkpointer) {
        let gy = grads.consume::<Flex>(&ops.node);
        let [pu, pv, pparams] = ops.parents;
        let nodes = vec![pu.map(|n| n.id), pv.map(|n| n.id)];
        ops.state.register(gy, nodes, pparams.map(|n| n.id), grads);
    }
}

#[derive(Debug)]
struct GatheredCostBackward;

impl Backward<Flex, 2> for GatheredCostBackward {
    type State = CostState;

    fn backward(self, ops: Ops<Self::State, 2>, grads: &mut Gradients, _checkpointer: &mut Checkpointer) {
        let gy = grads.consume::<Flex>(&ops.node);
        let [px, pparams] = ops.parents;
        ops.state
            .register(gy, vec![px.map(|n| n.id)], pparams.map(|n| n.id), grads);
    }
}

/// The window the cost volume's weighted sums run in under `mode`, for `rows` slot rows and the
/// MLP's widths `widths`: `None` (composed) for `never`, and by size for `auto`: where the
/// composed step would save more than [`super::recompute::RECOMPUTE_ABOVE_BYTES`] (the rule of
/// the grouped chains; at the paper's 16 × 256 points it saves about 330 MiB and stays
/// composed) or one `[rows, C]` tensor would pass [`super::recompute::WINDOW_ABOVE_BYTES`].
/// The cost volume has no recomputation without windows, so `always` means windows.
pub fn cost_window(mode: Recompute, rows: usize, widths: &[usize]) -> Option<usize> {
    match mode.resolved() {
        Recompute::Never => None,
        Recompute::InWindows(window) => Some(window),
        Recompute::Always => Some(WINDOW_PAIRS),
        Recompute::Auto => (recompute_pays(rows, widths) || windows_pay(rows, widths)).then_some(WINDOW_PAIRS),
    }
}

fn host(t: Tensor<1>) -> Option<Vec<f32>> {
    t.into_data().try_to_vec::<f32>().ok()
}

/// Host copies of `layers` (each with a bias, else `None`) and their parameters, each weight
/// flattened then its bias, for the packed parameter vector.
fn host_layers(layers: &[Linear]) -> Option<(Vec<HostLinear>, Vec<Tensor<1>>)> {
    let (mut host_layers, mut parts) = (Vec::new(), Vec::new());
    for l in layers {
        let b = l.bias.as_ref()?.val();
        let w = l.weight.val();
        let [c_in, c] = w.dims();
        let flat = w.reshape([c_in * c]);
        parts.push(flat.clone());
        parts.push(b.clone());
        host_layers.push(HostLinear {
            w: host(flat)?,
            b: host(b)?,
            c_in,
            c,
        });
    }
    Some((host_layers, parts))
}

/// Whether the layers chain from `c_in` channels (the first of them) to `c_out`.
fn chains(layers: &[HostLinear], c_in: usize) -> Option<usize> {
    let mut c = c_in;
    for l in layers {
        if l.c_in != c {
            return None;
        }
        c = l.c;
    }
    Some(c)
}

/// `x_nb[j] − x_centre[i]` per slot (`[k·R, 3]`, the values burn's select and subtraction give),
/// or `None` for tracked points, whose gradients the windowed operations do not compute.
fn slot_directions(x_nb: &Tensor<2>, x_centre: &Tensor<2>, pairs: &PairIndex) -> Option<Arc<[f32]>> {
    if x_nb.is_require_grad() || x_centre.is_require_grad() {
        return None;
    }
    let nb = host(x_nb.clone().reshape([-1]))?;
    let centre = host(x_centre.clone().reshape([-1]))?;
    let (rows_nb, rows_centre) = (nb.len() / 3, centre.len() / 3);
    let in_range = pairs.rows_j.iter().all(|&j| (j as usize) < rows_nb)
        && pairs.rows_i.iter().all(|&i| (i as usize) < rows_centre);
    in_range.then(|| {
        pairs
            .rows_j
            .iter()
            .zip(&pairs.rows_i)
            .flat_map(|(&j, &i)| (0..3).map(move |d| (j as usize * 3 + d, i as usize * 3 + d)))
            .map(|(j, i)| nb[j] - centre[i])
            .collect()
    })
}

/// Point-to-patch: `Σ_s net(x2[j] − x1[i]) ⊙ mlp(LeakyReLU(v[j] + u[i]))` over the slots
/// `pairs` (`k·R1` slot rows, centre `p mod R1`), each MLP layer followed by LeakyReLU(`slope`)
/// and each WeightNet layer by ReLU, as one autodiff operation in windows of `window` slot
/// rows. `None` off the autodiff flex backend, for layers without bias, or for tracked points;
/// the caller then composes the step.
#[allow(clippy::too_many_arguments)]
pub(super) fn point_to_patch_windowed(
    mlp: &[Linear],
    net: &[Linear],
    (u, v): (&Tensor<2>, &Tensor<2>),
    (xyz1, xyz2): (&Tensor<2>, &Tensor<2>),
    pairs: &Arc<PairIndex>,
    slope: f32,
    r: usize,
    window: usize,
) -> Option<Tensor<2>> {
    let ([ru, c0], [rv, cv]) = (u.dims(), v.dims());
    let shapes_ok = c0 == cv && ru == r && pairs.inverse_i.rows() == r && pairs.inverse_j.rows() == rv;
    if !window.is_multiple_of(REDUCTION_ALIGN) || !shapes_ok || pairs.is_empty() {
        return None;
    }
    let ua = autodiff_parts!(u);
    let va = autodiff_parts!(v);
    let (host_mlp, mut parts) = host_layers(mlp)?;
    let (host_net, net_parts) = host_layers(net)?;
    parts.extend(net_parts);
    let c = chains(&host_mlp, c0)?;
    if chains(&host_net, 3)? != c {
        return None;
    }
    let dir = slot_directions(xyz2, xyz1, pairs)?;
    let packed = Tensor::cat(parts, 0);
    let params = autodiff_parts!(packed);
    let state = CostState {
        features: Features::Mlp {
            u: contiguous_f32(ua.primitive().clone()),
            v: contiguous_f32(va.primitive().clone()),
            mlp: host_mlp,
            slope,
        },
        pairs: Arc::clone(pairs),
        dir,
        net: host_net,
        r,
        window,
    };
    note_windows();
    let cost = flex(state.forward(), vec![r, c]);
    Some(record(
        CostBackward,
        [ua.node(), va.node(), params.node()],
        cost,
        |_| state,
    ))
}

/// Patch-to-patch: `Σ_s net(x1[j] − x1[i]) ⊙ cost[j]` over the slots `pairs` of pc1 (`k·R1`
/// slot rows), each WeightNet layer followed by ReLU, as one autodiff operation in windows of
/// `window` slot rows; `None` where [`point_to_patch_windowed`] gives `None`.
pub(super) fn patch_to_patch_windowed(
    net: &[Linear],
    cost: &Tensor<2>,
    xyz1: &Tensor<2>,
    pairs: &Arc<PairIndex>,
    r: usize,
    window: usize,
) -> Option<Tensor<2>> {
    let [rx, c] = cost.dims();
    let shapes_ok = rx == r && pairs.inverse_i.rows() == r && pairs.inverse_j.rows() == rx;
    if !window.is_multiple_of(REDUCTION_ALIGN) || !shapes_ok || pairs.is_empty() {
        return None;
    }
    let xa = autodiff_parts!(cost);
    let (host_net, parts) = host_layers(net)?;
    if chains(&host_net, 3)? != c {
        return None;
    }
    let dir = slot_directions(xyz1, xyz1, pairs)?;
    let packed = Tensor::cat(parts, 0);
    let params = autodiff_parts!(packed);
    let state = CostState {
        features: Features::Gathered {
            x: contiguous_f32(xa.primitive().clone()),
        },
        pairs: Arc::clone(pairs),
        dir,
        net: host_net,
        r,
        window,
    };
    note_windows();
    let out = flex(state.forward(), vec![r, c]);
    Some(record(GatheredCostBackward, [xa.node(), params.node()], out, |_| state))
}
