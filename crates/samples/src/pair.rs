//! One frame pair → one sample (SPEC §1.3–1.6).

use cmflow_geometry::{Transform3, Vec3};
use cmflow_supervision::{BoxFlow, BoxFlowStats, FrameBoxes, box_flow, ground_truth};
use cmflow_vod::frame_name;

use crate::frame::{LabelledBoxes, RadarFrame};
use crate::{PrepareConfig, Sample, SampleInfo};

/// What the boxes of a pair are used for.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum BoxUse {
    /// No boxes (train without tracks).
    None,
    /// Annotated boxes → `gt_flow`, `gt_static` (val/test).
    GroundTruth,
    /// LiDAR tracks → `fg_mask`, `fg_flow`, `fg_score` (train).
    Tracks,
}

/// Builds the sample of the pair `(f1, f2)`, or `None` when either cloud is empty after
/// filtering (such pairs are skipped and counted). `dt` is the frame interval to record.
pub fn build_sample(
    clip: &str,
    f1: &RadarFrame,
    f2: &RadarFrame,
    dt: f64,
    use_boxes: BoxUse,
    config: &PrepareConfig,
) -> (Option<Sample>, BoxFlowStats) {
    if f1.points.is_empty() || f2.points.is_empty() {
        return (None, BoxFlowStats::default());
    }
    // odom_radar_k maps radar k → odom; T = odom_radar_2⁻¹ · odom_radar_1 maps radar 1 → radar 2.
    let radar2_from_radar1: Transform3 = f2.odom_from_radar.inverse() * f1.odom_from_radar;
    let xyz: Vec<Vec3> = f1
        .points
        .iter()
        .map(|p| Vec3::new(f64::from(p[0]), f64::from(p[1]), f64::from(p[2])))
        .collect();
    let mut sample = Sample {
        info: SampleInfo {
            id: format!("{clip}/{}_{}", frame_name(f1.frame), frame_name(f2.frame)),
            clip: clip.to_owned(),
            frame1: f1.frame,
            frame2: f2.frame,
            dt,
            pose_filled: f1.pose_filled || f2.pose_filled,
        },
        pc1: f1.points.clone(),
        pc2: f2.points.clone(),
        radar2_from_radar1: radar2_from_radar1.to_row_major().map(|v| v as f32),
        gt_flow: None,
        gt_static: None,
        fg_mask: None,
        fg_flow: None,
        fg_score: None,
    };
    let (Some(b1), Some(b2)) = (&f1.boxes, &f2.boxes) else {
        return (Some(sample), BoxFlowStats::default());
    };
    let (boxes, stats) = box_flow(
        &xyz,
        &frame_boxes(b1),
        &frame_boxes(b2),
        config.compat.box_centre(),
        config.max_box_flow,
    );
    match use_boxes {
        BoxUse::None => {}
        BoxUse::GroundTruth => {
            let gt = ground_truth(&xyz, &radar2_from_radar1, &boxes, config.moving_threshold);
            sample.gt_flow = Some(gt.flow.iter().map(to_f32).collect());
            sample.gt_static = Some(gt.is_static.iter().map(|s| u8::from(*s)).collect());
        }
        BoxUse::Tracks => store_tracks(&mut sample, &boxes),
    }
    (Some(sample), stats)
}

fn store_tracks(sample: &mut Sample, boxes: &BoxFlow) {
    sample.fg_mask = Some(boxes.foreground.iter().map(|f| u8::from(*f)).collect());
    sample.fg_flow = Some(boxes.flow.iter().map(to_f32).collect());
    sample.fg_score = Some(boxes.score.iter().map(|s| *s as f32).collect());
}

fn frame_boxes(b: &LabelledBoxes) -> FrameBoxes<'_> {
    FrameBoxes {
        labels: &b.labels,
        radar_from_camera: b.radar_from_camera,
        radar_from_lidar_rotation: b.radar_from_lidar_rotation,
    }
}

fn to_f32(v: &Vec3) -> [f32; 3] {
    [v.x as f32, v.y as f32, v.z as f32]
}
