//! Writes a cmflow sample store in the layouts other scene-flow toolkits read, so their methods
//! train and score on cmflow's data (simulated or prepared from a real log).
//!
//! [`export_opensceneflow`]: OpenSceneFlow's per-scene HDF5 files (one file per unbroken run of
//! consecutive frames, one group per frame named by its frame number), written with the
//! pure-Rust `hdf5-pure` (no libhdf5 to install).

mod opensceneflow;

pub use opensceneflow::{ExportReport, export_opensceneflow};

use std::path::PathBuf;

/// Why an export failed.
#[derive(Debug, thiserror::Error)]
pub enum ExportError {
    #[error("sample store: {0}")]
    Store(#[from] cmflow_samples::SampleError),
    #[error("{path}: the {split} split has no samples")]
    EmptySplit { path: PathBuf, split: cmflow_vod::Split },
    #[error("sample {sample}: bad radar2_from_radar1: {message}")]
    Transform { sample: String, message: String },
    #[error("{path}: HDF5: {message}")]
    Hdf5 { path: PathBuf, message: String },
    #[error(transparent)]
    Write(#[from] cmflow_vod::VodError),
}
