//! The `cmflow` binary on the GPU path (burn's wgpu backend): a run trained on the GPU is a
//! run like any other (its checkpoint scores on the CPU, as the CPU-trained run does), and
//! `bench --device gpu` names the adapter. Built only with `--features gpu`; needs a wgpu
//! adapter (CI: Mesa's lavapipe). Run with `--nocapture` to see the figures.

mod common;

use std::path::Path;

use common::cmflow_ok as cmflow;

fn path(p: &Path) -> &str {
    p.to_str().unwrap()
}

/// One epoch of the small CMFlow with every cue on `device`.
fn train(store: &Path, run: &Path, device: &str) {
    let args = [
        "train",
        "--store",
        path(store),
        "--out",
        path(run),
        "--size",
        "small",
        "--epochs",
        "1",
        "--supervision",
        "o,l,c",
        "--device",
        device,
    ];
    cmflow(&args);
}

/// The first data row of a run's metrics.csv, by column name.
fn first_epoch(run: &Path) -> Vec<(String, f64)> {
    let text = std::fs::read_to_string(run.join("metrics.csv")).unwrap();
    let mut lines = text.lines();
    let header: Vec<String> = lines.next().unwrap().split(',').map(str::to_owned).collect();
    let row = lines
        .next()
        .unwrap()
        .split(',')
        .map(|v| v.parse::<f64>().unwrap_or(f64::NAN));
    header.into_iter().zip(row).collect()
}

/// `cmflow eval` on the CPU (the only device `eval` uses) of a run's best checkpoint: EPE.
fn cpu_test_epe(run: &Path, store: &Path, json: &Path) -> f64 {
    cmflow(&["eval", "--run", path(run), "--store", path(store), "--json", path(json)]);
    let summary: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(json).unwrap()).unwrap();
    summary["summary"]["epe"].as_f64().unwrap()
}

fn relative(a: f64, b: f64) -> f64 {
    (a - b).abs() / b.abs().max(f64::MIN_POSITIVE)
}

#[test]
fn a_gpu_trained_run_matches_the_cpu_run_and_scores_on_the_cpu() {
    let dir = tempfile::tempdir().unwrap();
    let sim = dir.path().join("sim");
    let store = dir.path().join("store");
    cmflow(&["simulate", "--preset", "tiny", "--seed", "5", "--out", path(&sim)]);
    cmflow(&["prepare", "--root", path(&sim), "--out", path(&store)]);
    let (gpu_run, cpu_run) = (dir.path().join("gpu"), dir.path().join("cpu"));
    train(&store, &gpu_run, "gpu");
    train(&store, &cpu_run, "cpu");
    let config: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(gpu_run.join("config.json")).unwrap()).unwrap();
    assert_eq!(config["device"], "gpu");

    // The same seed on either device: the same losses and validation metric, to float noise.
    for ((name, g), (_, c)) in first_epoch(&gpu_run).into_iter().zip(first_epoch(&cpu_run)) {
        if name == "epoch" || name == "seconds" || !c.is_finite() {
            continue;
        }
        let rel = relative(g, c);
        eprintln!("metrics.csv {name}: gpu {g} cpu {c} (relative difference {rel:.2e})");
        assert!(rel <= 1e-3, "{name}: gpu {g} vs cpu {c}");
    }
    // The GPU's checkpoint loads and scores on the CPU, as the CPU's own does.
    let gpu_epe = cpu_test_epe(&gpu_run, &store, &dir.path().join("gpu.json"));
    let cpu_epe = cpu_test_epe(&cpu_run, &store, &dir.path().join("cpu.json"));
    eprintln!("test EPE on the CPU: GPU-trained {gpu_epe} m, CPU-trained {cpu_epe} m");
    assert!(
        gpu_epe.is_finite() && relative(gpu_epe, cpu_epe) <= 1e-3,
        "{gpu_epe} vs {cpu_epe}"
    );
}

#[test]
fn bench_on_the_gpu_names_the_adapter() {
    let out = cmflow(&[
        "bench",
        "--device",
        "gpu",
        "--size",
        "small",
        "--points",
        "32",
        "--batch",
        "2",
        "--iters",
        "1",
        "--warmup",
        "0",
        "--factorised-only",
        "--json",
    ]);
    let report: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    let adapter = report["device"].as_str().unwrap_or_default();
    eprintln!("cmflow bench --device gpu: adapter {adapter:?}, report {report}");
    assert!(!adapter.is_empty() && adapter != "cpu (flex)", "{report}");
    for key in ["infer_ms", "train_step_ms"] {
        let v = report[key].as_f64().unwrap_or(f64::NAN);
        assert!(v.is_finite() && v > 0.0, "{key} = {v}");
    }
}
