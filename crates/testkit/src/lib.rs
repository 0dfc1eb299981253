//! Fixtures that several crates' integration tests share, written once. Only ever a
//! dev-dependency: it panics on failure, as a test fixture should.

use std::path::{Path, PathBuf};

use cmflow_samples::{PrepareConfig, PrepareOptions, prepare};
use cmflow_sim::{Preset, SimConfig, simulate};
use cmflow_vod::{ClipSet, Split};

/// Simulates the `tiny` preset (seed 5) under `dir/sim` and prepares every split, odometer cue
/// only (no tracks, no optical flow), into `dir/store`; returns the store's path.
pub fn tiny_store(dir: &Path) -> PathBuf {
    let sim = dir.join("sim");
    simulate(&SimConfig::preset(Preset::Tiny, 5), &sim, &|_, _| {}).expect("simulate the tiny preset");
    let store = dir.join("store");
    let options = PrepareOptions {
        root: sim.clone(),
        store: store.clone(),
        splits: Split::ALL.to_vec(),
        clips: ClipSet::read(&sim.join(cmflow_sim::SPLIT_FILE)).expect("the simulator's split file"),
        tracks: None,
        flow: None,
        config: PrepareConfig::default(),
    };
    prepare(&options, &|_| {}).expect("prepare the tiny store");
    store
}
