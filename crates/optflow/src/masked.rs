//! A flow field with a validity mask: what the flow-file readers return (its own module, so
//! the `.flo` and KITTI PNG readers do not depend on each other).

use cmflow_vod::FlowField;

/// Middlebury's convention: components at or above this magnitude mean "unknown".
const MIDDLEBURY_UNKNOWN: f32 = 1e9;

/// A flow field with a per-pixel validity mask (`valid[y·width + x]`).
#[derive(Clone, Debug, PartialEq)]
pub struct MaskedFlow {
    pub flow: FlowField,
    pub valid: Vec<bool>,
}

impl MaskedFlow {
    /// Every finite pixel below Middlebury's "unknown" magnitude is valid.
    pub fn from_flow(flow: FlowField) -> Self {
        let valid = flow
            .data
            .chunks_exact(2)
            .map(|uv| uv.iter().all(|c| c.is_finite() && c.abs() < MIDDLEBURY_UNKNOWN))
            .collect();
        Self { flow, valid }
    }
}
