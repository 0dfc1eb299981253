//! The `cmflow` binary end to end on a hand-made layout.

mod common;

use std::process::Command;

use cmflow_samples::fixture;
use common::cmflow;

fn copy_dir(from: &std::path::Path, to: &std::path::Path) {
    std::fs::create_dir_all(to).unwrap();
    for entry in std::fs::read_dir(from).unwrap() {
        let entry = entry.unwrap();
        let target = to.join(entry.file_name());
        if entry.file_type().unwrap().is_dir() {
            copy_dir(&entry.path(), &target);
        } else {
            std::fs::copy(entry.path(), target).unwrap();
        }
    }
}

/// `cmflow train` of the `small` CMFlow with every cue.
fn train_small(store: &std::path::Path, run: &std::path::Path, epochs: &str, extra: &[&str]) -> std::process::Output {
    train_small_with(store, run, epochs, "o,l,c", extra)
}

/// `cmflow train` of the `small` CMFlow with the cues `supervision`.
fn train_small_with(
    store: &std::path::Path,
    run: &std::path::Path,
    epochs: &str,
    supervision: &str,
    extra: &[&str],
) -> std::process::Output {
    let mut args = vec![
        "train",
        "--store",
        store.to_str().unwrap(),
        "--out",
        run.to_str().unwrap(),
        "--size",
        "small",
        "--epochs",
        epochs,
        "--supervision",
        supervision,
    ];
    args.extend_from_slice(extra);
    cmflow(&args)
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

/// Without the `rerun` feature, `viz --rerun` says how to get it, before reading anything.
#[cfg(not(feature = "rerun"))]
#[test]
fn viz_rerun_without_the_feature_says_how_to_build_it() {
    let dir = tempfile::tempdir().unwrap();
    let rrd = dir.path().join("scenes.rrd");
    let out = cmflow(&[
        "viz",
        "--run",
        "no-run",
        "--store",
        "no-store",
        "--all",
        "--rerun",
        rrd.to_str().unwrap(),
    ]);
    assert!(!out.status.success());
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(
        stderr.contains("--features rerun") && !stderr.contains("panicked"),
        "{stderr}"
    );
    assert!(!rrd.exists());
}

#[test]
fn demo_on_the_tiny_preset_writes_a_report_and_reuses_its_work() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("demo");
    let run = || {
        cmflow(&[
            "demo",
            "--preset",
            "tiny",
            "--epochs",
            "1",
            "--out",
            out.to_str().unwrap(),
        ])
    };
    let first = run();
    let stdout = String::from_utf8_lossy(&first.stdout);
    assert!(
        first.status.success(),
        "{stdout}\n{}",
        String::from_utf8_lossy(&first.stderr)
    );
    assert!(stdout.contains("Pseudo-label quality"), "{stdout}");
    // A redirected log is plain text, and each model's epoch is one line.
    let stderr = String::from_utf8_lossy(&first.stderr);
    assert!(
        !stderr.contains('\x1b') && !stdout.contains('\x1b'),
        "ANSI codes in a redirected log:\n{stderr}"
    );
    for model in ["CMFlow (o,l,c) epoch   0", "RaFlow epoch   0"] {
        assert_eq!(stdout.matches(model).count(), 1, "{model}:\n{stdout}");
    }
    assert!(!stderr.contains("epoch done"), "{stderr}");
    let report = std::fs::read_to_string(out.join("report.md")).unwrap();
    assert!(
        report.contains("## Test split results") && report.contains("## Sample store"),
        "{report}"
    );
    // Prose paragraphs read as prose: no source-code indentation leaked into a sentence
    // (tables and fenced blocks, aligned on purpose, excepted).
    let mut fenced = false;
    for line in report.lines() {
        if line.starts_with("```") {
            fenced = !fenced;
            continue;
        }
        if fenced || line.starts_with(['|', ' ']) || line.contains("clips") {
            continue;
        }
        assert!(!line.contains("   "), "{line}");
    }
    // The results table parses and has one finite EPE per method.
    let table = cmflow_eval::parse_markdown_table(&report);
    let methods: Vec<&str> = table[1..].iter().map(|row| row[0].as_str()).collect();
    assert_eq!(
        methods,
        [
            "CMFlow (o,l,c)",
            "CMFlow (o,l,c) + Doppler ego",
            "RaFlow",
            "ICP",
            "Graph Prior",
            "Doppler",
            "ego-motion oracle"
        ],
        "{report}"
    );
    assert!(table[0][1].starts_with("EPE"), "{:?}", table[0]);
    for row in &table[1..] {
        let epe: f64 = row[1].parse().unwrap();
        assert!(epe.is_finite() && epe >= 0.0, "{row:?}");
    }
    let pictures: Vec<&str> = report
        .lines()
        .filter(|l| l.starts_with("!["))
        .map(|l| l.split('(').nth(1).unwrap().trim_end_matches(')'))
        .collect();
    assert!(
        pictures.iter().any(|p| p.contains("loss")) && pictures.iter().any(|p| p.contains("cmflow_")),
        "{pictures:?}"
    );
    for file in pictures {
        assert!(out.join(file).is_file(), "{file} referenced but missing");
    }
    let second = run();
    let stdout = String::from_utf8_lossy(&second.stdout);
    assert!(
        stdout.contains("reusing the simulated log")
            && stdout.contains("0 samples written")
            && stdout.contains("reusing the trained"),
        "{stdout}"
    );

    // The demo's model scores with `eval`, its baseline with `baseline`, pictures with `viz`.
    let store = out.join("store");
    let model = out.join("runs").join("cmflow");
    let json = dir.path().join("eval.json");
    let evaluated = cmflow(&[
        "eval",
        "--run",
        model.to_str().unwrap(),
        "--store",
        store.to_str().unwrap(),
        "--json",
        json.to_str().unwrap(),
        "--per-frame",
        dir.path().join("frames.csv").to_str().unwrap(),
    ]);
    assert!(
        evaluated.status.success(),
        "{}",
        String::from_utf8_lossy(&evaluated.stderr)
    );
    let summary: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
    assert!(summary["summary"]["epe"].as_f64().unwrap().is_finite());
    // The store has each point's class, so eval adds the bucketed EPE (five classes; the
    // simulated drive's background has static points at least).
    let bucketed = &summary["summary"]["bucketed"];
    assert_eq!(bucketed["classes"].as_array().map(Vec::len), Some(5), "{bucketed}");
    assert!(bucketed["classes"][0]["static_epe"].as_f64().unwrap().is_finite());
    assert!(String::from_utf8_lossy(&evaluated.stdout).contains("Bucketed EPE"));
    // The same store for OpenSceneFlow (read back array by array in crates/export's tests).
    let osf = dir.path().join("osf");
    let exported = cmflow(&[
        "export",
        "--store",
        store.to_str().unwrap(),
        "--out",
        osf.to_str().unwrap(),
        "--split",
        "test",
    ]);
    assert!(
        exported.status.success(),
        "{}",
        String::from_utf8_lossy(&exported.stderr)
    );
    let scenes = std::fs::read_dir(osf.join("test")).unwrap().count();
    assert!(scenes >= 1 && String::from_utf8_lossy(&exported.stdout).contains("scene file(s)"));
    let frames = std::fs::read_to_string(dir.path().join("frames.csv")).unwrap();
    assert_eq!(
        frames.lines().count() as u64,
        summary["summary"]["counts"]["frames"].as_u64().unwrap() + 1
    );
    let icp = cmflow(&["baseline", "icp", "--store", store.to_str().unwrap()]);
    assert!(icp.status.success(), "{}", String::from_utf8_lossy(&icp.stderr));
    assert!(String::from_utf8_lossy(&icp.stdout).contains("| ICP |"));
    // Graph Prior scores like the others; its flow is finite (the EPE parses as a number).
    let gp = cmflow(&[
        "baseline",
        "graph-prior",
        "--store",
        store.to_str().unwrap(),
        "--iterations",
        "30",
    ]);
    let gp_out = String::from_utf8_lossy(&gp.stdout);
    assert!(gp.status.success(), "{}", String::from_utf8_lossy(&gp.stderr));
    let table = cmflow_eval::parse_markdown_table(&gp_out);
    assert_eq!(table[1][0], "Graph Prior", "{gp_out}");
    assert!(table[1][1].parse::<f64>().is_ok_and(f64::is_finite), "{gp_out}");
    // The Doppler baseline (its mounting calibrated on the train split, said on the terminal)
    // and the model with the Doppler ego motion score like the others.
    let doppler = cmflow(&["baseline", "doppler", "--store", store.to_str().unwrap()]);
    let doppler_out = String::from_utf8_lossy(&doppler.stdout);
    let doppler_err = String::from_utf8_lossy(&doppler.stderr);
    assert!(doppler.status.success(), "{doppler_err}");
    assert!(doppler_err.contains("Doppler yaw-rate model from"), "{doppler_err}");
    let table = cmflow_eval::parse_markdown_table(&doppler_out);
    assert_eq!(table[1][0], "Doppler", "{doppler_out}");
    assert!(table[1][1].parse::<f64>().is_ok_and(f64::is_finite), "{doppler_out}");
    let translation_only = cmflow(&[
        "baseline",
        "doppler",
        "--rotation",
        "none",
        "--store",
        store.to_str().unwrap(),
    ]);
    let stderr = String::from_utf8_lossy(&translation_only.stderr);
    assert!(translation_only.status.success(), "{stderr}");
    assert!(
        !stderr.contains("yaw-rate model"),
        "no calibration without a rotation: {stderr}"
    );
    let with_doppler_ego = cmflow(&[
        "eval",
        "--run",
        model.to_str().unwrap(),
        "--store",
        store.to_str().unwrap(),
        "--ego",
        "doppler",
    ]);
    assert!(
        with_doppler_ego.status.success(),
        "{}",
        String::from_utf8_lossy(&with_doppler_ego.stderr)
    );
    let pictures = dir.path().join("viz");
    let drawn = cmflow(&[
        "viz",
        "--run",
        model.to_str().unwrap(),
        "--store",
        store.to_str().unwrap(),
        "--all",
        "--out",
        pictures.to_str().unwrap(),
    ]);
    assert!(drawn.status.success(), "{}", String::from_utf8_lossy(&drawn.stderr));
    assert!(std::fs::read_dir(&pictures).unwrap().count() > 0);

    // Radar-only inference: a copy of the log with nothing but radar/ and the clip list.
    let radar_only = dir.path().join("radar_only");
    copy_dir(&out.join("sim").join("radar"), &radar_only.join("radar"));
    std::fs::copy(out.join("sim").join("splits.toml"), radar_only.join("splits.toml")).unwrap();
    let clips = std::fs::read_to_string(radar_only.join("splits.toml")).unwrap();
    let clip = clips
        .lines()
        .find_map(|l| l.split_once(" = {").map(|(name, _)| name.trim()))
        .unwrap();
    let inferred_dir = dir.path().join("infer");
    let inferred = cmflow(&[
        "infer",
        "--checkpoint",
        model.join("best.safetensors").to_str().unwrap(),
        "--root",
        radar_only.to_str().unwrap(),
        "--clip",
        clip,
        "--out",
        inferred_dir.to_str().unwrap(),
    ]);
    assert!(
        inferred.status.success(),
        "{}",
        String::from_utf8_lossy(&inferred.stderr)
    );
    let lines = std::fs::read_to_string(inferred_dir.join("predictions.jsonl")).unwrap();
    let pairs = lines.lines().count();
    assert!(pairs > 0);
    let trajectory = std::fs::read_to_string(inferred_dir.join("trajectory.csv")).unwrap();
    assert_eq!(trajectory.lines().count(), pairs + 2, "header + one pose per frame");
    assert_eq!(std::fs::read_dir(inferred_dir.join("pairs")).unwrap().count(), pairs);
    assert!(std::fs::metadata(inferred_dir.join("trajectory.png")).unwrap().len() > 1000);
    // The same with the radar's Doppler ego motion: the rotation by registration needs no
    // mounting; the yaw-rate rotation without one is refused, saying what to give.
    let best = model.join("best.safetensors");
    let infer_doppler = |out: &std::path::Path, extra: &[&str]| {
        let mut args = vec![
            "infer",
            "--checkpoint",
            best.to_str().unwrap(),
            "--root",
            radar_only.to_str().unwrap(),
            "--clip",
            clip,
            "--out",
            out.to_str().unwrap(),
            "--ego",
            "doppler",
        ];
        args.extend_from_slice(extra);
        cmflow(&args)
    };
    let doppler_dir = dir.path().join("infer-doppler");
    let with_doppler = infer_doppler(&doppler_dir, &["--doppler-rotation", "registration"]);
    assert!(
        with_doppler.status.success(),
        "{}",
        String::from_utf8_lossy(&with_doppler.stderr)
    );
    let doppler_lines = std::fs::read_to_string(doppler_dir.join("predictions.jsonl")).unwrap();
    assert_eq!(doppler_lines.lines().count(), pairs);
    let transforms = |text: &str| -> Vec<serde_json::Value> {
        text.lines()
            .map(|l| serde_json::from_str::<serde_json::Value>(l).unwrap()["radar2_from_radar1"].clone())
            .collect()
    };
    assert_ne!(transforms(&doppler_lines), transforms(&lines), "another ego motion");
    // The label-free check: each pair says how its ego motion agrees with the radar's own
    // Doppler. The Doppler ego motion, fitted to it, agrees better than the barely trained
    // network's.
    let median_residual = |text: &str| -> f64 {
        // `null` where the model called no return static.
        let mut residuals: Vec<f64> = text
            .lines()
            .map(|l| serde_json::from_str::<serde_json::Value>(l).unwrap()["doppler_agreement"].clone())
            .filter(|a| !a.is_null())
            .map(|a| {
                let share = a["inlier_share"].as_f64().unwrap();
                assert!((0.0..=1.0).contains(&share), "{a}");
                a["median_residual_mps"].as_f64().unwrap()
            })
            .collect();
        assert!(!residuals.is_empty(), "no pair compared: {text}");
        residuals.sort_by(f64::total_cmp);
        residuals[residuals.len() / 2]
    };
    let (network, doppler) = (median_residual(&lines), median_residual(&doppler_lines));
    assert!(doppler < network, "Doppler ego {doppler} m/s vs network {network} m/s");
    assert!(
        String::from_utf8_lossy(&inferred.stdout).contains("radar's own Doppler"),
        "{}",
        String::from_utf8_lossy(&inferred.stdout)
    );
    let refused = infer_doppler(&dir.path().join("infer-refused"), &[]);
    assert!(!refused.status.success());
    assert!(
        String::from_utf8_lossy(&refused.stderr).contains("--mounting"),
        "{}",
        String::from_utf8_lossy(&refused.stderr)
    );
    let mounted = infer_doppler(&dir.path().join("infer-mounted"), &["--mounting", "2.5"]);
    assert!(mounted.status.success(), "{}", String::from_utf8_lossy(&mounted.stderr));

    // Two clouds of any radar: here two of the log's scans read as plain float32 records
    // (VoD's seven columns), without the log's layout or calibration.
    let mut scans: Vec<_> = std::fs::read_dir(radar_only.join("radar/training/velodyne"))
        .unwrap()
        .map(|e| e.unwrap().path())
        .collect();
    scans.sort();
    let two_dir = dir.path().join("infer-two");
    let two = |pc1: &std::path::Path, columns: &str| {
        cmflow(&[
            "infer",
            "--checkpoint",
            best.to_str().unwrap(),
            "--pc1",
            pc1.to_str().unwrap(),
            "--pc2",
            scans[1].to_str().unwrap(),
            "--columns",
            columns,
            "--out",
            two_dir.to_str().unwrap(),
        ])
    };
    let ran = two(&scans[0], "x,y,z,rcs,v_r,v_r_comp,time");
    assert!(ran.status.success(), "{}", String::from_utf8_lossy(&ran.stderr));
    let line: serde_json::Value = serde_json::from_str(
        std::fs::read_to_string(two_dir.join("predictions.jsonl"))
            .unwrap()
            .trim(),
    )
    .unwrap();
    let points = std::fs::metadata(&scans[0]).unwrap().len() / 28;
    assert_eq!(line["points"].as_u64(), Some(points), "every point, unfiltered: {line}");
    assert!(two_dir.join("pairs/00000_00001.safetensors").is_file());
    let cut = dir.path().join("cut.bin");
    let bytes = std::fs::read(&scans[0]).unwrap();
    std::fs::write(&cut, &bytes[..bytes.len() - 4]).unwrap();
    let truncated = two(&cut, "x,y,z,rcs,v_r,v_r_comp,time");
    assert!(!truncated.status.success());
    let stderr = String::from_utf8_lossy(&truncated.stderr);
    assert!(
        stderr.contains("whole number") && stderr.contains("cut.bin"),
        "{stderr}"
    );

    // The same clip as a TJ4DRadSet log: each scan rewritten in its 8 columns (RCS in Power's
    // place) with its calibration, no images. Read through the TJ4D layout, the clip is the
    // run of consecutive scans and every pair's ego motion is the VoD layout's, bit for bit.
    let tj4d = dir.path().join("tj4d");
    let log = cmflow_vod::tj4d::Tj4dLayout::new(&tj4d);
    let vod = cmflow_vod::VodLayout::new(&radar_only);
    let range = cmflow_vod::ClipSet::read(&radar_only.join("splits.toml"))
        .unwrap()
        .clip(clip)
        .unwrap();
    for frame in range.frames() {
        let scan = cmflow_vod::read_radar_bin(&vod.radar_scan(frame)).unwrap();
        let points: Vec<_> = scan
            .points
            .iter()
            .map(|p| cmflow_vod::tj4d::Tj4dPoint {
                x: p.x,
                y: p.y,
                z: p.z,
                v_r: p.v_r,
                range: (p.x * p.x + p.y * p.y + p.z * p.z).sqrt(),
                power: p.rcs,
                alpha: 0.0,
                beta: 0.0,
            })
            .collect();
        std::fs::create_dir_all(log.radar_scan(frame).parent().unwrap()).unwrap();
        cmflow_vod::tj4d::write_tj4d_radar(&log.radar_scan(frame), &points).unwrap();
        std::fs::create_dir_all(log.calib(frame).parent().unwrap()).unwrap();
        std::fs::copy(vod.radar_calib(frame), log.calib(frame)).unwrap();
    }
    // `infer --layout tj4d` on a clip of the log at `root`, into `out`: its predictions.jsonl.
    let infer_tj4d = |root: &std::path::Path, clip: &str, out: &std::path::Path| -> String {
        let args = [
            "--root",
            root.to_str().unwrap(),
            "--clip",
            clip,
            "--out",
            out.to_str().unwrap(),
        ];
        let ran = cmflow(
            &[
                &["infer", "--checkpoint", best.to_str().unwrap(), "--layout", "tj4d"][..],
                &args,
            ]
            .concat(),
        );
        assert!(ran.status.success(), "{}", String::from_utf8_lossy(&ran.stderr));
        std::fs::read_to_string(out.join("predictions.jsonl")).unwrap()
    };
    let tj4d_clip = format!("tj4d_{:06}", range.first);
    let tj4d_lines = infer_tj4d(&tj4d, &tj4d_clip, &dir.path().join("infer-tj4d"));
    assert_eq!(transforms(&tj4d_lines), transforms(&lines));
    // Pair files are named as the layout names its scans (six digits in TJ4DRadSet).
    let first_pair = format!("{:06}_{:06}.safetensors", range.first, range.first + 1);
    assert!(
        dir.path().join("infer-tj4d/pairs").join(&first_pair).is_file(),
        "{first_pair}"
    );

    // A simulated TJ4DRadSet log (`simulate --layout tj4d`): its reader finds the clips and
    // the split, its labels read, and `infer --layout tj4d` runs every pair with the Doppler
    // check and a trajectory picture.
    let tj4d_sim = dir.path().join("tj4d-sim");
    let simulated = cmflow(&[
        "simulate",
        "--preset",
        "tiny",
        "--seed",
        "3",
        "--layout",
        "tj4d",
        "--out",
        tj4d_sim.to_str().unwrap(),
    ]);
    assert!(
        simulated.status.success(),
        "{}",
        String::from_utf8_lossy(&simulated.stderr)
    );
    let sim_log = cmflow_vod::tj4d::Tj4dLayout::new(&tj4d_sim);
    let sim_clips = sim_log.clips().unwrap();
    let (test_clip, test_range) = sim_clips.clips_of(cmflow_vod::Split::Test).remove(0);
    assert!(
        !cmflow_vod::read_labels(&sim_log.labels(test_range.first))
            .unwrap()
            .is_empty()
    );
    let sim_out = dir.path().join("infer-tj4d-sim");
    let sim_lines = infer_tj4d(&tj4d_sim, &test_clip, &sim_out);
    assert_eq!(sim_lines.lines().count(), test_range.pairs());
    for line in sim_lines.lines() {
        let v: serde_json::Value = serde_json::from_str(line).unwrap();
        assert!(
            v["doppler_agreement"]["median_residual_mps"]
                .as_f64()
                .is_some_and(f64::is_finite),
            "{v}"
        );
    }
    assert!(sim_out.join("trajectory.png").is_file());

    // Saved predictions: `infer` on the test clips, scored by `eval --predictions`, gives
    // `eval --run`'s numbers; rewritten as the official code's --save_res JSON, the same again.
    let clip_set = cmflow_vod::ClipSet::read(&radar_only.join("splits.toml")).unwrap();
    let saved = dir.path().join("saved");
    // The field of view of the log's own camera, as `prepare` read it from the images.
    let image = cmflow_vod::VodLayout::new(out.join("sim")).image(range.first);
    let (width, height) = cmflow_vod::image_size(&image).unwrap();
    let (width, height) = (width.to_string(), height.to_string());
    for (name, _) in clip_set.clips_of(cmflow_vod::Split::Test) {
        let out = saved.join(&name);
        let args = [
            "--root",
            radar_only.to_str().unwrap(),
            "--clip",
            &name,
            "--out",
            out.to_str().unwrap(),
            "--image-size",
            &width,
            &height,
        ];
        let ran = cmflow(&[&["infer", "--checkpoint", best.to_str().unwrap()][..], &args].concat());
        assert!(ran.status.success(), "{}", String::from_utf8_lossy(&ran.stderr));
    }
    let scored_summary = |predictions: &std::path::Path, format: &str| -> serde_json::Value {
        let json = predictions.with_extension("json");
        let args = [
            "eval",
            "--predictions",
            predictions.to_str().unwrap(),
            "--format",
            format,
            "--store",
            store.to_str().unwrap(),
            "--json",
            json.to_str().unwrap(),
        ];
        let ran = cmflow(&args);
        assert!(
            ran.status.success(),
            "{format}: {}",
            String::from_utf8_lossy(&ran.stderr)
        );
        serde_json::from_str::<serde_json::Value>(&std::fs::read_to_string(&json).unwrap()).unwrap()["summary"].clone()
    };
    let from_files = scored_summary(&saved, "cmflow");
    assert_eq!(
        from_files, summary["summary"],
        "eval --predictions (cmflow) = eval --run"
    );
    let official = dir.path().join("official");
    let test = cmflow_samples::SampleStore::new(&store)
        .load_split(cmflow_vod::Split::Test, None)
        .unwrap();
    for (index, sample) in test.iter().enumerate() {
        let pair = format!(
            "{}_{}.safetensors",
            cmflow_vod::frame_name(sample.info.frame1),
            cmflow_vod::frame_name(sample.info.frame2)
        );
        let p = cmflow_nn::infer::read_prediction(&saved.join(&sample.info.clip).join("pairs").join(pair)).unwrap();
        let rows = |points: &[[f32; 5]]| -> Vec<Vec<f64>> {
            (0..3)
                .map(|k| points.iter().map(|q| f64::from(q[k])).collect())
                .collect()
        };
        let flow: Vec<Vec<f64>> = (0..3)
            .map(|k| p.flow.iter().map(|f| f64::from(f[k])).collect())
            .collect();
        let t: Vec<Vec<f64>> = p
            .radar2_from_radar1
            .chunks(4)
            .map(|r| r.iter().map(|&v| f64::from(v)).collect())
            .collect();
        let file = serde_json::json!({
            "pc1": rows(&sample.pc1), "pc2": rows(&sample.pc2), "pred_f": flow,
            "pred_m": p.static_mask.iter().map(|&s| if s { 1.0 } else { 0.0 }).collect::<Vec<f64>>(),
            "pred_t": t,
        });
        let path = official.join(&sample.info.clip).join(format!("{index}.json"));
        std::fs::create_dir_all(path.parent().unwrap()).unwrap();
        std::fs::write(path, file.to_string()).unwrap();
    }
    assert_eq!(
        scored_summary(&official, "official"),
        from_files,
        "official JSON = cmflow files"
    );

    // The store trains with every cue (odometer, LiDAR, camera).
    let run_dir = dir.path().join("run");
    let store = out.join("store");
    let trained = train_small(&store, &run_dir, "1", &[]);
    let stdout = String::from_utf8_lossy(&trained.stdout);
    assert!(
        trained.status.success(),
        "{stdout}\n{}",
        String::from_utf8_lossy(&trained.stderr)
    );
    assert!(stdout.contains("epoch   0") && stdout.contains("val RNE"), "{stdout}");
    assert!(run_dir.join("best.safetensors").is_file() && run_dir.join("config.json").is_file());
    assert!(run_dir.join("metrics.csv").is_file() && run_dir.join("loss.png").is_file());
    // --resume with more epochs continues the run from its last epoch.
    let resumed = train_small(&store, &run_dir, "2", &["--resume"]);
    let stdout = String::from_utf8_lossy(&resumed.stdout);
    assert!(
        resumed.status.success(),
        "{stdout}\n{}",
        String::from_utf8_lossy(&resumed.stderr)
    );
    assert!(
        stdout.contains("epoch   1") && !stdout.contains("epoch   0"),
        "{stdout}"
    );
    // The optical-flow loss projects with the store's own camera: the tiny preset's image is
    // scaled by 1/8, and so is its focal length.
    let config: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(run_dir.join("config.json")).unwrap()).unwrap();
    let fx = config["camera"]["fx"].as_f64().unwrap();
    assert!((fx - 1495.468642 / 8.0).abs() < 1.0, "fx = {fx}");

    // Cue d: the radar's Doppler in the odometer's place. The mounting it calibrated on the
    // train split is written into config.json.
    let doppler_run = dir.path().join("run-d");
    let trained = train_small_with(&store, &doppler_run, "1", "d,l,c", &[]);
    let stdout = String::from_utf8_lossy(&trained.stdout);
    assert!(
        trained.status.success(),
        "{stdout}\n{}",
        String::from_utf8_lossy(&trained.stderr)
    );
    assert!(stdout.contains("val RNE"), "{stdout}");
    let config: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(doppler_run.join("config.json")).unwrap()).unwrap();
    assert_eq!(config["supervision"]["doppler"], true, "{config}");
    let offset = config["doppler"]["yaw"]["forward_offset_m"].as_f64().unwrap();
    assert!(offset.is_finite() && offset.abs() > 0.1, "{config}");

    // A store left by another cmflow version (its prepare.toml differs) is rebuilt, and the
    // runs trained on it are trained again.
    let config_path = store.join("prepare.toml");
    let text = std::fs::read_to_string(&config_path).unwrap();
    std::fs::write(&config_path, text.replace("[doppler_check]", "[older_section]")).unwrap();
    let rebuilt = run();
    let stdout = String::from_utf8_lossy(&rebuilt.stdout);
    assert!(rebuilt.status.success(), "{stdout}");
    assert!(
        stdout.contains("rebuilding it") && !stdout.contains("reusing the trained"),
        "{stdout}"
    );
    assert_eq!(std::fs::read_to_string(&config_path).unwrap(), text);
}

#[test]
fn bench_prints_one_json_object_with_the_documented_keys() {
    let out = cmflow(&[
        "bench", "--size", "small", "--points", "32", "--batch", "2", "--iters", "1", "--warmup", "0", "--json",
    ]);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let report: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    for key in [
        "infer_ms",
        "train_step_ms",
        "infer_direct_ms",
        "train_step_direct_ms",
        "threads",
    ] {
        let v = report[key].as_f64().unwrap_or(f64::NAN);
        assert!(v.is_finite() && v > 0.0, "{key} = {v}");
    }
    assert_eq!(report["device"], "cpu (flex)");
}

/// A tmpfs mounted for one test (needs root, as CI has); unmounted when dropped.
struct SmallDisk(std::path::PathBuf);

impl SmallDisk {
    fn mount(at: &std::path::Path, size: &str) -> Option<Self> {
        std::fs::create_dir_all(at).unwrap();
        let ok = Command::new("mount")
            .args([
                "-t",
                "tmpfs",
                "-o",
                &format!("size={size}"),
                "tmpfs",
                at.to_str().unwrap(),
            ])
            .output()
            .is_ok_and(|o| o.status.success());
        ok.then(|| Self(at.to_owned()))
    }

    fn remount(&self, options: &str) {
        let out = Command::new("mount")
            .args(["-o", &format!("remount,{options}"), self.0.to_str().unwrap()])
            .output()
            .unwrap();
        assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    }
}

impl Drop for SmallDisk {
    fn drop(&mut self) {
        let _ = Command::new("umount").arg("-l").arg(&self.0).output();
    }
}

/// Every file under `dir` whose name marks a temporary.
fn temporaries(dir: &std::path::Path) -> Vec<std::path::PathBuf> {
    let mut out = Vec::new();
    for entry in std::fs::read_dir(dir).into_iter().flatten().flatten() {
        let path = entry.path();
        if path.is_dir() {
            out.extend(temporaries(&path));
        } else if path.to_string_lossy().ends_with(".tmp") {
            out.push(path);
        }
    }
    out
}

#[test]
fn a_full_disk_or_a_read_only_folder_is_named_and_leaves_no_partial_file() {
    let dir = tempfile::tempdir().unwrap();
    let root = dir.path().join("vod");
    fixture::write_layout(&root, &fixture::drive(0, 10, 3, 150, 1), true).unwrap();
    fixture::split_file(&root, &[("a", 0, 3, "train"), ("b", 4, 6, "val"), ("c", 7, 9, "test")]).unwrap();
    let Some(disk) = SmallDisk::mount(&dir.path().join("small"), "24k") else {
        eprintln!("SKIPPED: cannot mount a tmpfs here (needs root; CI runs as root)");
        return;
    };
    let store = disk.0.join("store");
    let prepare = || {
        cmflow(&[
            "prepare",
            "--root",
            root.to_str().unwrap(),
            "--out",
            store.to_str().unwrap(),
        ])
    };
    let out = prepare();
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(
        !out.status.success(),
        "prepare fitted into 24 KiB; make the disk smaller"
    );
    assert!(
        stderr.contains("No space left on device") && stderr.contains(store.to_str().unwrap()),
        "{stderr}"
    );
    assert!(temporaries(&disk.0).is_empty(), "{:?}", temporaries(&disk.0));
    // With space, the same command completes the store.
    disk.remount("size=64m");
    let out = prepare();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let verify = cmflow(&["inspect", store.to_str().unwrap(), "--verify"]);
    assert!(verify.status.success(), "{}", String::from_utf8_lossy(&verify.stderr));

    // A run into a full disk: named, no temporary; into a read-only folder: named.
    let run = disk.0.join("run");
    disk.remount("size=3m");
    let filler = disk.0.join("filler");
    let free = 3 * 1024 * 1024 - 1024 * 1024 - 200 * 1024;
    let _ = std::fs::write(&filler, vec![0u8; free]);
    let out = train_small(&store, &run, "1", &[]);
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(
        !out.status.success() && stderr.contains("No space left on device"),
        "{stderr}"
    );
    assert!(
        stderr.matches("No space left on device").count() == 1,
        "said once: {stderr}"
    );
    assert!(temporaries(&disk.0).is_empty(), "{:?}", temporaries(&disk.0));
    disk.remount("ro");
    let out = train_small(&store, &disk.0.join("run2"), "1", &[]);
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(
        stderr.contains("Read-only file system") && stderr.contains("run2"),
        "{stderr}"
    );
}
