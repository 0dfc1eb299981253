//! Ground-truth scene flow and motion mask from annotated boxes (SPEC §1.5).

use cmflow_geometry::{Transform3, Vec3, rigid_flow};

use crate::{BoxFlow, moves_beyond_rigid};

/// Ground truth of one frame pair, per frame-1 point.
#[derive(Clone, Debug, PartialEq)]
pub struct GroundTruth {
    /// `p + flow` is the point's position at frame 2, in frame-2 radar coordinates.
    pub flow: Vec<Vec3>,
    /// True for static points (background and non-moving foreground).
    pub is_static: Vec<bool>,
}

impl GroundTruth {
    /// Number of moving points.
    pub fn moving(&self) -> usize {
        self.is_static.iter().filter(|s| !**s).count()
    }
}

/// A foreground point is moving when its box flow differs from the rigid flow by more than
/// `moving_threshold` metres ([`crate::MOVING_THRESHOLD_M`] by default, the rule of
/// [`moves_beyond_rigid`]); moving points take the box flow, all others the rigid flow.
pub fn ground_truth(
    points: &[Vec3],
    radar2_from_radar1: &Transform3,
    boxes: &BoxFlow,
    moving_threshold: f64,
) -> GroundTruth {
    let rigid = rigid_flow(points, radar2_from_radar1);
    let mut flow = Vec::with_capacity(points.len());
    let mut is_static = Vec::with_capacity(points.len());
    for (i, f_r) in rigid.into_iter().enumerate() {
        let moving = boxes.foreground[i] && moves_beyond_rigid(&boxes.flow[i], &f_r, moving_threshold);
        flow.push(if moving { boxes.flow[i] } else { f_r });
        is_static.push(!moving);
    }
    GroundTruth { flow, is_static }
}
