//! Throughput of `prepare` on the val/test path (ground truth from boxes), against the floor
//! of just reading the same files. `cargo bench -p cmflow-samples --bench prepare`.

use std::path::Path;

use criterion::{Criterion, Throughput, criterion_group, criterion_main};

use cmflow_samples::{PrepareConfig, PrepareOptions, fixture, prepare};
use cmflow_vod::{Split, VodLayout, image_size, read_calib, read_labels, read_pose, read_radar_bin};

const FRAMES: usize = 101;

fn read_everything(root: &Path) {
    let layout = VodLayout::new(root);
    for f in 0..FRAMES as u32 {
        read_radar_bin(&layout.radar_scan(f)).unwrap();
        read_calib(&layout.radar_calib(f)).unwrap();
        read_calib(&layout.lidar_calib(f)).unwrap();
        read_pose(&layout.pose(f)).unwrap();
        read_labels(&layout.label(f)).unwrap();
        image_size(&layout.image(f)).unwrap();
    }
}

fn bench(c: &mut Criterion) {
    let dir = tempfile::tempdir().unwrap();
    let root = dir.path().join("vod");
    // VoD-like frames: ~300 raw radar points, 12 tracked objects, full-size JPEGs.
    fixture::write_layout(&root, &fixture::drive(0, FRAMES, 12, 300, 3), true).unwrap();
    let clips = fixture::split_file(&root, &[("clip", 0, FRAMES as u32 - 1, "val")]).unwrap();
    let mut group = c.benchmark_group("prepare");
    group.sample_size(10);
    group.throughput(Throughput::Elements(FRAMES as u64 - 1));
    group.bench_function("read_files_only", |b| b.iter(|| read_everything(&root)));
    let mut run = 0;
    group.bench_function("val_pairs", |b| {
        b.iter(|| {
            run += 1;
            let options = PrepareOptions {
                root: root.clone(),
                store: dir.path().join(format!("store{run}")),
                splits: vec![Split::Val],
                clips: clips.clone(),
                tracks: None,
                flow: None,
                config: PrepareConfig::default(),
            };
            prepare(&options, &|_| {}).unwrap()
        })
    });
    group.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
