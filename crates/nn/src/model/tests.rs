use super::*;
use crate::batch::pair_input;
use crate::kernels::Act;
use burn::tensor::activation::relu;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

pub(crate) fn random_cloud(rng: &mut ChaCha8Rng, n: usize) -> Vec<[f32; 5]> {
    (0..n)
        .map(|_| {
            [
                rng.random_range(2.0..25.0),
                rng.random_range(-8.0..8.0),
                rng.random_range(-1.5..1.5),
                rng.random_range(-20.0..20.0),
                rng.random_range(-5.0..5.0),
            ]
        })
        .collect()
}

pub(crate) fn random_input(seed: u64, b: usize, n: usize, m: usize, cfg: &ModelConfig, device: &Device) -> PairInput {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let c1: Vec<Vec<[f32; 5]>> = (0..b).map(|_| random_cloud(&mut rng, n)).collect();
    let c2: Vec<Vec<[f32; 5]>> = (0..b).map(|_| random_cloud(&mut rng, m)).collect();
    let r1: Vec<&[[f32; 5]]> = c1.iter().map(Vec::as_slice).collect();
    let r2: Vec<&[[f32; 5]]> = c2.iter().map(Vec::as_slice).collect();
    pair_input(&r1, &r2, &vec![0.1; b], &cfg.neighbor_spec(), device).unwrap()
}

/// `n` seeded points and their ball-query grouping (radius 4, `k` slots), checked to pad some
/// lists, so that the tests exercise the repeated slots.
fn padded_grouping(rng: &mut ChaCha8Rng, n: usize, k: usize, dev: &Device) -> (Vec<[f32; 3]>, grouping::Grouping) {
    let pts: Vec<[f32; 3]> = random_cloud(rng, n).iter().map(cmflow_samples::point_xyz).collect();
    let g = grouping::Grouping::new(&crate::neighbors::ball_query(&pts, 4.0, k), k, dev);
    assert!(g.pairs() < n * k, "the ball query should pad some lists");
    (pts, g)
}

/// A tensor of standard-normal draws from a seeded stream (Box–Muller), so that every test
/// input is the same on every run and machine; burn's `Tensor::random` draws from an unseeded
/// global generator.
fn normal<const D: usize>(seed: u64, shape: [usize; D], device: &Device) -> Tensor<D> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let len: usize = shape.iter().product();
    let draws: Vec<f32> = (0..len)
        .map(|_| {
            let u1: f64 = 1.0 - rng.random::<f64>(); // (0, 1]: the logarithm stays finite
            let u2: f64 = rng.random();
            ((-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos()) as f32
        })
        .collect();
    Tensor::from_data(TensorData::new(draws, shape), device)
}

fn values<const D: usize>(t: Tensor<D>) -> Vec<f32> {
    t.into_data().try_to_vec::<f32>().unwrap()
}

/// `r` with its entries set to zero where the pre-activation `pre` lies within `width` of
/// ReLU's kink. Two paths that round differently may put such an entry on different sides of
/// the kink and so disagree on its gradient by the whole upstream value; with a zero upstream
/// value there, the side taken no longer matters, while every other entry (all but a tiny
/// share, asserted) still checks the gradient.
fn vanish_near_kink(r: Tensor<2>, pre: &[f32], width: f32) -> Tensor<2> {
    let mask: Vec<f32> = pre.iter().map(|p| if p.abs() < width { 0.0 } else { 1.0 }).collect();
    let zeroed = mask.iter().filter(|m| **m == 0.0).count();
    assert!(
        zeroed * 100 < pre.len(),
        "{zeroed} of {} entries near the kink: the test no longer checks much",
        pre.len()
    );
    let (shape, device) = (r.dims(), r.device());
    r * Tensor::<2>::from_data(TensorData::new(mask, shape), &device)
}

/// Batch-norm pre-activations in f64 on the host: row `u` of `x` (`[U, C]`, row-major) stands
/// for `weight[u]` identical rows; biased variance, as in training mode.
fn bn_pre_activation(x: &[f32], weight: &[f32], c: usize, gamma: &[f32], beta: &[f32], eps: f64) -> Vec<f32> {
    let total: f64 = weight.iter().map(|w| *w as f64).sum();
    let mut out = vec![0.0f32; x.len()];
    for j in 0..c {
        let column = || {
            x.iter()
                .skip(j)
                .step_by(c)
                .map(|v| *v as f64)
                .zip(weight.iter().map(|w| *w as f64))
        };
        let mean = column().map(|(v, w)| v * w).sum::<f64>() / total;
        let var = column().map(|(v, w)| w * (v - mean).powi(2)).sum::<f64>() / total;
        let scale = gamma[j] as f64 / (var + eps).sqrt();
        for (u, (v, _)) in column().enumerate() {
            out[u * c + j] = ((v - mean) * scale + beta[j] as f64) as f32;
        }
    }
    out
}

fn rel_diff(a: &[f32], b: &[f32]) -> f32 {
    let scale = a.iter().fold(0.0f32, |m, v| m.max(v.abs())).max(1e-6);
    a.iter().zip(b).fold(0.0f32, |m, (x, y)| m.max((x - y).abs())) / scale
}

#[test]
fn parameter_counts_match_spec() {
    let dev = Device::flex();
    let count = |kind| trainable_params(&ModelConfig::new(kind, SizePreset::Paper).init(0, &dev));
    assert_eq!(count(ModelKind::Cmflow), 4_228_560);
    assert_eq!(count(ModelKind::Raflow), 4_055_568);
    assert_eq!(count(ModelKind::CmflowT), 4_623_312);
    // Parts of SPEC §2.2's table.
    let net = ModelConfig::new(ModelKind::Cmflow, SizePreset::Paper).init(0, &dev);
    assert_eq!(trainable_params(&net.enc1), 64_768);
    assert_eq!(trainable_params(&net.cost), 1_061_072);
    assert_eq!(trainable_params(&net.enc2), 2_756_608);
    assert_eq!(trainable_params(&net.flow_head), 173_120);
    assert_eq!(net.motion_head.as_ref().map(trainable_params), Some(172_992));
    // burn's num_params adds the BN running mean and variance (buffers in PyTorch).
    assert!(net.num_params() > trainable_params(&net));
}

#[test]
fn factorised_first_layers_equal_direct() {
    // Inference (running statistics) on the plain device, and training-mode batch norm on the
    // autodiff device: both must agree to 1e-4 relative.
    for dev in [Device::flex(), Device::flex().autodiff()] {
        let cfg = ModelConfig::new(ModelKind::Cmflow, SizePreset::Small);
        let net = cfg.init(3, &dev);
        let x = random_input(11, 2, 40, 35, &cfg, &dev);
        let fac = net.forward(&cfg, &x, &ForwardOptions::default());
        let dir = net.forward(
            &cfg,
            &x,
            &ForwardOptions {
                direct: true,
                ..Default::default()
            },
        );
        let a = values(fac.flow_init);
        let b = values(dir.flow_init);
        assert!(rel_diff(&a, &b) < 1e-4, "flow: {}", rel_diff(&a, &b));
        let a = values(fac.static_logit.unwrap());
        let b = values(dir.static_logit.unwrap());
        assert!(rel_diff(&a, &b) < 1e-4, "logit: {}", rel_diff(&a, &b));
    }
}

#[test]
fn factorised_set_conv_scale_equals_direct() {
    // One scale with C = 1027 input channels, like encoder 2's first layer.
    let dev = Device::flex();
    let mut init = init::Init::new(5, &dev);
    let scale = encoder::SetConvScale::new(&mut init, 1027, &[64, 32], &[16]);
    let mut rng = ChaCha8Rng::seed_from_u64(1);
    let n = 30;
    let pts: Vec<[f32; 3]> = random_cloud(&mut rng, n)
        .iter()
        .map(cmflow_samples::point_xyz)
        .collect();
    let feat: Vec<f32> = (0..n * 1027).map(|_| rng.random_range(-1.0..1.0)).collect();
    let idx = crate::neighbors::ball_query(&pts, 8.0, 8);
    let xyz = crate::batch::tensor3(&[pts], &dev).reshape([n, 3]);
    let f = Tensor::<2>::from_data(TensorData::new(feat, [n, 1027]), &dev);
    let g = grouping::Grouping::new(&idx, 8, &dev);
    assert!(g.pairs() < n * 8, "the test should have padded repeats");
    let xf = Tensor::cat(vec![xyz.clone(), f.clone()], 1);
    let a = values(scale.forward(xyz.clone(), xf, &g));
    let b = values(scale.forward_direct(xyz, f, &g));
    assert!(rel_diff(&a, &b) < 1e-4, "{}", rel_diff(&a, &b));
}

#[test]
fn same_seed_same_model() {
    let dev = Device::flex();
    let cfg = ModelConfig::new(ModelKind::CmflowT, SizePreset::Small);
    let x = random_input(2, 1, 25, 30, &cfg, &dev);
    let a = cfg.init(42, &dev);
    let b = cfg.init(42, &dev);
    let c = cfg.init(43, &dev);
    let wa = values(a.enc2.scales[1].first.linear.weight.val());
    assert_eq!(wa, values(b.enc2.scales[1].first.linear.weight.val()));
    assert_ne!(wa, values(c.enc2.scales[1].first.linear.weight.val()));
    let fa = values(a.forward(&cfg, &x, &ForwardOptions::default()).flow);
    let fb = values(b.forward(&cfg, &x, &ForwardOptions::default()).flow);
    assert_eq!(fa, fb);
}

#[test]
fn inference_any_point_count_all_models() {
    let dev = Device::flex();
    for kind in [ModelKind::Cmflow, ModelKind::CmflowT, ModelKind::Raflow] {
        let cfg = ModelConfig::new(kind, SizePreset::Small);
        let net = cfg.init(1, &dev);
        for (n, m) in [(1, 1), (3, 7), (50, 20)] {
            let x = random_input(n as u64, 1, n, m, &cfg, &dev);
            let out = net.forward(&cfg, &x, &ForwardOptions::default());
            assert_eq!(out.flow.dims(), [1, n, 3]);
            assert!(values(out.flow).iter().all(|v| v.is_finite()), "{kind:?} n={n}");
            assert!(values(out.rotation).iter().all(|v| v.is_finite()));
            if kind == ModelKind::CmflowT {
                assert_eq!(out.hidden.map(|h| h.dims()), Some([1, 32 * 4]));
            }
        }
    }
}

#[test]
fn refinement_replaces_exactly_the_static_points() {
    let dev = Device::flex();
    let pos = crate::batch::tensor3(&[vec![[1.0, 2.0, 3.0], [4.0, 5.0, 6.0], [-1.0, 0.5, 2.0]]], &dev);
    let init = crate::batch::tensor3(&[vec![[9.0, 9.0, 9.0]; 3]], &dev);
    // R = rotation of 90° about z, t = (1, 0, 0).
    let r = Tensor::<3>::from_data(
        TensorData::new(vec![0.0f32, -1.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 1.0], [1, 3, 3]),
        &dev,
    );
    let t = Tensor::<2>::from_data(TensorData::new(vec![1.0f32, 0.0, 0.0], [1, 3]), &dev);
    let mask = Tensor::<2>::from_data(TensorData::new(vec![0.9f32, 0.1, 0.6], [1, 3]), &dev).greater_elem(0.5);
    let f = values(refine(&pos, &init, &r, &t, &mask));
    // Point 0: R·(1,2,3) + t − p = (−2+1−1, 1−2, 0) = (−2, −1, 0).
    assert_eq!(&f[0..3], &[-2.0, -1.0, 0.0]);
    assert_eq!(&f[3..6], &[9.0, 9.0, 9.0]);
    // Point 2: R·(−1, 0.5, 2) + t − p = (−0.5+1+1, −1−0.5, 0) = (1.5, −1.5, 0).
    assert_eq!(&f[6..9], &[1.5, -1.5, 0.0]);
}

#[test]
fn gru_cell_follows_pytorch_equations() {
    let dev = Device::flex();
    let mut init = init::Init::new(9, &dev);
    let gru = heads::GruCell::new(&mut init, 4, 4);
    let x = Tensor::<2>::from_data(TensorData::new(vec![0.5f32, -1.0, 0.25, 2.0], [1, 4]), &dev);
    let h = Tensor::<2>::from_data(TensorData::new(vec![0.1f32, 0.2, -0.3, 0.4], [1, 4]), &dev);
    let out = values(gru.forward(x.clone(), h.clone()));
    // Reference in plain f64 from the same weights.
    let wi = values(gru.input.weight.val());
    let bi = values(gru.input.bias.as_ref().unwrap().val());
    let wh = values(gru.hidden.weight.val());
    let bh = values(gru.hidden.bias.as_ref().unwrap().val());
    let (xv, hv) = (values(x), values(h));
    let lin = |w: &[f32], b: &[f32], v: &[f32], o: usize| {
        (0..4).map(|i| w[i * 12 + o] as f64 * v[i] as f64).sum::<f64>() + b[o] as f64
    };
    let sig = |v: f64| 1.0 / (1.0 + (-v).exp());
    for j in 0..4 {
        let r = sig(lin(&wi, &bi, &xv, j) + lin(&wh, &bh, &hv, j));
        let z = sig(lin(&wi, &bi, &xv, 4 + j) + lin(&wh, &bh, &hv, 4 + j));
        let nn = (lin(&wi, &bi, &xv, 8 + j) + r * lin(&wh, &bh, &hv, 8 + j)).tanh();
        let expect = (1.0 - z) * nn + z * hv[j] as f64;
        assert!((out[j] as f64 - expect).abs() < 1e-5, "{j}: {} vs {expect}", out[j]);
    }
}

#[test]
fn custom_batch_norm_matches_burn() {
    let ad = Device::flex().autodiff();
    let mut init = init::Init::new(4, &ad);
    let layer = layers::ConvBnRelu::new(&mut init, 7, 5);
    let x = (normal::<2>(101, [300, 7], &ad) * 3.0 + 2.0).require_grad();
    // The pre-activations, from an identical layer (this one's running statistics must see
    // exactly one update).
    let pre = {
        let twin = layers::ConvBnRelu::new(&mut init::Init::new(4, &ad), 7, 5);
        values(twin.bn.forward(twin.linear.forward(x.clone())))
    };
    let r = vanish_near_kink(normal::<2>(102, [300, 5], &ad), &pre, 1e-3);
    // Training mode: output, input gradient and running statistics against burn's BatchNorm.
    let ours = layer.forward(x.clone());
    let gx_ours = x.grad(&(ours.clone() * r.clone()).sum().backward()).unwrap();
    let theirs = relu(layer.bn.forward(layer.linear.forward(x.clone())));
    let gx_theirs = x.grad(&(theirs.clone() * r.clone()).sum().backward()).unwrap();
    assert!(rel_diff(&values(ours), &values(theirs)) < 1e-5);
    let (a, b) = (values(gx_ours), values(gx_theirs));
    assert!(rel_diff(&a, &b) < 1e-4, "grad {}", rel_diff(&a, &b));
    // Both updated the running statistics once from the same batch: ours then burn's, so the
    // variance after two identical updates is v·0.81 + s·0.19 either way; compare with a fresh
    // layer updated by burn twice.
    let mut init2 = init::Init::new(4, &ad);
    let twice = layers::ConvBnRelu::new(&mut init2, 7, 5);
    let _ = twice.bn.forward(twice.linear.forward(x.clone()));
    let _ = twice.bn.forward(twice.linear.forward(x.clone()));
    let v = |bn: &burn::nn::BatchNorm| {
        (
            values(bn.running_mean.value_sync()),
            values(bn.running_var.value_sync()),
        )
    };
    let ((m1, v1), (m2, v2)) = (v(&layer.bn), v(&twice.bn));
    assert!(
        rel_diff(&m1, &m2) < 1e-5 && rel_diff(&v1, &v2) < 1e-5,
        "{m1:?} {m2:?} {v1:?} {v2:?}"
    );
    // Eval mode (running statistics, folded into the weights) on the plain device.
    let plain = layer.valid();
    let xp = x.inner();
    let a = values(plain.forward(xp.clone()));
    let b = values(relu(plain.bn.forward(plain.linear.forward(xp))));
    assert!(rel_diff(&a, &b) < 1e-5, "eval {}", rel_diff(&a, &b));
}

#[test]
fn slot_major_set_conv_equals_query_major_reference() {
    // The original query-major formulation with burn's BatchNorm, against the slot-major
    // factorised scale, in training mode (autodiff) and eval mode.
    for dev in [Device::flex().autodiff(), Device::flex()] {
        let mut init = init::Init::new(8, &dev);
        let scale = encoder::SetConvScale::new(&mut init, 5, &[16, 12, 8], &[6]);
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        let n = 40;
        let k = 6;
        let pts: Vec<[f32; 3]> = random_cloud(&mut rng, n)
            .iter()
            .map(cmflow_samples::point_xyz)
            .collect();
        let feat: Vec<f32> = (0..n * 5).map(|_| rng.random_range(-1.0..1.0)).collect();
        let qm = crate::neighbors::ball_query(&pts, 6.0, k);
        let xyz = crate::batch::tensor3(&[pts], &dev).reshape([n, 3]);
        let f = Tensor::<2>::from_data(TensorData::new(feat, [n, 5]), &dev);
        let idx_qm = Tensor::<1, Int>::from_data(
            TensorData::new(qm.iter().map(|&i| i as i64).collect::<Vec<_>>(), [n * k]),
            &dev,
        );
        let grouping = grouping::Grouping::new(&qm, k, &dev);
        assert!(grouping.pairs() < n * k, "the test should have padded repeats");
        let reference = {
            let off = (xyz.clone().select(0, idx_qm.clone()).reshape([n, k, 3]) - xyz.clone().reshape([n, 1, 3]))
                .reshape([n * k, 3]);
            let g = Tensor::cat(vec![off, f.clone().select(0, idx_qm)], 1);
            let block = |l: &layers::ConvBnRelu, h: Tensor<2>| relu(l.bn.forward(l.linear.forward(h)));
            let mut h = block(&scale.first, g);
            for l in &scale.mlp {
                h = block(l, h);
            }
            let [_, c] = h.dims();
            let mut y = h.reshape([n, k, c]).max_dim(1).reshape([n, c]);
            for l in &scale.mlp2 {
                y = block(l, y);
            }
            y
        };
        let xf = Tensor::cat(vec![xyz.clone(), f.clone()], 1);
        let ours = scale.forward(xyz.clone(), xf, &grouping);
        let direct = scale.forward_direct(xyz, f, &grouping);
        let r = values(reference);
        assert!(rel_diff(&values(ours), &r) < 1e-4, "autodiff {}", dev.is_autodiff());
        assert!(rel_diff(&values(direct), &r) < 1e-4);
    }
}

#[test]
fn leaky_relu_is_exact() {
    let dev = Device::flex();
    let x = Tensor::<2>::from_data(
        TensorData::new(vec![-3.7f32, -1e-30, 0.0, 2.5, -0.1, 1e30], [2, 3]),
        &dev,
    );
    let ad = Device::flex().autodiff();
    let ours = values(layers::leaky_relu(Tensor::from_data(x.to_data(), &ad), 0.1));
    let theirs = values(burn::tensor::activation::leaky_relu(x, 0.1));
    assert_eq!(ours, theirs);
}

#[test]
fn param_ids_are_stable_across_inits() {
    let dev = Device::flex();
    let cfg = ModelConfig::new(ModelKind::CmflowT, SizePreset::Small);
    // Trainable parameters only: batch-norm running statistics keep burn's own ids (the
    // optimiser never sees them).
    struct Ids(Vec<u64>, Vec<String>);
    impl burn::module::ModuleVisitor for Ids {
        fn enter_module(&mut self, name: &str, _container_type: &str) {
            self.1.push(name.to_owned());
        }
        fn exit_module(&mut self, _name: &str, _container_type: &str) {
            self.1.pop();
        }
        fn visit_float<const D: usize>(&mut self, p: &burn::module::Param<Tensor<D>>) {
            if !self.1.last().is_some_and(|n| n.starts_with("running_")) {
                self.0.push(p.id.val());
            }
        }
    }
    let ids = |seed| {
        let mut v = Ids(Vec::new(), Vec::new());
        cfg.init(seed, &dev).visit(&mut v);
        v.0
    };
    let a = ids(1);
    assert_eq!(a, ids(2));
    let mut sorted = a.clone();
    sorted.sort_unstable();
    sorted.dedup();
    assert_eq!(sorted.len(), a.len(), "ids are unique");
}

#[test]
fn deduplicated_training_gradients_equal_direct() {
    // Training mode: the factorised scale (distinct pairs, weighted batch statistics) and the
    // direct one (every padded slot) give the same input and weight gradients.
    let dev = Device::flex().autodiff();
    let mut init = init::Init::new(12, &dev);
    let scale = encoder::SetConvScale::new(&mut init, 4, &[16, 8], &[8]);
    let mut rng = ChaCha8Rng::seed_from_u64(5);
    let (n, k) = (50, 8);
    let (pts, g) = padded_grouping(&mut rng, n, k, &dev);
    let feat: Vec<f32> = (0..n * 4).map(|_| rng.random_range(-1.0..1.0)).collect();
    let xyz = crate::batch::tensor3(&[pts], &dev).reshape([n, 3]);
    let f = Tensor::<2>::from_data(TensorData::new(feat, [n, 4]), &dev).require_grad();
    let r = normal::<2>(103, [n, 8], &dev);
    let xf = Tensor::cat(vec![xyz.clone(), f.clone()], 1);
    let ga = (scale.forward(xyz.clone(), xf, &g) * r.clone()).sum().backward();
    let gb = (scale.forward_direct(xyz, f.clone(), &g) * r).sum().backward();
    let (a, b) = (values(f.grad(&ga).unwrap()), values(f.grad(&gb).unwrap()));
    assert!(rel_diff(&a, &b) < 1e-4, "input grad {}", rel_diff(&a, &b));
    let w = &scale.first.linear.weight;
    let (a, b) = (values(w.grad(&ga).unwrap()), values(w.grad(&gb).unwrap()));
    assert!(rel_diff(&a, &b) < 1e-4, "weight grad {}", rel_diff(&a, &b));
}

#[test]
fn max_over_slots_matches_max_dim() {
    for k in [1usize, 2, 3, 5, 8, 32] {
        let (r, c) = (7, 3);
        let dev = Device::flex();
        let x = normal::<2>(104, [k * r, c], &dev);
        let expect = values(x.clone().reshape([k, r * c]).max_dim(0).reshape([r, c]));
        assert_eq!(values(grouping::max_slots(x.clone(), k, r)), expect, "k = {k}");
        let ad = Device::flex().autodiff();
        let xa = Tensor::<2>::from_data(x.into_data(), &ad);
        assert_eq!(values(grouping::max_slots(xa, k, r)), expect, "k = {k}, autodiff");
    }
}

#[test]
fn split_global_columns_multiply_like_dense_rows() {
    let dev = Device::flex();
    let (b, r) = (3, 5);
    for (cl, g, at) in [(4usize, 2usize, 0usize), (4, 2, 1), (4, 2, 4), (0, 3, 0)] {
        let x = layers::PointInput {
            local: normal::<2>(105, [b * r, cl], &dev),
            global: Some((normal::<2>(106, [b, g], &dev), at)),
        };
        let w = normal::<2>(107, [cl + g, 6], &dev);
        let dense = x.dense();
        assert_eq!(dense.dims(), [b * r, cl + g]);
        let (a, d) = (values(x.matmul(w.clone())), values(dense.clone().matmul(w)));
        assert!(rel_diff(&a, &d) < 1e-5, "at {at}: {}", rel_diff(&a, &d));
        // Row 7 (cloud 1) carries cloud 1's global values at `at`.
        let row = values(dense.slice([7..8, at..at + g]));
        let glob = values(x.global.as_ref().unwrap().0.clone().slice([1..2, 0..g]));
        assert_eq!(row, glob);
    }
}

#[test]
fn fused_batch_norm_equals_composed_with_row_weights() {
    // The fused flex operation and the composed burn operations (the GPU path) on the same
    // de-duplicated rows: output, statistics and the gradients of input, γ and β.
    let ad = Device::flex().autodiff();
    let mut init = init::Init::new(9, &ad);
    let layer = layers::ConvBnRelu::new(&mut init, 6, 700); // rows span more than one block
    let (u, c) = (1100, 700);
    let host: Vec<f32> = (0..u).map(|i| 1.0 + (i % 4) as f32).collect();
    let total = host.iter().sum::<f32>() as usize;
    let weight = Tensor::<2>::from_data(TensorData::new(host.clone(), [1, u]), &ad);
    let host: std::sync::Arc<[f32]> = host.into();
    let rows = layers::Rows {
        weight: &weight,
        host: &host,
        total,
    };
    let x = (normal::<2>(108, [u, c], &ad) * 2.0 - 0.5).require_grad();
    let bn = &layer.bn;
    let pre = bn_pre_activation(
        &values(x.clone()),
        &host,
        c,
        &values(bn.gamma.val()),
        &values(bn.beta.val()),
        bn.epsilon,
    );
    let r = vanish_near_kink(normal::<2>(109, [u, c], &ad), &pre, 1e-3);
    for then_relu in [false, true] {
        let fused = fused::bn_train_flex(
            &x,
            &bn.gamma.val(),
            &bn.beta.val(),
            Some((&host, total)),
            bn.epsilon,
            then_relu,
        )
        .expect("flex autodiff takes the fused path");
        let (y, mean, var) = layers::bn_train_composed(bn, x.clone(), Some(rows), then_relu);
        let ga = (fused.y.clone() * r.clone()).sum().backward();
        let gb = (y.clone() * r.clone()).sum().backward();
        assert!(rel_diff(&values(fused.y), &values(y)) < 1e-5);
        assert!(rel_diff(&values(fused.mean), &values(mean.reshape([c]))) < 1e-5);
        assert!(rel_diff(&values(fused.var), &values(var.reshape([c]))) < 1e-5);
        macro_rules! grads {
            ($g:expr) => {
                [
                    values(x.grad(&$g).unwrap()),
                    values(bn.gamma.val().grad(&$g).unwrap()),
                    values(bn.beta.val().grad(&$g).unwrap()),
                ]
            };
        }
        for (name, (a, b)) in ["x", "gamma", "beta"]
            .iter()
            .zip(grads!(ga).iter().zip(grads!(gb).iter()))
        {
            assert!(
                rel_diff(a, b) < 1e-4,
                "{name} grad {} (relu {then_relu})",
                rel_diff(a, b)
            );
        }
    }
    // Not on the autodiff flex backend: no fused path (the caller composes).
    let plain = x.clone().inner();
    assert!(
        fused::bn_train_flex(
            &plain,
            &bn.gamma.val().inner(),
            &bn.beta.val().inner(),
            None,
            1e-5,
            true
        )
        .is_none()
    );
}

#[test]
fn fused_inference_kernels_equal_burn_ops() {
    let dev = Device::flex();
    let mut rng = ChaCha8Rng::seed_from_u64(8);
    let (n, k, c) = (120, 8, 33);
    let (_, g) = padded_grouping(&mut rng, n, k, &dev);
    let p = normal::<2>(110, [n, c], &dev);
    let q = normal::<2>(111, [n, c], &dev);
    let b = normal::<1>(112, [c], &dev);
    for then_relu in [false, true] {
        let act = |t: Tensor<2>| if then_relu { relu(t) } else { t };
        let fused = fused::gather_sub_flex(&p, &q, &g, then_relu).expect("plain flex");
        let burn_ops = act(p.clone().select(0, g.rows_j.clone()) - q.clone().select(0, g.rows_i.clone()));
        assert_eq!(values(fused.clone()), values(burn_ops));
        let fused_max = fused::gather_max_flex(&fused, &g, n, then_relu).expect("plain flex");
        let burn_max = act(grouping::max_slots(fused.clone().select(0, g.pad.clone()), k, n));
        assert_eq!(values(fused_max), values(burn_max));
        let kind = if then_relu {
            crate::kernels::Act::Relu
        } else {
            crate::kernels::Act::None
        };
        let fused_bias = fused::add_bias_flex(&p, &b, kind).expect("plain flex");
        assert_eq!(values(fused_bias), values(act(p.clone() + b.clone().reshape([1, c]))));
        let w = normal::<2>(113, [c, 17], &dev);
        let b17 = normal::<1>(114, [17], &dev);
        let fused_linear = fused::linear_flex(&p, &w, Some(&b17), kind).expect("plain flex");
        let burn_linear = act(p.clone().matmul(w.clone()) + b17.reshape([1, 17]));
        assert!(rel_diff(&values(fused_linear), &values(burn_linear)) < 1e-5);
    }
    // On the autodiff device the fused inference kernels step aside.
    let ad = Device::flex().autodiff();
    let pa = Tensor::<2>::from_data(p.into_data(), &ad);
    assert!(fused::gather_sub_flex(&pa, &pa, &g, true).is_none());
    assert!(fused::add_bias_flex(&pa, &Tensor::<1>::zeros([c], &ad), crate::kernels::Act::Relu).is_none());
    assert!(fused::linear_flex(&pa, &pa.clone().transpose(), None, crate::kernels::Act::None).is_none());
}

#[test]
fn fused_training_ops_equal_composed_burn_ops() {
    // Each training-mode autodiff operation against the burn operations it replaces (the GPU
    // path): outputs and the gradients of every input, for a loss Σ y ⊙ r.
    let ad = Device::flex().autodiff();
    let mut rng = ChaCha8Rng::seed_from_u64(21);
    let (n, k, c) = (120, 8, 19);
    let (_, g) = padded_grouping(&mut rng, n, k, &ad);
    let check = |name: &str, fused: Tensor<2>, composed: Tensor<2>, inputs: &[&Tensor<2>], seed: u64| {
        let r = normal::<2>(seed, fused.dims(), &ad);
        assert!(
            rel_diff(&values(fused.clone()), &values(composed.clone())) < 1e-5,
            "{name}: output"
        );
        let ga = (fused * r.clone()).sum().backward();
        let gb = (composed * r).sum().backward();
        for (i, x) in inputs.iter().enumerate() {
            let (a, b) = (values(x.grad(&ga).unwrap()), values(x.grad(&gb).unwrap()));
            assert!(
                rel_diff(&a, &b) < 1e-4,
                "{name}: gradient of input {i}: {}",
                rel_diff(&a, &b)
            );
        }
    };
    let p = normal::<2>(120, [n, c], &ad).require_grad();
    let q = normal::<2>(121, [n, c], &ad).require_grad();
    let w = normal::<2>(122, [c, 23], &ad).require_grad();
    let b = normal::<1>(123, [23], &ad).require_grad();
    for act in [Act::None, Act::Relu, Act::Leaky(0.1)] {
        let fused = fused_train::linear_train_flex(&p, &w, Some(&b), act).expect("autodiff flex");
        let composed = layers::activate(p.clone().matmul(w.clone()) + b.clone().reshape([1, 23]), act);
        check(&format!("linear {act:?}"), fused, composed, &[&p, &w], 124);
        let ga = (fused_train::linear_train_flex(&p, &w, Some(&b), act).unwrap())
            .sum()
            .backward();
        let gb = layers::activate(p.clone().matmul(w.clone()) + b.clone().reshape([1, 23]), act)
            .sum()
            .backward();
        assert!(rel_diff(&values(b.grad(&ga).unwrap()), &values(b.grad(&gb).unwrap())) < 1e-4);
        let fused = fused_train::linear_train_flex(&p, &w, None, act).expect("autodiff flex");
        check(
            &format!("linear {act:?}, no bias"),
            fused,
            layers::activate(p.clone().matmul(w.clone()), act),
            &[&p, &w],
            125,
        );
    }
    let fused = fused_train::gather_sub_train_flex(&p, &q, &g).expect("autodiff flex");
    let composed = p.clone().select(0, g.rows_j.clone()) - q.clone().select(0, g.rows_i.clone());
    assert_eq!(
        values(fused.clone()),
        values(composed.clone()),
        "gather − centre is exact"
    );
    check("gather sub", fused.clone(), composed, &[&p, &q], 126);
    let h = normal::<2>(127, [g.pairs(), c], &ad).require_grad();
    for then_relu in [false, true] {
        let fused = fused_train::gather_max_train_flex(&h, &g, n, then_relu).expect("autodiff flex");
        let act = Act::relu_if(then_relu);
        let composed = layers::activate(grouping::max_slots(h.clone().select(0, g.pad.clone()), k, n), act);
        assert_eq!(values(fused.clone()), values(composed.clone()), "the max is exact");
        check(&format!("gather max, relu {then_relu}"), fused, composed, &[&h], 128);
    }
    // The cost volume's slots: LeakyReLU(v_j + u_i) and Σ_s w ⊙ x, x gathered or not.
    let kc = 4;
    let list: Vec<u32> = (0..n * kc).map(|i| ((i * 37 + 11) % n) as u32).collect();
    let slots = grouping::SlotList::new(&list, kc, n, &ad);
    let first =
        fused_train::gather_combine_train_flex(&p, &q, &slots.host, 1.0, Act::Leaky(0.1)).expect("autodiff flex");
    let composed = layers::leaky_relu(
        (p.clone().select(0, slots.index.clone()).reshape([kc, n, c]) + q.clone().reshape([1, n, c]))
            .reshape([kc * n, c]),
        0.1,
    );
    check("gather + centre, leaky", first, composed, &[&p, &q], 129);
    let wt = normal::<2>(130, [kc * n, c], &ad).require_grad();
    let hx = normal::<2>(131, [kc * n, c], &ad).require_grad();
    let slot_sum = |t: Tensor<2>| t.reshape([kc, n * c]).sum_dim(0).reshape([n, c]);
    let fused = fused_train::slot_weighted_sum_train_flex(&wt, &hx, kc, n, None).expect("autodiff flex");
    check("Σ w ⊙ h", fused, slot_sum(wt.clone() * hx.clone()), &[&wt, &hx], 132);
    let fused = fused_train::slot_weighted_sum_train_flex(&wt, &p, kc, n, Some(&slots.host)).expect("autodiff flex");
    check(
        "Σ w ⊙ p[j]",
        fused,
        slot_sum(wt.clone() * p.clone().select(0, slots.index.clone())),
        &[&wt, &p],
        133,
    );
    // Without autodiff the training operations step aside.
    let plain = p.clone().inner();
    assert!(fused_train::linear_train_flex(&plain, &w.clone().inner(), None, Act::None).is_none());
    assert!(fused_train::gather_sub_train_flex(&plain, &plain, &g).is_none());
}

/// A set conv scale's training forward with recomputation `mode` on `n` seeded points grouped
/// with `k` slots: the output, the input features' gradient, and per layer of `mlp` the weight,
/// γ and β gradients and the running mean and variance.
fn grouped_chain_results(n: usize, k: usize, mlp: &[usize], mode: encoder::Recompute) -> Vec<Vec<f32>> {
    let dev = Device::flex().autodiff();
    let mut rng = ChaCha8Rng::seed_from_u64(31);
    let c_in = 4;
    let (pts, g) = padded_grouping(&mut rng, n, k, &dev);
    let xyz = crate::batch::tensor3(&[pts], &dev).reshape([n, 3]);
    let scale = encoder::SetConvScale::new(&mut init::Init::new(40, &dev), c_in, mlp, &[6]);
    let f = normal::<2>(41, [n, c_in], &dev).require_grad();
    let xf = Tensor::cat(vec![xyz.clone(), f.clone()], 1);
    let y = scale.forward_with(xyz, xf, &g, mode);
    let grads = (y.clone() * normal::<2>(42, [n, 6], &dev)).sum().backward();
    let mut all = vec![values(y), values(f.grad(&grads).unwrap())];
    for l in std::iter::once(&scale.first).chain(&scale.mlp) {
        all.push(values(l.linear.weight.grad(&grads).unwrap()));
        all.push(values(l.bn.gamma.grad(&grads).unwrap()));
        all.push(values(l.bn.beta.grad(&grads).unwrap()));
        all.push(values(l.bn.running_mean.value_sync()));
        all.push(values(l.bn.running_var.value_sync()));
    }
    all
}

/// Asserts two runs' tensors equal bit for bit, each finite and not all zero.
fn assert_same_bits(what: &str, a: &[Vec<f32>], b: &[Vec<f32>]) {
    assert_eq!(a.len(), b.len());
    for (i, (a, b)) in a.iter().zip(b).enumerate() {
        assert!(
            a.iter().all(|v| v.is_finite()) && a.iter().any(|v| *v != 0.0),
            "{what}, tensor {i}: {a:?} vs {b:?}"
        );
        let bits = |v: &[f32]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
        assert_eq!(bits(a), bits(b), "{what}, tensor {i} differs");
    }
}

#[test]
fn recomputed_grouped_chain_is_bit_identical() {
    // The set conv's grouped chain recomputed in the backward pass against the composed
    // operations that save their activations: output, every gradient and the running
    // statistics, bit for bit, with one, two and three layers before the max.
    use encoder::Recompute;
    for mlp in [vec![16], vec![16, 8], vec![12, 16, 8]] {
        let recomputed = grouped_chain_results(90, 8, &mlp, Recompute::Always);
        let composed = grouped_chain_results(90, 8, &mlp, Recompute::Never);
        assert_same_bits(&format!("mlp {mlp:?}"), &recomputed, &composed);
    }
}

#[test]
fn grouped_chain_in_windows_is_bit_identical() {
    // The recomputed chain evaluated in windows of pairs (one pass per batch norm, centres'
    // ranges straddling windows, a short last window) against the composed chain, bit for bit.
    use encoder::Recompute;
    let window = crate::kernels::training::REDUCTION_ALIGN;
    let (n, k) = (400, 32);
    for mlp in [vec![16], vec![12, 16, 8]] {
        let composed = grouped_chain_results(n, k, &mlp, Recompute::Never);
        let windowed = grouped_chain_results(n, k, &mlp, Recompute::InWindows(window));
        assert_same_bits(&format!("mlp {mlp:?}, windows of {window}"), &windowed, &composed);
    }
    let mut rng = ChaCha8Rng::seed_from_u64(31);
    let (_, g) = padded_grouping(&mut rng, n, k, &Device::flex());
    let pairs = g.pairs();
    assert!(
        pairs > 3 * window && pairs % window != 0,
        "{pairs} pairs: want several windows and a short last one"
    );
}

#[test]
fn recomputation_turns_on_only_for_large_chains() {
    // The study's largest chain (batch 16 × 256 points, k = 32, the small network's second
    // encoder) saves its activations; B = 16, N = 4096 recomputes.
    let widths = [64, 32, 32];
    assert!(!recompute::recompute_pays(32 * 16 * 256, &widths));
    assert!(recompute::recompute_pays(32 * 16 * 4096, &widths));
    assert!(!recompute::recompute_pays(0, &widths));
    use recompute::Recompute;
    assert_eq!(Recompute::parse("Always"), Some(Recompute::Always));
    assert_eq!(Recompute::parse("never"), Some(Recompute::Never));
    assert_eq!(Recompute::parse(" auto"), Some(Recompute::Auto));
    assert_eq!(Recompute::parse("sometimes"), None);
    assert!(Recompute::Always.decide(0, &widths) && !Recompute::Never.decide(1 << 30, &widths));
    assert_eq!(
        Recompute::parse("windows"),
        Some(Recompute::InWindows(recompute::WINDOW_PAIRS))
    );
    // Windows: the paper network's second encoder (512 channels first) at 16 × 4096, not at the
    // paper's 16 × 256, and not the small network (64 channels at most) at 16 × 4096.
    let paper = [512, 256, 64];
    assert_eq!(
        Recompute::Always.plan(32 * 16 * 4096, &paper),
        Some(Some(recompute::WINDOW_PAIRS))
    );
    assert_eq!(Recompute::Always.plan(32 * 16 * 256, &paper), Some(None));
    assert!(!recompute::windows_pay(32 * 16 * 4096, &widths));
    assert_eq!(Recompute::InWindows(2048).plan(1, &widths), Some(Some(2048)));
    assert_eq!(Recompute::Never.plan(1 << 30, &paper), None);
    // The paper network's cost volume (k = 8, widths 512): composed at 16 × 256, in windows at
    // 4 × 4096 (saved activations past 900 MiB) and at 16 × 4096.
    let cost = [512, 512, 512];
    assert_eq!(windowed_cost::cost_window(Recompute::Auto, 8 * 16 * 256, &cost), None);
    for points in [4 * 4096, 16 * 4096] {
        assert_eq!(
            windowed_cost::cost_window(Recompute::Auto, 8 * points, &cost),
            Some(recompute::WINDOW_PAIRS)
        );
    }
    assert_eq!(windowed_cost::cost_window(Recompute::Never, 1 << 30, &cost), None);
    assert_eq!(
        windowed_cost::cost_window(Recompute::InWindows(2048), 1, &cost),
        Some(2048)
    );
}

#[test]
fn cost_volume_in_windows_is_bit_identical() {
    // The point-to-patch step in windows of slot rows (a short last window, centres' slots in
    // several windows) against the composed operations: the output, the features' gradients
    // and every parameter's gradient, bit for bit.
    use encoder::Recompute;
    let dev = Device::flex().autodiff();
    let window = crate::kernels::training::REDUCTION_ALIGN;
    let (r1, r2, f, k) = (1000, 900, 6, 8);
    assert!(k * r1 > 3 * window && (k * r1) % window != 0);
    let knn = |rows: usize, salt: usize| -> Vec<u32> {
        (0..r1 * k)
            .map(|p| ((p * 131 + salt + p / k * 7) % rows) as u32)
            .collect()
    };
    let knn12 = grouping::SlotList::new(&knn(r2, 3), k, r2, &dev);
    let knn11 = grouping::SlotList::new(&knn(r1, 5), k, r1, &dev);
    let run = |mode: Recompute| {
        let cv = cost_volume::CostVolume::new(&mut init::Init::new(50, &dev), f, &[16, 12, 10], &[8, 8]);
        let xyz1 = normal::<2>(51, [r1, 3], &dev);
        let xyz2 = normal::<2>(52, [r2, 3], &dev);
        let f1 = normal::<2>(53, [r1, f], &dev).require_grad();
        let f2 = normal::<2>(54, [r2, f], &dev).require_grad();
        let y = cv.forward_with(
            xyz1,
            xyz2,
            (f1.clone().into(), f2.clone().into()),
            (&knn12, &knn11),
            k,
            false,
            mode,
        );
        let grads = (y.clone() * normal::<2>(55, [r1, 10], &dev)).sum().backward();
        let mut all = vec![
            values(y),
            values(f1.grad(&grads).unwrap()),
            values(f2.grad(&grads).unwrap()),
        ];
        let linears = cv
            .mlp
            .iter()
            .chain(&cv.weight_net1.layers)
            .chain(&cv.weight_net2.layers);
        for l in linears {
            all.push(values(l.weight.grad(&grads).unwrap()));
            all.push(values(l.bias.as_ref().unwrap().grad(&grads).unwrap()));
        }
        all
    };
    assert_same_bits(
        "cost volume",
        &run(Recompute::InWindows(window)),
        &run(Recompute::Never),
    );
}
