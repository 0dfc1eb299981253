//! Full-resolution VoD-sized pair (1936 × 1216): the real camera frame 00549 of the shared
//! example, warped by a known smooth flow (expansion as when driving forward plus a
//! sinusoidal sway, up to ~19 px). Prints the AEPE of each preset once, then times:
//! the pyramid build alone (baseline), and the `fast`, `default` and `accurate` presets.
//!
//! `CARGO_TARGET_DIR=/work/target-optflow cargo bench -p cmflow-optflow --bench optical_flow`

use std::hint::black_box;
use std::time::{Duration, Instant};

use cmflow_optflow::test_patterns::warp_to_known_flow;
use cmflow_optflow::{FlowField, FlowParams, GrayF32, Pyramid, border_mask, estimate_flow, flow_metrics, load_gray};
use criterion::{Criterion, criterion_group, criterion_main};

/// Expansion about the principal point plus a gentle sway: a smooth, forward-driving-like
/// field with displacements up to about 19 px at the corners.
fn known_flow(x: f64, y: f64) -> (f64, f64) {
    let (cx, cy, scale) = (961.27, 624.9, 0.015);
    let tau = std::f64::consts::TAU;
    (
        scale * (x - cx) + 4.0 * (tau * y / 600.0).sin(),
        scale * (y - cy) + 3.0 * (tau * x / 800.0).cos(),
    )
}

/// The warped pair, or `None` without the shared data folder (the bench then says so and
/// measures nothing: its image is a real VoD frame).
fn load_pair() -> Option<(GrayF32, GrayF32, FlowField)> {
    let shared = cmflow_vod::testing::shared_dir()?;
    let path = shared.join("data/vod-example/lidar/training/image_2/00549.jpg");
    let to = load_gray(&path).expect("example camera image");
    let (from, truth) = warp_to_known_flow(&to, known_flow).expect("warped pair");
    Some((from, to, truth))
}

fn presets() -> [(&'static str, FlowParams); 3] {
    [
        ("fast", FlowParams::fast()),
        ("default", FlowParams::default()),
        ("accurate", FlowParams::accurate()),
    ]
}

fn report_accuracy(from: &GrayF32, to: &GrayF32, truth: &FlowField) {
    // The outer 32 px sample outside the photo when warped: not scored.
    let mask = border_mask(truth.width, truth.height, 32);
    for (name, params) in presets() {
        let started = Instant::now();
        let estimate = estimate_flow(from, to, &params).expect("flow");
        let elapsed = started.elapsed().as_secs_f64();
        let m = flow_metrics(&estimate, truth, Some(&mask)).expect("metrics");
        eprintln!(
            "{name:>8}: AEPE {:.3} px, > 3 px {:.2} %, Fl {:.2} %, first run {:.3} s ({} px scored)",
            m.aepe,
            100.0 * m.outliers_3px,
            100.0 * m.fl,
            elapsed,
            m.count
        );
    }
}

fn bench_full_resolution(c: &mut Criterion) {
    let Some((from, to, truth)) = load_pair() else { return };
    eprintln!(
        "pair {}×{}, {} rayon threads",
        from.width(),
        from.height(),
        rayon::current_num_threads()
    );
    report_accuracy(&from, &to, &truth);

    let mut group = c.benchmark_group("optical_flow_1936x1216");
    group.sample_size(10);
    group.warm_up_time(Duration::from_secs(1));
    group.measurement_time(Duration::from_secs(8));
    group.bench_function("baseline_pyramid_build", |b| {
        b.iter(|| {
            let p0 = Pyramid::build(black_box(&from), 7);
            let p1 = Pyramid::build(black_box(&to), 7);
            (p0.len(), p1.len())
        })
    });
    for (name, params) in presets() {
        group.bench_function(name, |b| {
            b.iter(|| estimate_flow(black_box(&from), black_box(&to), &params).expect("flow"))
        });
    }
    group.finish();
}

criterion_group!(benches, bench_full_resolution);
criterion_main!(benches);
