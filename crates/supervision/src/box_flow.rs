//! Box flow (SPEC §1.4): radar points inside an object's box in frame 1 move with the box to
//! its pose in frame 2, matched by track id.

use cmflow_geometry::{BoxCentre, Mat3, OrientedBox, Transform3, Vec3};
use cmflow_vod::ObjectLabel;

/// The labelled boxes of one frame and how to bring them into that frame's radar coordinates.
#[derive(Clone, Copy, Debug)]
pub struct FrameBoxes<'a> {
    pub labels: &'a [ObjectLabel],
    /// Rectified camera → radar of this frame (inverse of the radar calib's rect_from_sensor).
    pub radar_from_camera: Transform3,
    /// Rotation part of radar_from_lidar (labels' yaw is about the LiDAR's z axis).
    pub radar_from_lidar_rotation: Mat3,
}

impl FrameBoxes<'_> {
    fn oriented(&self, label: &ObjectLabel, centre: BoxCentre) -> OrientedBox {
        OrientedBox::from_camera_label(
            &label.camera_box(),
            &self.radar_from_camera,
            &self.radar_from_lidar_rotation,
            centre,
        )
    }
}

/// Per-point box flow of frame-1 points.
#[derive(Clone, Debug, PartialEq)]
pub struct BoxFlow {
    /// `flow[i]`: frame-1 point `i` moved with its box, in frame-2 radar coordinates, minus the
    /// frame-1 position (zero for background points).
    pub flow: Vec<Vec3>,
    /// True when the point lies in an accepted box.
    pub foreground: Vec<bool>,
    /// The box's score (1 for ground truth; the tracker's confidence for tracks); 0 for background.
    pub score: Vec<f64>,
    /// The box's track id, −1 for background.
    pub track_id: Vec<i64>,
}

/// What happened to the boxes of frame 1.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct BoxFlowStats {
    /// Boxes in frame 1.
    pub boxes: usize,
    /// Boxes whose track id does not occur in frame 2 (skipped, SPEC §9 item 14).
    pub unmatched: usize,
    /// Boxes skipped because some in-box flow reached the sanity gate (default 3 m).
    pub gated: usize,
    /// Boxes accepted with at least one point inside.
    pub accepted: usize,
}

impl std::ops::AddAssign for BoxFlowStats {
    fn add_assign(&mut self, o: Self) {
        self.boxes += o.boxes;
        self.unmatched += o.unmatched;
        self.gated += o.gated;
        self.accepted += o.accepted;
    }
}

/// Computes the box flow of `points` (frame-1 radar coordinates) exactly as SPEC §1.4: for each
/// frame-1 box whose track id occurs in frame 2 (first match), the points inside box 1 get
/// `T_box2 · T_box1⁻¹ · p − p`, unless any of them moves `max_flow` metres or more, in which case
/// the whole box is skipped. A point inside several boxes takes the last one.
pub fn box_flow(
    points: &[Vec3],
    frame1: &FrameBoxes,
    frame2: &FrameBoxes,
    centre: BoxCentre,
    max_flow: f64,
) -> (BoxFlow, BoxFlowStats) {
    let n = points.len();
    let mut out = BoxFlow {
        flow: vec![Vec3::zeros(); n],
        foreground: vec![false; n],
        score: vec![0.0; n],
        track_id: vec![-1; n],
    };
    let mut stats = BoxFlowStats {
        boxes: frame1.labels.len(),
        ..Default::default()
    };
    for label in frame1.labels {
        let Some(next) = frame2.labels.iter().find(|l| l.track_id == label.track_id) else {
            stats.unmatched += 1;
            continue;
        };
        let box1 = frame1.oriented(label, centre);
        let box2 = frame2.oriented(next, centre);
        let (Ok(pose1), Ok(pose2)) = (box1.pose(), box2.pose()) else {
            stats.gated += 1;
            continue;
        };
        let motion = pose2 * pose1.inverse();
        let inside: Vec<usize> = (0..n).filter(|&i| box1.contains(&points[i])).collect();
        let flows: Vec<Vec3> = inside
            .iter()
            .map(|&i| motion.apply(&points[i]) - points[i])
            .collect();
        if flows.iter().any(|f| !(f.norm() < max_flow)) {
            stats.gated += 1;
            continue;
        }
        if inside.is_empty() {
            continue;
        }
        stats.accepted += 1;
        for (&i, f) in inside.iter().zip(flows) {
            out.flow[i] = f;
            out.foreground[i] = true;
            out.score[i] = label.score;
            out.track_id[i] = label.track_id;
        }
    }
    (out, stats)
}
