//! Simulator speed: the `tiny` preset, and one 100-frame `vod-like` clip with full LiDAR
//! and the full-resolution camera (issue 3 asks for under 60 s on 2 cores).
//!
//! `cargo bench -p cmflow-sim --bench simulate`; the long one (criterion takes at least 10
//! samples, about 10 minutes) only with `CMFLOW_SIM_BENCH_VODLIKE=1`. A single timed run of
//! the same clip: `cargo run --release -p cmflow-sim --example simulate -- vod-like 1 OUT
//! clip100.toml` with `[clips] lengths = [100]  splits = ["test"]`.

use std::time::Duration;

use cmflow_sim::{Preset, SimConfig, simulate};
use cmflow_vod::Split;
use criterion::{Criterion, criterion_group, criterion_main};

fn bench(c: &mut Criterion) {
    let mut group = c.benchmark_group("simulate");
    group.sample_size(10);
    let tiny = SimConfig::preset(Preset::Tiny, 1);
    group.bench_function("tiny", |b| {
        b.iter(|| {
            let dir = tempfile::tempdir().expect("temporary folder");
            simulate(&tiny, dir.path(), &|_, _| {}).expect("simulation")
        })
    });
    if std::env::var("CMFLOW_SIM_BENCH_VODLIKE").as_deref() == Ok("1") {
        let mut vod = SimConfig::preset(Preset::VodLike, 1);
        vod.clips.lengths = vec![100];
        vod.clips.splits = vec![Split::Test];
        group.sample_size(10);
        group.measurement_time(Duration::from_secs(60));
        group.warm_up_time(Duration::from_millis(1));
        group.bench_function("vod_like_100_frames", |b| {
            b.iter(|| {
                let dir = tempfile::tempdir().expect("temporary folder");
                simulate(&vod, dir.path(), &|_, _| {}).expect("simulation")
            })
        });
    }
    group.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
