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

/// SPEC §1.4's sanity gate: a box whose in-box flow reaches this length (m) in any point is
/// skipped (the default of `max_flow`).
pub const MAX_BOX_FLOW_M: f64 = 3.0;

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
    /// The index of the point's box among frame 1's labels (`None` for background): which
    /// label it was, even where track ids repeat.
    pub label: Vec<Option<usize>>,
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
    /// Frame-1 boxes whose track id is shared with another box of the same frame: matching by
    /// id is then ambiguous (the first match is used, as the official code does). Labels
    /// without real track ids (VoD's plain release puts 0/1 there) show up here.
    pub duplicate_ids: usize,
    /// Accepted boxes whose motion the radar's radial velocities rejected (they took the rigid
    /// flow; see [`crate::doppler_check`]).
    pub doppler_overruled: usize,
}

impl std::ops::AddAssign for BoxFlowStats {
    fn add_assign(&mut self, o: Self) {
        self.boxes += o.boxes;
        self.unmatched += o.unmatched;
        self.gated += o.gated;
        self.accepted += o.accepted;
        self.duplicate_ids += o.duplicate_ids;
        self.doppler_overruled += o.doppler_overruled;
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
        label: vec![None; n],
    };
    let mut stats = BoxFlowStats {
        boxes: frame1.labels.len(),
        duplicate_ids: frame1
            .labels
            .iter()
            .filter(|a| frame1.labels.iter().filter(|b| b.track_id == a.track_id).count() > 1)
            .count(),
        ..Default::default()
    };
    for (label_index, label) in frame1.labels.iter().enumerate() {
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
        let flows: Vec<Vec3> = inside.iter().map(|&i| motion.apply(&points[i]) - points[i]).collect();
        // NaN flows fail the gate too.
        if flows.iter().any(|f| f.norm().is_nan() || f.norm() >= max_flow) {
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
            out.label[i] = Some(label_index);
        }
    }
    (out, stats)
}

#[cfg(test)]
mod tests {
    use super::*;
    use cmflow_vod::ObjectClass;

    /// A label whose camera frame equals the radar frame (identity transforms): location is the
    /// bottom centre, rotation_y = −π/2 means yaw 0.
    fn label(track_id: i64, x: f64, y: f64) -> ObjectLabel {
        ObjectLabel {
            class: ObjectClass::Car,
            track_id,
            truncated: 0.0,
            occluded: 0.0,
            alpha: 0.0,
            bbox: [0.0; 4],
            h: 2.0,
            w: 2.0,
            l: 2.0,
            location: [x, y, 0.0],
            rotation_y: -std::f64::consts::FRAC_PI_2,
            score: 0.7,
        }
    }

    fn frame(labels: &[ObjectLabel]) -> FrameBoxes<'_> {
        FrameBoxes {
            labels,
            radar_from_camera: Transform3::identity(),
            radar_from_lidar_rotation: Mat3::identity(),
        }
    }

    #[test]
    fn translation_gate_and_matching() {
        let points = [
            Vec3::new(10.0, 0.0, 1.0),
            Vec3::new(20.0, 0.0, 1.0),
            Vec3::new(30.0, 0.0, 1.0),
            Vec3::new(50.0, 0.0, 1.0),
        ];
        let l1 = [label(1, 10.0, 0.0), label(2, 20.0, 0.0), label(3, 30.0, 0.0)];
        // Track 1 moves 0.5 m, track 2 jumps 4 m (gated), track 3 vanishes.
        let l2 = [label(2, 24.0, 0.0), label(1, 10.5, 0.0)];
        let (flow, stats) = box_flow(&points, &frame(&l1), &frame(&l2), BoxCentre::BottomCentre, 3.0);
        assert_eq!(
            stats,
            BoxFlowStats {
                boxes: 3,
                unmatched: 1,
                gated: 1,
                accepted: 1,
                duplicate_ids: 0,
                doppler_overruled: 0,
            }
        );
        assert!((flow.flow[0] - Vec3::new(0.5, 0.0, 0.0)).norm() < 1e-12);
        assert_eq!(flow.foreground, [true, false, false, false]);
        assert_eq!(flow.score[0], 0.7);
        assert_eq!(flow.track_id, [1, -1, -1, -1]);
    }

    #[test]
    fn overlapping_boxes_last_wins_and_duplicates_are_counted() {
        let points = [Vec3::new(10.0, 0.0, 1.0)];
        let l1 = [label(1, 10.0, 0.0), label(2, 10.2, 0.0), label(2, 40.0, 0.0)];
        let l2 = [label(1, 10.5, 0.0), label(2, 10.0, 0.0)];
        let (flow, stats) = box_flow(&points, &frame(&l1), &frame(&l2), BoxCentre::BottomCentre, 3.0);
        assert_eq!(flow.track_id[0], 2);
        assert!((flow.flow[0] - Vec3::new(-0.2, 0.0, 0.0)).norm() < 1e-12);
        assert_eq!(stats.duplicate_ids, 2);
    }
}
