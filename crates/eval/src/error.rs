//! The crate's one error type. Frame-level errors name the frame id and the offending field,
//! so a bad sample in a 2717-frame test run can be found without a debugger.

use std::path::PathBuf;

/// Why a frame, a trajectory, a baseline or a report could not be evaluated or written.
#[derive(Debug, thiserror::Error)]
pub enum EvalError {
    #[error("frame {frame}: `{field}` has {got} entries, expected {expected} (one per pc1 point)")]
    LengthMismatch {
        frame: String,
        field: &'static str,
        expected: usize,
        got: usize,
    },
    #[error("frame {frame}: `{field}` has a non-finite value at index {index}")]
    NonFinite {
        frame: String,
        field: &'static str,
        index: usize,
    },
    #[error("frame {frame}: `{field}` has value {value} at index {index}, expected 0 or 1")]
    NotBinary {
        frame: String,
        field: &'static str,
        index: usize,
        value: u8,
    },
    #[error("frame {frame}: `gt_class` has value {value} at index {index}, which is no class (0–4)")]
    NotAClass { frame: String, index: usize, value: u8 },
    #[error("frame {frame}: no points to evaluate")]
    Empty { frame: String },
    #[error("frame {frame}: frame interval dt = {dt} s, expected a finite positive number")]
    BadDt { frame: String, dt: f64 },
    #[error("frame {frame}: `{field}` is not a valid transform: {source}")]
    BadTransform {
        frame: String,
        field: &'static str,
        source: cmflow_geometry::TransformError,
    },
    #[error("frame {frame}: the sample has no ground truth `{field}`")]
    MissingTruth { frame: String, field: &'static str },
    #[error("no frames to summarise")]
    NoFrames,
    #[error("trajectories differ in length: {predicted} predicted poses, {ground_truth} ground-truth poses")]
    TrajectoryLength { predicted: usize, ground_truth: usize },
    #[error("empty trajectory")]
    EmptyTrajectory,
    #[error("transform {index} of the trajectory is not a valid transform: {source}")]
    BadStep {
        index: usize,
        source: cmflow_geometry::TransformError,
    },
    #[error("ICP needs at least 3 points in each cloud, got {source_points} source and {target_points} target")]
    IcpTooFewPoints { source_points: usize, target_points: usize },
    #[error("{method}: {cloud} point {index} is not finite")]
    BaselineNonFinite {
        method: &'static str,
        cloud: &'static str,
        index: usize,
    },
    #[error("{method}: bad configuration: {config}")]
    BaselineConfig { method: &'static str, config: String },
    #[error("{method} needs points in both clouds, got {source_points} source and {target_points} target")]
    BaselineEmpty {
        method: &'static str,
        source_points: usize,
        target_points: usize,
    },
    #[error(
        "ICP: only {inliers} source point(s) have a target within {max_distance_m} m at the start; the clouds do not overlap"
    )]
    IcpNoOverlap { inliers: usize, max_distance_m: f64 },
    #[error("ICP: bad configuration: {0}")]
    IcpConfig(String),
    #[error("ICP: {0}")]
    Kabsch(#[from] cmflow_geometry::KabschError),
    #[error("ICP: {0}")]
    Neighbors(#[from] cmflow_geometry::NeighborError),
    #[error("Doppler ego motion of {frame}: {source}")]
    Doppler {
        frame: String,
        source: cmflow_geometry::DopplerError,
    },
    #[error(
        "Doppler ego motion of {frame}: the yaw-rate rotation needs the radar's mounting, which was not calibrated (calibrate it on a store's train split, or use the translation alone)"
    )]
    DopplerUncalibrated { frame: String },
    #[error("{path}: {source}")]
    Json { path: PathBuf, source: serde_json::Error },
    #[error(transparent)]
    Io(#[from] cmflow_vod::VodError),
    #[error("sample store: {0}")]
    Store(#[from] cmflow_samples::SampleError),
}
