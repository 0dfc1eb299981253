//! The moving rule of SPEC §1.5, written once: a point moves when its flow differs from the
//! rigid flow of the ego motion by more than [`MOVING_THRESHOLD_M`]. Ground truth, the LiDAR
//! pseudo label S^l, the simulator's truth, the tracking-quality report and the radar
//! statistics all call [`moves_beyond_rigid`].

use cmflow_geometry::Vec3;

/// Non-rigid displacement per frame pair beyond which a point moves: 0.05 m, i.e. 0.5 m/s at
/// 10 Hz (SPEC §1.5; the official code's S^l uses the same number, §9 item 14).
pub const MOVING_THRESHOLD_M: f64 = 0.05;

/// True when `flow` differs from `rigid_flow` (the flow the ego motion alone gives the same
/// point) by more than `threshold` metres. NaN flows never move.
pub fn moves_beyond_rigid(flow: &Vec3, rigid_flow: &Vec3, threshold: f64) -> bool {
    (flow - rigid_flow).norm() > threshold
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_threshold_is_strict_and_nan_never_moves() {
        let rigid = Vec3::new(0.5, 0.0, 0.0);
        assert!(!moves_beyond_rigid(&Vec3::new(0.5, 0.05, 0.0), &rigid, 0.05 + 1e-12));
        assert!(moves_beyond_rigid(
            &Vec3::new(0.5, 0.0501, 0.0),
            &rigid,
            MOVING_THRESHOLD_M
        ));
        assert!(!moves_beyond_rigid(
            &Vec3::new(0.54, 0.0, 0.0),
            &rigid,
            MOVING_THRESHOLD_M
        ));
        assert!(!moves_beyond_rigid(
            &Vec3::new(f64::NAN, 0.0, 0.0),
            &rigid,
            MOVING_THRESHOLD_M
        ));
    }
}
