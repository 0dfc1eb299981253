//! The ego vehicle: a speed profile along its lane of the route.

use cmflow_geometry::{Transform3, Vec3};
use rand::Rng;

use crate::config::EgoConfig;
use crate::motion::{DriveStyle, SpeedProfile};
use crate::rig::Rig;
use crate::route::Route;

/// The ego's drive through one clip.
#[derive(Clone, Debug)]
pub struct Ego {
    pub profile: SpeedProfile,
    /// Arc length at time 0.
    pub s_start: f64,
    /// Lateral offset of its lane.
    pub lane: f64,
}

impl Ego {
    pub fn generate(cfg: &EgoConfig, s_start: f64, duration: f64, rng: &mut impl Rng) -> Self {
        let style = DriveStyle {
            speed_range: cfg.cruise_speed_range,
            cruise_duration_range: cfg.cruise_duration_range_s,
            stop_probability: cfg.stop_probability,
            stop_duration_range: cfg.stop_duration_range_s,
            acceleration: cfg.acceleration,
        };
        Self {
            profile: SpeedProfile::random(&style, duration, rng),
            s_start,
            lane: cfg.lane_offset_m,
        }
    }

    /// Arc length of the ego at time `t`.
    pub fn s(&self, t: f64) -> f64 {
        self.s_start + self.profile.distance(t)
    }

    /// The true vehicle (LiDAR) pose at time `t`.
    pub fn world_from_lidar(&self, route: &Route, t: f64) -> Transform3 {
        let p = route.offset(self.s(t), self.lane);
        Rig::world_from_lidar(p.x, p.y, p.heading)
    }

    /// Velocity of a point rigidly attached to the vehicle (given in LiDAR coordinates), by
    /// a central difference of the exact trajectory.
    pub fn point_velocity(&self, route: &Route, t: f64, p_lidar: &Vec3) -> Vec3 {
        const H: f64 = 1e-3;
        let a = self.world_from_lidar(route, t - H).apply(p_lidar);
        let b = self.world_from_lidar(route, t + H).apply(p_lidar);
        (b - a) / (2.0 * H)
    }
}
