//! Recorded (RTK-GNSS/INS) poses: the true vehicle pose with a slow random-walk drift and a
//! small white noise. Position errors are applied in the world frame (GNSS), attitude errors
//! about the vehicle (INS), so that frame-to-frame relative poses stay accurate to millimetres
//! and thousandths of a degree, as a good RTK/INS delivers.

use cmflow_geometry::{Mat3, Transform3, Vec3};
use rand::Rng;

use crate::config::PoseNoiseConfig;
use crate::rng::RngExt;

fn small_rotation(roll: f64, pitch: f64, yaw: f64) -> Mat3 {
    nalgebra::Rotation3::from_euler_angles(roll, pitch, yaw).into_inner()
}

/// The recorded `world_from_lidar` for each true one.
pub fn recorded_poses(cfg: &PoseNoiseConfig, truth: &[Transform3], rng: &mut impl Rng) -> Vec<Transform3> {
    let mut drift_pos = Vec3::zeros();
    let mut drift_att = Vec3::zeros();
    let att_noise = cfg.attitude_noise_deg.to_radians();
    let att_drift = cfg.attitude_drift_deg.to_radians();
    truth
        .iter()
        .map(|t| {
            // Height is the best-constrained GNSS axis for a car on a road: half the noise.
            drift_pos += Vec3::new(
                rng.gauss(cfg.position_drift_m),
                rng.gauss(cfg.position_drift_m),
                rng.gauss(cfg.position_drift_m * 0.5),
            );
            drift_att += Vec3::new(rng.gauss(att_drift), rng.gauss(att_drift), rng.gauss(att_drift));
            let pos = drift_pos
                + Vec3::new(
                    rng.gauss(cfg.position_noise_m),
                    rng.gauss(cfg.position_noise_m),
                    rng.gauss(cfg.position_noise_m * 0.5),
                );
            let att = drift_att + Vec3::new(rng.gauss(att_noise), rng.gauss(att_noise), rng.gauss(att_noise));
            let gnss = Transform3::from_parts(Mat3::identity(), pos).unwrap_or_else(|_| Transform3::identity());
            let ins = Transform3::from_parts(small_rotation(att.x, att.y, att.z), Vec3::zeros())
                .unwrap_or_else(|_| Transform3::identity());
            gnss.compose(t).compose(&ins)
        })
        .collect()
}

/// Fixed `map_from_odom` and `utm_from_odom` of the simulated log (Delft lies in UTM zone
/// 31U near E 594 km, N 5763 km), so the map and UTM poses are well-formed and distinct.
pub fn map_and_utm_from_odom() -> (Transform3, Transform3) {
    let map = Transform3::from_parts(cmflow_geometry::rot_z(0.35), Vec3::new(-312.5, 148.25, 0.0))
        .unwrap_or_else(|_| Transform3::identity());
    let utm = Transform3::from_parts(cmflow_geometry::rot_z(1.2), Vec3::new(594_120.0, 5_763_450.0, 42.0))
        .unwrap_or_else(|_| Transform3::identity());
    (map, utm)
}
