//! The networks of SPEC §2: CMFlow, CMFlow(T) (GRU on the second global feature) and RaFlow.

mod chain_state;
pub mod cost_volume;
pub mod encoder;
pub(crate) mod fused;
pub(crate) mod fused_train;
pub mod grouping;
pub mod heads;
mod hidden;
pub mod init;
pub mod kabsch;
pub mod layers;
pub mod recompute;
mod windowed_chain;
mod windowed_cost;

pub use cmflow_samples::PairPlace;
pub use hidden::{HiddenCarry, HiddenSchedule};

use burn::prelude::*;
use burn::tensor::activation::sigmoid;
use serde::{Deserialize, Serialize};

use crate::neighbors::NeighborSpec;
use cost_volume::CostVolume;
use encoder::MultiScaleEncoder;
use heads::{GruCell, Head};
use init::Init;
use kabsch::{DEFAULT_SQUARINGS, transform_points, weighted_kabsch};

/// Which network.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum ModelKind {
    #[default]
    Cmflow,
    CmflowT,
    Raflow,
}

impl std::str::FromStr for ModelKind {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        match s {
            "cmflow" => Ok(Self::Cmflow),
            "cmflow-t" => Ok(Self::CmflowT),
            "raflow" => Ok(Self::Raflow),
            _ => Err(format!("unknown model {s:?} (cmflow, cmflow-t, raflow)")),
        }
    }
}

/// Channel widths: `paper` is SPEC §2 exactly, `small` the same architecture, narrower.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum SizePreset {
    #[default]
    Paper,
    Small,
}

impl std::str::FromStr for SizePreset {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        match s {
            "paper" => Ok(Self::Paper),
            "small" => Ok(Self::Small),
            _ => Err(format!("unknown size {s:?} (paper, small)")),
        }
    }
}

/// Every architectural number of SPEC §2.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ModelConfig {
    pub kind: ModelKind,
    pub radii: Vec<f32>,
    pub ks: Vec<usize>,
    pub k_cost: usize,
    pub in_features: usize,
    pub enc1_mlp: Vec<usize>,
    pub enc1_mlp2: Vec<usize>,
    pub cost_mlp: Vec<usize>,
    pub weight_net: Vec<usize>,
    pub enc2_mlp: Vec<usize>,
    pub enc2_mlp2: Vec<usize>,
    pub head_mlp: Vec<usize>,
    /// η_b: static score above which a point takes the rigid flow.
    pub static_threshold: f32,
    /// Added to the static scores before normalising the Kabsch weights (CMFlow 1e-4; CMFlow(T) 0).
    pub kabsch_eps: f32,
    /// RaFlow: |res / v_r| below this is a static inlier (seconds).
    pub rigid_threshold: f32,
    /// RaFlow: fraction of inliers above which the rigid re-estimate is used.
    pub rigid_fraction: f32,
    /// RaFlow: official centroid over all N in the masked Kabsch (SPEC §9 item 6).
    pub raflow_official_centroid: bool,
    /// Encoders group by kNN instead of the index-order ball query.
    pub knn_grouping: bool,
}

impl ModelConfig {
    pub fn new(kind: ModelKind, size: SizePreset) -> Self {
        let (enc1_mlp, enc1_mlp2, cost_mlp, enc2_mlp, enc2_mlp2, head_mlp) = match size {
            SizePreset::Paper => (
                vec![32, 32, 64],
                vec![64, 64, 64],
                vec![512, 512, 512],
                vec![512, 256, 64],
                vec![64, 64, 64],
                vec![256, 128, 64],
            ),
            SizePreset::Small => (
                vec![16, 16, 32],
                vec![32, 32, 32],
                vec![64, 64, 64],
                vec![64, 32, 32],
                vec![32, 32, 32],
                vec![64, 32, 32],
            ),
        };
        Self {
            kind,
            radii: vec![2.0, 4.0, 8.0, 16.0],
            ks: vec![4, 8, 16, 32],
            k_cost: 8,
            in_features: 3,
            enc1_mlp,
            enc1_mlp2,
            cost_mlp,
            weight_net: vec![8, 8],
            enc2_mlp,
            enc2_mlp2,
            head_mlp,
            static_threshold: 0.5,
            kabsch_eps: if kind == ModelKind::CmflowT { 0.0 } else { 1e-4 },
            rigid_threshold: 0.15,
            rigid_fraction: 0.25,
            raflow_official_centroid: false,
            knn_grouping: false,
        }
    }

    pub fn neighbor_spec(&self) -> NeighborSpec {
        NeighborSpec {
            radii: self.radii.clone(),
            ks: self.ks.clone(),
            k_cost: self.k_cost,
            knn_grouping: self.knn_grouping,
        }
    }

    /// Builds the network with seeded PyTorch-default initialisation.
    pub fn init(&self, seed: u64, device: &Device) -> Network {
        let mut init = Init::new(seed, device);
        let scales = self.radii.len();
        let enc1 = MultiScaleEncoder::new(&mut init, scales, self.in_features, &self.enc1_mlp, &self.enc1_mlp2);
        let f = 2 * enc1.out_channels();
        let cost = CostVolume::new(&mut init, f, &self.cost_mlp, &self.weight_net);
        let e0 = self.in_features + f + cost.out_channels();
        let enc2 = MultiScaleEncoder::new(&mut init, scales, e0, &self.enc2_mlp, &self.enc2_mlp2);
        let p = enc2.out_channels();
        let flow_head = Head::new(&mut init, 2 * p, &self.head_mlp, 3);
        let motion_head = (self.kind != ModelKind::Raflow).then(|| Head::new(&mut init, 2 * p, &self.head_mlp, 1));
        let gru = (self.kind == ModelKind::CmflowT).then(|| GruCell::new(&mut init, p, p));
        Network {
            enc1,
            cost,
            enc2,
            flow_head,
            motion_head,
            gru,
        }
        .map(&mut StableParamIds(PARAM_ID_BASE))
    }
}

/// First parameter id of every network: ids are assigned in visiting order (see
/// [`StableParamIds`]), so two networks of one configuration have the same ids.
const PARAM_ID_BASE: u64 = 0xC3F1_0000_0000;

/// Gives every float parameter the id `base + its index in visiting order`. burn draws random
/// ids, but the optimiser state is keyed by id, so a resumed run needs the ids of the run it
/// continues.
struct StableParamIds(u64);

impl burn::module::ModuleMapper for StableParamIds {
    fn map_float<const D: usize>(&mut self, param: burn::module::Param<Tensor<D>>) -> burn::module::Param<Tensor<D>> {
        let (_, tensor, mapper) = param.consume();
        let id = burn::module::ParamId::from(self.0);
        self.0 += 1;
        burn::module::Param::from_mapped_value(id, tensor, mapper)
    }
}

/// The trainable module. Architecture numbers live in [`ModelConfig`].
#[derive(Module, Debug)]
pub struct Network {
    pub enc1: MultiScaleEncoder,
    pub cost: CostVolume,
    pub enc2: MultiScaleEncoder,
    pub flow_head: Head,
    pub motion_head: Option<Head>,
    pub gru: Option<GruCell>,
}

/// Counts trainable parameters only: burn's `num_params` also counts batch-norm running
/// statistics, which PyTorch (and SPEC's counts) treat as buffers.
struct TrainableCount {
    path: Vec<String>,
    count: usize,
}

impl burn::module::ModuleVisitor for TrainableCount {
    fn enter_module(&mut self, name: &str, _container_type: &str) {
        self.path.push(name.to_owned());
    }

    fn exit_module(&mut self, _name: &str, _container_type: &str) {
        self.path.pop();
    }

    fn visit_float<const D: usize>(&mut self, param: &burn::module::Param<Tensor<D>>) {
        if !self.path.last().is_some_and(|n| n.starts_with("running_")) {
            self.count += param.lazy_shape().num_elements();
        }
    }
}

/// Trainable parameters of any module (weights, biases, batch-norm γ and β).
pub fn trainable_params<M: Module>(module: &M) -> usize {
    let mut v = TrainableCount {
        path: Vec::new(),
        count: 0,
    };
    module.visit(&mut v);
    v.count
}

/// Neighbour lists as index tensors (global rows, **slot-major**: entry `s·R + i` is the `s`-th
/// neighbour of row `i`), computed outside autodiff.
#[derive(Clone, Debug)]
pub struct NeighborTensors {
    /// Per encoder scale: the ball-query grouping of pc1 in pc1.
    pub ball1: Vec<grouping::Grouping>,
    /// Per encoder scale: the ball-query grouping of pc2 in pc2.
    pub ball2: Vec<grouping::Grouping>,
    /// The cost volume's k nearest pc2 points of each pc1 point.
    pub knn12: grouping::SlotList,
    /// The cost volume's k nearest pc1 points of each pc1 point.
    pub knn11: grouping::SlotList,
}

/// Query-major `[R·k]` (row `i`'s k neighbours together) → slot-major `[k·R]`.
pub fn slot_major(v: &[u32], k: usize) -> Vec<i64> {
    if k == 0 {
        return Vec::new();
    }
    let r = v.len() / k;
    let mut out = vec![0i64; v.len()];
    for (i, row) in v.chunks_exact(k).enumerate() {
        for (s, &j) in row.iter().enumerate() {
            out[s * r + i] = j as i64;
        }
    }
    out
}

impl NeighborTensors {
    /// `nb` holds query-major lists (as `NeighborSpec::compute` returns
    /// them); `ks` the per-scale neighbour counts and `k_cost` the cost volume's.
    pub fn from_lists(nb: &crate::neighbors::BatchNeighbors, ks: &[usize], k_cost: usize, device: &Device) -> Self {
        use rayon::prelude::*;
        // The eight or so groupings of a batch are independent: built in parallel, each the
        // same as built alone.
        let groupings = |lists: &[Vec<u32>]| -> Vec<grouping::Grouping> {
            lists
                .par_iter()
                .zip(ks)
                .map(|(v, &k)| grouping::Grouping::new(v, k, device))
                .collect()
        };
        let rows1 = nb.knn11.len().checked_div(k_cost).unwrap_or(0);
        let rows2 = nb
            .ball2
            .first()
            .zip(ks.first())
            .map_or(0, |(v, &k)| v.len().checked_div(k).unwrap_or(0));
        Self {
            ball1: groupings(&nb.ball1),
            ball2: groupings(&nb.ball2),
            knn12: grouping::SlotList::new(&nb.knn12, k_cost, rows2, device),
            knn11: grouping::SlotList::new(&nb.knn11, k_cost, rows1, device),
        }
    }
}

/// One batch of frame pairs on a device.
#[derive(Clone, Debug)]
pub struct PairInput {
    /// `[B, N, 3]`
    pub pos1: Tensor<3>,
    /// `[B, M, 3]`
    pub pos2: Tensor<3>,
    /// `[B, N, C]` (`[v_r, RCS, RCS]` by default)
    pub feat1: Tensor<3>,
    /// `[B, M, C]`
    pub feat2: Tensor<3>,
    /// `[B, N]` measured radial velocity (RaFlow's inlier test)
    pub v_r: Tensor<2>,
    /// `[B, N, 3]` unit line of sight p/‖p‖ (0 at the origin)
    pub unit1: Tensor<3>,
    /// `[B, 1]` frame interval, seconds
    pub dt: Tensor<2>,
    pub neighbors: NeighborTensors,
}

/// What the network returns.
#[derive(Clone, Debug)]
pub struct Output {
    /// `[B, N, 3]` final (refined) flow
    pub flow: Tensor<3>,
    /// `[B, N, 3]` flow-head output before refinement
    pub flow_init: Tensor<3>,
    /// `[B, N]` static logit (CMFlow, CMFlow(T))
    pub static_logit: Option<Tensor<2>>,
    /// `[B, N]` static probability
    pub static_prob: Option<Tensor<2>>,
    /// `[B, 3, 3]`, `[B, 3]`: T̂ (frame 1 → frame 2)
    pub rotation: Tensor<3>,
    pub translation: Tensor<2>,
    /// `[B, N]` true = static (took the rigid flow)
    pub static_mask: Tensor<2, Bool>,
    /// `[B, H]` the next GRU hidden state (CMFlow(T))
    pub hidden: Option<Tensor<2>>,
}

/// Options of one forward pass.
#[derive(Clone, Debug, Default)]
pub struct ForwardOptions {
    /// `[B, N]` pseudo static label (0/1) replacing the predicted score in the ego head and the
    /// refinement mask (training, SPEC §2.2 step 9).
    pub static_label: Option<Tensor<2>>,
    /// `[B, H]` previous GRU hidden state (CMFlow(T)); zeros when absent.
    pub hidden: Option<Tensor<2>>,
    /// Use the direct (unfactorised) first layers.
    pub direct: bool,
}

impl Network {
    /// The backbone up to `E` (SPEC §2.2 steps 1–6). Returns `(E = [P | g], next hidden)` with
    /// the global feature g kept per cloud (see [`layers::PointInput`]).
    fn backbone(
        &self,
        cfg: &ModelConfig,
        x: &PairInput,
        opts: &ForwardOptions,
    ) -> (layers::PointInput, Option<Tensor<2>>) {
        let [b, n, _] = x.pos1.dims();
        let [_, m, _] = x.pos2.dims();
        let c_in = cfg.in_features;
        let xyz1 = x.pos1.clone().reshape([b * n, 3]); // [B·N, 3]
        let xyz2 = x.pos2.clone().reshape([b * m, 3]); // [B·M, 3]
        let ft1 = x.feat1.clone().reshape([b * n, c_in]); // [B·N, C]
        let ft2 = x.feat2.clone().reshape([b * m, c_in]); // [B·M, C]
        let nb = &x.neighbors;
        let l1 = self.enc1.forward(xyz1.clone(), ft1.clone(), &nb.ball1, opts.direct); // [B·N, L]
        let l2 = self.enc1.forward(xyz2.clone(), ft2, &nb.ball2, opts.direct); // [B·M, L]
        let [_, l] = l1.dims();
        let g1 = global_max(l1.clone(), b, n); // [B, L]
        let g2 = global_max(l2.clone(), b, m); // [B, L]
        // F = [local | global]: the global half stays per cloud.
        let f1 = layers::PointInput {
            local: l1.clone(),
            global: Some((g1.clone(), l)),
        }; // [B·N, 2L]
        let f2 = layers::PointInput {
            local: l2,
            global: Some((g2, l)),
        }; // [B·M, 2L]
        let cost = self.cost.forward(
            xyz1.clone(),
            xyz2,
            f1,
            f2,
            &nb.knn12,
            &nb.knn11,
            cfg.k_cost,
            opts.direct,
        ); // [B·N, C_cost]
        // E0 = [ft1 | F1 | cost] with F1's global half at column c_in + L.
        let e0 = layers::PointInput {
            local: Tensor::cat(vec![ft1, l1, cost], 1),
            global: Some((g1, c_in + l)),
        }; // [B·N, 3 + 2L + C_cost]
        let p = self.enc2.forward(xyz1, e0, &nb.ball1, opts.direct); // [B·N, P]
        let [_, pc] = p.dims();
        let g = global_max(p.clone(), b, n); // [B, P]
        let (g, hidden) = match &self.gru {
            Some(gru) => {
                let h = opts
                    .hidden
                    .clone()
                    .unwrap_or_else(|| Tensor::zeros([b, pc], &g.device()));
                let g_new = gru.forward(g, h); // [B, P]
                (g_new.clone(), Some(g_new))
            }
            None => (g, None),
        };
        (
            layers::PointInput {
                local: p,
                global: Some((g, pc)),
            },
            hidden,
        )
    }

    /// The full forward pass of the configured model.
    pub fn forward(&self, cfg: &ModelConfig, x: &PairInput, opts: &ForwardOptions) -> Output {
        let [b, n, _] = x.pos1.dims();
        let (e, hidden) = self.backbone(cfg, x, opts);
        let flow_init = self.flow_head.forward(e.clone()).reshape([b, n, 3]); // [B, N, 3]
        let warped = x.pos1.clone() + flow_init.clone(); // [B, N, 3]
        match &self.motion_head {
            Some(head) => {
                let logit = head.forward(e).reshape([b, n]); // [B, N]
                let prob = sigmoid(logit.clone()); // [B, N]
                let scores = opts.static_label.clone().unwrap_or_else(|| prob.clone()); // [B, N]
                let mask = scores.clone().greater_elem(cfg.static_threshold); // [B, N]
                let w = scores + cfg.kabsch_eps;
                let w = w.clone() / (w.sum_dim(1) + 1e-12); // [B, N]
                let (r, t) = weighted_kabsch(x.pos1.clone(), warped, w.clone(), w, DEFAULT_SQUARINGS);
                let flow = refine(&x.pos1, &flow_init, &r, &t, &mask);
                Output {
                    flow,
                    flow_init,
                    static_logit: Some(logit),
                    static_prob: Some(prob),
                    rotation: r,
                    translation: t,
                    static_mask: mask,
                    hidden,
                }
            }
            None => raflow_refine(cfg, x, flow_init, warped),
        }
    }
}

/// `[B·R, L]` local features → `[B, L]` per-cloud max over points.
fn global_max(local: Tensor<2>, b: usize, r: usize) -> Tensor<2> {
    let [_, l] = local.dims();
    local.reshape([b, r, l]).max_dim(1).reshape([b, l])
}

/// Refinement (SPEC §2.4): points where `mask` is true take the rigid flow `T̂·p − p`.
pub fn refine(
    pos1: &Tensor<3>,
    flow_init: &Tensor<3>,
    r: &Tensor<3>,
    t: &Tensor<2>,
    mask: &Tensor<2, Bool>,
) -> Tensor<3> {
    let [b, n, _] = pos1.dims();
    let rigid = transform_points(r.clone(), t.clone(), pos1.clone()) - pos1.clone(); // [B, N, 3]
    let m = mask.clone().unsqueeze_dim::<3>(2).expand([b, n, 3]); // [B, N, 3]
    flow_init.clone().mask_where(m, rigid)
}

/// RaFlow's static flow refinement (SPEC §2.6).
fn raflow_refine(cfg: &ModelConfig, x: &PairInput, flow_init: Tensor<3>, warped: Tensor<3>) -> Output {
    let [b, n, _] = x.pos1.dims();
    let device = x.pos1.device();
    let ones = Tensor::<2>::ones([b, n], &device) / n as f32; // [B, N]
    let (r_all, t_all) = weighted_kabsch(x.pos1.clone(), warped.clone(), ones.clone(), ones, DEFAULT_SQUARINGS);
    let rigid = transform_points(r_all.clone(), t_all.clone(), x.pos1.clone()) - x.pos1.clone(); // [B, N, 3]
    let proj = (rigid * x.unit1.clone()).sum_dim(2).reshape([b, n]).detach(); // [B, N]
    let res = x.v_r.clone() * x.dt.clone() - proj; // [B, N]
    // |res / v_r| < thr; v_r = 0 gives inf/NaN, which is never an inlier.
    let inlier = (res / x.v_r.clone()).abs().lower_elem(cfg.rigid_threshold); // [B, N]
    let m = inlier.clone().float(); // [B, N]
    let count = m.clone().sum_dim(1); // [B, 1]
    let use_inliers = count.clone().greater_elem(cfg.rigid_fraction * n as f32); // [B, 1]
    let (wc, wv) = if cfg.raflow_official_centroid {
        (m.clone() / n as f32, m.clone())
    } else {
        let w = m.clone() / count.clamp_min(1.0);
        (w.clone(), w)
    };
    let (r_in, t_in) = weighted_kabsch(x.pos1.clone(), warped, wc, wv, DEFAULT_SQUARINGS);
    let rigid_in = transform_points(r_in.clone(), t_in.clone(), x.pos1.clone()) - x.pos1.clone(); // [B, N, 3]
    let take = inlier.clone().bool_and(use_inliers.clone().expand([b, n])); // [B, N]
    let flow = flow_init
        .clone()
        .mask_where(take.unsqueeze_dim::<3>(2).expand([b, n, 3]), rigid_in);
    let r = r_all.mask_where(use_inliers.clone().unsqueeze_dim::<3>(2).expand([b, 3, 3]), r_in);
    let t = t_all.mask_where(use_inliers.expand([b, 3]), t_in);
    Output {
        flow,
        flow_init,
        static_logit: None,
        static_prob: None,
        rotation: r,
        translation: t,
        static_mask: inlier,
        hidden: None,
    }
}

#[cfg(test)]
pub(crate) mod tests;
