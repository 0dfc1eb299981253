//! The study runner on the simulator's `tiny` preset: 2 trained configs × 2 seeds × 2 epochs
//! and a baseline. A study interrupted between runs and inside a training ends, when rerun,
//! with exactly the numbers of an uninterrupted one.

use std::path::Path;

use cmflow_nn::train::{TrainConfig, read_metrics_log, train};
use cmflow_study::{Plan, PlanFile, Recipe, ResultRow, StudyOptions, render_study_report, run_dir, run_study};
use cmflow_testkit::tiny_store as make_store;
use cmflow_vod::Split;

fn smoke_plan(store: &Path) -> Plan {
    let text = format!(
        r#"
store = "{}"
splits = ["val", "test"]
seeds = [1, 2]
reference = "cmflow"

[[config]]
name = "cmflow"
method = "cmflow"
supervision = "o"
epochs = 2
batch_size = 4

[[config]]
name = "raflow"
method = "raflow"
epochs = 2
batch_size = 4

[[config]]
name = "icp"
method = "icp"
"#,
        store.display()
    );
    Plan::resolve(toml::from_str::<PlanFile>(&text).unwrap(), Path::new(".")).unwrap()
}

/// The rows without their wall times.
fn numbers(rows: &[ResultRow]) -> Vec<ResultRow> {
    rows.iter()
        .map(|r| ResultRow {
            train_seconds: 0.0,
            score_seconds: 0.0,
            ..r.clone()
        })
        .collect()
}

#[test]
fn an_interrupted_study_ends_with_the_numbers_of_an_uninterrupted_one() {
    let dir = tempfile::tempdir().unwrap();
    let store = make_store(dir.path());
    let plan = smoke_plan(&store);
    assert_eq!(plan.runs().len(), 5, "2 configs × 2 seeds + one baseline run");

    let whole = run_study(&plan, &dir.path().join("whole"), &StudyOptions::default(), &|_| {}).unwrap();
    assert_eq!(whole.len(), 5 * 2, "5 runs × 2 splits");

    // Interrupted after the first run, then inside the second run's training (its first epoch
    // done, as a kill after epoch 0 leaves it), then rerun to the end.
    let out = dir.path().join("interrupted");
    let first = run_study(
        &plan,
        &out,
        &StudyOptions {
            max_runs: Some(1),
            jobs: 1,
            ..StudyOptions::default()
        },
        &|_| {},
    )
    .unwrap();
    assert_eq!(first.len(), 2);
    let Recipe::Train(cfg) = &plan.configs[0].recipe else {
        panic!("cmflow trains")
    };
    let half = TrainConfig {
        seed: 2,
        epochs: 1,
        ..(**cfg).clone()
    };
    let first_sitting = train(&half, &store, &run_dir(&out, "cmflow", 2), &|_| {}).unwrap();
    let first_sitting_seconds = first_sitting.epochs[0].seconds;
    let skipped = std::sync::atomic::AtomicUsize::new(0);
    let rest = run_study(&plan, &out, &StudyOptions::default(), &|p| {
        if matches!(p, cmflow_study::StudyProgress::Skipped { .. }) {
            skipped.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
        }
    })
    .unwrap();
    assert_eq!(skipped.into_inner(), 1, "the finished run is not run again");
    assert_eq!(numbers(&rest), numbers(&whole));
    // The resumed run's training time counts both sittings; a baseline trains nothing.
    let resumed = rest.iter().find(|r| r.config == "cmflow" && r.seed == 2).unwrap();
    let logged = read_metrics_log(&run_dir(&out, "cmflow", 2)).unwrap();
    assert_eq!((logged.len(), logged[0].seconds), (2, first_sitting_seconds));
    assert_eq!(resumed.train_seconds, logged.iter().map(|e| e.seconds).sum::<f64>());
    assert!(
        rest.iter()
            .filter(|r| r.config == "icp")
            .all(|r| r.train_seconds == 0.0)
    );

    // Two runs at a time: the same rows, in the same order.
    let parallel = StudyOptions {
        jobs: 2,
        ..StudyOptions::default()
    };
    let side_by_side = run_study(&plan, &dir.path().join("parallel"), &parallel, &|_| {}).unwrap();
    assert_eq!(numbers(&side_by_side), numbers(&whole));

    // The report has every config with its seeds, a paired table and a chart per split.
    let report = render_study_report(&plan, &rest);
    for needle in [
        "## val split",
        "## test split",
        "| cmflow | 2 |",
        "| raflow | 2 |",
        "| icp | 1 |",
        "Paired differences",
        // The one ICP run pairs with both seeds of the reference.
        "| icp | 2 |",
    ] {
        assert!(report.contains(needle), "{needle}:\n{report}");
    }
    let findings_path = dir.path().join("findings.toml");
    std::fs::write(
        &findings_path,
        "[[finding]]\nclaim = \"o beats RaFlow\"\npaper = \"-10 %\"\ncandidate = \"cmflow\"\n\
         reference = \"raflow\"\nmetric = \"EPE [m]\"\n\n[[finding]]\nclaim = \"beats ICP on ATE\"\n\
         candidate = \"cmflow\"\nreference = \"icp\"\nmetric = \"ATE [m]\"\nsplit = \"val\"\n",
    )
    .unwrap();
    let findings = cmflow_study::read_findings(&findings_path, &plan).unwrap();
    cmflow_study::write_study_report(&plan, &rest, &findings, &out).unwrap();
    assert!(out.join("epe_test.png").is_file() && out.join("report.md").is_file());
    let written = std::fs::read_to_string(out.join("report.md")).unwrap();
    assert!(
        written.contains("## Findings") && written.contains("| o beats RaFlow | -10 % |"),
        "{written}"
    );
    // A baseline (one run) pairs with every seed of the candidate.
    assert_eq!(cmflow_study::outcome(&findings[1], &rest).pairs, 2);
    // The verdicts against hand-computed intervals: two pairs (t = 12.706 at 1 degree of freedom).
    let with_epe = |diffs: [f64; 2]| -> Vec<ResultRow> {
        let mut rows = rest.clone();
        for r in rows.iter_mut().filter(|r| r.split == Split::Test) {
            match (r.config.as_str(), r.seed) {
                ("raflow", _) => r.summary.epe = 0.5,
                ("cmflow", s) => r.summary.epe = 0.5 + diffs[s as usize - 1],
                _ => {}
            }
        }
        rows
    };
    for (diffs, verdict) in [
        // mean −0.11, se 0.01: [−0.237, 0.017]
        ([-0.10, -0.12], cmflow_eval::Verdict::Inconclusive),
        // mean −0.105, se 0.005: [−0.1685, −0.0415]
        ([-0.10, -0.11], cmflow_eval::Verdict::Reproduced),
        ([0.10, 0.11], cmflow_eval::Verdict::Contradicted),
        // mean 0, se 0.0001: [−0.0013, 0.0013], within the default δ = 5 % of 0.5 = 0.025
        ([0.0001, -0.0001], cmflow_eval::Verdict::Absent),
    ] {
        let o = cmflow_study::outcome(&findings[0], &with_epe(diffs));
        assert_eq!((o.pairs, o.verdict), (2, Some(verdict)), "{diffs:?}");
        let d = o.difference.unwrap();
        let (lo, hi) = d.ci95.unwrap();
        let half = 12.706 * (diffs[0] - diffs[1]).abs() / 2.0;
        assert!((d.mean - (diffs[0] + diffs[1]) / 2.0).abs() < 1e-12);
        assert!((hi - lo - 2.0 * half).abs() < 1e-3, "{lo} {hi}");
        assert!((o.delta.unwrap() - 0.025).abs() < 1e-12);
        // The power calculation: seeds for a half-width ≤ δ at the paired sd seen.
        let sd = d.sd.unwrap();
        assert_eq!(o.seeds_needed, cmflow_eval::seeds_for_half_width(sd, 0.025, 100));
    }
    // A finding naming a config the plan lacks, or an unknown metric, is refused.
    for (candidate, metric, needle) in [
        ("cmflow-x", "EPE [m]", "not a config"),
        ("cmflow", "EPE", "unknown metric"),
    ] {
        let text = format!(
            "[[finding]]\nclaim = \"x\"\ncandidate = \"{candidate}\"\nreference = \"raflow\"\nmetric = \"{metric}\"\n"
        );
        std::fs::write(&findings_path, text).unwrap();
        let err = cmflow_study::read_findings(&findings_path, &plan)
            .err()
            .unwrap()
            .to_string();
        assert!(err.contains(needle), "{err}");
    }

    // Another plan in the same folder is refused.
    let mut other = smoke_plan(&store);
    other.file.seeds = vec![7];
    let err = run_study(&other, &out, &StudyOptions::default(), &|_| {}).unwrap_err();
    assert!(err.to_string().contains("another plan"), "{err}");
}

/// A `rescore` config scores the runs of the config it names with the radar's Doppler ego
/// motion, without training again (two jobs at once: one waits for the other's training);
/// the Doppler baseline scores like the other baselines.
#[test]
fn a_rescore_config_reuses_the_training_and_the_doppler_baseline_scores() {
    let dir = tempfile::tempdir().unwrap();
    let store = make_store(dir.path());
    let text = format!(
        r#"
store = "{}"
splits = ["test"]
seeds = [1]
reference = "cmflow"

[[config]]
name = "cmflow"
method = "cmflow"
supervision = "o"
epochs = 1
batch_size = 4

[[config]]
name = "cmflow+doppler-ego"
method = "cmflow"
rescore = "cmflow"
ego = "doppler"

[[config]]
name = "doppler"
method = "doppler"
"#,
        store.display()
    );
    let plan = Plan::resolve(toml::from_str::<PlanFile>(&text).unwrap(), Path::new(".")).unwrap();
    let out = dir.path().join("study");
    let options = StudyOptions {
        jobs: 2,
        ..StudyOptions::default()
    };
    let rows = run_study(&plan, &out, &options, &|_| {}).unwrap();
    let names: Vec<&str> = rows.iter().map(|r| r.config.as_str()).collect();
    assert_eq!(names, ["cmflow", "cmflow+doppler-ego", "doppler"]);
    assert!(
        !out.join("runs").join("cmflow+doppler-ego").exists(),
        "no training of its own"
    );
    let (own, rescored) = (&rows[0], &rows[1]);
    assert_eq!((own.epochs, rescored.epochs), (Some(1), Some(1)));
    // Another ego motion (after one epoch the model may call every point moving, so that its
    // flow, and the EPE, need not change).
    assert_ne!(own.summary.rte_m, rescored.summary.rte_m);
    assert!(rows.iter().all(|r| r.summary.epe.is_finite()));
    // A rescore must name an earlier learned config and bring nothing of its own training.
    for bad in [
        "[[config]]\nname = \"x\"\nmethod = \"cmflow\"\nrescore = \"nope\"\n",
        "[[config]]\nname = \"a\"\nmethod = \"cmflow\"\n[[config]]\nname = \"x\"\nmethod = \"cmflow\"\nrescore = \"a\"\nepochs = 3\n",
        "[[config]]\nname = \"i\"\nmethod = \"icp\"\n[[config]]\nname = \"x\"\nmethod = \"cmflow\"\nrescore = \"i\"\n",
    ] {
        let text = format!("store = \"s\"\nseeds = [1]\n{bad}");
        let err = Plan::resolve(toml::from_str::<PlanFile>(&text).unwrap(), Path::new(".")).unwrap_err();
        assert!(err.contains("rescore"), "{err}");
    }
}

/// Two `--only` runs of one plan at the same time into one folder lose and duplicate no row;
/// with `--committed`, a fresh folder (a new machine) trains nothing that is committed.
#[test]
fn concurrent_only_runs_merge_and_committed_rows_are_not_retrained() {
    let dir = tempfile::tempdir().unwrap();
    let store = make_store(dir.path());
    let plan = smoke_plan(&store);
    let ids = cmflow_study::run_ids(&plan);
    assert_eq!(
        ids,
        [
            "cmflow/seed-1",
            "cmflow/seed-2",
            "raflow/seed-1",
            "raflow/seed-2",
            "icp/seed-0"
        ]
    );
    let out = dir.path().join("shared-folder");
    let committed = dir.path().join("committed").join("results.jsonl");
    std::fs::create_dir_all(committed.parent().unwrap()).unwrap();
    let only = |id: &str| StudyOptions {
        only: Some(id.into()),
        committed: Some(committed.clone()),
        ..StudyOptions::default()
    };
    std::thread::scope(|scope| {
        let a = scope.spawn(|| run_study(&plan, &out, &only("cmflow/seed-1"), &|_| {}));
        let b = scope.spawn(|| run_study(&plan, &out, &only("icp/seed-0"), &|_| {}));
        a.join().unwrap().unwrap();
        b.join().unwrap().unwrap();
    });
    let rows = cmflow_study::read_results(&out).unwrap();
    let keys: Vec<(String, u64, Split)> = rows.iter().map(|r| (r.config.clone(), r.seed, r.split)).collect();
    assert_eq!(
        keys,
        [
            ("cmflow".into(), 1, Split::Val),
            ("cmflow".into(), 1, Split::Test),
            ("icp".into(), 0, Split::Val),
            ("icp".into(), 0, Split::Test),
        ]
    );
    assert_eq!(cmflow_study::read_results_file(&committed).unwrap(), rows);
    // An unknown id is refused by name.
    let err = run_study(&plan, &out, &only("cmflow/seed-9"), &|_| {}).unwrap_err();
    assert!(err.to_string().contains("cmflow/seed-9"), "{err}");
    // A new machine: an empty folder and the committed rows. Nothing committed is trained.
    let fresh = dir.path().join("new-machine");
    let again = run_study(&plan, &fresh, &only("cmflow/seed-1"), &|_| {}).unwrap();
    assert_eq!(numbers(&again), numbers(&rows));
    assert!(!fresh.join("runs").exists(), "a committed run was trained again");
    // Rows of another machine copied in as results-NAME.jsonl are merged, not duplicated.
    std::fs::copy(&committed, fresh.join("results-other.jsonl")).unwrap();
    assert_eq!(cmflow_study::read_results(&fresh).unwrap().len(), rows.len());
}
