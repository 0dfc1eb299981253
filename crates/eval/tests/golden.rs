//! Golden files: the report tables and the demo report as a user sees them. A change to a
//! column, a header or the number format fails here; after an intended change, regenerate with
//! `CMFLOW_BLESS=1 cargo test --workspace golden` and review the diff.

use std::path::{Path, PathBuf};

use cmflow_eval::{
    DemoReport, DemoResults, FrameInput, MethodResult, Summary, evaluate_frame, markdown_table, render_demo_report,
};

fn golden(name: &str, actual: &str) {
    let path: PathBuf = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/golden").join(name);
    if std::env::var_os("CMFLOW_BLESS").is_some() {
        std::fs::write(&path, actual).unwrap();
    }
    let expected = std::fs::read_to_string(&path).unwrap_or_default();
    assert!(
        actual == expected,
        "{} differs; the new text:\n{actual}\n(regenerate with CMFLOW_BLESS=1 if intended)",
        path.display()
    );
}

fn translation(x: f32) -> [f32; 16] {
    let mut t = [0.0f32; 16];
    (t[0], t[5], t[10], t[15], t[3]) = (1.0, 1.0, 1.0, 1.0, x);
    t
}

/// A method's summary over two hand-made frames whose every metric is defined: one moving and
/// two static points at 10–12 m, flow errors `e` along y, a mask and an ego transform.
fn summary(e: f32, pred_static: [bool; 3], tx: f32) -> Summary {
    let points = [[10.0, 0.0, 0.0], [11.0, 1.0, 0.0], [12.0, -1.0, 0.5]];
    let gt = [[1.0, 0.0, 0.0], [0.5, 0.0, 0.0], [0.5, 0.0, 0.0]];
    let gt_static = [0u8, 1, 1];
    let gt_fg = [1u8, 1, 0];
    let frames: Vec<_> = (0..2)
        .map(|k| {
            let shift = e * (k as f32 + 1.0);
            let pred: Vec<[f32; 3]> = gt.iter().map(|g| [g[0], g[1] + shift, g[2]]).collect();
            let input = FrameInput {
                points: &points,
                pred_flow: &pred,
                gt_flow: &gt,
                pred_static: Some(&pred_static),
                gt_static: &gt_static,
                gt_fg: Some(&gt_fg),
                gt_class: None,
                pred_transform: Some(translation(0.5 + tx)),
                gt_transform: translation(0.5),
                dt: 0.1,
                ego_trusted: true,
            };
            evaluate_frame(&format!("c/{k}"), &input).unwrap()
        })
        .collect();
    Summary::from_frames(&frames).unwrap()
}

#[test]
fn golden_report_tables() {
    let (a, b) = (summary(0.05, [false, true, true], 0.01), summary(0.2, [true; 3], 0.1));
    golden(
        "report_tables.md",
        &markdown_table(&[("CMFlow (o,l,c)", &a), ("ICP | rigid", &b)]),
    );
}

#[test]
fn golden_demo_report() {
    let s: Vec<Summary> = [0.05, 0.08, 0.2, 0.4, 0.1, 0.03, 0.09]
        .iter()
        .map(|&e| summary(e, [false, true, true], e / 10.0))
        .collect();
    let result = |name, summary| MethodResult {
        name,
        summary,
        ms_per_pair: 12.5,
    };
    let report = DemoReport {
        preset: "tiny",
        seed: 1,
        epochs: 2,
        seconds: 42.0,
        results: DemoResults {
            cross_modal: result("CMFlow (o,l,c)", &s[0]),
            cross_modal_doppler: result("CMFlow (o,l,c) + Doppler ego", &s[5]),
            raflow: result("RaFlow", &s[1]),
            icp: result("ICP", &s[2]),
            graph_prior: result("Graph Prior", &s[3]),
            doppler: result("Doppler", &s[6]),
            oracle: result("ego-motion oracle", &s[4]),
        },
        trajectory_table: "| clip | frames |\n| --- | --- |\n| c | 2 |\n",
        trajectory_pictures: &["pictures/trajectory_c.png".into()],
        loss_png: "pictures/loss.png",
        val_png: "pictures/val_epe.png",
        legend: "Legend.",
        pictures: &[("c/00001_00002".into(), "pictures/cmflow_c_00001_00002.png".into())],
        label_quality: Some("quality table\n".into()),
        store: "runs/demo/store",
        store_summaries: &["train: 10 samples".into()],
        sim_dir: "runs/demo/sim",
        sim_summary: "3 clips".into(),
    };
    golden("demo_report.md", &render_demo_report(&report));
}
