//! Flow recovery on procedurally textured pairs with exactly known motion.

use std::time::Instant;

use cmflow_optflow::test_patterns::synthetic_pair;
use cmflow_optflow::{FlowParams, ImageFlowMetrics, border_mask, estimate_flow, flow_metrics};

/// Estimates the flow of the texture moved by `flow` and scores it away from the border.
fn recover(
    width: usize,
    height: usize,
    margin: u32,
    params: &FlowParams,
    flow: impl Fn(f64, f64) -> (f64, f64) + Sync,
) -> ImageFlowMetrics {
    let (from, to, truth) = synthetic_pair(width, height, 7, flow).unwrap();
    let started = Instant::now();
    let estimate = estimate_flow(&from, &to, params).unwrap();
    let elapsed = started.elapsed();
    let mask = border_mask(truth.width, truth.height, margin);
    let metrics = flow_metrics(&estimate, &truth, Some(&mask)).unwrap();
    eprintln!("{width}×{height}: {metrics:?} in {:.1} ms", elapsed.as_secs_f64() * 1e3);
    metrics
}

#[test]
fn recovers_a_sub_pixel_translation() {
    let m = recover(320, 240, 8, &FlowParams::default(), |_, _| (3.4, -1.7));
    assert!(m.aepe < 0.1, "AEPE {}", m.aepe);
    assert_eq!(m.outliers_3px, 0.0);
}

#[test]
fn recovers_a_small_rotation() {
    // 2° about the image centre: up to ~7 px at the corners.
    let (cx, cy, angle) = (160.0f64, 120.0f64, 2.0f64.to_radians());
    let m = recover(320, 240, 8, &FlowParams::default(), move |x, y| {
        let (dx, dy) = (x - cx, y - cy);
        let (s, c) = angle.sin_cos();
        (c * dx - s * dy - dx, s * dx + c * dy - dy)
    });
    assert!(m.aepe < 0.1, "AEPE {}", m.aepe);
}

#[test]
fn recovers_a_large_displacement() {
    let m = recover(384, 288, 32, &FlowParams::default(), |_, _| (25.0, -9.5));
    assert!(m.aepe < 0.2, "AEPE {}", m.aepe);
    assert!(m.outliers_3px < 0.01, "outliers {}", m.outliers_3px);
}

#[test]
fn fast_preset_recovers_a_translation_roughly() {
    let m = recover(320, 240, 8, &FlowParams::fast(), |_, _| (3.4, -1.7));
    assert!(m.aepe < 0.3, "AEPE {}", m.aepe);
}

#[test]
fn accurate_preset_is_tighter_still() {
    let p = FlowParams::accurate();
    let m = recover(320, 240, 8, &p, |_, _| (3.4, -1.7));
    assert!(m.aepe < 0.03, "translation AEPE {}", m.aepe);
    let (cx, cy, angle) = (160.0f64, 120.0f64, 2.0f64.to_radians());
    let m = recover(320, 240, 8, &p, move |x, y| {
        let (dx, dy) = (x - cx, y - cy);
        let (s, c) = angle.sin_cos();
        (c * dx - s * dy - dx, s * dx + c * dy - dy)
    });
    assert!(m.aepe < 0.05, "rotation AEPE {}", m.aepe);
}

#[test]
fn estimates_from_image_files() {
    let dir = tempfile::tempdir().unwrap();
    let (from, to, truth) = synthetic_pair(160, 120, 3, |_, _| (2.0, 1.0)).unwrap();
    let paths = [dir.path().join("a.png"), dir.path().join("b.png")];
    for (img, path) in [&from, &to].into_iter().zip(&paths) {
        let bytes: Vec<u8> = img.data().iter().map(|v| v.round().clamp(0.0, 255.0) as u8).collect();
        image::GrayImage::from_raw(160, 120, bytes).unwrap().save(path).unwrap();
    }
    let estimate = cmflow_optflow::estimate_flow_from_files(&paths[0], &paths[1], &FlowParams::default()).unwrap();
    let mask = border_mask(160, 120, 8);
    let m = flow_metrics(&estimate, &truth, Some(&mask)).unwrap();
    // 8-bit quantisation of the inputs costs a little accuracy.
    assert!(m.aepe < 0.15, "AEPE {}", m.aepe);
    let missing = dir.path().join("missing.png");
    let err = cmflow_optflow::estimate_flow_from_files(&paths[0], &missing, &FlowParams::default()).unwrap_err();
    assert!(err.to_string().contains("missing.png"), "{err}");
}
