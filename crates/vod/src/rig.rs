//! The real View-of-Delft sensor rig (SPEC §7.4): camera intrinsics, image size and the radar
//! and LiDAR extrinsics, as numbers. Used by the simulator and by test fixtures; a real log
//! always brings its own calib files.

use cmflow_geometry::{Calibration, Mat3, Transform3};
use nalgebra::Matrix3x4;

/// VoD camera image size, `(width, height)`.
pub const IMAGE_SIZE: (u32, u32) = (1936, 1216);

/// `P2` of the VoD camera (fx = fy = 1495.468642, cx = 961.272442, cy = 624.89592).
pub fn camera_projection() -> Matrix3x4<f64> {
    Matrix3x4::new(
        1495.468642,
        0.0,
        961.272442,
        0.0,
        0.0,
        1495.468642,
        624.89592,
        0.0,
        0.0,
        0.0,
        1.0,
        0.0,
    )
}

fn calibration(tr_velo_to_cam: [f64; 12]) -> Calibration {
    Calibration {
        p2: camera_projection(),
        r0_rect: Mat3::identity(),
        camera_from_sensor: Transform3::from_row_major_3x4(&tr_velo_to_cam)
            .unwrap_or_else(|_| unreachable!("the VoD extrinsics are invertible")),
    }
}

/// The radar calibration (`radar/training/calib/*.txt`).
pub fn radar_calibration() -> Calibration {
    calibration([
        -0.013857,
        -0.9997468,
        0.01772762,
        0.05283124,
        0.10934269,
        -0.01913807,
        -0.99381983,
        0.98100483,
        0.99390751,
        -0.01183297,
        0.1095802,
        1.44445002,
    ])
}

/// The LiDAR calibration (`lidar/training/calib/*.txt`).
pub fn lidar_calibration() -> Calibration {
    calibration([
        -0.0079802, -0.9998541, 0.0151049, 0.151, 0.118497, -0.0159445, -0.9928264, -0.461, 0.9929224, -0.0061331,
        0.1186069, -0.915,
    ])
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn constants_match_the_shipped_calibration_files() {
        let dir = crate::shared_or_skip!().join("data/vod-cmflow");
        assert_eq!(
            crate::read_calib(&dir.join("vod_radar_calib.txt")).unwrap(),
            radar_calibration()
        );
        assert_eq!(
            crate::read_calib(&dir.join("vod_lidar_calib.txt")).unwrap(),
            lidar_calibration()
        );
    }
}
