//! One frame pair → one sample (SPEC §1.3–1.7).

use cmflow_geometry::{Transform3, Vec3};
use cmflow_supervision::camera::camera_cue;
use cmflow_supervision::{
    BoxFlow, BoxFlowStats, Compat, FlowClass, GroundTruth, box_flow, doppler_check, ground_truth,
};
use cmflow_vod::FlowField;

use crate::frame::{LabelledBoxes, RadarFrame};
use crate::{PrepareConfig, Sample, SampleInfo};

/// Builds the sample of the pair `(f1, f2)`, or `None` when either cloud is empty after
/// filtering (such pairs are skipped and counted). Ground truth comes from annotations on both
/// frames, foreground labels from tracks on both frames, the camera cue from `flow`.
/// Returns the box statistics of the annotations and of the tracks.
pub fn build_sample(
    clip: &str,
    f1: &RadarFrame,
    f2: &RadarFrame,
    dt: f64,
    flow: Option<&FlowField>,
    config: &PrepareConfig,
) -> (Option<Sample>, BoxFlowStats, BoxFlowStats) {
    let none = BoxFlowStats::default();
    if f1.points.is_empty() || f2.points.is_empty() {
        return (None, none, none);
    }
    // odom_radar_k maps radar k → odom; T = odom_radar_2⁻¹ · odom_radar_1 maps radar 1 → radar 2.
    let radar2_from_radar1: Transform3 = f2.odom_from_radar.inverse() * f1.odom_from_radar;
    let xyz: Vec<Vec3> = f1
        .points
        .iter()
        .map(|p| Vec3::new(f64::from(p[0]), f64::from(p[1]), f64::from(p[2])))
        .collect();
    let info = SampleInfo {
        pose_filled: f1.pose_filled || f2.pose_filled,
        ..SampleInfo::new(clip, f1.frame, f2.frame, dt)
    };
    let mut sample = Sample::new(
        info,
        f1.points.clone(),
        f2.points.clone(),
        radar2_from_radar1.to_row_major().map(|v| v as f32),
    );
    let mut gt_stats = none;
    if let (Some(a1), Some(a2)) = (&f1.annotations, &f2.annotations) {
        let (gt, boxes, stats) = annotated_truth(&xyz, &radar2_from_radar1, a1, a2, config);
        sample.gt_flow = Some(gt.flow.iter().map(to_f32).collect());
        sample.gt_static = Some(gt.is_static.iter().map(|s| u8::from(*s)).collect());
        sample.gt_fg = Some(boxes.foreground.iter().map(|f| u8::from(*f)).collect());
        sample.gt_class = Some(point_classes(&boxes, a1));
        gt_stats = stats;
    }
    let mut track_stats = none;
    if let (Some(t1), Some(t2)) = (&f1.tracks, &f2.tracks) {
        let (mut boxes, mut stats) = pair_box_flow(&xyz, t1, t2, config);
        if config.compat == Compat::Fixed {
            let v_r: Vec<f64> = f1.points.iter().map(|p| f64::from(p[4])).collect();
            stats.doppler_overruled =
                doppler_check(&xyz, &v_r, &radar2_from_radar1, dt, &mut boxes, &config.doppler_check);
        }
        store_tracks(&mut sample, &boxes);
        track_stats = stats;
    }
    if let Some(flow) = flow {
        let cue = camera_cue(&xyz, &f1.calib, flow, config.compat);
        sample.radar_uv = Some(cue.pixel);
        sample.opt_flow = Some(cue.flow);
        sample.opt_valid = Some(cue.valid.iter().map(|v| u8::from(*v)).collect());
    }
    (Some(sample), gt_stats, track_stats)
}

/// Each point's [`FlowClass`] from the frame-1 label of its box (background outside boxes).
fn point_classes(boxes: &BoxFlow, labels: &LabelledBoxes) -> Vec<u8> {
    boxes
        .label
        .iter()
        .map(|l| l.map_or(FlowClass::Background, |i| FlowClass::of(&labels.labels[i].class)) as u8)
        .collect()
}

fn store_tracks(sample: &mut Sample, boxes: &BoxFlow) {
    sample.fg_mask = Some(boxes.foreground.iter().map(|f| u8::from(*f)).collect());
    sample.fg_flow = Some(boxes.flow.iter().map(to_f32).collect());
    sample.fg_score = Some(boxes.score.iter().map(|s| *s as f32).collect());
}

/// SPEC §1.4's box flow of the frame-1 points `xyz` between two frames' boxes.
fn pair_box_flow(
    xyz: &[Vec3],
    b1: &LabelledBoxes,
    b2: &LabelledBoxes,
    config: &PrepareConfig,
) -> (BoxFlow, BoxFlowStats) {
    let centre = config.compat.box_centre();
    box_flow(xyz, &b1.frame_boxes(), &b2.frame_boxes(), centre, config.max_box_flow)
}

/// The ground truth of §1.5 from two frames' annotations: the one definition `prepare` writes
/// and `radar-stats` counts. Also returns the box flow and its statistics.
pub(crate) fn annotated_truth(
    xyz: &[Vec3],
    radar2_from_radar1: &Transform3,
    a1: &LabelledBoxes,
    a2: &LabelledBoxes,
    config: &PrepareConfig,
) -> (GroundTruth, BoxFlow, BoxFlowStats) {
    let (boxes, stats) = pair_box_flow(xyz, a1, a2, config);
    let gt = ground_truth(xyz, radar2_from_radar1, &boxes, config.moving_threshold);
    (gt, boxes, stats)
}

fn to_f32(v: &Vec3) -> [f32; 3] {
    [v.x as f32, v.y as f32, v.z as f32]
}
