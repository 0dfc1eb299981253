//! End to end: simulate (tiny preset) → prepare → train `small` for a few epochs → the training
//! loss decreases, the best checkpoint reloads and reproduces the validation metric exactly.

use std::path::Path;

use burn::prelude::*;
use cmflow_nn::infer::load_run;
use cmflow_nn::loss::Supervision;
use cmflow_nn::model::{ModelKind, SizePreset};
use cmflow_nn::train::{TrainConfig, train, validate, validation_set};
use cmflow_samples::{PrepareConfig, PrepareOptions, prepare};
use cmflow_sim::{Preset, SimConfig, simulate};
use cmflow_vod::{ClipSet, Split};

fn make_store(dir: &Path) -> std::path::PathBuf {
    let sim = dir.join("sim");
    simulate(&SimConfig::preset(Preset::Tiny, 5), &sim, &|_, _| {}).unwrap();
    let store = dir.join("store");
    let options = PrepareOptions {
        root: sim.clone(),
        store: store.clone(),
        splits: Split::ALL.to_vec(),
        clips: ClipSet::read(&sim.join(cmflow_sim::SPLIT_FILE)).unwrap(),
        tracks: None,
        flow: None,
        config: PrepareConfig::default(),
    };
    prepare(&options, &|_| {}).unwrap();
    store
}

#[test]
fn tiny_store_trains_and_checkpoint_reloads() {
    let dir = tempfile::tempdir().unwrap();
    let store = make_store(dir.path());
    let cfg = TrainConfig {
        model: ModelKind::Cmflow,
        size: SizePreset::Small,
        supervision: "o".parse::<Supervision>().unwrap(),
        epochs: 4,
        batch_size: 4,
        val_batch_size: 4,
        points: 64,
        lr: 2e-3,
        ..TrainConfig::default()
    };
    let run = dir.path().join("run");
    let report = train(&cfg, &store, &run, &|_| {}).unwrap();
    assert_eq!(report.epochs.len(), 4);
    let first = report.epochs[0].train.total;
    let last = report.epochs[3].train.total;
    assert!(last < first, "loss {first} → {last}");
    assert!(run.join("config.json").is_file() && run.join("metrics.jsonl").is_file());
    let best_rne = report.best_val_rne.expect("the tiny store has a val split");

    // Reload the best checkpoint: the validation metric is reproduced exactly.
    let device = Device::flex();
    let (net, mcfg) = load_run(&run, None, &device).unwrap();
    let val = validation_set(&cfg, &store).unwrap();
    let m = validate(&net, &mcfg, &cfg, &val, &device).unwrap();
    assert_eq!(m.rne, best_rne);

    // Same seed, same run on CPU: identical losses and validation metrics.
    let again = train(&cfg, &store, &dir.path().join("run2"), &|_| {}).unwrap();
    for (a, b) in report.epochs.iter().zip(&again.epochs) {
        assert_eq!((&a.train, a.val), (&b.train, b.val));
    }

    // LiDAR supervision on a store without LiDAR pseudo labels: a clear error naming the field.
    let bad = TrainConfig {
        supervision: "o,l".parse().unwrap(),
        epochs: 1,
        ..cfg.clone()
    };
    let err = train(&bad, &store, &dir.path().join("bad"), &|_| {}).unwrap_err();
    assert!(err.to_string().contains("fg_mask"), "{err}");
}
