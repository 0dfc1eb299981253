use super::*;
use crate::batch::pair_input;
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

fn values<const D: usize>(t: Tensor<D>) -> Vec<f32> {
    t.into_data().try_to_vec::<f32>().unwrap()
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
    let pts: Vec<[f32; 3]> = random_cloud(&mut rng, n).iter().map(|p| [p[0], p[1], p[2]]).collect();
    let feat: Vec<f32> = (0..n * 1027).map(|_| rng.random_range(-1.0..1.0)).collect();
    let idx = crate::neighbors::ball_query(&pts, 8.0, 8);
    let xyz = crate::batch::tensor3(&[pts], &dev).reshape([n, 3]);
    let f = Tensor::<2>::from_data(TensorData::new(feat, [n, 1027]), &dev);
    let idx = Tensor::<1, Int>::from_data(
        TensorData::new(idx.iter().map(|&i| i as i64).collect::<Vec<_>>(), [n * 8]),
        &dev,
    );
    let xf = Tensor::cat(vec![xyz.clone(), f.clone()], 1);
    let a = values(scale.forward(xyz.clone(), xf, idx.clone(), 8));
    let b = values(scale.forward_direct(xyz, f, idx, 8));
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
