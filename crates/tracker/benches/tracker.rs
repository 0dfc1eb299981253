//! Tracker throughput on synthetic scenes of 20 objects per frame, and detector time on a
//! ~170k-point synthetic HDL-64-sized scan.
//!
//! `CARGO_TARGET_DIR=/work/target-tracker cargo bench -p cmflow-tracker`

use std::hint::black_box;

use cmflow_geometry::Calibration;
use cmflow_tracker::synthetic::{ScanSettings, SceneBox, SplitMix, detection_sequence, lidar_scene};
use cmflow_tracker::{DetectorConfig, TrackerConfig, detect, detect_lidar, track_sequence};
use criterion::{Criterion, Throughput, criterion_group, criterion_main};

const FRAMES: usize = 200;

fn tracking(c: &mut Criterion) {
    let frames = detection_sequence(20, FRAMES, 0.1, 1);
    let config = TrackerConfig::default();
    let mut group = c.benchmark_group("tracker");
    group.sample_size(20);
    group.throughput(Throughput::Elements(FRAMES as u64));
    group.bench_function("20_objects_200_frames", |b| {
        b.iter(|| track_sequence(black_box(&frames), None, &config))
    });
    group.finish();
}

/// The VoD LiDAR calibration (SPEC §7.4).
fn vod_lidar_calib() -> Calibration {
    cmflow_vod::rig::lidar_calibration()
}

fn detector(c: &mut Criterion) {
    let mut rng = SplitMix(3);
    let boxes: Vec<SceneBox> = (0..20)
        .map(|k| {
            let angle = k as f64 / 20.0 * std::f64::consts::TAU;
            let range = rng.uniform(8.0, 45.0);
            SceneBox {
                centre: [range * angle.cos(), range * angle.sin()],
                yaw: rng.uniform(-1.5, 1.5),
                size: [4.2, 1.8, 1.5],
            }
        })
        .collect();
    let settings = ScanSettings {
        extent: 50.0,
        ground_spacing: 0.27,
        surface_spacing: 0.1,
        ..ScanSettings::default()
    };
    let cloud = lidar_scene(&boxes, &settings);
    let config = DetectorConfig::default();
    let calib = vod_lidar_calib();
    eprintln!(
        "detector benchmark cloud: {} points, {} of 20 boxes found (360°), {} in the camera FoV",
        cloud.len(),
        detect_lidar(&cloud, &config).len(),
        detect(&cloud, &calib, &config).len()
    );
    let mut group = c.benchmark_group("detector");
    group.sample_size(10);
    group.bench_function("camera_fov_170k_points", |b| {
        b.iter(|| detect(black_box(&cloud), &calib, &config))
    });
    group.bench_function("full_360_170k_points", |b| {
        b.iter(|| detect_lidar(black_box(&cloud), &config))
    });
    group.finish();
}

criterion_group!(benches, tracking, detector);
criterion_main!(benches);
