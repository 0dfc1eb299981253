//! Timing of one training step (neighbours + forward + the self-supervised losses + backward +
//! Adam, batch `B`) and of batch-1 inference, in the factorised and the direct (unfactorised
//! first layer) formulation, on random clouds. All times are medians over `iters` runs after `warmup` runs.
//!
//! Achieved GFLOP/s are computed from the network's multiply–accumulate count per frame pair
//! ([`macs_per_pair`], counted analytically from the layer shapes of the factorised form; a
//! training step counts 3× the forward work).

use std::time::Instant;

use burn::optim::{AdamConfig, GradientsParams};
use burn::prelude::*;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use crate::batch::{pair_input, tensor2, tensor3};
use crate::error::NnError;
use crate::model::{ForwardOptions, ModelConfig, ModelKind, Network, SizePreset};
use crate::train::DeviceChoice;

/// What to time.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct BenchConfig {
    pub size: SizePreset,
    /// Points per cloud (N = M).
    pub points: usize,
    /// Training batch size (inference always runs batch 1).
    pub batch: usize,
    /// Timed runs per measurement (inference runs 4× as many).
    pub iters: usize,
    /// Untimed runs before each measurement.
    pub warmup: usize,
    pub model: ModelKind,
    /// CPU (flex) or GPU (wgpu, with the `gpu` feature).
    #[serde(default)]
    pub device: DeviceChoice,
    /// Time the factorised formulation only (the direct one's fields are then `None`).
    #[serde(default)]
    pub factorised_only: bool,
}

impl Default for BenchConfig {
    fn default() -> Self {
        Self {
            size: SizePreset::Paper,
            points: 256,
            batch: 16,
            iters: 5,
            warmup: 1,
            model: ModelKind::Cmflow,
            device: DeviceChoice::Cpu,
            factorised_only: false,
        }
    }
}

/// Medians of one benchmark run.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct BenchReport {
    pub size: SizePreset,
    pub model: ModelKind,
    pub points: usize,
    pub batch: usize,
    pub iters: usize,
    /// Rayon worker threads (the flex backend and the neighbour search use them).
    pub threads: usize,
    /// Batch-1 inference, factorised (the default path), ms per frame pair.
    pub infer_ms: f64,
    /// Training step at `batch`, factorised, ms.
    pub train_step_ms: f64,
    /// Cores busy during the timed factorised training steps: the process's CPU time over the
    /// wall time (`None` where the platform does not report CPU time).
    #[serde(default)]
    pub train_cores_used: Option<f64>,
    /// The process's peak resident memory (Linux `VmHWM`) at the end of the factorised training
    /// steps, the first thing measured, in MiB: an upper bound of one step's memory (it also
    /// counts the network, Adam's state and the clouds). `None` where the platform does not say.
    #[serde(default)]
    pub train_peak_mib: Option<f64>,
    /// The direct formulation's times (`None` with `factorised_only`).
    pub infer_direct_ms: Option<f64>,
    pub train_step_direct_ms: Option<f64>,
    /// Multiply–accumulates of one forward pass per frame pair (factorised form).
    pub macs_per_pair: u64,
    /// Achieved GFLOP/s (2 FLOP per MAC) of the factorised inference.
    pub infer_gflops: f64,
    /// Achieved GFLOP/s of the factorised training step (forward work × 3).
    pub train_gflops: f64,
    pub trainable_params: usize,
    /// The device that ran it, as it names itself ([`crate::device_name`]: the GPU adapter's
    /// name on wgpu).
    #[serde(default)]
    pub device: String,
}

/// A random radar-like cloud (`x y z RCS v_r` in VoD-like ranges), the benchmarks' input.
pub fn random_cloud(rng: &mut ChaCha8Rng, n: usize) -> Vec<[f32; 5]> {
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

/// The median (upper median for even counts); NaN when empty.
pub fn median(mut v: Vec<f64>) -> f64 {
    if v.is_empty() {
        return f64::NAN;
    }
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

fn chain(widths: &[usize]) -> u64 {
    widths.windows(2).map(|w| (w[0] * w[1]) as u64).sum()
}

/// Multiply–accumulates of one encoder on a cloud of `n` points (factorised first layer).
fn encoder_macs(cfg: &ModelConfig, n: u64, c_in: usize, mlp: &[usize], mlp2: &[usize]) -> u64 {
    let c0 = mlp[0];
    let mut post = vec![mlp[mlp.len() - 1]];
    post.extend_from_slice(mlp2);
    cfg.ks
        .iter()
        .map(|&k| {
            let per_point = ((3 + c_in) * c0 + 3 * c0) as u64 + chain(&post);
            n * per_point + n * k as u64 * chain(mlp)
        })
        .sum()
}

fn encoder_out(cfg: &ModelConfig, mlp: &[usize], mlp2: &[usize]) -> usize {
    cfg.ks.len() * mlp2.last().copied().unwrap_or(mlp[mlp.len() - 1])
}

/// Multiply–accumulates of one forward pass on a pair of `n`-point clouds, counted from the
/// layer shapes with the first layers of the grouped MLPs factorised (per point, not per
/// neighbour), every one of the k neighbour slots counted and the global-feature columns
/// counted per point. The default path does less than this (padded repeats of the ball query and
/// the repeated global columns are skipped), so the GFLOP/s derived from it are *effective*
/// rates of the network's layer shapes. Neighbour search, batch norm, activations, reductions
/// and the Kabsch head are not counted.
pub fn macs_per_pair(cfg: &ModelConfig, n: usize) -> u64 {
    let n = n as u64;
    let enc1 = 2 * encoder_macs(cfg, n, cfg.in_features, &cfg.enc1_mlp, &cfg.enc1_mlp2);
    let f = 2 * encoder_out(cfg, &cfg.enc1_mlp, &cfg.enc1_mlp2);
    let c0 = cfg.cost_mlp[0];
    let c = cfg.cost_mlp[cfg.cost_mlp.len() - 1];
    let kc = cfg.k_cost as u64;
    let mut wn = vec![3];
    wn.extend_from_slice(&cfg.weight_net);
    wn.push(c);
    // u and v (per point of each cloud), the rest of the MLP per (point, neighbour), two
    // WeightNets per (point, neighbour).
    let cost = 2 * n * ((f + 3) * c0) as u64 + n * kc * (chain(&cfg.cost_mlp) + 2 * chain(&wn));
    let e0 = cfg.in_features + f + c;
    let enc2 = encoder_macs(cfg, n, e0, &cfg.enc2_mlp, &cfg.enc2_mlp2);
    let p = encoder_out(cfg, &cfg.enc2_mlp, &cfg.enc2_mlp2);
    let mut head = vec![2 * p];
    head.extend_from_slice(&cfg.head_mlp);
    let flow_head = n * (chain(&head) + (cfg.head_mlp[cfg.head_mlp.len() - 1] * 3) as u64);
    let motion_head = if cfg.kind == ModelKind::Raflow {
        0
    } else {
        n * (chain(&head) + cfg.head_mlp[cfg.head_mlp.len() - 1] as u64)
    };
    let gru = if cfg.kind == ModelKind::CmflowT {
        (2 * p * 3 * p) as u64
    } else {
        0
    };
    enc1 + cost + enc2 + flow_head + motion_head + gru
}

/// The self-supervised losses of SPEC §3.1 (Soft Chamfer, smoothness, radial displacement) with
/// their targets built on the host as training builds them: a training step's real loss work,
/// less the cross-modal terms (which need a store's labels).
fn train_loss(out: &crate::model::Output, clouds: &BenchClouds, device: &Device) -> Tensor<1> {
    use crate::loss::targets::{SMOOTH_K, density_masks, smooth_neighbors};
    let xyz = |c: &[[f32; 5]]| -> Vec<[f32; 3]> { c.iter().map(|p| [p[0], p[1], p[2]]).collect() };
    let p1: Vec<Vec<[f32; 3]>> = clouds.pc1.iter().map(|c| xyz(c)).collect();
    let p2: Vec<Vec<[f32; 3]>> = clouds.pc2.iter().map(|c| xyz(c)).collect();
    let (b, n) = (p1.len(), p1[0].len());
    let (mut mask1, mut mask2, mut idx, mut weights) = (Vec::new(), Vec::new(), Vec::new(), Vec::new());
    for (s, (a, c)) in p1.iter().zip(&p2).enumerate() {
        let (m1, m2) = density_masks(a, c);
        mask1.push(m1);
        mask2.push(m2);
        let (i, w) = smooth_neighbors(a);
        idx.extend(i.into_iter().map(|j| (j as usize + s * n) as i64));
        weights.extend(w);
    }
    let units: Vec<Vec<[f32; 3]>> = p1
        .iter()
        .map(|c| c.iter().map(|&p| crate::batch::unit(p)).collect())
        .collect();
    let radial_target: Vec<Vec<f32>> = clouds
        .pc1
        .iter()
        .zip(&clouds.dts)
        .map(|(c, dt)| c.iter().map(|p| p[4] * dt).collect())
        .collect();
    let pos1 = tensor3(&p1, device);
    let chamfer = crate::loss::chamfer(
        pos1 + out.flow.clone(),
        tensor3(&p2, device),
        tensor2(&mask1, device),
        tensor2(&mask2, device),
    );
    let smooth = crate::loss::smoothness(
        out.flow.clone(),
        Tensor::from_data(TensorData::new(idx, [b * n * SMOOTH_K]), device),
        Tensor::from_data(TensorData::new(weights, [b * n, SMOOTH_K]), device),
    );
    let radial = crate::loss::radial(
        out.flow.clone(),
        tensor3(&units, device),
        tensor2(&radial_target, device),
    );
    chamfer + smooth + radial
}

/// The batch every measurement runs on (inference takes its first pair).
struct BenchClouds<'a> {
    pc1: Vec<&'a [[f32; 5]]>,
    pc2: Vec<&'a [[f32; 5]]>,
    dts: Vec<f32>,
}

/// One formulation's measurements.
struct Timings {
    train_ms: f64,
    infer_ms: f64,
    params: usize,
    /// Cores busy during the timed training steps.
    cores: Option<f64>,
    /// Peak resident memory after the training steps, MiB.
    peak_mib: Option<f64>,
}

/// Times one formulation on `device`.
fn time_formulation(
    cfg: &BenchConfig,
    mcfg: &ModelConfig,
    clouds: &BenchClouds,
    device: &Device,
    direct: bool,
    progress: &dyn Fn(&str),
) -> Result<Timings, NnError> {
    let name = if direct { "direct" } else { "factorised" };
    let spec = mcfg.neighbor_spec();
    let (r1, r2, dts) = (&clouds.pc1, &clouds.pc2, &clouds.dts);
    let opts = ForwardOptions {
        direct,
        ..Default::default()
    };
    // Training step: neighbours + forward + backward + Adam.
    let ad = device.clone().autodiff();
    let mut net: Network = mcfg.init(1, &ad);
    let params = crate::model::trainable_params(&net);
    let mut optim = AdamConfig::new().init();
    let mut times = Vec::new();
    let mut cpu = CpuClock::default();
    for it in 0..cfg.warmup + cfg.iters {
        if it == cfg.warmup {
            cpu = CpuClock::start();
        }
        let t0 = Instant::now();
        let x = pair_input(r1, r2, dts, &spec, &ad)?;
        let out = net.forward(mcfg, &x, &opts);
        let loss = train_loss(&out, clouds, &ad);
        let grads = GradientsParams::from_grads(loss.backward(), &net);
        net = optim.step(1e-3, net, grads);
        // Wait for the update (flex is eager; a GPU queues work until a read).
        let _ = net.flow_head.out.weight.val().into_data();
        if it >= cfg.warmup {
            times.push(t0.elapsed().as_secs_f64() * 1e3);
        }
    }
    let cores = cpu.cores_used();
    let peak_mib = peak_resident_bytes().map(|b| b as f64 / (1u64 << 20) as f64);
    let train = median(times);
    let cores_text = cores.map_or(String::new(), |c| format!(", {c:.2} cores busy"));
    progress(&format!(
        "{:?} {name}: train step (B={}, N={}) {train:.1} ms{cores_text}",
        cfg.size, cfg.batch, cfg.points
    ));
    // Inference, batch 1, eval-mode batch norm.
    let model = net.valid();
    let mut times = Vec::new();
    for it in 0..cfg.warmup + 4 * cfg.iters {
        let t0 = Instant::now();
        let x = pair_input(&r1[..1], &r2[..1], &dts[..1], &spec, device)?;
        let out = model.forward(mcfg, &x, &opts);
        let _ = out.flow.into_data();
        if it >= cfg.warmup {
            times.push(t0.elapsed().as_secs_f64() * 1e3);
        }
    }
    let infer = median(times);
    progress(&format!(
        "{:?} {name}: inference (B=1, N={}) {infer:.1} ms",
        cfg.size, cfg.points
    ));
    Ok(Timings {
        train_ms: train,
        infer_ms: infer,
        params,
        cores,
        peak_mib,
    })
}

/// The process's peak resident set so far (`VmHWM` of `/proc/self/status`), in bytes.
fn peak_resident_bytes() -> Option<u64> {
    let status = std::fs::read_to_string("/proc/self/status").ok()?;
    let line = status.lines().find(|l| l.starts_with("VmHWM:"))?;
    let kib: u64 = line
        .trim_start_matches("VmHWM:")
        .trim()
        .trim_end_matches("kB")
        .trim()
        .parse()
        .ok()?;
    Some(kib * 1024)
}

/// Wall time and this process's CPU time (user + system, all threads) since `start`.
#[derive(Default)]
struct CpuClock {
    start: Option<(Instant, f64)>,
}

impl CpuClock {
    fn start() -> Self {
        Self {
            start: process_cpu_seconds().map(|cpu| (Instant::now(), cpu)),
        }
    }

    /// CPU seconds per wall second since `start`: how many cores were busy on average
    /// (`None` where the platform does not report CPU time).
    fn cores_used(&self) -> Option<f64> {
        let (t0, cpu0) = self.start?;
        let wall = t0.elapsed().as_secs_f64();
        Some((process_cpu_seconds()? - cpu0) / wall.max(1e-9))
    }
}

/// User + system CPU time of this process so far, in seconds.
#[cfg(unix)]
fn process_cpu_seconds() -> Option<f64> {
    let mut usage = std::mem::MaybeUninit::<libc::rusage>::uninit();
    // SAFETY: `getrusage` fills the struct it is given, and reports failure by its return value.
    let usage = unsafe {
        if libc::getrusage(libc::RUSAGE_SELF, usage.as_mut_ptr()) != 0 {
            return None;
        }
        usage.assume_init()
    };
    let seconds = |t: libc::timeval| t.tv_sec as f64 + t.tv_usec as f64 * 1e-6;
    Some(seconds(usage.ru_utime) + seconds(usage.ru_stime))
}

#[cfg(not(unix))]
fn process_cpu_seconds() -> Option<f64> {
    None
}

/// Times `cfg`; `progress` receives a line per finished measurement.
pub fn run_bench(cfg: &BenchConfig, progress: &dyn Fn(&str)) -> Result<BenchReport, NnError> {
    if cfg.points == 0 || cfg.batch == 0 || cfg.iters == 0 {
        return Err(NnError::Config("bench: points, batch and iters must be ≥ 1".into()));
    }
    crate::tune_allocator();
    let mcfg = ModelConfig::new(cfg.model, cfg.size);
    let mut rng = ChaCha8Rng::seed_from_u64(0);
    let c1: Vec<Vec<[f32; 5]>> = (0..cfg.batch).map(|_| random_cloud(&mut rng, cfg.points)).collect();
    let c2: Vec<Vec<[f32; 5]>> = (0..cfg.batch).map(|_| random_cloud(&mut rng, cfg.points)).collect();

    let base = cfg.device.device()?;
    let device_name = crate::device_name(&base);
    progress(&format!("device: {device_name}"));
    let clouds = BenchClouds {
        pc1: c1.iter().map(Vec::as_slice).collect(),
        pc2: c2.iter().map(Vec::as_slice).collect(),
        dts: vec![0.1f32; cfg.batch],
    };
    let factorised = time_formulation(cfg, &mcfg, &clouds, &base, false, progress)?;
    let direct = if cfg.factorised_only {
        None
    } else {
        Some(time_formulation(cfg, &mcfg, &clouds, &base, true, progress)?)
    };
    let macs = macs_per_pair(&mcfg, cfg.points);
    let gflop = 2.0 * macs as f64 * 1e-9;
    Ok(BenchReport {
        size: cfg.size,
        model: cfg.model,
        points: cfg.points,
        batch: cfg.batch,
        iters: cfg.iters,
        threads: rayon::current_num_threads(),
        infer_ms: factorised.infer_ms,
        train_step_ms: factorised.train_ms,
        infer_direct_ms: direct.as_ref().map(|t| t.infer_ms),
        train_step_direct_ms: direct.as_ref().map(|t| t.train_ms),
        train_cores_used: factorised.cores,
        train_peak_mib: factorised.peak_mib,
        macs_per_pair: macs,
        infer_gflops: gflop / (factorised.infer_ms * 1e-3),
        train_gflops: 3.0 * gflop * cfg.batch as f64 / (factorised.train_ms * 1e-3),
        trainable_params: factorised.params,
        device: device_name,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn mac_count_of_paper_cmflow() {
        let cfg = ModelConfig::new(ModelKind::Cmflow, SizePreset::Paper);
        let n = 256u64;
        // Encoder 2 by hand: per scale, the per-point first layer (1030 + 3)·512, the
        // per-neighbour 512·256 + 256·64, and the per-point mlp2 3·64·64.
        let enc2: u64 = [4u64, 8, 16, 32]
            .iter()
            .map(|&k| n * (1033 * 512 + 3 * 64 * 64) + n * k * (512 * 256 + 256 * 64))
            .sum();
        let m = macs_per_pair(&cfg, 256);
        assert!(m > enc2 && m < 2 * enc2, "{m} vs enc2 {enc2}");
        // The cost volume's two 512×512 layers over 8 neighbours.
        assert!(m - enc2 > n * 8 * 2 * 512 * 512);
    }

    #[test]
    fn small_bench_runs() {
        let cfg = BenchConfig {
            size: SizePreset::Small,
            points: 32,
            batch: 2,
            iters: 1,
            warmup: 0,
            model: ModelKind::Cmflow,
            device: DeviceChoice::Cpu,
            factorised_only: false,
        };
        let r = run_bench(&cfg, &|_| {}).unwrap();
        assert!(r.infer_ms > 0.0 && r.train_step_ms > 0.0 && r.infer_direct_ms.is_some_and(|t| t > 0.0));
        assert!(r.infer_gflops.is_finite() && r.train_gflops > 0.0);
        #[cfg(unix)]
        assert!(
            r.train_cores_used
                .is_some_and(|c| c > 0.0 && c <= r.threads as f64 + 1.5)
        );
        assert!(serde_json::to_string(&r).unwrap().contains("\"infer_ms\""));
        assert_eq!(r.device, "cpu (flex)");
        let only = run_bench(
            &BenchConfig {
                factorised_only: true,
                ..cfg
            },
            &|_| {},
        )
        .unwrap();
        assert!(only.infer_direct_ms.is_none() && only.train_step_direct_ms.is_none() && only.train_step_ms > 0.0);
    }
}
