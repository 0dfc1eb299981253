//! Profiling helper: `profile <mode> <paper|small> <batch> <iters> [direct]` prints each
//! iteration's time. Modes: `infer` (neighbours + forward, plain device), `train` (neighbours,
//! forward, backward, Adam), `stages` / `stages-infer` (encoder 1, cost volume, encoder 2,
//! heads, backward; dense global features), `enc1` (each encoder-1 scale, forward and backward).
//! The allocator is tuned as in `train` unless `NO_TUNE` is set; `POINTS` sets the cloud size
//! (default 256).
//!
//! `cargo run --release -p cmflow-nn --features profiling --example profile -- train paper 16 3`

use std::time::Instant;

use burn::optim::{AdamConfig, GradientsParams};
use burn::prelude::*;
use cmflow_nn::batch::pair_input;
use cmflow_nn::model::{ForwardOptions, ModelConfig, ModelKind, SizePreset};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

fn main() -> Result<(), Box<dyn std::error::Error>> {
    if std::env::var_os("NO_TUNE").is_none() {
        cmflow_nn::tune_allocator();
    }
    let a: Vec<String> = std::env::args().collect();
    let mode = a.get(1).cloned().unwrap_or_else(|| "infer".into());
    let size: SizePreset = a.get(2).map_or(Ok(SizePreset::Paper), |s| s.parse())?;
    let batch: usize = a.get(3).map_or(Ok(16), |s| s.parse())?;
    let iters: usize = a.get(4).map_or(Ok(3), |s| s.parse())?;
    let direct = a.iter().any(|s| s == "direct");
    let points: usize = std::env::var("POINTS").map_or(Ok(256), |s| s.parse())?;
    let cfg = ModelConfig::new(ModelKind::Cmflow, size);
    let mut rng = ChaCha8Rng::seed_from_u64(0);
    let c1: Vec<Vec<[f32; 5]>> = (0..batch)
        .map(|_| cmflow_nn::bench::random_cloud(&mut rng, points))
        .collect();
    let c2: Vec<Vec<[f32; 5]>> = (0..batch)
        .map(|_| cmflow_nn::bench::random_cloud(&mut rng, points))
        .collect();
    let r1: Vec<&[[f32; 5]]> = c1.iter().map(Vec::as_slice).collect();
    let r2: Vec<&[[f32; 5]]> = c2.iter().map(Vec::as_slice).collect();
    let opts = ForwardOptions {
        direct,
        ..Default::default()
    };
    let base = Device::flex();
    if mode == "enc1" {
        let ad = base.autodiff();
        let net = cfg.init(1, &ad);
        let x = pair_input(&r1, &r2, &vec![0.1; batch], &cfg.neighbor_spec(), &ad)?;
        let (b, n) = (batch, points);
        let xyz1 = x.pos1.clone().reshape([b * n, 3]);
        let ft1 = x.feat1.clone().reshape([b * n, 3]);
        let xf = Tensor::cat(vec![xyz1.clone(), ft1.clone()], 1);
        for _ in 0..iters {
            for (s, scale) in net.enc1.scales.iter().enumerate() {
                let t0 = Instant::now();
                let y = scale.forward(xyz1.clone(), xf.clone(), &x.neighbors.ball1[s]);
                let _ = y.clone().slice([0..1, 0..1]).into_data();
                let t1 = Instant::now();
                let g = y.sum().backward();
                drop(g);
                println!(
                    "scale {s}: fwd {:.1} bwd {:.1} ms",
                    (t1 - t0).as_secs_f64() * 1e3,
                    t1.elapsed().as_secs_f64() * 1e3
                );
            }
        }
    } else if mode == "stages" || mode == "stages-infer" {
        // `stages-infer`: the same split on the plain device with eval-mode batch norm.
        let ad = if mode == "stages" {
            base.autodiff()
        } else {
            base.clone()
        };
        let net = cfg.init(1, &ad);
        for _ in 0..iters {
            let x = pair_input(&r1, &r2, &vec![0.1; batch], &cfg.neighbor_spec(), &ad)?;
            let sync = |t: &Tensor<2>| {
                let _ = t.clone().slice([0..1, 0..1]).into_data();
            };
            let (b, n) = (batch, points);
            let t0 = Instant::now();
            let xyz1 = x.pos1.clone().reshape([b * n, 3]);
            let xyz2 = x.pos2.clone().reshape([b * n, 3]);
            let ft1 = x.feat1.clone().reshape([b * n, 3]);
            let ft2 = x.feat2.clone().reshape([b * n, 3]);
            let nb = &x.neighbors;
            let l1 = net.enc1.forward(xyz1.clone(), ft1.clone(), &nb.ball1, direct);
            let l2 = net.enc1.forward(xyz2.clone(), ft2, &nb.ball2, direct);
            sync(&l2);
            let t1 = Instant::now();
            let g = |l: Tensor<2>| {
                let [_, c] = l.dims();
                let gl = l
                    .clone()
                    .reshape([b, n, c])
                    .max_dim(1)
                    .repeat_dim(1, n)
                    .reshape([b * n, c]);
                Tensor::cat(vec![l, gl], 1)
            };
            let f1 = g(l1);
            let f2 = g(l2);
            let cost = net
                .cost
                .forward(xyz1.clone(), xyz2, f1.clone(), f2, &nb.knn12, &nb.knn11, 8, direct);
            sync(&cost);
            let t2 = Instant::now();
            let e0 = Tensor::cat(vec![ft1, f1, cost], 1);
            let p = net.enc2.forward(xyz1, e0, &nb.ball1, direct);
            sync(&p);
            let t3 = Instant::now();
            let e = g(p);
            let fl = net.flow_head.forward(e.clone());
            let mo = net.motion_head.as_ref().map(|h| h.forward(e));
            sync(&fl);
            let t4 = Instant::now();
            let loss = fl.square().mean() + mo.map_or(Tensor::zeros([1], &ad), |m| m.mean());
            if mode == "stages" {
                drop(loss.backward());
            }
            let t5 = Instant::now();
            let ms = |a: Instant, b: Instant| (b - a).as_secs_f64() * 1e3;
            println!(
                "enc1 {:.0} cost {:.0} enc2 {:.0} heads {:.0} | bwd {:.0} ms",
                ms(t0, t1),
                ms(t1, t2),
                ms(t2, t3),
                ms(t3, t4),
                ms(t4, t5)
            );
        }
    } else if mode == "train" {
        let ad = base.autodiff();
        let mut net = cfg.init(1, &ad);
        let mut optim = AdamConfig::new().init();
        for _ in 0..iters {
            let t0 = Instant::now();
            let x = pair_input(&r1, &r2, &vec![0.1; batch], &cfg.neighbor_spec(), &ad)?;
            let t1 = Instant::now();
            let out = net.forward(&cfg, &x, &opts);
            let loss = out.flow.square().mean() + out.static_prob.unwrap().mean();
            let _ = loss.clone().into_data();
            let t2 = Instant::now();
            let grads = loss.backward();
            let t3 = Instant::now();
            let grads = GradientsParams::from_grads(grads, &net);
            net = optim.step(1e-3, net, grads);
            let _ = net.flow_head.out.weight.val().into_data();
            let t4 = Instant::now();
            println!(
                "nb {:.1} fwd {:.1} bwd {:.1} adam {:.1} ms",
                (t1 - t0).as_secs_f64() * 1e3,
                (t2 - t1).as_secs_f64() * 1e3,
                (t3 - t2).as_secs_f64() * 1e3,
                (t4 - t3).as_secs_f64() * 1e3
            );
        }
    } else {
        let net = cfg.init(1, &base);
        for _ in 0..iters {
            let t0 = Instant::now();
            let x = pair_input(&r1[..1], &r2[..1], &[0.1], &cfg.neighbor_spec(), &base)?;
            let t1 = Instant::now();
            let out = net.forward(&cfg, &x, &opts);
            let _ = out.flow.into_data();
            println!(
                "nb {:.1} fwd {:.1} ms",
                (t1 - t0).as_secs_f64() * 1e3,
                t1.elapsed().as_secs_f64() * 1e3
            );
        }
    }
    Ok(())
}
