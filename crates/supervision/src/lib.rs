//! Per-point labels for radar frame pairs.
//!
//! - the box flow of SPEC §1.4 (points inside a tracked box follow the box's rigid motion),
//!   for the ground-truth flow and motion mask of §1.5 and for the train split's LiDAR
//!   foreground pseudo labels (S^fg, F^fg);
//! - the pseudo motion labels of §3.6: radial-velocity S^v (odometer), LiDAR S^l, fused S;
//! - the LiDAR cue ([`lidar`]): object tracks per clip from precomputed tracks, external
//!   detections, or cmflow's detector + tracker, and their agreement with annotations;
//! - stationary-track freezing ([`freeze_stationary_tracks`]): parked objects keep one
//!   world-fixed box, so detector jitter does not make them look moving;
//! - the Doppler check ([`doppler_check`]): a box whose motion the radar's radial velocities
//!   reject (a parked car's drifting box) takes the rigid flow;
//! - the camera cue ([`camera`]): optical flow at each radar point's pixel (§1.7, §3.5).

mod box_flow;
pub mod camera;
mod compat;
mod doppler;
mod flow_class;
mod ground_truth;
pub mod lidar;
mod motion_labels;
mod moving;
mod stationary;
pub mod tracking_quality;

pub use box_flow::{BoxFlow, BoxFlowStats, FrameBoxes, MAX_BOX_FLOW_M, box_flow};
pub use cmflow_geometry::rigid_flow;
pub use compat::Compat;
pub use doppler::{DopplerCheckParams, doppler_check};
pub use flow_class::FlowClass;
pub use ground_truth::{GroundTruth, ground_truth};
pub use motion_labels::{
    MotionLabelParams, MotionLabels, doppler_velocity_static, ego_radial_velocity, fuse_with_lidar, lidar_moving,
    motion_labels, radial_velocity_static,
};
pub use moving::{MOVING_THRESHOLD_M, moves_beyond_rigid};
pub use stationary::{StationaryTrackParams, freeze_stationary_tracks};

#[cfg(test)]
mod test_support {
    use cmflow_geometry::{Transform3, Vec3, rot_z};

    /// radar2_from_radar1 of an ego that drives 0.5 m forward in 0.1 s (5 m/s) and yaws slightly.
    pub fn ego() -> Transform3 {
        Transform3::from_parts(rot_z(0.01), Vec3::new(0.5, 0.0, 0.0))
            .unwrap()
            .inverse()
    }
}
