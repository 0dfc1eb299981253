//! Shared by the integration tests: a tiny simulated store (odometer cue only).

use std::path::{Path, PathBuf};

use cmflow_samples::{PrepareConfig, PrepareOptions, prepare};
use cmflow_sim::{Preset, SimConfig, simulate};
use cmflow_vod::{ClipSet, Split};

/// Simulates the `tiny` preset (seed 5) under `dir/sim` and prepares every split into `dir/store`.
pub fn make_store(dir: &Path) -> PathBuf {
    let sim = dir.join("sim");
    simulate(&SimConfig::preset(Preset::Tiny, 5), &sim, &|_, _| {}).unwrap();
    let store = dir.join("store");
    let options = PrepareOptions {
        root: sim.clone(),
        store: store.clone(),
        splits: Split::ALL.to_vec(),
        clips: ClipSet::read(&sim.join(cmflow_sim::SPLIT_FILE)).unwrap(),
        tracks: None,
        flow: None,
        config: PrepareConfig::default(),
    };
    prepare(&options, &|_| {}).unwrap();
    store
}
