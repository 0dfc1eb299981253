//! Every knob of the simulator, with its default, and the three presets.
//!
//! A config is a preset plus an optional TOML file whose tables override the preset's
//! values key by key (`[radar] detection_threshold_db = 3.0` changes that one number and
//! keeps the rest). Unknown keys are errors, so a typo never passes silently. The resolved
//! config is written next to the output as `sim_config.toml`, so a run can be repeated.

use std::path::Path;

use cmflow_vod::Split;
use serde::{Deserialize, Serialize};

use crate::SimError;

/// The built-in starting points.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Preset {
    /// 3 clips × 8 frames (train/val/test), small LiDAR and image: seconds, for tests.
    Tiny,
    /// 6 clips × 60 frames, reduced LiDAR and image: enough to train a small model in minutes.
    Demo,
    /// Full rig resolution (HDL-64 LiDAR, 1936 × 1216 camera) and VoD-like clip lengths.
    VodLike,
    /// Big enough to rank methods on 2 cores: 8 train clips × 130 frames, 2 val × 110, 4 test
    /// × 110 (1,032 / 218 / 436 pairs), each on its own street with turns, HDL-64 LiDAR,
    /// a half-resolution camera (968 × 608: the optical-flow cue at full resolution would take
    /// most of the half-hour budget for simulating and preparing), no exact optical flow.
    Study,
    /// A dense 4D radar like TJ4DRadSet's (2,300–3,200 returns a frame there; here a median of
    /// 2,300–2,700 over seeds 1–3, raw, before cmflow's field-of-view filter), ranges to 300 m:
    /// 3 clips × 20 frames (train / val / test), small LiDAR and image. For `simulate --layout
    /// tj4d` and training at density.
    Tj4dLike,
}

impl std::str::FromStr for Preset {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        match s {
            "tiny" => Ok(Preset::Tiny),
            "demo" => Ok(Preset::Demo),
            "vod-like" | "vod_like" | "vodlike" => Ok(Preset::VodLike),
            "study" => Ok(Preset::Study),
            "tj4d-like" | "tj4d_like" | "tj4dlike" => Ok(Preset::Tj4dLike),
            other => Err(format!(
                "unknown preset {other:?} (expected tiny, demo, vod-like, study or tj4d-like)"
            )),
        }
    }
}

impl std::fmt::Display for Preset {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(match self {
            Preset::Tiny => "tiny",
            Preset::Demo => "demo",
            Preset::VodLike => "vod-like",
            Preset::Study => "study",
            Preset::Tj4dLike => "tj4d-like",
        })
    }
}

/// The whole simulator configuration.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SimConfig {
    /// Seed of every random choice; the output is a pure function of (config, seed).
    pub seed: u64,
    pub clips: ClipsConfig,
    pub ego: EgoConfig,
    pub street: StreetConfig,
    pub traffic: TrafficConfig,
    pub radar: RadarConfig,
    pub lidar: LidarConfig,
    pub camera: CameraConfig,
    pub poses: PoseNoiseConfig,
    pub labels: LabelConfig,
    pub gt: GtConfig,
}

/// How many clips, how long, which split each belongs to, and the frame clock.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ClipsConfig {
    /// Frames per clip (default: 8, 8, 8).
    pub lengths: Vec<usize>,
    /// Split of each clip, same length as `lengths` (default: train, val, test).
    pub splits: Vec<Split>,
    /// Id of the first frame; clips follow each other without gaps (default 0).
    pub first_frame: u32,
    /// Clip names are `<prefix><n>` with n from 1 (default "sim_").
    pub name_prefix: String,
    /// Frame period, seconds (default 0.1: VoD's 10 Hz).
    pub frame_period_s: f64,
    /// Standard deviation of the timestamp jitter around the nominal period, seconds
    /// (default 0.002). The ground truth uses the jittered times.
    pub timestamp_jitter_s: f64,
}

/// The ego vehicle's drive.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct EgoConfig {
    /// Cruise speeds are drawn uniformly in this range, m/s (default 1.5–6.5: VoD averages
    /// 3–4 m/s through Delft's old town).
    pub cruise_speed_range: [f64; 2],
    /// Duration of one cruise phase, seconds (default 3–9).
    pub cruise_duration_range_s: [f64; 2],
    /// Probability that a phase ends in a stop (default 0.3).
    pub stop_probability: f64,
    /// Duration of a stop, seconds (default 1.5–5).
    pub stop_duration_range_s: [f64; 2],
    /// Acceleration and braking magnitude, m/s² (default 1.2).
    pub acceleration: f64,
    /// Lateral offset of the ego lane from the street centreline, metres (default −1.6:
    /// driving on the right).
    pub lane_offset_m: f64,
}

/// The static street: cross-section, façades, furniture, parked cars.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct StreetConfig {
    /// Straight segment length range, metres (default 40–140).
    pub straight_length_range_m: [f64; 2],
    /// The straight the ego starts on runs at least this far ahead of it, metres (default 70:
    /// a clip of a minute or less then stays on one straight street; the `study` preset sets
    /// 10, so that its clips turn).
    pub straight_ahead_at_start_m: f64,
    /// Curve radius range, metres (default 18–60).
    pub curve_radius_range_m: [f64; 2],
    /// Curve turning angle range (absolute), degrees (default 20–90).
    pub curve_angle_range_deg: [f64; 2],
    /// Distance between intersections (cross streets with crossing traffic), metres
    /// (default 70–160).
    pub intersection_spacing_range_m: [f64; 2],
    /// Half-width of the carriageway (lanes, bike lanes, parking strip), metres (default 7.2).
    pub road_half_width_m: f64,
    /// Sidewalk width, metres (default 2.8).
    pub sidewalk_width_m: f64,
    /// Probability of a gap between two buildings (default 0.25).
    pub facade_gap_probability: f64,
    /// Building height range, metres (default 6–18).
    pub building_height_range_m: [f64; 2],
    /// Expected number of parked cars per 100 m per side (default 2: with more, over 29 % of
    /// the radar's near points fall in a box, where VoD has 24–28 %).
    pub parked_cars_per_100m: f64,
    /// Expected number of trees per 100 m per side (default 5).
    pub trees_per_100m: f64,
    /// Spacing of street-light poles, metres (default 25).
    pub pole_spacing_m: f64,
    /// Probability that a building gap is closed by a fence (default 0.5).
    pub fence_probability: f64,
    /// Whether a second row of buildings stands behind the first (far returns through
    /// gaps; default true).
    pub back_row: bool,
}

/// Dynamic agents (VoD classes) and static foreground people.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct TrafficConfig {
    /// Oncoming cars per 100 m of street (default 0.5; with the defaults of the other agents,
    /// 22–27 % of the radar's near points then fall in a box, as on VoD's frames).
    pub oncoming_cars_per_100m: f64,
    /// Cars driving ahead of the ego in its lane, following its speed profile (default 1).
    pub leading_cars: usize,
    /// Car speed range, m/s (default 4–12; VoD classes go 0–15).
    pub car_speed_range: [f64; 2],
    /// Cyclists per 100 m of street, both directions (default 1.5).
    pub cyclists_per_100m: f64,
    /// Cyclist speed range, m/s (default 3–7).
    pub cyclist_speed_range: [f64; 2],
    /// Pedestrians walking along the sidewalks per 100 m (default 4).
    pub pedestrians_per_100m: f64,
    /// Pedestrian speed range, m/s (default 0.5–2).
    pub pedestrian_speed_range: [f64; 2],
    /// Fraction of sidewalk pedestrians that stand still (static foreground; default 0.3).
    pub standing_fraction: f64,
    /// Crossing events per clip-minute: cars, cyclists or pedestrians crossing the street in
    /// front of the ego at an intersection, moving tangentially to the radar (default 8).
    pub crossings_per_minute: f64,
    /// Pedestrians and cyclists crossing between intersections, 12–45 m ahead, per
    /// clip-minute (default 10: Delft's old town, where people cross anywhere).
    pub midblock_crossings_per_minute: f64,
    /// Share of cyclists among the mid-block crossings (default 0.3).
    pub midblock_cyclist_fraction: f64,
    /// Oncoming cars turning left across the ego's lane into a cross street ahead, per
    /// clip-minute (default 3).
    pub turning_cars_per_minute: f64,
}

/// The 4D radar (ZF FRGen21 in VoD): a grid of probing rays, a detection model and noise.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct RadarConfig {
    /// Azimuth field of view (±), degrees (default 60).
    pub azimuth_fov_deg: f64,
    /// Elevation field of view `[min, max]`, degrees (default −12…14).
    pub elevation_fov_deg: [f64; 2],
    /// Probing-ray spacing in azimuth, degrees (default 0.35).
    pub azimuth_step_deg: f64,
    /// Probing-ray spacing in elevation, degrees (default 1.0).
    pub elevation_step_deg: f64,
    /// Maximum range, metres (default 100).
    pub max_range_m: f64,
    /// Detection threshold on the signal margin, dB (default −7). Higher: fewer points.
    pub detection_threshold_db: f64,
    /// Width of the soft detection threshold, dB (default 3).
    pub detection_softness_db: f64,
    /// Path loss of the signal margin per decade of range, dB (default 3: the range-cell
    /// spreading of oblique surfaces already grows with range, and VoD keeps 19 % of its
    /// points beyond 50 m).
    pub range_loss_db_per_decade: f64,
    /// Two-way antenna loss at the edge of the field of view, dB (default 20; quadratic in
    /// the angle from boresight).
    pub antenna_edge_loss_db: f64,
    /// Largest probability that one probing ray yields a detection (default 0.35).
    pub max_detection_probability: f64,
    /// Standard deviation of the RCS fluctuation, dB (default 4).
    pub rcs_noise_db: f64,
    /// Range noise, metres (default 0.08).
    pub range_noise_m: f64,
    /// Azimuth noise, degrees (default 0.35).
    pub azimuth_noise_deg: f64,
    /// Elevation noise, degrees (default 0.6; the radar's elevation is its weakest axis).
    pub elevation_noise_deg: f64,
    /// Radial-velocity noise of clean returns, m/s (default 0.01: on the real VoD frames in
    /// `shared/data/vod-example`, 1.4826 · MAD of the ego-compensated radial velocity of
    /// static-looking points is 0.009 m/s; FMCW radars measure Doppler far more precisely
    /// than position).
    pub velocity_noise_mps: f64,
    /// Share of real returns whose radial velocity is corrupted (range–Doppler sidelobes of a
    /// strong neighbour, velocity ambiguity, interference; it also stands in for the moving
    /// things nobody annotates), default 0.1. Marked in `sim_gt/` (flag bit 3). Calibrated
    /// with the clutter rate so that `cmflow radar-stats` finds VoD's 7.5 % of near points
    /// with |v_r_comp| > 0.3 m/s outside every box (ghosts add little: a façade image's
    /// Doppler differs from the static world's by only `½ v_ego · (u_mirror − u_direct)`).
    pub doppler_outlier_rate: f64,
    /// Scale of the corrupted returns' Doppler error (Laplace), m/s (default 1.0).
    pub doppler_outlier_scale_mps: f64,
    /// Spread of the micro-Doppler of wheels, pedals and legs relative to the body's radial
    /// velocity (default 1.0: a wheel rim moves at 0–2× the car's speed). 0 switches it off.
    /// Marked in `sim_gt/` (flag bit 4).
    pub micro_doppler_scale: f64,
    /// Fluctuation of the reported RCS of each detection around its cell's signal, dB
    /// (default 8: VoD's reported RCS spans −26.8 … −1.8 dBsm from p10 to p90 on the example
    /// frames, twice the detection model's spread; the estimate of one cell is noisy).
    pub rcs_report_noise_db: f64,
    /// Offset added to the reported RCS, dB (default −12: the simulator's scattering model
    /// is relative, and VoD's reported RCS has a median of −13.9 dBsm on the example frames
    /// where the model's is −1.6). Detection does not depend on it.
    pub rcs_offset_db: f64,
    /// Multipath ghosts as a fraction of real detections (default 0.06).
    pub ghost_rate: f64,
    /// Share of ghosts on the mixed path (radar → target → wall → radar), whose Doppler is
    /// the mean of the direct and the mirrored path's, so that a static target's ghost shows
    /// a Doppler of its own; the rest are double-bounce mirror images (default 0.7).
    pub ghost_mixed_path_fraction: f64,
    /// Clutter (false alarms) as a fraction of real detections (default 0.1; about a quarter
    /// of it lands inside the camera's view and within 50 m).
    pub clutter_rate: f64,
    /// Share of clutter with a Doppler of its own (uniform within ±`clutter_doppler_max_mps`);
    /// the rest sits at the static world's Doppler (default 0.8).
    pub clutter_doppler_fraction: f64,
    /// Largest own Doppler of clutter, m/s (default 4).
    pub clutter_doppler_max_mps: f64,
    /// Probability that a probing ray continues through foliage, fences and under cars after
    /// a detection attempt (radar sees partly through them; default: per-material table
    /// scaled by this factor, 1.0).
    pub penetration_scale: f64,
}

/// The LiDAR (Velodyne HDL-64 in VoD).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct LidarConfig {
    /// Write LiDAR scans at all (default true).
    pub enabled: bool,
    /// Number of beams, spread linearly over the vertical field of view (default 64).
    pub beams: usize,
    /// Vertical field of view `[min, max]`, degrees (default HDL-64: −24.8…2.0).
    pub vertical_fov_deg: [f64; 2],
    /// Azimuth steps per revolution (default 2048).
    pub azimuth_steps: usize,
    /// Maximum range, metres (default 120).
    pub max_range_m: f64,
    /// Range noise, metres (default 0.02).
    pub range_noise_m: f64,
    /// Probability that a return is dropped (default 0.03).
    pub dropout: f64,
}

/// The camera: ray-cast rendering with procedural textures.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct CameraConfig {
    /// Write camera images at all (default true).
    pub enabled: bool,
    /// Image scale relative to VoD's 1936 × 1216 (default 1.0). The written `P2` has fx, fy,
    /// cx, cy scaled by the same factors as the image width and height.
    pub scale: f64,
    /// JPEG quality 1–100 (default 90).
    pub jpeg_quality: u8,
}

/// Noise on the recorded (RTK-GNSS/INS) poses; the truth is kept in `sim_gt/`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct PoseNoiseConfig {
    /// White position noise per frame, metres (default 0.003).
    pub position_noise_m: f64,
    /// Position random-walk step per frame (slow GNSS drift), metres (default 0.0015).
    pub position_drift_m: f64,
    /// White attitude noise per frame (roll, pitch, yaw), degrees (default 0.002).
    pub attitude_noise_deg: f64,
    /// Attitude random-walk step per frame, degrees (default 0.001).
    pub attitude_drift_deg: f64,
}

/// Box annotations.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct LabelConfig {
    /// Objects are annotated out to this distance from the camera, metres (default 50, as VoD).
    pub max_distance_m: f64,
    /// Annotated boxes are this much larger than the object's body on every side, metres
    /// (default 0.25: annotators draw slightly loose boxes, and noisy radar points of an
    /// object then still fall inside its box).
    pub box_margin_m: f64,
}

/// What ground truth is written to `sim_gt/`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct GtConfig {
    /// Dense optical flow per consecutive camera pair as `.flo` (default true; at full
    /// resolution one file is 18.8 MB).
    pub optical_flow: bool,
}

impl Default for SimConfig {
    fn default() -> Self {
        Self::preset(Preset::Tiny, 0)
    }
}

impl Default for ClipsConfig {
    fn default() -> Self {
        Self {
            lengths: vec![8, 8, 8],
            splits: vec![Split::Train, Split::Val, Split::Test],
            first_frame: 0,
            name_prefix: "sim_".into(),
            frame_period_s: 0.1,
            timestamp_jitter_s: 0.002,
        }
    }
}

impl Default for EgoConfig {
    fn default() -> Self {
        Self {
            cruise_speed_range: [1.5, 6.5],
            cruise_duration_range_s: [3.0, 9.0],
            stop_probability: 0.3,
            stop_duration_range_s: [1.5, 5.0],
            acceleration: 1.2,
            lane_offset_m: -1.6,
        }
    }
}

impl Default for StreetConfig {
    fn default() -> Self {
        Self {
            straight_length_range_m: [40.0, 140.0],
            straight_ahead_at_start_m: 70.0,
            curve_radius_range_m: [18.0, 60.0],
            curve_angle_range_deg: [20.0, 90.0],
            intersection_spacing_range_m: [70.0, 160.0],
            road_half_width_m: 7.2,
            sidewalk_width_m: 2.8,
            facade_gap_probability: 0.25,
            building_height_range_m: [6.0, 18.0],
            parked_cars_per_100m: 2.0,
            trees_per_100m: 5.0,
            pole_spacing_m: 25.0,
            fence_probability: 0.5,
            back_row: true,
        }
    }
}

impl Default for TrafficConfig {
    fn default() -> Self {
        Self {
            oncoming_cars_per_100m: 0.5,
            leading_cars: 1,
            car_speed_range: [4.0, 12.0],
            cyclists_per_100m: 1.5,
            cyclist_speed_range: [3.0, 7.0],
            pedestrians_per_100m: 4.0,
            pedestrian_speed_range: [0.5, 2.0],
            standing_fraction: 0.3,
            crossings_per_minute: 8.0,
            midblock_crossings_per_minute: 10.0,
            midblock_cyclist_fraction: 0.3,
            turning_cars_per_minute: 3.0,
        }
    }
}

impl Default for RadarConfig {
    fn default() -> Self {
        Self {
            azimuth_fov_deg: 60.0,
            elevation_fov_deg: [-12.0, 14.0],
            azimuth_step_deg: 0.35,
            elevation_step_deg: 1.0,
            max_range_m: 100.0,
            detection_threshold_db: -7.0,
            detection_softness_db: 3.0,
            range_loss_db_per_decade: 3.0,
            antenna_edge_loss_db: 20.0,
            max_detection_probability: 0.35,
            rcs_noise_db: 4.0,
            range_noise_m: 0.08,
            azimuth_noise_deg: 0.35,
            elevation_noise_deg: 0.6,
            velocity_noise_mps: 0.01,
            doppler_outlier_rate: 0.1,
            doppler_outlier_scale_mps: 1.0,
            micro_doppler_scale: 1.0,
            rcs_report_noise_db: 8.0,
            rcs_offset_db: -12.0,
            ghost_rate: 0.06,
            ghost_mixed_path_fraction: 0.7,
            clutter_rate: 0.1,
            clutter_doppler_fraction: 0.8,
            clutter_doppler_max_mps: 4.0,
            penetration_scale: 1.0,
        }
    }
}

impl Default for LidarConfig {
    fn default() -> Self {
        Self {
            enabled: true,
            beams: 64,
            vertical_fov_deg: [-24.8, 2.0],
            azimuth_steps: 2048,
            max_range_m: 120.0,
            range_noise_m: 0.02,
            dropout: 0.03,
        }
    }
}

impl Default for CameraConfig {
    fn default() -> Self {
        Self {
            enabled: true,
            scale: 1.0,
            jpeg_quality: 90,
        }
    }
}

impl Default for PoseNoiseConfig {
    fn default() -> Self {
        Self {
            position_noise_m: 0.003,
            position_drift_m: 0.0015,
            attitude_noise_deg: 0.002,
            attitude_drift_deg: 0.001,
        }
    }
}

impl Default for LabelConfig {
    fn default() -> Self {
        Self {
            max_distance_m: 50.0,
            box_margin_m: 0.25,
        }
    }
}

impl Default for GtConfig {
    fn default() -> Self {
        Self { optical_flow: true }
    }
}

impl SimConfig {
    /// A preset with the given seed.
    pub fn preset(preset: Preset, seed: u64) -> Self {
        let mut c = Self {
            seed,
            clips: ClipsConfig::default(),
            ego: EgoConfig::default(),
            street: StreetConfig::default(),
            traffic: TrafficConfig::default(),
            radar: RadarConfig::default(),
            lidar: LidarConfig::default(),
            camera: CameraConfig::default(),
            poses: PoseNoiseConfig::default(),
            labels: LabelConfig::default(),
            gt: GtConfig::default(),
        };
        match preset {
            Preset::Tiny => {
                c.lidar.beams = 16;
                c.lidar.azimuth_steps = 360;
                c.camera.scale = 0.125;
            }
            Preset::Demo => {
                c.clips.lengths = vec![60; 6];
                c.clips.splits = vec![
                    Split::Train,
                    Split::Train,
                    Split::Train,
                    Split::Train,
                    Split::Val,
                    Split::Test,
                ];
                c.lidar.beams = 32;
                c.lidar.azimuth_steps = 1024;
                c.camera.scale = 0.25;
            }
            Preset::VodLike => {
                // VoD's clips run 155–784 frames with a median near 300.
                c.clips.lengths = vec![320, 260, 240, 300];
                c.clips.splits = vec![Split::Train, Split::Train, Split::Val, Split::Test];
            }
            Preset::Study => {
                // Val and test clips are interleaved with train clips so that no split gets
                // the first or last streets of the generator's sequence.
                use Split::{Test, Train, Val};
                let splits = [
                    Train, Train, Test, Train, Val, Train, Test, Train, Train, Test, Val, Train, Test, Train,
                ];
                c.clips.lengths = splits.iter().map(|s| if *s == Train { 130 } else { 110 }).collect();
                c.clips.splits = splits.to_vec();
                // The first bend comes 10–60 m after the start and straights are short, so
                // most clips of 45–60 m of driving hold a turn.
                c.street.straight_length_range_m = [20.0, 60.0];
                c.street.straight_ahead_at_start_m = 10.0;
                c.camera.scale = 0.5;
                // Exact optical flow at this size is 4.7 MB a frame (8 GB for the log); turn
                // it on with `[gt] optical_flow = true` to score an optical-flow estimator.
                c.gt.optical_flow = false;
            }
            Preset::Tj4dLike => {
                c.clips.lengths = vec![20; 3];
                c.lidar.beams = 16;
                c.lidar.azimuth_steps = 360;
                c.camera.scale = 0.25;
                // Finer probing rays and a surer detection per ray: about 12 × VoD's returns.
                c.radar.azimuth_step_deg = 0.08;
                c.radar.elevation_step_deg = 0.4;
                c.radar.max_detection_probability = 0.9;
                c.radar.max_range_m = 300.0;
            }
        }
        c
    }

    /// This config with the keys of a TOML document laid over it (tables merge key by key).
    pub fn merged_with_toml(&self, text: &str, origin: &str) -> Result<Self, SimError> {
        let overlay: toml::Table = toml::from_str(text).map_err(|e| SimError::Config {
            origin: origin.into(),
            message: e.to_string(),
        })?;
        let mut base = toml::Table::try_from(self).map_err(|e| SimError::Config {
            origin: origin.into(),
            message: e.to_string(),
        })?;
        merge_tables(&mut base, overlay);
        let merged: SimConfig = toml::Value::Table(base)
            .try_into()
            .map_err(|e: toml::de::Error| SimError::Config {
                origin: origin.into(),
                message: e.to_string(),
            })?;
        // Name the file: the problems are in what it asked for.
        merged.validate().map_err(|e| SimError::Config {
            origin: origin.into(),
            message: e.to_string(),
        })?;
        Ok(merged)
    }

    /// Reads a TOML file and lays it over this config.
    pub fn merged_with_file(&self, path: &Path) -> Result<Self, SimError> {
        let text = std::fs::read_to_string(path).map_err(|e| SimError::Config {
            origin: path.display().to_string(),
            message: e.to_string(),
        })?;
        self.merged_with_toml(&text, &path.display().to_string())
    }

    /// The config as TOML (every key, resolved).
    pub fn to_toml(&self) -> String {
        toml::to_string_pretty(self).unwrap_or_else(|e| format!("# config not serialisable: {e}\n"))
    }

    /// Total number of frames.
    pub fn total_frames(&self) -> usize {
        self.clips.lengths.iter().sum()
    }

    /// Image size in pixels for the configured scale.
    pub fn image_size(&self) -> (u32, u32) {
        crate::rig::scaled_image_size(self.camera.scale)
    }

    /// Checks every value; the message names the key and says what is allowed.
    pub fn validate(&self) -> Result<(), SimError> {
        let mut problems = Vec::new();
        let mut check = |ok: bool, msg: String| {
            if !ok {
                problems.push(msg);
            }
        };
        let range = |r: [f64; 2], lo: f64, hi: f64| {
            r[0].is_finite() && r[1].is_finite() && r[0] >= lo && r[1] <= hi && r[0] <= r[1]
        };
        let c = &self.clips;
        check(!c.lengths.is_empty(), "clips.lengths: at least one clip".into());
        check(
            c.lengths.iter().all(|&n| (2..=100_000).contains(&n)),
            "clips.lengths: every clip needs 2–100000 frames".into(),
        );
        check(
            c.splits.len() == c.lengths.len(),
            format!(
                "clips.splits has {} entries but clips.lengths has {}",
                c.splits.len(),
                c.lengths.len()
            ),
        );
        check(
            u64::from(c.first_frame) + self.total_frames() as u64 <= 100_000,
            "clips: frame ids must stay below 100000 (5 digits)".into(),
        );
        check(
            c.frame_period_s.is_finite() && (0.01..=1.0).contains(&c.frame_period_s),
            "clips.frame_period_s must be in 0.01–1".into(),
        );
        check(
            c.timestamp_jitter_s.is_finite()
                && c.timestamp_jitter_s >= 0.0
                && c.timestamp_jitter_s <= c.frame_period_s / 10.0,
            "clips.timestamp_jitter_s must be in 0–frame_period_s/10".into(),
        );
        check(
            !c.name_prefix.is_empty()
                && c.name_prefix
                    .chars()
                    .all(|ch| ch.is_ascii_alphanumeric() || ch == '_' || ch == '-'),
            "clips.name_prefix: letters, digits, '_' or '-'".into(),
        );
        let e = &self.ego;
        check(
            range(e.cruise_speed_range, 0.5, 20.0),
            "ego.cruise_speed_range: 0.5 ≤ min ≤ max ≤ 20 m/s".into(),
        );
        check(
            range(e.cruise_duration_range_s, 0.5, 120.0),
            "ego.cruise_duration_range_s: 0.5 ≤ min ≤ max ≤ 120".into(),
        );
        check(
            range(e.stop_duration_range_s, 0.1, 120.0),
            "ego.stop_duration_range_s: 0.1 ≤ min ≤ max ≤ 120".into(),
        );
        check(
            (0.0..=1.0).contains(&e.stop_probability),
            "ego.stop_probability in 0–1".into(),
        );
        check(
            e.acceleration.is_finite() && (0.2..=5.0).contains(&e.acceleration),
            "ego.acceleration in 0.2–5 m/s²".into(),
        );
        check(
            e.lane_offset_m.is_finite() && e.lane_offset_m.abs() <= 3.0,
            "ego.lane_offset_m within ±3 m (inside the car lanes)".into(),
        );
        let s = &self.street;
        check(
            range(s.straight_length_range_m, 5.0, 1000.0),
            "street.straight_length_range_m: 5 ≤ min ≤ max ≤ 1000".into(),
        );
        check(
            range(s.curve_radius_range_m, 12.0, 1000.0),
            "street.curve_radius_range_m: 12 ≤ min ≤ max ≤ 1000 (tighter curves fold the façades)".into(),
        );
        check(
            range(s.curve_angle_range_deg, 0.0, 120.0),
            "street.curve_angle_range_deg: 0 ≤ min ≤ max ≤ 120".into(),
        );
        check(
            range(s.intersection_spacing_range_m, 20.0, 10_000.0),
            "street.intersection_spacing_range_m: 20 ≤ min ≤ max".into(),
        );
        check(
            s.road_half_width_m.is_finite() && (5.5..=20.0).contains(&s.road_half_width_m),
            "street.road_half_width_m in 5.5–20".into(),
        );
        check(
            s.sidewalk_width_m.is_finite() && (1.5..=10.0).contains(&s.sidewalk_width_m),
            "street.sidewalk_width_m in 1.5–10".into(),
        );
        check(
            range(s.building_height_range_m, 2.0, 100.0),
            "street.building_height_range_m: 2 ≤ min ≤ max ≤ 100".into(),
        );
        for (name, v) in [
            ("street.facade_gap_probability", s.facade_gap_probability),
            ("street.fence_probability", s.fence_probability),
            ("traffic.standing_fraction", self.traffic.standing_fraction),
            (
                "traffic.midblock_cyclist_fraction",
                self.traffic.midblock_cyclist_fraction,
            ),
        ] {
            check((0.0..=1.0).contains(&v), format!("{name} in 0–1"));
        }
        for (name, v) in [
            ("street.parked_cars_per_100m", s.parked_cars_per_100m),
            ("street.trees_per_100m", s.trees_per_100m),
            ("traffic.oncoming_cars_per_100m", self.traffic.oncoming_cars_per_100m),
            ("traffic.cyclists_per_100m", self.traffic.cyclists_per_100m),
            ("traffic.pedestrians_per_100m", self.traffic.pedestrians_per_100m),
            ("traffic.crossings_per_minute", self.traffic.crossings_per_minute),
            (
                "traffic.midblock_crossings_per_minute",
                self.traffic.midblock_crossings_per_minute,
            ),
            ("traffic.turning_cars_per_minute", self.traffic.turning_cars_per_minute),
        ] {
            check(v.is_finite() && (0.0..=100.0).contains(&v), format!("{name} in 0–100"));
        }
        check(
            s.straight_ahead_at_start_m.is_finite() && (0.0..=1000.0).contains(&s.straight_ahead_at_start_m),
            "street.straight_ahead_at_start_m in 0–1000".into(),
        );
        check(
            s.pole_spacing_m.is_finite() && s.pole_spacing_m >= 2.0,
            "street.pole_spacing_m ≥ 2".into(),
        );
        let t = &self.traffic;
        check(t.leading_cars <= 5, "traffic.leading_cars ≤ 5".into());
        check(
            range(t.car_speed_range, 0.0, 20.0),
            "traffic.car_speed_range: 0 ≤ min ≤ max ≤ 20".into(),
        );
        check(
            range(t.cyclist_speed_range, 0.0, 15.0),
            "traffic.cyclist_speed_range: 0 ≤ min ≤ max ≤ 15".into(),
        );
        check(
            range(t.pedestrian_speed_range, 0.0, 4.0),
            "traffic.pedestrian_speed_range: 0 ≤ min ≤ max ≤ 4".into(),
        );
        let r = &self.radar;
        check(
            r.azimuth_fov_deg.is_finite() && (5.0..=90.0).contains(&r.azimuth_fov_deg),
            "radar.azimuth_fov_deg in 5–90".into(),
        );
        check(
            range(r.elevation_fov_deg, -45.0, 45.0) && r.elevation_fov_deg[0] < r.elevation_fov_deg[1],
            "radar.elevation_fov_deg: −45 ≤ min < max ≤ 45".into(),
        );
        check(
            r.azimuth_step_deg.is_finite() && (0.05..=5.0).contains(&r.azimuth_step_deg),
            "radar.azimuth_step_deg in 0.05–5".into(),
        );
        check(
            r.elevation_step_deg.is_finite() && (0.05..=10.0).contains(&r.elevation_step_deg),
            "radar.elevation_step_deg in 0.05–10".into(),
        );
        check(
            r.max_range_m.is_finite() && (5.0..=300.0).contains(&r.max_range_m),
            "radar.max_range_m in 5–300".into(),
        );
        check(
            r.detection_softness_db.is_finite() && r.detection_softness_db > 0.0,
            "radar.detection_softness_db > 0".into(),
        );
        check(
            r.detection_threshold_db.is_finite() && r.range_loss_db_per_decade.is_finite(),
            "radar.detection_threshold_db and range_loss_db_per_decade must be finite".into(),
        );
        check(
            (0.0..=1.0).contains(&r.max_detection_probability),
            "radar.max_detection_probability in 0–1".into(),
        );
        for (name, v) in [
            ("radar.rcs_noise_db", r.rcs_noise_db),
            ("radar.rcs_report_noise_db / 10", r.rcs_report_noise_db / 10.0),
            ("radar.antenna_edge_loss_db / 10", r.antenna_edge_loss_db / 10.0),
            ("radar.range_noise_m", r.range_noise_m),
            ("radar.azimuth_noise_deg", r.azimuth_noise_deg),
            ("radar.elevation_noise_deg", r.elevation_noise_deg),
            ("radar.velocity_noise_mps", r.velocity_noise_mps),
            ("lidar.range_noise_m", self.lidar.range_noise_m),
            ("poses.position_noise_m", self.poses.position_noise_m),
            ("poses.position_drift_m", self.poses.position_drift_m),
            ("poses.attitude_noise_deg", self.poses.attitude_noise_deg),
            ("poses.attitude_drift_deg", self.poses.attitude_drift_deg),
            ("labels.box_margin_m", self.labels.box_margin_m),
        ] {
            check(v.is_finite() && (0.0..=10.0).contains(&v), format!("{name} in 0–10"));
        }
        for (name, v) in [
            ("radar.ghost_rate", r.ghost_rate),
            ("radar.clutter_rate", r.clutter_rate),
            ("radar.doppler_outlier_rate", r.doppler_outlier_rate),
            ("radar.ghost_mixed_path_fraction", r.ghost_mixed_path_fraction),
            ("radar.clutter_doppler_fraction", r.clutter_doppler_fraction),
        ] {
            check((0.0..=1.0).contains(&v), format!("{name} in 0–1"));
        }
        for (name, v) in [
            ("radar.doppler_outlier_scale_mps", r.doppler_outlier_scale_mps),
            ("radar.micro_doppler_scale", r.micro_doppler_scale),
            ("radar.clutter_doppler_max_mps", r.clutter_doppler_max_mps),
        ] {
            check(v.is_finite() && (0.0..=50.0).contains(&v), format!("{name} in 0–50"));
        }
        check(
            r.rcs_offset_db.is_finite() && r.rcs_offset_db.abs() <= 60.0,
            "radar.rcs_offset_db within ±60".into(),
        );
        check(
            (0.0..=1.0).contains(&r.penetration_scale),
            "radar.penetration_scale in 0–1".into(),
        );
        let l = &self.lidar;
        check((1..=256).contains(&l.beams), "lidar.beams in 1–256".into());
        check(
            (8..=8192).contains(&l.azimuth_steps),
            "lidar.azimuth_steps in 8–8192".into(),
        );
        check(
            range(l.vertical_fov_deg, -60.0, 60.0) && l.vertical_fov_deg[0] < l.vertical_fov_deg[1],
            "lidar.vertical_fov_deg: −60 ≤ min < max ≤ 60".into(),
        );
        check(
            l.max_range_m.is_finite() && (5.0..=300.0).contains(&l.max_range_m),
            "lidar.max_range_m in 5–300".into(),
        );
        check((0.0..=1.0).contains(&l.dropout), "lidar.dropout in 0–1".into());
        let cam = &self.camera;
        check(
            cam.scale.is_finite() && (0.02..=2.0).contains(&cam.scale),
            "camera.scale in 0.02–2".into(),
        );
        check(
            (1..=100).contains(&cam.jpeg_quality),
            "camera.jpeg_quality in 1–100".into(),
        );
        check(
            self.labels.max_distance_m.is_finite() && (1.0..=300.0).contains(&self.labels.max_distance_m),
            "labels.max_distance_m in 1–300".into(),
        );
        if problems.is_empty() {
            Ok(())
        } else {
            Err(SimError::InvalidConfig(problems))
        }
    }
}

fn merge_tables(base: &mut toml::Table, overlay: toml::Table) {
    for (key, value) in overlay {
        match (base.get_mut(&key), value) {
            (Some(toml::Value::Table(b)), toml::Value::Table(o)) => merge_tables(b, o),
            (_, v) => {
                base.insert(key, v);
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn presets_are_valid_and_round_trip_through_toml() {
        for p in [
            Preset::Tiny,
            Preset::Demo,
            Preset::VodLike,
            Preset::Study,
            Preset::Tj4dLike,
        ] {
            let c = SimConfig::preset(p, 7);
            c.validate().unwrap();
            let back = SimConfig::preset(Preset::Tiny, 0)
                .merged_with_toml(&c.to_toml(), "test")
                .unwrap();
            assert_eq!(back, c, "{p}");
            assert_eq!(p.to_string().parse::<Preset>().unwrap(), p);
        }
    }

    #[test]
    fn overlay_changes_only_the_given_keys() {
        let base = SimConfig::preset(Preset::Demo, 1);
        let c = base
            .merged_with_toml("seed = 9\n[radar]\nghost_rate = 0.1\n", "x.toml")
            .unwrap();
        assert_eq!(c.seed, 9);
        assert_eq!(c.radar.ghost_rate, 0.1);
        assert_eq!(c.radar.azimuth_fov_deg, base.radar.azimuth_fov_deg);
        assert_eq!(c.clips, base.clips);
    }

    #[test]
    fn bad_config_is_a_clear_error() {
        let base = SimConfig::preset(Preset::Tiny, 1);
        let err = base
            .merged_with_toml("[radar]\nghost_rat = 0.1\n", "x.toml")
            .unwrap_err()
            .to_string();
        assert!(err.contains("x.toml") && err.contains("ghost_rat"), "{err}");
        let err = base
            .merged_with_toml("[clips]\nlengths = [5, 1]\n", "y.toml")
            .unwrap_err()
            .to_string();
        assert!(err.contains("clips.lengths"), "{err}");
        assert!(err.contains("clips.splits"), "{err}");
        let err = base
            .merged_with_toml("[camera]\nscale = -1.0\n", "y.toml")
            .unwrap_err()
            .to_string();
        assert!(err.contains("camera.scale") && err.starts_with("y.toml"), "{err}");
    }
}
