//! What a method predicts for one frame pair, and the rigid flow of a transform: shared by the
//! per-frame scoring (`frame`) and the baselines (`baseline`), which therefore do not depend on
//! each other.

use cmflow_samples::Sample;

/// A method's output for one frame, owned (what a baseline or a network returns).
#[derive(Clone, Debug, PartialEq)]
pub struct Prediction {
    pub flow: Vec<[f32; 3]>,
    /// `true` = static.
    pub pred_static: Option<Vec<bool>>,
    /// Frame-1 → frame-2, row-major 4×4.
    pub transform: Option<[f32; 16]>,
}

/// The x y z columns of a sample's pc1 (what [`crate::FrameInput::points`] holds).
pub fn sample_points(sample: &Sample) -> Vec<[f32; 3]> {
    cmflow_samples::cloud_xyz(&sample.pc1)
}

/// [`cmflow_geometry::rigid_flow`] for `f32` points and a row-major `f32` transform (frame 1 →
/// frame 2), computed in `f64`. A transform that is not an invertible affine map (NaN, a
/// singular or non-affine matrix, as a broken prediction may give) yields NaN flows, which the
/// evaluation rejects.
pub fn rigid_flow_f32(points: &[[f32; 3]], t: &[f32; 16]) -> Vec<[f32; 3]> {
    let Ok(t) = cmflow_geometry::Transform3::from_row_major_f32(t) else {
        return vec![[f32::NAN; 3]; points.len()];
    };
    let pts: Vec<cmflow_geometry::Vec3> = points
        .iter()
        .map(|p| cmflow_geometry::Vec3::new(f64::from(p[0]), f64::from(p[1]), f64::from(p[2])))
        .collect();
    cmflow_geometry::rigid_flow(&pts, &t)
        .iter()
        .map(|f| [f.x as f32, f.y as f32, f.z as f32])
        .collect()
}
