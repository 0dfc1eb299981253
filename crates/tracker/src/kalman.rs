//! A linear Kalman filter with AB3DMOT's constant-velocity model.
//!
//! State (10): `[x y z yaw l w h vx vy vz]`, where velocities are per frame (AB3DMOT uses
//! `dt = 1` frame); measurement (7): `[x y z yaw l w h]`. The sizes and yaw follow a random
//! walk; only the location moves with the velocity.

use nalgebra::{SMatrix, SVector};
use serde::{Deserialize, Serialize};

use crate::detection::wrap_angle;

/// The filter state `[x y z yaw l w h vx vy vz]`.
pub type State = SVector<f64, 10>;
/// A measurement `[x y z yaw l w h]`.
pub type Measurement = SVector<f64, 7>;
type Mat10 = SMatrix<f64, 10, 10>;
type Mat7 = SMatrix<f64, 7, 7>;
type Mat7x10 = SMatrix<f64, 7, 10>;

/// Index of yaw in state and measurement.
pub const YAW: usize = 3;

/// Diagonal noise settings. The defaults are AB3DMOT's (v1, KITTI): `P0 = 10·I` with the
/// velocity block `10·1000` (a new track's velocity is unknown), `Q = I` with the velocity
/// block `0.01`, `R = I`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct KalmanConfig {
    /// Initial variance of location, yaw and size.
    pub initial_pose_variance: f64,
    /// Initial variance of the velocities.
    pub initial_velocity_variance: f64,
    /// Process noise of location, yaw and size, per frame.
    pub process_pose_variance: f64,
    /// Process noise of the velocities, per frame.
    pub process_velocity_variance: f64,
    /// Measurement noise of every measured component.
    pub measurement_variance: f64,
}

impl Default for KalmanConfig {
    fn default() -> Self {
        Self {
            initial_pose_variance: 10.0,
            initial_velocity_variance: 10_000.0,
            process_pose_variance: 1.0,
            process_velocity_variance: 0.01,
            measurement_variance: 1.0,
        }
    }
}

/// The constant-velocity filter of one track.
#[derive(Clone, Debug, PartialEq)]
pub struct ConstantVelocityKalman {
    /// State mean.
    pub x: State,
    /// State covariance.
    pub p: Mat10,
}

/// `x_{k+1} = F x_k`: location += velocity.
fn transition() -> Mat10 {
    let mut f = Mat10::identity();
    for axis in 0..3 {
        f[(axis, axis + 7)] = 1.0;
    }
    f
}

/// `z = H x`: the first seven state components are measured.
fn observation() -> Mat7x10 {
    Mat7x10::identity()
}

impl ConstantVelocityKalman {
    /// Starts a filter at a measurement with zero velocity.
    pub fn new(z: &Measurement, config: &KalmanConfig) -> Self {
        let mut x = State::zeros();
        x.fixed_rows_mut::<7>(0).copy_from(z);
        x[YAW] = wrap_angle(x[YAW]);
        let mut p = Mat10::identity() * config.initial_pose_variance;
        for i in 7..10 {
            p[(i, i)] = config.initial_velocity_variance;
        }
        Self { x, p }
    }

    fn process_noise(config: &KalmanConfig) -> Mat10 {
        let mut q = Mat10::identity() * config.process_pose_variance;
        for i in 7..10 {
            q[(i, i)] = config.process_velocity_variance;
        }
        q
    }

    /// Predicts one frame ahead: `x = F x`, `P = F P Fᵀ + Q`.
    pub fn predict(&mut self, config: &KalmanConfig) {
        let f = transition();
        self.x = f * self.x;
        self.x[YAW] = wrap_angle(self.x[YAW]);
        self.p = f * self.p * f.transpose() + Self::process_noise(config);
    }

    /// Corrects with a measurement. The yaw residual is wrapped into (−π, π] so a yaw near
    /// ±π does not look like a 2π jump; flipping a measurement by π is the tracker's job.
    /// The covariance uses the Joseph form, which stays symmetric and positive definite.
    pub fn update(&mut self, z: &Measurement, config: &KalmanConfig) {
        let h = observation();
        let mut residual = z - h * self.x;
        residual[YAW] = wrap_angle(residual[YAW]);
        let r = Mat7::identity() * config.measurement_variance;
        let s = h * self.p * h.transpose() + r;
        // S is symmetric positive definite for positive noise; fall back to a general inverse
        // (and to skipping the update) rather than panicking on degenerate settings.
        let s_inv = match s.cholesky() {
            Some(chol) => chol.inverse(),
            None => match s.try_inverse() {
                Some(inv) => inv,
                None => {
                    tracing::warn!("singular innovation covariance; measurement ignored");
                    return;
                }
            },
        };
        let gain = self.p * h.transpose() * s_inv;
        self.x += gain * residual;
        self.x[YAW] = wrap_angle(self.x[YAW]);
        let i_kh = Mat10::identity() - gain * h;
        self.p = i_kh * self.p * i_kh.transpose() + gain * r * gain.transpose();
    }

    /// The measured part of the state, `[x y z yaw l w h]`.
    pub fn measurement(&self) -> Measurement {
        self.x.fixed_rows::<7>(0).into_owned()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn z(values: [f64; 7]) -> Measurement {
        Measurement::from_column_slice(&values)
    }

    #[test]
    fn predict_and_update_match_hand_computation() {
        let config = KalmanConfig::default();
        let mut kf = ConstantVelocityKalman::new(&z([1.0, 2.0, 3.0, 0.5, 4.0, 1.8, 1.5]), &config);
        kf.predict(&config);
        // Zero velocity: the mean stays. Per axis, F P Fᵀ + Q with P = diag(10, 10000):
        // [[10 + 10000 + 1, 10000], [10000, 10000 + 0.01]]; yaw and sizes: 10 + 1.
        assert_eq!(kf.x[0], 1.0);
        assert!((kf.p[(0, 0)] - 10_011.0).abs() < 1e-9);
        assert!((kf.p[(0, 7)] - 10_000.0).abs() < 1e-9);
        assert!((kf.p[(7, 7)] - 10_000.01).abs() < 1e-9);
        assert!((kf.p[(3, 3)] - 11.0).abs() < 1e-12);

        // Measure x one metre further, everything else unchanged.
        kf.update(&z([2.0, 2.0, 3.0, 0.5, 4.0, 1.8, 1.5]), &config);
        // S = 10011 + 1; gain on x = 10011/10012, on vx = 10000/10012.
        let s = 10_012.0;
        assert!((kf.x[0] - (1.0 + 10_011.0 / s)).abs() < 1e-9);
        assert!((kf.x[7] - 10_000.0 / s).abs() < 1e-9);
        assert!((kf.x[1] - 2.0).abs() < 1e-12 && kf.x[8].abs() < 1e-12);
        // Posterior variance of x: P − K P = 10011 − 10011²/10012 = 10011/10012.
        assert!((kf.p[(0, 0)] - 10_011.0 / s).abs() < 1e-6);
        // Yaw variance: 11 · 1 / 12.
        assert!((kf.p[(3, 3)] - 11.0 / 12.0).abs() < 1e-9);
    }

    #[test]
    fn constant_velocity_is_learned() {
        let config = KalmanConfig::default();
        let mut kf = ConstantVelocityKalman::new(&z([0.0, 0.0, 0.0, 0.0, 4.0, 2.0, 1.5]), &config);
        for k in 1..=20 {
            kf.predict(&config);
            kf.update(&z([0.5 * k as f64, 0.0, 0.0, 0.0, 4.0, 2.0, 1.5]), &config);
        }
        assert!((kf.x[7] - 0.5).abs() < 0.01, "vx = {}", kf.x[7]);
        kf.predict(&config);
        assert!((kf.x[0] - 10.5).abs() < 0.05);
    }

    #[test]
    fn yaw_residual_is_wrapped() {
        let config = KalmanConfig::default();
        let mut kf = ConstantVelocityKalman::new(&z([0.0, 0.0, 0.0, 3.1, 4.0, 2.0, 1.5]), &config);
        kf.predict(&config);
        // −3.1 is 0.083 rad away from 3.1 across ±π, not 6.2 rad.
        kf.update(&z([0.0, 0.0, 0.0, -3.1, 4.0, 2.0, 1.5]), &config);
        let yaw = kf.x[YAW];
        assert!(yaw.abs() > 3.1 && yaw.abs() <= std::f64::consts::PI, "{yaw}");
    }
}
