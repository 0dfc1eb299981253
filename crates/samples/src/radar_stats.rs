//! What a radar log looks like, in numbers that can be compared between a real View-of-Delft
//! log and a simulated one (`cmflow radar-stats`).
//!
//! Every statistic is computed on the points that survive SPEC's field-of-view and height
//! filter (the points a sample would hold). The Doppler statistics look only at points whose
//! camera depth is under [`RadarStatsParams::max_depth_m`] (50 m: VoD annotates objects out
//! to 50 m, so beyond it an unannotated mover is not an annotation gap but the rule), and
//! every share is a fraction of that population:
//!
//! - **static σ**: 1.4826 · MAD of the ego-compensated radial velocity `v_r_comp` over the
//!   points with `|v_r_comp| < 0.3 m/s` (a robust spread of the Doppler of static returns);
//! - **off-box / in-box large-Doppler share**: the points outside every annotated box
//!   (inside some box) with `|v_r_comp| > 0.3 m/s`. A box is grown by
//!   [`RadarStatsParams::box_margin_m`] on every side; `DontCare` regions are not boxes;
//! - **in-box share**: the share of points inside some box.
//!
//! Where two consecutive frames both have labels with track ids and poses, the box motion
//! gives the truth (SPEC §1.5: a point in a box is moving when the box moves it more than
//! 0.05 m beyond the ego motion), and two more figures follow: the share of truly moving
//! points whose `|v_r_comp|` is under 0.3 m/s (movers the odometer label S^v cannot see),
//! and S^v's false-moving rate (truly static points that S^v calls moving).
//!
//! Every frame also gets the radar's own ego-velocity fit from its Doppler
//! ([`cmflow_geometry::fit_ego_velocity`], on all filtered points): the share of returns it
//! keeps as static, its residual σ, and how far the fitted velocity lies from the one the log's
//! ego compensation implies (`v_r − v_r_compensated = −d · v_s`, fitted exactly).

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use cmflow_geometry::{BoxCentre, Calibration, DopplerFitConfig, OrientedBox, Transform3, Vec3, fit_ego_velocity};
use cmflow_supervision::radial_velocity_static;
use cmflow_vod::{
    ClipSet, FrameId, ObjectClass, ObjectLabel, RadarPoint, Split, VodError, VodLayout, read_calib, read_labels,
    read_pose, read_radar_bin, read_timestamps,
};
use serde::{Deserialize, Serialize};

use crate::PrepareConfig;
use crate::frame::{LabelledBoxes, frame_image_size, keeps_radar_point, place_boxes};
use crate::pair::annotated_truth;

/// The thresholds of the statistics (the definitions by default).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct RadarStatsParams {
    /// Doppler statistics use points with a smaller camera depth, metres (default 50).
    pub max_depth_m: f64,
    /// Growth of every annotated box on each side for the in-box test, metres (default 0.1).
    pub box_margin_m: f64,
    /// `|v_r_comp|` above which a point has a large Doppler, m/s (default 0.3).
    pub doppler_threshold_mps: f64,
}

impl Default for RadarStatsParams {
    fn default() -> Self {
        Self {
            max_depth_m: 50.0,
            box_margin_m: 0.1,
            doppler_threshold_mps: 0.3,
        }
    }
}

/// Which frames of which log.
#[derive(Clone, Debug)]
pub struct RadarStatsRequest {
    pub root: PathBuf,
    /// Clips and split (frames of a clip are paired only within it). `None`: every radar
    /// frame of the log, paired when consecutive.
    pub clips: Option<ClipSet>,
    /// Only the clips of this split (needs `clips`).
    pub split: Option<Split>,
    /// Only frames in this inclusive range.
    pub frames: Option<(FrameId, FrameId)>,
    /// The filter (height band, image size fallback, label folder) as `prepare` uses it.
    pub prepare: PrepareConfig,
    pub params: RadarStatsParams,
}

/// p10 / median / p90 of a quantity.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Spread {
    pub p10: f64,
    pub median: f64,
    pub p90: f64,
}

impl Spread {
    fn of(mut values: Vec<f64>) -> Option<Self> {
        if values.is_empty() {
            return None;
        }
        values.sort_by(f64::total_cmp);
        let at = |q: f64| values[((values.len() - 1) as f64 * q).round() as usize];
        Some(Self {
            p10: at(0.1),
            median: at(0.5),
            p90: at(0.9),
        })
    }
}

/// The statistics of one log (see the module docs for the definitions).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct RadarStats {
    pub frames: usize,
    /// Frames with a label file (the Doppler/box statistics use only these).
    pub annotated_frames: usize,
    /// Points after the filter, all frames.
    pub points: usize,
    pub points_per_frame: Option<Spread>,
    pub fraction_beyond_30m: Option<f64>,
    pub fraction_beyond_50m: Option<f64>,
    /// RCS quantiles, dBsm.
    pub rcs_dbsm: Option<Spread>,
    /// Points of annotated frames nearer than `max_depth_m` (the Doppler statistics' population).
    pub doppler_points: usize,
    pub static_sigma_mps: Option<f64>,
    pub off_box_large_doppler: Option<f64>,
    pub in_box_large_doppler: Option<f64>,
    pub in_box_share: Option<f64>,
    /// Consecutive annotated frame pairs with track ids and poses.
    pub pairs: usize,
    /// Truly moving frame-1 points of those pairs (nearer than `max_depth_m`).
    pub moving_points: usize,
    pub slow_mover_share: Option<f64>,
    pub sv_false_moving_rate: Option<f64>,
    /// The per-frame Doppler ego-velocity fit ([`cmflow_geometry::fit_ego_velocity`] on every
    /// filtered point): frames it succeeded on, and on which it failed.
    #[serde(default)]
    pub doppler_fit_frames: usize,
    #[serde(default)]
    pub doppler_fit_failures: usize,
    /// Share of a frame's returns the fit keeps as static (inliers).
    #[serde(default)]
    pub doppler_inlier_share: Option<Spread>,
    /// Standard deviation of the inliers' residuals per frame, m/s.
    #[serde(default)]
    pub doppler_residual_sigma_mps: Option<Spread>,
    /// ‖fitted − odometer-derived velocity‖ per frame, m/s; the odometer-derived velocity is
    /// the exact least-squares fit of `v_r − v_r_compensated` (the log's compensation).
    #[serde(default)]
    pub doppler_vs_odometer_mps: Option<Spread>,
}

/// The table `cmflow radar-stats` prints (and the demo's report quotes): one aligned row per
/// figure, `–` where a figure is not available.
impl std::fmt::Display for RadarStats {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let s = self;
        let pct = |v: Option<f64>| v.map_or("–".into(), |v| format!("{:.1} %", 100.0 * v));
        let spread = |v: Option<Spread>, unit: &str| {
            v.map_or("–".into(), |v| {
                format!("{:.1} / {:.1} / {:.1}{unit}", v.p10, v.median, v.p90)
            })
        };
        let mps = |v: Option<Spread>| {
            v.map_or("–".into(), |v| {
                format!("{:.3} / {:.3} / {:.3} m/s", v.p10, v.median, v.p90)
            })
        };
        let rows = [
            ("frames (annotated)", format!("{} ({})", s.frames, s.annotated_frames)),
            ("points after the filter", s.points.to_string()),
            ("points per frame p10 / median / p90", spread(s.points_per_frame, "")),
            ("beyond 30 m", pct(s.fraction_beyond_30m)),
            ("beyond 50 m", pct(s.fraction_beyond_50m)),
            ("RCS p10 / median / p90", spread(s.rcs_dbsm, " dBsm")),
            ("points of annotated frames within 50 m", s.doppler_points.to_string()),
            (
                "static σ of v_r_comp (1.4826·MAD, |v| < 0.3)",
                s.static_sigma_mps.map_or("–".into(), |v| format!("{v:.3} m/s")),
            ),
            ("|v_r_comp| > 0.3 outside every box", pct(s.off_box_large_doppler)),
            ("|v_r_comp| > 0.3 inside a box", pct(s.in_box_large_doppler)),
            ("points inside any box", pct(s.in_box_share)),
            ("consecutive annotated pairs", s.pairs.to_string()),
            ("truly moving points", s.moving_points.to_string()),
            ("movers with |v_r_comp| < 0.3 (unseen by S^v)", pct(s.slow_mover_share)),
            ("S^v false-moving rate", pct(s.sv_false_moving_rate)),
            (
                "Doppler ego-velocity fit: frames (failed)",
                format!("{} ({})", s.doppler_fit_frames, s.doppler_fit_failures),
            ),
            (
                "Doppler fit inliers p10 / median / p90",
                s.doppler_inlier_share.map_or("–".into(), |v| {
                    format!(
                        "{:.1} / {:.1} / {:.1} %",
                        100.0 * v.p10,
                        100.0 * v.median,
                        100.0 * v.p90
                    )
                }),
            ),
            (
                "Doppler fit residual σ p10 / median / p90",
                mps(s.doppler_residual_sigma_mps),
            ),
            (
                "|fit − odometer velocity| p10 / median / p90",
                mps(s.doppler_vs_odometer_mps),
            ),
        ];
        let width = rows.iter().map(|(k, _)| k.chars().count()).max().unwrap_or(0);
        for (k, v) in &rows {
            writeln!(f, "{k:<width$}  {v}")?;
        }
        Ok(())
    }
}

/// What went wrong, naming the file.
#[derive(Debug, thiserror::Error)]
pub enum RadarStatsError {
    #[error(transparent)]
    Vod(#[from] VodError),
    #[error("{0}: no radar frames found (expected radar/training/velodyne/NNNNN.bin)")]
    NoFrames(PathBuf),
    #[error("--split needs a clip list (a split file or a splits.toml beside the log)")]
    SplitWithoutClips,
    #[error("{dir}: none of the log's radar frames lies in the clips asked for{}", split.map_or(String::new(), |s| format!(" (split {})", s.name())))]
    NoFramesInClips { dir: PathBuf, split: Option<Split> },
}

/// One filtered frame with what the statistics need.
struct StatFrame {
    points: Vec<RadarPoint>,
    /// Depth of each point in the (rectified) camera frame.
    depth: Vec<f64>,
    /// The frame's annotations, `None` without a label file.
    boxes: Option<StatBoxes>,
    odom_from_radar: Option<Transform3>,
    time: Option<f64>,
}

/// The clip list of a log for the statistics: `split_file` when given, else `ROOT/splits.toml`
/// when the log has one (the simulator writes it), else none (consecutive frame ids pair up;
/// CMFlow's built-in VoD split is not assumed, since a log may hold frames outside it).
pub fn log_clips(root: &Path, split_file: Option<&Path>) -> Result<Option<ClipSet>, VodError> {
    let beside = root.join(cmflow_vod::LOG_SPLIT_FILE);
    match split_file {
        Some(path) => ClipSet::read(path).map(Some),
        None if beside.is_file() => ClipSet::read(&beside).map(Some),
        None => Ok(None),
    }
}

/// Computes the statistics of the requested frames.
pub fn radar_stats(req: &RadarStatsRequest) -> Result<RadarStats, RadarStatsError> {
    let layout = VodLayout::new(&req.root);
    let groups = frame_groups(req, &layout)?;
    let times = match read_timestamps(&layout.timestamps()) {
        Ok(t) => Some(t),
        Err(e) if e.is_missing() => None,
        Err(e) => return Err(e.into()),
    };
    let mut acc = Accumulator::default();
    for group in &groups {
        let mut previous: Option<(FrameId, StatFrame)> = None;
        for &frame in group {
            let current = load_stat_frame(&layout, frame, req, times.as_ref())?;
            acc.add_frame(&current, &req.params);
            if let Some((f1, first)) = &previous
                && *f1 + 1 == frame
            {
                acc.add_pair(first, &current, &req.params, &req.prepare);
            }
            previous = Some((frame, current));
        }
    }
    Ok(acc.finish())
}

/// The frames to look at, grouped by clip (consecutive frames of a group may be paired).
fn frame_groups(req: &RadarStatsRequest, layout: &VodLayout) -> Result<Vec<Vec<FrameId>>, RadarStatsError> {
    let dir = layout.radar_scan(0).parent().map(Path::to_path_buf).unwrap_or_default();
    let mut present: Vec<FrameId> = std::fs::read_dir(&dir)
        .map_err(|error| VodError::Io {
            path: dir.clone(),
            error,
        })?
        .filter_map(|entry| {
            let path = entry.ok()?.path();
            (path.extension()? == "bin").then_some(())?;
            path.file_stem()?.to_str()?.parse().ok()
        })
        .filter(|f| req.frames.is_none_or(|(a, b)| (a..=b).contains(f)))
        .collect();
    present.sort_unstable();
    if present.is_empty() {
        return Err(RadarStatsError::NoFrames(dir));
    }
    let groups = match (&req.clips, req.split) {
        (None, Some(_)) => return Err(RadarStatsError::SplitWithoutClips),
        (None, None) => vec![present],
        (Some(clips), split) => {
            let ranges: Vec<_> = match split {
                Some(s) => clips.clips_of(s).into_iter().map(|(_, r)| r).collect(),
                None => [Split::Train, Split::Val, Split::Test]
                    .into_iter()
                    .flat_map(|s| clips.clips_of(s).into_iter().map(|(_, r)| r))
                    .collect(),
            };
            ranges
                .iter()
                .map(|r| {
                    r.frames()
                        .into_iter()
                        .filter(|f| present.binary_search(f).is_ok())
                        .collect()
                })
                .filter(|g: &Vec<FrameId>| !g.is_empty())
                .collect()
        }
    };
    if groups.is_empty() {
        return Err(RadarStatsError::NoFramesInClips { dir, split: req.split });
    }
    Ok(groups)
}

fn load_stat_frame(
    layout: &VodLayout,
    frame: FrameId,
    req: &RadarStatsRequest,
    times: Option<&BTreeMap<FrameId, f64>>,
) -> Result<StatFrame, RadarStatsError> {
    let calib = read_calib(&layout.radar_calib(frame))?;
    let scan = read_radar_bin(&layout.radar_scan(frame))?;
    let size = frame_image_size(layout, frame, &req.prepare)?;
    let z_range = (req.prepare.z_min, req.prepare.z_max);
    let points: Vec<RadarPoint> = scan
        .points
        .into_iter()
        .filter(|p| keeps_radar_point(p, &calib, size, z_range))
        .collect();
    let rect_from_radar = calib.rect_from_sensor();
    let depth = points.iter().map(|p| rect_from_radar.apply(&xyz(p)).z).collect();
    let label_path = match &req.prepare.label_dir {
        Some(dir) => {
            let dir = if dir.is_absolute() {
                dir.clone()
            } else {
                req.root.join(dir)
            };
            dir.join(format!("{}.txt", cmflow_vod::frame_name(frame)))
        }
        None => layout.label(frame),
    };
    let boxes = match read_labels(&label_path) {
        Ok(labels) => Some(radar_boxes(layout, frame, &calib, labels, req.params.box_margin_m)?),
        Err(e) if e.is_missing() => None,
        Err(e) => return Err(e.into()),
    };
    let odom_from_radar = match read_pose(&layout.pose(frame)) {
        Ok(pose) => pose.map(|p| p.odom_from_camera * calib.camera_from_sensor),
        Err(e) if e.is_missing() => None,
        Err(e) => return Err(e.into()),
    };
    Ok(StatFrame {
        points,
        depth,
        boxes,
        odom_from_radar,
        time: times.and_then(|t| t.get(&frame).copied()),
    })
}

/// A frame's annotations: as placed for the box motion (exactly as `prepare` places them), and
/// as grown boxes for the in-box shares.
struct StatBoxes {
    placed: LabelledBoxes,
    /// The boxes (not `DontCare`) in radar coordinates, grown by the margin on each side.
    grown: Vec<OrientedBox>,
}

fn radar_boxes(
    layout: &VodLayout,
    frame: FrameId,
    radar: &Calibration,
    labels: Vec<ObjectLabel>,
    margin: f64,
) -> Result<StatBoxes, VodError> {
    let placed = place_boxes(layout, frame, radar, labels)?;
    let grown = placed
        .labels
        .iter()
        .filter(|l| l.class != ObjectClass::DontCare)
        .map(|l| {
            let mut b = OrientedBox::from_camera_label(
                &l.camera_box(),
                &placed.radar_from_camera,
                &placed.radar_from_lidar_rotation,
                BoxCentre::BottomCentre,
            );
            b.extent += Vec3::repeat(2.0 * margin);
            b
        })
        .collect();
    Ok(StatBoxes { placed, grown })
}

impl StatFrame {
    /// The points nearer than `max_depth_m` (the Doppler statistics' population).
    fn near<'a>(&'a self, params: &'a RadarStatsParams) -> impl Iterator<Item = &'a RadarPoint> + 'a {
        self.points
            .iter()
            .zip(&self.depth)
            .filter(|(_, d)| **d < params.max_depth_m)
            .map(|(p, _)| p)
    }
}

fn xyz(p: &RadarPoint) -> Vec3 {
    Vec3::new(f64::from(p.x), f64::from(p.y), f64::from(p.z))
}

/// Running counts over frames and pairs.
#[derive(Default)]
struct Accumulator {
    frames: usize,
    annotated_frames: usize,
    per_frame: Vec<f64>,
    ranges: Vec<f64>,
    rcs: Vec<f64>,
    static_doppler: Vec<f64>,
    doppler_points: usize,
    in_box: usize,
    in_box_large: usize,
    off_box_large: usize,
    pairs: usize,
    moving: usize,
    slow_moving: usize,
    truly_static: usize,
    sv_false_moving: usize,
    doppler_fit_failures: usize,
    doppler_inlier_share: Vec<f64>,
    doppler_residual_sigma: Vec<f64>,
    doppler_vs_odometer: Vec<f64>,
}

impl Accumulator {
    fn add_frame(&mut self, f: &StatFrame, params: &RadarStatsParams) {
        self.frames += 1;
        self.per_frame.push(f.points.len() as f64);
        self.ranges.extend(f.points.iter().map(|p| xyz(p).norm()));
        self.rcs.extend(f.points.iter().map(|p| f64::from(p.rcs)));
        self.add_doppler_fit(f);
        let Some(boxes) = &f.boxes else { return };
        self.annotated_frames += 1;
        for p in f.near(params) {
            let v = f64::from(p.v_r_compensated).abs();
            let large = v > params.doppler_threshold_mps;
            if v < params.doppler_threshold_mps {
                self.static_doppler.push(f64::from(p.v_r_compensated));
            }
            self.doppler_points += 1;
            if boxes.grown.iter().any(|b| b.contains(&xyz(p))) {
                self.in_box += 1;
                self.in_box_large += usize::from(large);
            } else {
                self.off_box_large += usize::from(large);
            }
        }
    }

    /// The frame's Doppler ego-velocity fit, and its difference to the velocity the log's own
    /// ego compensation implies.
    fn add_doppler_fit(&mut self, f: &StatFrame) {
        let positions: Vec<Vec3> = f.points.iter().map(xyz).collect();
        let v_r: Vec<f64> = f.points.iter().map(|p| f64::from(p.v_r)).collect();
        let config = DopplerFitConfig::default();
        let fit = match fit_ego_velocity(&positions, &v_r, &config) {
            Ok(fit) => fit,
            Err(e) => {
                tracing::debug!("Doppler fit failed on a frame: {e}");
                self.doppler_fit_failures += 1;
                return;
            }
        };
        self.doppler_inlier_share.push(fit.inlier_share());
        self.doppler_residual_sigma.push(fit.residual_sigma_mps);
        // v_r − v_r_comp = −d·v_s exactly: every point is an inlier of this fit.
        let ego_part: Vec<f64> = f
            .points
            .iter()
            .map(|p| f64::from(p.v_r) - f64::from(p.v_r_compensated))
            .collect();
        if let Ok(odometer) = fit_ego_velocity(&positions, &ego_part, &config) {
            self.doppler_vs_odometer.push((fit.velocity - odometer.velocity).norm());
        }
    }

    /// Truth from the box motion between two consecutive annotated frames (SPEC §1.5).
    fn add_pair(&mut self, first: &StatFrame, second: &StatFrame, params: &RadarStatsParams, config: &PrepareConfig) {
        let (Some(boxes1), Some(boxes2), Some(pose1), Some(pose2)) = (
            &first.boxes,
            &second.boxes,
            first.odom_from_radar,
            second.odom_from_radar,
        ) else {
            return;
        };
        let radar2_from_radar1 = pose2.inverse() * pose1;
        let near: Vec<&RadarPoint> = first.near(params).collect();
        if near.is_empty() {
            return;
        }
        let xyz1: Vec<Vec3> = near.iter().map(|p| xyz(p)).collect();
        let (truth, _, _) = annotated_truth(&xyz1, &radar2_from_radar1, &boxes1.placed, &boxes2.placed, config);
        let moving: Vec<bool> = truth.is_static.iter().map(|s| !s).collect();
        let dt = match (first.time, second.time) {
            (Some(a), Some(b)) if b > a => b - a,
            _ => config.default_dt,
        };
        let v_r: Vec<f64> = near.iter().map(|p| f64::from(p.v_r)).collect();
        let sv_static = radial_velocity_static(&xyz1, &v_r, &radar2_from_radar1, dt, params.doppler_threshold_mps);
        self.pairs += 1;
        for ((p, is_moving), sv) in near.iter().zip(&moving).zip(&sv_static) {
            if *is_moving {
                self.moving += 1;
                self.slow_moving += usize::from(f64::from(p.v_r_compensated).abs() < params.doppler_threshold_mps);
            } else {
                self.truly_static += 1;
                self.sv_false_moving += usize::from(!*sv);
            }
        }
    }

    fn finish(self) -> RadarStats {
        let share = |k: usize, n: usize| (n > 0).then(|| k as f64 / n as f64);
        let of_near = |k: usize| share(k, self.doppler_points);
        let n_ranges = self.ranges.len();
        let beyond = |d: f64| share(self.ranges.iter().filter(|&&r| r > d).count(), n_ranges);
        RadarStats {
            frames: self.frames,
            annotated_frames: self.annotated_frames,
            points: n_ranges,
            points_per_frame: Spread::of(self.per_frame),
            fraction_beyond_30m: beyond(30.0),
            fraction_beyond_50m: beyond(50.0),
            rcs_dbsm: Spread::of(self.rcs),
            doppler_points: self.doppler_points,
            static_sigma_mps: robust_sigma(self.static_doppler),
            off_box_large_doppler: of_near(self.off_box_large),
            in_box_large_doppler: of_near(self.in_box_large),
            in_box_share: of_near(self.in_box),
            pairs: self.pairs,
            moving_points: self.moving,
            slow_mover_share: share(self.slow_moving, self.moving),
            sv_false_moving_rate: share(self.sv_false_moving, self.truly_static),
            doppler_fit_frames: self.doppler_inlier_share.len(),
            doppler_fit_failures: self.doppler_fit_failures,
            doppler_inlier_share: Spread::of(self.doppler_inlier_share),
            doppler_residual_sigma_mps: Spread::of(self.doppler_residual_sigma),
            doppler_vs_odometer_mps: Spread::of(self.doppler_vs_odometer),
        }
    }
}

/// 1.4826 · median absolute deviation from the median (σ for Gaussian data).
fn robust_sigma(mut values: Vec<f64>) -> Option<f64> {
    let median = |v: &mut Vec<f64>| {
        v.sort_by(f64::total_cmp);
        let n = v.len();
        if n % 2 == 1 {
            v[n / 2]
        } else {
            0.5 * (v[n / 2 - 1] + v[n / 2])
        }
    };
    if values.is_empty() {
        return None;
    }
    let m = median(&mut values);
    let mut deviations: Vec<f64> = values.iter().map(|v| (v - m).abs()).collect();
    Some(1.4826 * median(&mut deviations))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::fixture::{FixtureFrame, FixtureObject, radar_point, upright_box, write_layout};

    fn point(x: f64, y: f64, z: f64, v: f32) -> RadarPoint {
        // A static ego: the measured and the compensated radial velocity agree.
        RadarPoint {
            v_r_compensated: v,
            ..radar_point(Vec3::new(x, y, z), v)
        }
    }

    fn car(track_id: i64, x: f64, y: f64) -> FixtureObject {
        FixtureObject {
            track_id,
            class: ObjectClass::Car,
            bbox: upright_box(Vec3::new(x, y, 0.0), 0.0, Vec3::new(4.0, 2.0, 1.5)),
        }
    }

    /// Two frames of a parked ego: five background points (one with a large Doppler), a car
    /// driving 1 m per frame with a slow (tangential) and a fast point, a parked car with one
    /// point, and a far point beyond the 50 m depth limit.
    fn frames() -> Vec<FixtureFrame> {
        let background = [
            point(8.0, -5.0, 0.0, 0.01),
            point(9.0, -1.0, 0.2, -0.01),
            point(16.0, 0.8, -0.3, 0.02),
            point(18.0, 6.0, 0.5, 0.0),
            point(20.0, -8.0, 0.0, 1.0),
            point(60.0, 0.0, 0.0, 3.0),
        ];
        (0..2)
            .map(|k| {
                let dx = f64::from(k);
                let mut points = background.to_vec();
                points.extend([
                    point(10.0 + dx, 2.0, 0.0, 0.1),
                    point(10.5 + dx, 2.2, 0.1, 2.0),
                    point(12.0, -4.0, 0.0, 0.0),
                ]);
                FixtureFrame {
                    frame: 100 + k,
                    odom_from_radar: Transform3::identity(),
                    points,
                    objects: vec![car(1, 10.0 + dx, 2.0), car(2, 12.0, -4.0)],
                }
            })
            .collect()
    }

    fn stats_of(frames: &[FixtureFrame]) -> RadarStats {
        let dir = tempfile::tempdir().unwrap();
        write_layout(dir.path(), frames, false).unwrap();
        let request = RadarStatsRequest {
            root: dir.path().to_owned(),
            clips: None,
            split: None,
            frames: None,
            prepare: PrepareConfig {
                image_size: Some([1936, 1216]),
                ..PrepareConfig::default()
            },
            params: RadarStatsParams::default(),
        };
        radar_stats(&request).unwrap()
    }

    #[test]
    fn every_statistic_has_its_hand_computed_value() {
        let s = stats_of(&frames());
        assert_eq!((s.frames, s.annotated_frames, s.points, s.pairs), (2, 2, 18, 1));
        // Per frame: 8 points nearer than 50 m; the one at 60 m is beyond 30 and 50 m.
        assert_eq!(s.doppler_points, 16);
        assert_eq!(s.fraction_beyond_50m, Some(2.0 / 18.0));
        assert_eq!(s.fraction_beyond_30m, Some(2.0 / 18.0));
        assert_eq!(s.points_per_frame.map(|p| p.median), Some(9.0));
        // |v| > 0.3 outside every box: the 1.0 m/s point; inside: the 2.0 m/s point; in a box:
        // three of eight.
        assert_eq!(s.off_box_large_doppler, Some(1.0 / 8.0));
        assert_eq!(s.in_box_large_doppler, Some(1.0 / 8.0));
        assert_eq!(s.in_box_share, Some(3.0 / 8.0));
        // Static-looking values, twice: -0.01 0 0 0.01 0.02 0.1 → median 0.005, absolute
        // deviations 0.005 ×3, 0.015 ×2, 0.095 → MAD 0.01.
        let sigma = s.static_sigma_mps.unwrap();
        assert!((sigma - 0.014826).abs() < 1e-6, "{sigma}");
        // The driving car's two points move; the 0.1 m/s one is invisible to S^v.
        assert_eq!(s.moving_points, 2);
        assert_eq!(s.slow_mover_share, Some(0.5));
        // S^v (parked ego): residuals |v_r|, mean 3.14 / 8; of the six truly static points only
        // the 1.0 m/s one exceeds mean + 0.3.
        assert_eq!(s.sv_false_moving_rate, Some(1.0 / 6.0));
    }

    #[test]
    fn frames_without_labels_count_only_in_the_point_statistics() {
        let frames = frames();
        let dir = tempfile::tempdir().unwrap();
        write_layout(dir.path(), &frames, false).unwrap();
        std::fs::remove_file(VodLayout::new(dir.path()).label(101)).unwrap();
        let request = RadarStatsRequest {
            root: dir.path().to_owned(),
            clips: None,
            split: None,
            frames: Some((100, 101)),
            prepare: PrepareConfig {
                image_size: Some([1936, 1216]),
                ..PrepareConfig::default()
            },
            params: RadarStatsParams::default(),
        };
        let s = radar_stats(&request).unwrap();
        assert_eq!((s.frames, s.annotated_frames, s.points, s.pairs), (2, 1, 18, 0));
        assert_eq!(s.doppler_points, 8);
        assert_eq!(s.slow_mover_share, None);
        let only_first = radar_stats(&RadarStatsRequest {
            frames: Some((100, 100)),
            ..request.clone()
        })
        .unwrap();
        assert_eq!(only_first.frames, 1);
        let empty = radar_stats(&RadarStatsRequest {
            frames: Some((5, 6)),
            ..request.clone()
        });
        assert!(matches!(empty, Err(RadarStatsError::NoFrames(_))));
        // Clips that hold none of the log's frames.
        let far = [
            ("a", 5000, 5001, "train"),
            ("b", 5002, 5003, "val"),
            ("c", 5004, 5010, "test"),
        ];
        let clips = crate::fixture::split_file(dir.path(), &far).unwrap();
        let outside = radar_stats(&RadarStatsRequest {
            clips: Some(clips),
            split: Some(Split::Test),
            frames: None,
            ..request
        });
        assert!(
            matches!(outside, Err(RadarStatsError::NoFramesInClips { .. })),
            "{outside:?}"
        );
    }
}
