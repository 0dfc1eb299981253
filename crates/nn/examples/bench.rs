//! Forward+backward (+Adam) time of one training step and batch-1 inference time, factorised
//! and direct, on burn flex.
//!
//! `cargo run --release -p cmflow-nn --example bench -- [--size paper|small] [--batch 16]
//! [--points 256] [--iters 5] [--json]`

use std::time::Instant;

use burn::optim::{AdamConfig, GradientsParams};
use burn::prelude::*;
use cmflow_nn::batch::pair_input;
use cmflow_nn::model::{ForwardOptions, ModelConfig, ModelKind, SizePreset};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

fn cloud(rng: &mut ChaCha8Rng, n: usize) -> Vec<[f32; 5]> {
    (0..n)
        .map(|_| {
            [
                rng.random_range(1.0..60.0),
                rng.random_range(-25.0..25.0),
                rng.random_range(-2.0..2.0),
                rng.random_range(-20.0..20.0),
                rng.random_range(-5.0..5.0),
            ]
        })
        .collect()
}

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

fn main() {
    let args: Vec<String> = std::env::args().collect();
    let get = |name: &str| {
        args.iter()
            .position(|a| a == name)
            .and_then(|i| args.get(i + 1))
            .cloned()
    };
    let size: SizePreset = get("--size")
        .map_or(Ok(SizePreset::Paper), |s| s.parse())
        .expect("--size paper|small");
    let batch: usize = get("--batch").map_or(16, |s| s.parse().expect("--batch"));
    let points: usize = get("--points").map_or(256, |s| s.parse().expect("--points"));
    let iters: usize = get("--iters").map_or(5, |s| s.parse().expect("--iters"));
    let json = args.iter().any(|a| a == "--json");

    let cfg = ModelConfig::new(ModelKind::Cmflow, size);
    let mut rng = ChaCha8Rng::seed_from_u64(0);
    let c1: Vec<Vec<[f32; 5]>> = (0..batch).map(|_| cloud(&mut rng, points)).collect();
    let c2: Vec<Vec<[f32; 5]>> = (0..batch).map(|_| cloud(&mut rng, points)).collect();
    let r1: Vec<&[[f32; 5]]> = c1.iter().map(Vec::as_slice).collect();
    let r2: Vec<&[[f32; 5]]> = c2.iter().map(Vec::as_slice).collect();

    let base = Device::flex();
    let ad = base.clone().autodiff();
    let mut results = Vec::new();
    for direct in [false, true] {
        // Training step: neighbours + forward + backward + Adam.
        let mut net = cfg.init(1, &ad);
        let mut optim = AdamConfig::new().init();
        let mut times = Vec::new();
        for it in 0..iters + 1 {
            let t0 = Instant::now();
            let x = pair_input(&r1, &r2, &vec![0.1; batch], &cfg.neighbor_spec(), &ad).unwrap();
            let out = net.forward(
                &cfg,
                &x,
                &ForwardOptions {
                    direct,
                    ..Default::default()
                },
            );
            let loss = out.flow.square().mean() + out.static_prob.unwrap().mean();
            let grads = GradientsParams::from_grads(loss.backward(), &net);
            net = optim.step(1e-3, net, grads);
            let _ = net.flow_head.out.weight.val().into_data();
            if it > 0 {
                times.push(t0.elapsed().as_secs_f64() * 1e3);
            }
        }
        let train_ms = median(times);
        // Inference, batch 1, eval-mode batch norm.
        let model = net.valid();
        let mut times = Vec::new();
        for it in 0..iters * 4 + 1 {
            let t0 = Instant::now();
            let x = pair_input(&r1[..1], &r2[..1], &[0.1], &cfg.neighbor_spec(), &base).unwrap();
            let out = model.forward(
                &cfg,
                &x,
                &ForwardOptions {
                    direct,
                    ..Default::default()
                },
            );
            let _ = out.flow.into_data();
            if it > 0 {
                times.push(t0.elapsed().as_secs_f64() * 1e3);
            }
        }
        let infer_ms = median(times);
        results.push((direct, train_ms, infer_ms));
        if !json {
            println!(
                "{size:?} {} B={batch} N={points}: train step {train_ms:.1} ms, inference (B=1) {infer_ms:.1} ms",
                if direct { "direct    " } else { "factorised" }
            );
        }
    }
    if json {
        let threads = rayon::current_num_threads();
        println!(
            "{{\"size\":\"{size:?}\",\"batch\":{batch},\"points\":{points},\"train_step_ms\":{:.2},\"infer_ms\":{:.2},\"train_step_direct_ms\":{:.2},\"infer_direct_ms\":{:.2},\"threads\":{threads}}}",
            results[0].1, results[0].2, results[1].1, results[1].2
        );
    }
}
