//! `cmflow-sim`: a multi-sensor driving simulator that writes the View-of-Delft layout
//! (radar, LiDAR, camera, poses, calibration, labels with track ids, timestamps, split
//! file) together with exact ground truth in `sim_gt/` (see [`gt`] and the crate README).
//!
//! ```no_run
//! use cmflow_sim::{Preset, SimConfig, simulate};
//! let config = SimConfig::preset(Preset::Tiny, 7);
//! let summary = simulate(&config, std::path::Path::new("/tmp/sim"), &|done, total| {
//!     eprintln!("{done}/{total}");
//! })?;
//! println!("{summary}");
//! # Ok::<(), cmflow_sim::SimError>(())
//! ```
//!
//! The output is a pure function of the config (seed included): clips are planned
//! sequentially, frames are simulated in parallel with per-frame random streams, so two runs
//! are byte-identical whatever the thread count.

mod agents;
mod camera;
pub mod config;
mod ego;
mod error;
mod frame;
pub mod gt;
mod labels;
mod lidar;
mod motion;
mod poses;
mod preview;
mod radar;
pub mod rig;
mod rng;
mod route;
mod scene;
mod shapes;
mod stats;
mod street;
mod texture;
mod world;
mod writer;

use std::collections::BTreeMap;
use std::path::Path;
use std::sync::atomic::{AtomicUsize, Ordering};

use cmflow_vod::{ClipRange, ClipSet, FrameId, Split, VodLayout, write_atomic, write_timestamps};
use rayon::prelude::*;

pub use config::{Preset, SimConfig};
pub use error::SimError;
pub use gt::{FrameGt, FrameMeta, ObjectGt, PointGt, read_ego_gt, read_frame_gt, read_true_pose};
pub use preview::{PreviewFiles, write_preview};
pub use stats::SimSummary;
pub use writer::OutputLayout;

/// Name of the split file written at the output root.
pub const SPLIT_FILE: &str = cmflow_vod::LOG_SPLIT_FILE;
/// Name of the resolved config written at the output root.
pub const CONFIG_FILE: &str = "sim_config.toml";

/// Seconds between the end of one clip and the start of the next in the timestamps.
const CLIP_GAP_S: f64 = 60.0;

/// Simulates the configured log into `out` (created if needed; files of the same names are
/// replaced). `progress(done, total)` is called after each frame, from worker threads.
pub fn simulate(
    config: &SimConfig,
    out: &Path,
    progress: &(dyn Fn(usize, usize) + Sync),
) -> Result<SimSummary, SimError> {
    simulate_into(config, out, OutputLayout::Vod, progress)
}

/// [`simulate`] into `layout`: VoD's, or TJ4DRadSet's (`simulate --layout tj4d`; the same
/// drive, its radar in TJ4D's columns, with `ImageSets/` from the split).
pub fn simulate_into(
    config: &SimConfig,
    out: &Path,
    layout: OutputLayout,
    progress: &(dyn Fn(usize, usize) + Sync),
) -> Result<SimSummary, SimError> {
    config.validate()?;
    let start = std::time::Instant::now();
    let rig = rig::Rig::vod(config.camera.scale)?;
    write_atomic(&out.join(CONFIG_FILE), config.to_toml().as_bytes())?;

    // Plan the clips one after the other: frame ids, times and track ids follow on.
    let mut worlds = Vec::with_capacity(config.clips.lengths.len());
    let mut first_frame = config.clips.first_frame;
    let mut time_offset = 0.0;
    let mut first_track = 1;
    for index in 0..config.clips.lengths.len() {
        let world = world::ClipWorld::build(config, index, first_frame, time_offset, first_track);
        first_frame += world.n_frames as FrameId;
        time_offset += world.times[world.n_frames] + CLIP_GAP_S;
        first_track += world.agents.len() as i64 + 1;
        tracing::debug!(
            clip = %world.name,
            frames = world.n_frames,
            agents = world.agents.len(),
            primitives = world.street.prims.len(),
            "planned clip"
        );
        worlds.push(world);
    }

    let clips: BTreeMap<String, ClipRange> = worlds
        .iter()
        .map(|w| {
            (
                w.name.clone(),
                ClipRange {
                    first: w.first_frame,
                    last: w.first_frame + w.n_frames as FrameId - 1,
                },
            )
        })
        .collect();
    let names_of = |split: Split| -> Vec<String> {
        worlds
            .iter()
            .filter(|w| w.split == split)
            .map(|w| w.name.clone())
            .collect()
    };
    let clip_set = ClipSet::new(
        clips,
        names_of(Split::Train),
        names_of(Split::Val),
        names_of(Split::Test),
    )
    .map_err(|m| SimError::InvalidConfig(vec![m]))?;
    clip_set.write(&out.join(SPLIT_FILE))?;
    if layout == OutputLayout::Tj4d {
        let tj4d = cmflow_vod::tj4d::Tj4dLayout::new(out);
        for split in Split::ALL {
            let frames: Vec<FrameId> = clip_set.clips_of(split).iter().flat_map(|(_, r)| r.frames()).collect();
            cmflow_vod::tj4d::write_image_set(&tj4d.image_set(split), &frames)?;
        }
    }
    let timestamps: BTreeMap<FrameId, f64> = worlds
        .iter()
        .flat_map(|w| (0..w.n_frames).map(move |k| (w.frame_id(k), w.time_offset + w.times[k])))
        .collect();
    if layout == OutputLayout::Vod {
        write_timestamps(&VodLayout::new(out).timestamps(), &timestamps)?;
    }

    let jobs: Vec<(usize, usize)> = worlds
        .iter()
        .enumerate()
        .flat_map(|(c, w)| (0..w.n_frames).map(move |k| (c, k)))
        .collect();
    let total = jobs.len();
    let done = AtomicUsize::new(0);
    let stats = jobs
        .par_iter()
        .map(|&(c, k)| {
            let data = frame::simulate_frame(&worlds[c], k, config, &rig);
            match layout {
                OutputLayout::Vod => writer::write_frame(out, &data, &rig, config)?,
                OutputLayout::Tj4d => writer::write_tj4d_frame(out, &data, &rig)?,
            }
            progress(done.fetch_add(1, Ordering::Relaxed) + 1, total);
            Ok(data.stats)
        })
        .collect::<Result<Vec<_>, SimError>>()?;
    let summary = SimSummary::from_frames(
        worlds.len(),
        (rig.image_width, rig.image_height),
        &stats,
        start.elapsed().as_secs_f64(),
    );
    tracing::info!("simulated {} frames into {}", total, out.display());
    Ok(summary)
}

/// Marks a finished simulation with the config that made it ([`simulate_once`]).
pub const DONE_MARKER: &str = "simulation-complete.toml";
/// The [`SimSummary`] of a finished simulation, beside its marker.
pub const SUMMARY_FILE: &str = "sim_summary.json";

/// The finished simulation of `config` in `out`: its marker holds the same config and its
/// summary reads back. `None` for anything else (another config, an interrupted run).
pub fn finished_simulation(config: &SimConfig, out: &Path) -> Option<SimSummary> {
    let marker = std::fs::read_to_string(out.join(DONE_MARKER)).ok()?;
    if marker != config.to_toml() {
        return None;
    }
    serde_json::from_str(&std::fs::read_to_string(out.join(SUMMARY_FILE)).ok()?).ok()
}

/// [`simulate`] unless `out` already holds the finished simulation of `config`
/// ([`finished_simulation`]; `true` = reused). The marker is written last, so an interrupted
/// run is simulated again.
pub fn simulate_once(
    config: &SimConfig,
    out: &Path,
    progress: &(dyn Fn(usize, usize) + Sync),
) -> Result<(SimSummary, bool), SimError> {
    if let Some(summary) = finished_simulation(config, out) {
        return Ok((summary, true));
    }
    let summary = simulate(config, out, progress)?;
    let json = serde_json::to_string_pretty(&summary).map_err(|e| SimError::GtFormat {
        path: out.join(SUMMARY_FILE),
        message: e.to_string(),
    })?;
    cmflow_vod::write_atomic(&out.join(SUMMARY_FILE), json.as_bytes())?;
    cmflow_vod::write_atomic(&out.join(DONE_MARKER), config.to_toml().as_bytes())?;
    Ok((summary, false))
}
