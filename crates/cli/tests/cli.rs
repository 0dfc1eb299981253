//! The `cmflow` binary end to end on a hand-made layout.

use std::process::Command;

use cmflow_samples::fixture;

fn cmflow(args: &[&str]) -> std::process::Output {
    Command::new(env!("CARGO_BIN_EXE_cmflow")).args(args).output().unwrap()
}

#[test]
fn prepare_then_inspect() {
    let dir = tempfile::tempdir().unwrap();
    let root = dir.path().join("vod");
    fixture::write_layout(&root, &fixture::drive(0, 10, 3, 150, 1), true).unwrap();
    fixture::split_file(&root, &[("a", 0, 3, "train"), ("b", 4, 6, "val"), ("c", 7, 9, "test")]).unwrap();
    let store = dir.path().join("store");
    let out = cmflow(&[
        "prepare",
        "--root",
        root.to_str().unwrap(),
        "--out",
        store.to_str().unwrap(),
    ]);
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success(),
        "{stdout}\n{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(stdout.contains("7 samples written"), "{stdout}");
    assert!(stdout.contains("test") && stdout.contains("moving"), "{stdout}");
    assert!(store.join("prepare.toml").is_file());

    let out = cmflow(&["inspect", store.to_str().unwrap(), "--verify", "--json"]);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let summaries: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    let pairs: Vec<u64> = summaries
        .as_array()
        .unwrap()
        .iter()
        .map(|s| s["pairs"].as_u64().unwrap())
        .collect();
    assert_eq!(pairs, [3, 2, 2]);
    assert!(summaries[2]["moving_fraction"].as_f64().unwrap() > 0.0);
}

#[test]
fn errors_are_reported_without_panicking() {
    let dir = tempfile::tempdir().unwrap();
    let out = cmflow(&[
        "prepare",
        "--root",
        dir.path().join("nope").to_str().unwrap(),
        "--out",
        "x",
    ]);
    assert!(!out.status.success());
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(
        stderr.contains("error:") && stderr.contains("nope") && !stderr.contains("panicked"),
        "{stderr}"
    );
    let out = cmflow(&["inspect", dir.path().to_str().unwrap()]);
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("no split manifest"));
}

#[test]
fn demo_on_the_tiny_preset_writes_a_report_and_reuses_its_work() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("demo");
    let run = || cmflow(&["demo", "--preset", "tiny", "--out", out.to_str().unwrap()]);
    let first = run();
    let stdout = String::from_utf8_lossy(&first.stdout);
    assert!(
        first.status.success(),
        "{stdout}\n{}",
        String::from_utf8_lossy(&first.stderr)
    );
    assert!(stdout.contains("Pseudo-label quality"), "{stdout}");
    let report = std::fs::read_to_string(out.join("report.md")).unwrap();
    assert!(
        report.contains("## Sample store") && report.contains("![BEV](pictures/bev_"),
        "{report}"
    );
    for line in report.lines().filter(|l| l.starts_with("![")) {
        let file = line.split('(').nth(1).unwrap().trim_end_matches(')');
        assert!(out.join(file).is_file(), "{file} referenced but missing");
    }
    let second = run();
    let stdout = String::from_utf8_lossy(&second.stdout);
    assert!(
        stdout.contains("reusing the simulated log") && stdout.contains("0 samples written"),
        "{stdout}"
    );

    // The store trains with every cue (odometer, LiDAR, camera).
    let run_dir = dir.path().join("run");
    let store = out.join("store");
    let trained = cmflow(&[
        "train",
        "--store",
        store.to_str().unwrap(),
        "--out",
        run_dir.to_str().unwrap(),
        "--size",
        "small",
        "--epochs",
        "1",
        "--supervision",
        "o,l,c",
    ]);
    let stdout = String::from_utf8_lossy(&trained.stdout);
    assert!(
        trained.status.success(),
        "{stdout}\n{}",
        String::from_utf8_lossy(&trained.stderr)
    );
    assert!(stdout.contains("epoch   0") && stdout.contains("val RNE"), "{stdout}");
    assert!(run_dir.join("best.safetensors").is_file() && run_dir.join("config.json").is_file());
    // The optical-flow loss projects with the store's own camera: the tiny preset's image is
    // scaled by 1/8, and so is its focal length.
    let config: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(run_dir.join("config.json")).unwrap()).unwrap();
    let fx = config["camera"]["fx"].as_f64().unwrap();
    assert!((fx - 1495.468642 / 8.0).abs() < 1.0, "fx = {fx}");
}
