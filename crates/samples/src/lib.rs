//! Frame-pair scene-flow samples (SPEC §1) and the sample store.
//!
//! `prepare` turns a View-of-Delft log into one sample per consecutive radar frame pair of
//! each clip: the filtered clouds `pc1`, `pc2`, the ego transform `radar2_from_radar1`, and
//! for val/test the ground-truth flow and motion mask from the annotated boxes. Samples are
//! stored as one safetensors file each plus a `manifest.json` per split (format in
//! `docs/sample-format.md`). Seeded resampling to a fixed point count lives here too.

mod config;
#[doc(hidden)]
pub mod fixture;
pub mod frame;
pub mod pair;
mod prepare;
mod quality;
pub mod radar_stats;
mod resample;
mod sample;
mod stats;
mod store;

pub use cmflow_supervision::camera::FlowSource;
pub use cmflow_supervision::lidar::TrackSource;
pub use config::PrepareConfig;
pub use frame::{RadarFrame, filter_radar_points, keeps_radar_point, load_frame};
pub use pair::build_sample;
pub use prepare::{PrepareError, PrepareOptions, PrepareReport, Progress, prepare};
pub use quality::{LabelConfusion, PseudoLabelQuality, pseudo_label_quality};
pub use radar_stats::{RadarStats, RadarStatsError, RadarStatsParams, RadarStatsRequest, log_clips, radar_stats};
pub use resample::{resample_indices, resample_sample, sample_rng};
pub use sample::{PairPlace, Sample, SampleError, SampleInfo, cloud_xyz, point_xyz};
pub use stats::{Distribution, SplitSummary};
pub use store::{Manifest, ManifestEntry, SampleStore, SkippedPair};
