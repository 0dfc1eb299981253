//! Geometry shared by every cmflow crate: rigid transforms, KITTI-style calibration and
//! projection, oriented 3D boxes, closed-form weighted Kabsch, nearest neighbours and the radar's
//! ego velocity from its Doppler.
//!
//! Conventions (see DESIGN.md): metres and radians; a transform named `a_from_b` maps
//! coordinates in frame `b` into frame `a`; 3-vectors and 4×4 transforms use nalgebra's
//! fixed-size types.

mod boxes;
mod calib;
mod doppler;
mod kabsch;
mod neighbors;
mod transform;

pub use boxes::{BoxCentre, CameraBox, OrientedBox};
pub use calib::{Calibration, Pixel};
pub use doppler::{
    DopplerEgoMotion, DopplerError, DopplerFitConfig, EgoVelocity, VelocityPrior, YawObservation, YawRateModel,
    doppler_ego_motion, ego_motion_for_yaw, ego_motion_from_velocities, fit_ego_velocity, fit_ego_velocity_near,
    fit_yaw_rate_model, recorded_yaw_rate, static_radial_velocity,
};
pub use kabsch::{KabschError, weighted_kabsch};
pub use neighbors::{Neighbor, NeighborError, PointIndex};
pub use transform::{Transform3, TransformError, rigid_flow};

/// 3-vector of `f64`, the point type of all geometry code.
pub type Vec3 = nalgebra::Vector3<f64>;
/// 3×3 matrix of `f64`.
pub type Mat3 = nalgebra::Matrix3<f64>;
/// 4×4 matrix of `f64`.
pub type Mat4 = nalgebra::Matrix4<f64>;

/// Elementary rotation by `angle` about the z axis.
pub fn rot_z(angle: f64) -> Mat3 {
    let (s, c) = angle.sin_cos();
    Mat3::new(c, -s, 0.0, s, c, 0.0, 0.0, 0.0, 1.0)
}
