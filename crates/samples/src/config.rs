use std::path::PathBuf;

use serde::{Deserialize, Serialize};

use cmflow_optflow::FlowParams;
use cmflow_supervision::{Compat, DopplerCheckParams, MotionLabelParams, StationaryTrackParams};
use cmflow_tracker::{DetectorConfig, TrackerConfig};

/// Every rule of sample preparation that a user may change, with SPEC's values as defaults.
/// Written next to the store (`prepare.toml`) so a run can be repeated.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct PrepareConfig {
    /// `fixed` (default) or `official` (reproduce the official code's quirks, SPEC §11).
    pub compat: Compat,
    /// Height filter in the radar frame, metres, inclusive (SPEC §1.2).
    pub z_min: f64,
    pub z_max: f64,
    /// A foreground point moves when its box flow differs from the rigid flow by more (m).
    pub moving_threshold: f64,
    /// Boxes with any in-box flow at least this long (m) are skipped (SPEC §1.4 sanity gate).
    pub max_box_flow: f64,
    /// Frame interval (s) when the log has no timestamps.
    pub default_dt: f64,
    /// Folder of val/test labels with track ids, relative to the root unless absolute.
    /// Default: `lidar/training/label_2`.
    pub label_dir: Option<PathBuf>,
    /// Image size `[width, height]` to use when a frame has no camera image (the FoV filter
    /// needs it). Default: read from each frame's JPEG.
    pub image_size: Option<[u32; 2]>,
    /// The 3D multi-object tracker that turns detections into tracks (train split).
    pub tracker: TrackerConfig,
    /// Parked objects keep one world-fixed box while they stand still, so detector jitter
    /// does not make them look moving (train split, tracker output; off with `compat =
    /// "official"`, which uses the tracks as given).
    pub stationary_tracks: StationaryTrackParams,
    /// A tracked box whose motion the radar's radial velocities reject (clearly different
    /// from "static" and fitting worse) takes the rigid flow: a parked car's drifting box
    /// (train split; off with `compat = "official"`).
    pub doppler_check: DopplerCheckParams,
    /// The built-in LiDAR detector, used when neither tracks nor detections are given. Its
    /// image size is taken from each clip's camera images.
    pub detector: DetectorConfig,
    /// The built-in optical-flow estimator (train split, unless precomputed flow is given).
    pub optical_flow: FlowParams,
}

impl Default for PrepareConfig {
    fn default() -> Self {
        Self {
            compat: Compat::Fixed,
            z_min: -3.0,
            z_max: 3.0,
            moving_threshold: cmflow_supervision::MOVING_THRESHOLD_M,
            max_box_flow: cmflow_supervision::MAX_BOX_FLOW_M,
            default_dt: 0.1,
            label_dir: None,
            image_size: None,
            tracker: TrackerConfig::default(),
            stationary_tracks: StationaryTrackParams::default(),
            doppler_check: DopplerCheckParams::default(),
            detector: DetectorConfig::default(),
            optical_flow: FlowParams::default(),
        }
    }
}

impl PrepareConfig {
    /// The pseudo-label thresholds that go with this store: S^l takes the ground truth's moving
    /// threshold (SPEC §9 item 14), so a store prepared with another threshold trains with it.
    pub fn motion_label_params(&self) -> MotionLabelParams {
        MotionLabelParams {
            lidar_threshold: self.moving_threshold,
            ..MotionLabelParams::default()
        }
    }

    /// Checks the numbers for sense.
    pub fn validate(&self) -> Result<(), String> {
        let finite = [
            self.z_min,
            self.z_max,
            self.moving_threshold,
            self.max_box_flow,
            self.default_dt,
            self.stationary_tracks.max_speed,
            self.stationary_tracks.half_window,
            self.doppler_check.min_separation,
        ];
        if finite.iter().any(|v| !v.is_finite()) {
            return Err("configuration values must be finite".into());
        }
        if self.z_min > self.z_max {
            return Err(format!("z_min {} is above z_max {}", self.z_min, self.z_max));
        }
        if self.moving_threshold < 0.0 || self.max_box_flow <= 0.0 || self.default_dt <= 0.0 {
            return Err("moving_threshold must be ≥ 0; max_box_flow and default_dt > 0".into());
        }
        if let Some([w, h]) = self.image_size
            && (w == 0 || h == 0)
        {
            return Err("image_size must be positive".into());
        }
        self.optical_flow.validate().map_err(|e| e.to_string())
    }
}
