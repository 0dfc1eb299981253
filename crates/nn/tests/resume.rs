//! Resuming a training run: 2 epochs straight and 1 epoch + resume for 1 more reach the same
//! weights bit for bit (CPU, same seed); resuming with another configuration names the field.

use cmflow_nn::loss::Supervision;
use cmflow_nn::model::{ModelKind, SizePreset};
use cmflow_nn::train::{METRICS_CSV_HEADER, TrainConfig, TrainOptions, train, train_with_options};

mod common;
use common::{make_store, weights};

#[test]
fn resumed_run_reaches_the_same_weights() {
    let dir = tempfile::tempdir().unwrap();
    let store = make_store(dir.path());
    for model in [ModelKind::Cmflow, ModelKind::CmflowT] {
        let cfg = TrainConfig {
            model,
            size: SizePreset::Small,
            supervision: "o".parse::<Supervision>().unwrap(),
            epochs: 2,
            batch_size: 4,
            val_batch_size: 4,
            points: 48,
            clip_len: 2,
            lr: 2e-3,
            ..TrainConfig::default()
        };
        let straight = dir.path().join(format!("{model:?}-straight"));
        let a = train(&cfg, &store, &straight, &|_| {}).unwrap();
        let split = dir.path().join(format!("{model:?}-split"));
        let first = TrainConfig {
            epochs: 1,
            ..cfg.clone()
        };
        train(&first, &store, &split, &|_| {}).unwrap();
        let b = train_with_options(&cfg, &store, &split, &TrainOptions { resume: true }, &|_| {}).unwrap();

        let wa = weights(&cfg, &straight.join("last.safetensors"));
        let wb = weights(&cfg, &split.join("last.safetensors"));
        assert_eq!(wa.len(), wb.len());
        assert!(wa == wb, "{model:?}: resumed weights differ");
        assert_eq!(
            weights(&cfg, &straight.join("best.safetensors")),
            weights(&cfg, &split.join("best.safetensors"))
        );
        // The log of the resumed run holds both epochs, with the same losses and metrics.
        assert_eq!(a.epochs.len(), 2);
        assert_eq!(b.epochs.len(), 2);
        for (x, y) in a.epochs.iter().zip(&b.epochs) {
            assert_eq!(
                (x.epoch, &x.train, x.val, x.lr, x.best),
                (y.epoch, &y.train, y.val, y.lr, y.best)
            );
        }
        assert_eq!((a.best_epoch, a.best_val_rne), (b.best_epoch, b.best_val_rne));
        // metrics.csv: header and one row per epoch, in both runs.
        for run in [&straight, &split] {
            let csv = std::fs::read_to_string(run.join("metrics.csv")).unwrap();
            let lines: Vec<&str> = csv.lines().collect();
            assert_eq!(lines.len(), 3, "{csv}");
            assert_eq!(lines[0], METRICS_CSV_HEADER);
            let cols = METRICS_CSV_HEADER.split(',').count();
            assert!(lines[1..].iter().all(|l| l.split(',').count() == cols), "{csv}");
            assert!(lines[2].starts_with("1,"));
            let jsonl = std::fs::read_to_string(run.join("metrics.jsonl")).unwrap();
            assert_eq!(jsonl.lines().count(), 2);
        }
        // Resuming a finished run trains nothing and reports the same log.
        let again = train_with_options(&cfg, &store, &split, &TrainOptions { resume: true }, &|_| {}).unwrap();
        assert_eq!(again.epochs.len(), 2);
        assert_eq!(weights(&cfg, &split.join("last.safetensors")), wb);
    }

    // A different configuration is refused, naming the field.
    let cfg = TrainConfig {
        size: SizePreset::Small,
        supervision: "o".parse::<Supervision>().unwrap(),
        epochs: 2,
        batch_size: 4,
        points: 48,
        lr: 2e-3,
        ..TrainConfig::default()
    };
    let run = dir.path().join("other");
    train(
        &TrainConfig {
            epochs: 1,
            ..cfg.clone()
        },
        &store,
        &run,
        &|_| {},
    )
    .unwrap();
    let err = train_with_options(
        &TrainConfig {
            lr: 1e-3,
            ..cfg.clone()
        },
        &store,
        &run,
        &TrainOptions { resume: true },
        &|_| {},
    )
    .unwrap_err();
    assert!(err.to_string().contains("`lr`"), "{err}");
    // Nothing to resume: an error naming the missing state file.
    let err = train_with_options(
        &cfg,
        &store,
        &dir.path().join("empty"),
        &TrainOptions { resume: true },
        &|_| {},
    )
    .unwrap_err();
    assert!(err.to_string().contains("train_state.json"), "{err}");
}

/// With `patience`, a run stops once validation RNE has not improved for that many epochs, and
/// a run interrupted and resumed stops at the same epoch with the same best.
#[test]
fn a_run_with_patience_stops_where_its_resumed_twin_does() {
    let dir = tempfile::tempdir().unwrap();
    let store = make_store(dir.path());
    let cfg = TrainConfig {
        size: SizePreset::Small,
        supervision: "o".parse::<Supervision>().unwrap(),
        epochs: 8,
        patience: Some(1),
        batch_size: 4,
        val_batch_size: 4,
        points: 48,
        lr: 2e-2,
        ..TrainConfig::default()
    };
    let straight = train(&cfg, &store, &dir.path().join("straight"), &|_| {}).unwrap();
    let (n, best) = (straight.epochs.len(), straight.best_epoch.unwrap());
    if n < cfg.epochs {
        assert_eq!(n, best + 2, "stopped {n} epochs in with the best at {best}");
    }
    assert!(straight.epochs.iter().skip(best + 1).all(|e| !e.best));
    let split = dir.path().join("split");
    let first = TrainConfig {
        epochs: 2,
        ..cfg.clone()
    };
    train(&first, &store, &split, &|_| {}).unwrap();
    let resumed = train_with_options(&cfg, &store, &split, &TrainOptions { resume: true }, &|_| {}).unwrap();
    assert_eq!(
        (resumed.epochs.len(), resumed.best_epoch, resumed.best_val_rne),
        (n, straight.best_epoch, straight.best_val_rne)
    );
}
