//! The GPU path (burn's wgpu backend) against the CPU path (flex): the same weights and the same
//! inputs give the same outputs, losses and gradients. Built only with `--features gpu`
//! (`required-features` in Cargo.toml) and needs a wgpu adapter: a GPU, or Mesa's lavapipe,
//! which runs the same shaders on the CPU (`.ci/run` installs it when no Vulkan device exists).
//!
//! "Relative difference" here is `max |gpu − cpu| / max |cpu|` over a tensor: the error on the
//! scale of the tensor, which stays meaningful for entries near zero (an entrywise ratio would
//! not). The translation and the refined flow are differences of positions tens of metres long
//! (T̂'s translation is a centroid minus a rotated centroid; a static point's flow is
//! `R·p + t − p`), so float32 rounding leaves them an absolute error of a few units in the last
//! place of the coordinates on any device; theirs is measured on the scale of the coordinates
//! (`max |gpu − cpu| / max |pos1|`), and printed in metres too. Every test prints its figures;
//! run with `--nocapture` to see them.

use burn::module::{ModuleVisitor, Param, ParamId};
use burn::optim::GradientsParams;
use burn::prelude::*;
use cmflow_nn::batch::pair_input;
use cmflow_nn::bench::random_cloud;
use cmflow_nn::loss::{CameraModel, Supervision, build_targets, total_loss};
use cmflow_nn::model::{ForwardOptions, ModelConfig, ModelKind, Network, Output, PairInput, SizePreset};
use cmflow_nn::train::{TrainConfig, validation_set};
use cmflow_supervision::{Compat, MotionLabelParams};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

mod common;

/// Outputs may differ by this much (relative, see the module doc).
const FORWARD_TOLERANCE: f64 = 1e-4;
/// Losses may differ by this much.
const GRADIENT_TOLERANCE: f64 = 1e-3;
/// Each parameter's gradient may differ by this much, relative to the largest gradient value of
/// the whole network. Relative to the parameter's own largest value the difference means
/// little where the true gradient is nearly 0: batch norm's β feeding another batch norm has a
/// gradient that is exactly 0 but for the ReLU between them, so what both devices compute there
/// is mostly float32 rounding (up to 7e-2 of its own scale on lavapipe, 2026-12-22). The
/// first layers' weight gradients are a difference of two large sums in the factorised set
/// conv: measured against the direct formulation, where both devices agree to 2e-4, the CPU's
/// fused kernels were within 1.1e-3 of it and the GPU's factorised gradients up to 4.5e-2 off
/// (`enc2.scales.2.first`, 3.4e-2 of the network's largest gradient; lavapipe, 2026-12-22).
/// That is the GPU path's float32 cancellation, not a wrong gradient (which is off by far
/// more, and fails the cosine); the CLI's GPU test also compares a trained epoch.
const PARAMETER_GRADIENT_TOLERANCE: f64 = 5e-2;
/// The cosine between the CPU's and the GPU's whole gradients (all parameters) must exceed this.
const GRADIENT_COSINE: f64 = 0.9999;

fn gpu() -> Device {
    let device = cmflow_nn::gpu_device().unwrap_or_else(|e| panic!("the GPU tests need a wgpu adapter: {e}"));
    eprintln!("wgpu adapter: {}", cmflow_nn::device_name(&device));
    device
}

fn host<const D: usize>(t: Tensor<D>) -> Vec<f32> {
    t.into_data().convert::<f32>().try_to_vec::<f32>().expect("f32 data")
}

/// `max |a − b| / max |b|` (0 when both are zero).
fn relative_difference(a: &[f32], b: &[f32]) -> f64 {
    assert_eq!(a.len(), b.len(), "shapes differ");
    let scale = b.iter().fold(0.0f64, |m, &v| m.max(v.abs() as f64));
    let diff = a
        .iter()
        .zip(b)
        .fold(0.0f64, |m, (&x, &y)| m.max((x as f64 - y as f64).abs()));
    if scale == 0.0 { diff } else { diff / scale }
}

/// A random radar-like pair batch of `b` clouds of `n` and `m` points on `device`.
fn random_pair(b: usize, n: usize, m: usize, cfg: &ModelConfig, device: &Device) -> PairInput {
    let mut rng = ChaCha8Rng::seed_from_u64(11);
    let c1: Vec<Vec<[f32; 5]>> = (0..b).map(|_| random_cloud(&mut rng, n)).collect();
    let c2: Vec<Vec<[f32; 5]>> = (0..b).map(|_| random_cloud(&mut rng, m)).collect();
    let r1: Vec<&[[f32; 5]]> = c1.iter().map(Vec::as_slice).collect();
    let r2: Vec<&[[f32; 5]]> = c2.iter().map(Vec::as_slice).collect();
    pair_input(&r1, &r2, &vec![0.1; b], &cfg.neighbor_spec(), device).expect("a valid batch")
}

/// Two forward passes (the second carries the first's GRU state, so CMFlow(T)'s temporal path
/// runs), in eval mode; returns the second.
fn two_passes(net: &Network, cfg: &ModelConfig, x: &PairInput) -> Output {
    let first = net.forward(cfg, x, &ForwardOptions::default());
    let opts = ForwardOptions {
        hidden: first.hidden,
        ..Default::default()
    };
    net.forward(cfg, x, &opts)
}

/// The host copies of the outputs compared on their own scale, by name.
fn comparable(out: &Output) -> Vec<(&'static str, Vec<f32>)> {
    let mut v = vec![
        ("flow_init", host(out.flow_init.clone())),
        ("rotation", host(out.rotation.clone())),
    ];
    if let Some(p) = &out.static_prob {
        v.push(("static_prob", host(p.clone())));
    }
    if let Some(h) = &out.hidden {
        v.push(("hidden", host(h.clone())));
    }
    v
}

fn mask(out: &Output) -> Vec<bool> {
    host(out.static_mask.clone().float())
        .into_iter()
        .map(|v| v > 0.5)
        .collect()
}

/// Forward outputs of `kind` (small widths) at batch `b`, `n` → `m` points: GPU equals CPU.
fn forward_agrees(kind: ModelKind, b: usize, n: usize, m: usize) {
    let gpu = gpu();
    let cpu = Device::flex();
    let cfg = ModelConfig::new(kind, SizePreset::Small);
    let x_cpu = random_pair(b, n, m, &cfg, &cpu);
    let coordinate_scale = host(x_cpu.pos1.clone())
        .iter()
        .fold(0.0f64, |s, &v| s.max(v.abs() as f64));
    let out_cpu = two_passes(&cfg.init(3, &cpu), &cfg, &x_cpu);
    let out_gpu = two_passes(&cfg.init(3, &gpu), &cfg, &random_pair(b, n, m, &cfg, &gpu));
    let on_coordinate_scale = |name: &str, g: &[f32], c: &[f32]| {
        let metres = relative_difference(g, c) * c.iter().fold(0.0f64, |s, &v| s.max(v.abs() as f64));
        let rel = metres / coordinate_scale;
        eprintln!(
            "{kind:?} B={b} N={n} M={m}: {name} difference {metres:.2e} m, {rel:.2e} of the coordinates' {coordinate_scale:.1} m"
        );
        assert!(rel <= FORWARD_TOLERANCE, "{kind:?} {name}: {rel:e}");
    };
    on_coordinate_scale(
        "translation",
        &host(out_gpu.translation.clone()),
        &host(out_cpu.translation.clone()),
    );
    for ((name, c), (_, g)) in comparable(&out_cpu).iter().zip(comparable(&out_gpu)) {
        let rel = relative_difference(&g, c);
        eprintln!("{kind:?} B={b} N={n} M={m}: {name} relative difference {rel:.2e}");
        assert!(rel <= FORWARD_TOLERANCE, "{kind:?} {name}: {rel:e}");
    }
    // The refined flow takes the rigid flow where the static mask is on; a score within float
    // noise of the threshold may flip it, so compare the flow where the masks agree and allow
    // flips only there.
    let (mask_cpu, mask_gpu) = (mask(&out_cpu), mask(&out_gpu));
    let probs = out_cpu.static_prob.as_ref().map(|p| host(p.clone()));
    let flipped: Vec<usize> = (0..mask_cpu.len()).filter(|&i| mask_cpu[i] != mask_gpu[i]).collect();
    for &i in &flipped {
        let near = probs
            .as_ref()
            .is_some_and(|p| (p[i] - cfg.static_threshold).abs() < 1e-3);
        assert!(
            near,
            "{kind:?}: the static mask of point {i} differs away from the threshold"
        );
    }
    let (flow_cpu, flow_gpu) = (host(out_cpu.flow), host(out_gpu.flow));
    let keep = |f: &[f32]| -> Vec<f32> {
        f.chunks_exact(3)
            .enumerate()
            .filter(|(i, _)| !flipped.contains(i))
            .flat_map(|(_, p)| p.to_vec())
            .collect()
    };
    eprintln!(
        "{kind:?} B={b} N={n} M={m}: {} of {} static-mask flips",
        flipped.len(),
        mask_cpu.len()
    );
    on_coordinate_scale("flow", &keep(&flow_gpu), &keep(&flow_cpu));
}

#[test]
fn cmflow_forward_matches_cpu() {
    forward_agrees(ModelKind::Cmflow, 1, 37, 41);
    forward_agrees(ModelKind::Cmflow, 4, 64, 64);
}

#[test]
fn cmflow_t_forward_matches_cpu() {
    forward_agrees(ModelKind::CmflowT, 1, 37, 41);
    forward_agrees(ModelKind::CmflowT, 4, 64, 64);
}

#[test]
fn raflow_forward_matches_cpu() {
    forward_agrees(ModelKind::Raflow, 1, 37, 41);
    forward_agrees(ModelKind::Raflow, 4, 64, 64);
}

/// Every float parameter's gradient (on the host) by module path; `None` where it has none.
type NamedGradients = Vec<(String, Option<Vec<f32>>)>;

/// Collects every float parameter's gradient (by module path) from `grads`.
struct GradientCollector<'a> {
    grads: &'a GradientsParams,
    path: Vec<String>,
    out: NamedGradients,
}

impl ModuleVisitor for GradientCollector<'_> {
    fn enter_module(&mut self, name: &str, _container_type: &str) {
        self.path.push(name.to_owned());
    }

    fn exit_module(&mut self, _name: &str, _container_type: &str) {
        self.path.pop();
    }

    fn visit_float<const D: usize>(&mut self, param: &Param<Tensor<D>>) {
        let id: ParamId = param.id;
        let grad = self.grads.get::<D>(id).map(host);
        self.out.push((self.path.join("."), grad));
    }
}

/// One training step's loss and gradients of `kind` under `supervision` on a real batch of the
/// tiny store.
fn loss_and_gradients(
    kind: ModelKind,
    supervision: Supervision,
    samples: &[cmflow_samples::Sample],
    device: &Device,
) -> (f32, NamedGradients) {
    let ad = device.clone().autodiff();
    let cfg = ModelConfig::new(kind, SizePreset::Small);
    let net = cfg.init(5, &ad);
    let r1: Vec<&[[f32; 5]]> = samples.iter().map(|s| s.pc1.as_slice()).collect();
    let r2: Vec<&[[f32; 5]]> = samples.iter().map(|s| s.pc2.as_slice()).collect();
    let dts: Vec<f32> = samples.iter().map(|s| s.info.dt as f32).collect();
    let x = pair_input(&r1, &r2, &dts, &cfg.neighbor_spec(), &ad).expect("a valid batch");
    let opts = vec![None; samples.len()];
    let params = MotionLabelParams::default();
    let targets = build_targets(
        samples,
        &opts,
        &[],
        supervision,
        Compat::Fixed,
        &CameraModel::default(),
        &params,
        &ad,
    )
    .expect("targets of supervision o");
    let fwd = ForwardOptions {
        static_label: targets.static_label.clone(),
        ..Default::default()
    };
    let out = net.forward(&cfg, &x, &fwd);
    let weights = supervision.effective_weights(&TrainConfig::default().loss_weights);
    let loss = total_loss(&out, &x.pos1, &x.pos2, &targets, &weights).total;
    let value = host(loss.clone())[0];
    let grads = GradientsParams::from_grads(loss.backward(), &net);
    let mut collector = GradientCollector {
        grads: &grads,
        path: Vec::new(),
        out: Vec::new(),
    };
    net.visit(&mut collector);
    (value, collector.out)
}

fn gradients_agree(kind: ModelKind, supervision: &str) {
    let supervision: Supervision = supervision.parse().expect("a supervision");
    let dir = tempfile::tempdir().expect("a temp dir");
    let store = common::make_store(dir.path());
    let cfg = TrainConfig {
        points: 48,
        ..TrainConfig::default()
    };
    let samples: Vec<_> = validation_set(&cfg, &store)
        .expect("the val split")
        .into_iter()
        .take(4)
        .collect();
    let (loss_cpu, grads_cpu) = loss_and_gradients(kind, supervision, &samples, &Device::flex());
    let (loss_gpu, grads_gpu) = loss_and_gradients(kind, supervision, &samples, &gpu());
    let rel = relative_difference(&[loss_gpu], &[loss_cpu]);
    eprintln!("{kind:?} training step: loss {loss_cpu} (cpu) vs {loss_gpu} (gpu), relative difference {rel:.2e}");
    assert!(rel <= GRADIENT_TOLERANCE, "{kind:?} loss: {rel:e}");
    assert_eq!(grads_cpu.len(), grads_gpu.len());
    let mut worst = (0.0f64, String::new());
    let mut compared = 0;
    let (mut dot, mut norm_c, mut norm_g) = (0.0f64, 0.0f64, 0.0f64);
    let scale = grads_cpu
        .iter()
        .filter_map(|(_, c)| c.as_ref())
        .flatten()
        .fold(0.0f64, |m, &v| m.max(f64::from(v).abs()));
    for ((name, c), (_, g)) in grads_cpu.iter().zip(&grads_gpu) {
        match (c, g) {
            (Some(c), Some(g)) => {
                for (&a, &b) in c.iter().zip(g) {
                    dot += f64::from(a) * f64::from(b);
                    norm_c += f64::from(a) * f64::from(a);
                    norm_g += f64::from(b) * f64::from(b);
                }
                let own = relative_difference(g, c);
                let largest = c.iter().fold(0.0f64, |m, &v| m.max(f64::from(v).abs()));
                let rel = own * largest / scale.max(f64::MIN_POSITIVE);
                assert!(
                    rel <= PARAMETER_GRADIENT_TOLERANCE,
                    "{kind:?} gradient of {name}: {rel:e} of the network's largest gradient ({own:e} of its own)"
                );
                if rel > worst.0 {
                    worst = (rel, name.clone());
                }
                compared += 1;
            }
            (None, None) => {}
            _ => panic!("{kind:?}: {name} has a gradient on one device only"),
        }
    }
    assert!(compared > 20, "only {compared} gradients compared");
    let cosine = dot / (norm_c.sqrt() * norm_g.sqrt()).max(f64::MIN_POSITIVE);
    assert!(
        cosine >= GRADIENT_COSINE,
        "{kind:?}: the whole gradients' cosine is {cosine}"
    );
    eprintln!("{kind:?} training step: the whole gradients' cosine {cosine:.7}");
    eprintln!(
        "{kind:?} training step: {compared} parameter gradients, max relative difference {:.2e} ({})",
        worst.0, worst.1
    );
}

/// CMFlow under the odometer cue: the self-supervised terms, L_ego and L_seg.
#[test]
fn cmflow_training_step_matches_cpu() {
    gradients_agree(ModelKind::Cmflow, "o");
}

/// RaFlow: its self-supervised terms only.
#[test]
fn raflow_training_step_matches_cpu() {
    gradients_agree(ModelKind::Raflow, "none");
}
