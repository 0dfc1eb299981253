//! The radar-only runtime, what `cmflow infer` runs: it reads nothing but a clip's radar scans
//! and radar calibration (no LiDAR, camera or poses), runs the model pair after pair (CMFlow(T)'s
//! state carried as in training), optionally puts the radar's Doppler ego motion in place of
//! the network's, and writes per pair the flow, static probability, mask and ego transform,
//! how well that ego motion agrees with the radar's own Doppler (a label-free check,
//! [`doppler_agreement`]), plus the chained trajectory.

use std::io::Write as _;
use std::path::Path;
use std::time::Instant;

use burn::prelude::*;
use cmflow_eval::{DopplerAgreement, DopplerEgoConfig, DopplerRotation, doppler_agreement};
use cmflow_geometry::{VelocityPrior, YawRateModel};
use cmflow_samples::{Sample, SampleInfo, filter_radar_points};
use cmflow_vod::tj4d::{Tj4dLayout, read_tj4d_radar};
use cmflow_vod::{FrameId, VodLayout, frame_name, read_calib, read_radar_bin, write_atomic};

use super::{PairPlace, Prediction, SequenceRunner, TrainedRun, write_prediction};
use crate::error::NnError;

/// How a radar frame is read: SPEC §1.2's filter and the frame interval.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct RadarOnlyOptions {
    /// The camera image size of the field-of-view filter (VoD's by default, so no camera file
    /// is read).
    pub image_size: (u32, u32),
    /// Keep points with z in this range (m).
    pub z_range: (f64, f64),
    /// Frame interval (s): the radar's 10 Hz.
    pub dt: f64,
}

impl Default for RadarOnlyOptions {
    fn default() -> Self {
        Self {
            image_size: (1936, 1216),
            z_range: (-3.0, 3.0),
            dt: 0.1,
        }
    }
}

impl TrainedRun {
    /// The Doppler ego settings with `rotation`: the radar's mounting from `mounting`, else the
    /// one a cue-`d` run calibrated (its `config.json`). Refused when the yaw-rate rotation has
    /// no mounting either way.
    pub fn doppler_ego(
        &self,
        rotation: DopplerRotation,
        mounting: Option<YawRateModel>,
    ) -> Result<DopplerEgoConfig, NnError> {
        let config = DopplerEgoConfig {
            rotation,
            yaw: mounting.or(self.train.doppler.yaw),
            ..DopplerEgoConfig::default()
        };
        if config.needs_calibration() {
            return Err(NnError::Config(
                "the Doppler ego motion with the yaw-rate rotation needs the radar's mounting: give it \
                 (`--mounting FORWARD_M`, the radar's distance ahead of the rear axle), or use the \
                 registration rotation or none"
                    .into(),
            ));
        }
        Ok(config)
    }
}

/// A trained model run over the frame pairs of a recording in order, with the radar's Doppler
/// ego motion in place of the network's when asked.
pub struct RadarRuntime<'a> {
    runner: SequenceRunner<'a>,
    doppler: Option<DopplerEgoConfig>,
    /// Frame 2's Doppler velocity of the previous pair: where frame 1's fit is searched.
    prior: Option<VelocityPrior>,
}

impl<'a> RadarRuntime<'a> {
    pub fn new(trained: &'a TrainedRun, doppler: Option<DopplerEgoConfig>, device: &Device) -> Self {
        Self {
            runner: trained.sequence_runner(device),
            doppler,
            prior: None,
        }
    }

    /// The prediction for the pair at `place` (`x y z RCS v_r` points). With the Doppler ego
    /// motion, a pair whose fit fails keeps the network's, with a warning.
    pub fn next_pair(
        &mut self,
        place: &PairPlace,
        pc1: &[[f32; 5]],
        pc2: &[[f32; 5]],
        dt: f64,
    ) -> Result<Prediction, NnError> {
        let mut p = self.runner.next_pair(place, pc1, pc2, dt as f32)?;
        if let Some(config) = self.doppler {
            self.apply_doppler_ego(&mut p, place, (pc1, pc2), dt, &config);
        }
        Ok(p)
    }

    fn apply_doppler_ego(
        &mut self,
        p: &mut Prediction,
        place: &PairPlace,
        (pc1, pc2): (&[[f32; 5]], &[[f32; 5]]),
        dt: f64,
        config: &DopplerEgoConfig,
    ) {
        let info = SampleInfo::new(&place.clip, place.frame1, place.frame2, dt);
        let sample = Sample::new(info, pc1.to_vec(), pc2.to_vec(), p.radar2_from_radar1);
        match cmflow_eval::sample_doppler_ego(&sample, config, self.prior.as_ref()) {
            Ok(ego) => {
                let network = cmflow_eval::Prediction {
                    flow: std::mem::take(&mut p.flow),
                    pred_static: Some(p.static_mask.clone()),
                    transform: Some(p.radar2_from_radar1),
                };
                let fused = cmflow_eval::with_doppler_ego(&sample, &network, &ego);
                p.flow = fused.flow;
                p.radar2_from_radar1 = fused.transform.unwrap_or(p.radar2_from_radar1);
                self.prior = Some(VelocityPrior {
                    velocity: ego.frame2.velocity,
                    radius_mps: config.fit.max_acceleration_mps2 * dt,
                });
            }
            Err(e) => {
                tracing::warn!("{e}; the network's own ego motion is kept for this pair");
                self.prior = None;
            }
        }
    }
}

/// Where [`infer_clip`] is.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum InferProgress {
    /// The clip has this many frame pairs.
    Start { pairs: usize },
    /// One more pair written.
    Pair,
}

/// What [`infer_clip`] did.
#[derive(Clone, Debug, PartialEq)]
pub struct InferReport {
    pub pairs: usize,
    /// Seconds in the model (and the Doppler fit), reading and writing excluded.
    pub model_seconds: f64,
    /// Each pair's [`DopplerAgreement`] of the predicted ego motion (`None` where no return
    /// could be compared).
    pub agreement: Vec<Option<DopplerAgreement>>,
    /// The chained poses (row-major, in the first radar frame), one per frame: what
    /// `trajectory.csv` holds.
    pub poses: Vec<[f64; 16]>,
}

impl InferReport {
    /// The median over pairs of each pair's median residual (m/s) and of its inlier share,
    /// over the pairs that have one.
    pub fn median_agreement(&self) -> Option<(f64, f64)> {
        let known: Vec<&DopplerAgreement> = self.agreement.iter().flatten().collect();
        let median = |f: fn(&DopplerAgreement) -> f64| cmflow_eval::stats::median(known.iter().map(|a| f(a)).collect());
        Some((median(|a| a.median_residual_mps)?, median(|a| a.inlier_share)?))
    }
}

/// The layout of a log `infer` reads.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum LogLayout {
    /// View-of-Delft: `radar/training/velodyne`, clips from `splits.toml` or CMFlow's list.
    #[default]
    Vod,
    /// TJ4DRadSet: `training/velodyne` (8 columns), clips as runs of consecutive scans
    /// ([`cmflow_vod::tj4d::Tj4dLayout::clips`]).
    Tj4d,
}

impl LogLayout {
    /// A frame's file stem in this layout (VoD `01803`, TJ4DRadSet `001803`): the names of
    /// `infer`'s pair files.
    pub fn frame_name(self, frame: FrameId) -> String {
        match self {
            Self::Vod => frame_name(frame),
            Self::Tj4d => cmflow_vod::tj4d::frame_name(frame),
        }
    }
}

/// The frames of `clip` in the log at `root`.
pub fn clip_frames(root: &Path, layout: LogLayout, clip: &str) -> Result<Vec<FrameId>, NnError> {
    let (clips, list) = match layout {
        LogLayout::Vod => {
            let split_file = root.join(cmflow_vod::LOG_SPLIT_FILE);
            let list = if split_file.is_file() {
                split_file.display().to_string()
            } else {
                "the built-in CMFlow clip list".into()
            };
            (cmflow_vod::clips_of_log(root, None)?, list)
        }
        LogLayout::Tj4d => {
            let clips = Tj4dLayout::new(root).clips()?;
            (clips, format!("the runs of consecutive scans in {}", root.display()))
        }
    };
    let range = clips
        .clip(clip)
        .ok_or_else(|| NnError::Config(format!("no clip {clip:?} in {list}")))?;
    Ok(range.frames())
}

/// The filtered radar cloud of one VoD frame (`x y z RCS v_r`); an empty one is an error
/// naming the scan.
pub fn radar_frame(layout: &VodLayout, frame: FrameId, options: &RadarOnlyOptions) -> Result<Vec<[f32; 5]>, NnError> {
    let scan_path = layout.radar_scan(frame);
    let scan = read_radar_bin(&scan_path)?;
    let calib = read_calib(&layout.radar_calib(frame))?;
    kept_points(&scan.points, &calib, options.image_size, options, &scan_path)
}

/// [`radar_frame`] of a TJ4DRadSet frame: Power in RCS's place, and the field of view of the
/// frame's own image when it is there (`options.image_size` otherwise).
pub fn tj4d_radar_frame(
    layout: &Tj4dLayout,
    frame: FrameId,
    options: &RadarOnlyOptions,
) -> Result<Vec<[f32; 5]>, NnError> {
    let scan_path = layout.radar_scan(frame);
    let scan = read_tj4d_radar(&scan_path)?;
    let calib = read_calib(&layout.calib(frame))?;
    let image = layout.image(frame);
    let size = if image.is_file() {
        cmflow_vod::image_size(&image)?
    } else {
        options.image_size
    };
    let points: Vec<_> = scan.points.iter().map(|p| p.radar_point()).collect();
    kept_points(&points, &calib, size, options, &scan_path)
}

fn kept_points(
    points: &[cmflow_vod::RadarPoint],
    calib: &cmflow_geometry::Calibration,
    image_size: (u32, u32),
    options: &RadarOnlyOptions,
    scan_path: &Path,
) -> Result<Vec<[f32; 5]>, NnError> {
    let points = filter_radar_points(points, calib, image_size, options.z_range);
    if points.is_empty() {
        return Err(NnError::Input {
            path: scan_path.to_owned(),
            message: "no radar points left after the field-of-view filter".into(),
        });
    }
    Ok(points)
}

/// Runs `runtime` over every pair of `clip` in the log at `root` (in `layout`); writes what
/// [`infer_frames`] writes.
pub fn infer_clip(
    runtime: &mut RadarRuntime,
    (root, layout, clip): (&Path, LogLayout, &str),
    out: &Path,
    options: &RadarOnlyOptions,
    progress: &dyn Fn(InferProgress),
) -> Result<InferReport, NnError> {
    let frames = clip_frames(root, layout, clip)?;
    match layout {
        LogLayout::Vod => {
            let log = VodLayout::new(root);
            let read = |frame| radar_frame(&log, frame, options);
            infer_frames(runtime, (clip, &frames, layout), read, (out, options.dt), progress)
        }
        LogLayout::Tj4d => {
            let log = Tj4dLayout::new(root);
            let read = |frame| tj4d_radar_frame(&log, frame, options);
            infer_frames(runtime, (clip, &frames, layout), read, (out, options.dt), progress)
        }
    }
}

/// Runs `runtime` on two clouds in no known layout (`x y z RCS v_r` points, frame 1 then frame
/// 2), as the pair of frames 0 → 1 of a clip named `pair`; writes what [`infer_frames`] writes.
pub fn infer_two_clouds(
    runtime: &mut RadarRuntime,
    clouds: [Vec<[f32; 5]>; 2],
    out: &Path,
    dt: f64,
) -> Result<InferReport, NnError> {
    let mut clouds = clouds.map(Some);
    let read = |frame: FrameId| {
        clouds[frame as usize]
            .take()
            .ok_or_else(|| NnError::Config(format!("frame {frame} read twice")))
    };
    infer_frames(runtime, ("pair", &[0, 1], LogLayout::Vod), read, (out, dt), &|_| {})
}

/// Runs `runtime` over consecutive `frames` of `clip` (each cloud from `read`, `dt` seconds
/// apart) and writes into `out`: `pairs/<f1>_<f2>.safetensors` (see [`write_prediction`]; frame
/// names as `layout` spells them),
/// `predictions.jsonl` (a line per pair, with its [`DopplerAgreement`]) and `trajectory.csv`
/// (the chained poses in the first radar frame). Every file is written atomically.
pub fn infer_frames(
    runtime: &mut RadarRuntime,
    (clip, frames, layout): (&str, &[FrameId], LogLayout),
    mut read: impl FnMut(FrameId) -> Result<Vec<[f32; 5]>, NnError>,
    (out, dt): (&Path, f64),
    progress: &dyn Fn(InferProgress),
) -> Result<InferReport, NnError> {
    if frames.len() < 2 {
        return Err(NnError::Config(format!("clip {clip} has fewer than two frames")));
    }
    if !(dt.is_finite() && dt > 0.0) {
        return Err(NnError::Config(format!(
            "the frame interval must be a positive number of seconds, got {dt}"
        )));
    }
    let pairs_dir = out.join("pairs");
    std::fs::create_dir_all(&pairs_dir).map_err(|source| NnError::Io {
        path: pairs_dir.clone(),
        source,
    })?;
    progress(InferProgress::Start {
        pairs: frames.len() - 1,
    });
    let mut jsonl = Vec::new();
    let mut transforms = Vec::new();
    let mut agreement = Vec::new();
    let mut previous = read(frames[0])?;
    let mut model_seconds = 0.0;
    for w in frames.windows(2) {
        let current = read(w[1])?;
        let start = Instant::now();
        let name = format!("{}_{}", layout.frame_name(w[0]), layout.frame_name(w[1]));
        let p = runtime
            .next_pair(&PairPlace::new(clip, w[0], w[1]), &previous, &current, dt)
            .map_err(|e| NnError::Pair {
                pair: name.clone(),
                source: Box::new(e),
            })?;
        let seconds = start.elapsed().as_secs_f64();
        model_seconds += seconds;
        write_prediction(&pairs_dir.join(format!("{name}.safetensors")), &p)?;
        let agrees = doppler_agreement(&previous, &p.radar2_from_radar1, dt);
        let line = serde_json::json!({
            "frame1": w[0], "frame2": w[1], "points": p.flow.len(),
            "moving": p.static_mask.iter().filter(|s| !**s).count(),
            "radar2_from_radar1": p.radar2_from_radar1, "ms": seconds * 1e3,
            "doppler_agreement": agrees,
        });
        agreement.push(agrees);
        writeln!(jsonl, "{line}").map_err(|source| NnError::Io {
            path: out.join("predictions.jsonl"),
            source,
        })?;
        transforms.push(p.radar2_from_radar1);
        previous = current;
        progress(InferProgress::Pair);
    }
    write_atomic(&out.join("predictions.jsonl"), &jsonl)?;
    let poses = cmflow_eval::chain(&transforms)?;
    cmflow_eval::write_trajectory_csv(&out.join("trajectory.csv"), &poses)?;
    Ok(InferReport {
        pairs: transforms.len(),
        model_seconds,
        agreement,
        poses,
    })
}
