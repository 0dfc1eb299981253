//! KITTI-style calibration of one sensor: `P2`, `R0_rect` and `Tr_velo_to_cam`.

use nalgebra::{Matrix3x4, Vector4};

use crate::{Mat3, Transform3, Vec3};

/// A pixel position (u right, v down), in pixels, continuous.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Pixel {
    pub u: f64,
    pub v: f64,
}

impl Pixel {
    /// The official code's integer pixel: `round()` of each coordinate (numpy rounds half
    /// to even; exact halves do not occur for real projections).
    pub fn rounded(&self) -> (i64, i64) {
        (self.u.round_ties_even() as i64, self.v.round_ties_even() as i64)
    }

    /// The FoV test of the official preprocessing on the rounded pixel: `0 < u ≤ W` and
    /// `0 < v ≤ H` (1-based, inclusive of the far edge).
    pub fn in_image_rounded(&self, width: u32, height: u32) -> bool {
        let (u, v) = self.rounded();
        u > 0 && u <= i64::from(width) && v > 0 && v <= i64::from(height)
    }
}

/// Calibration of one sensor (radar or LiDAR) relative to the left colour camera, as in a
/// KITTI calib file. `rect_from_sensor = R0_rect · Tr_velo_to_cam` maps sensor coordinates
/// into the rectified camera frame in which labels are given; in VoD `R0_rect = I`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Calibration {
    /// The 3×4 projection matrix of camera 2.
    pub p2: Matrix3x4<f64>,
    /// The rectifying rotation.
    pub r0_rect: Mat3,
    /// `Tr_velo_to_cam`: sensor → (unrectified) camera.
    pub camera_from_sensor: Transform3,
}

impl Calibration {
    /// A pinhole camera at the sensor's origin looking along its x axis (sensor x forward,
    /// y left, z up; camera x right, y down, z forward), focal length `focal` pixels, principal
    /// point `(cx, cy)`, no rectification.
    pub fn forward_pinhole(focal: f64, cx: f64, cy: f64) -> Self {
        let camera_from_sensor = Mat3::new(0.0, -1.0, 0.0, 0.0, 0.0, -1.0, 1.0, 0.0, 0.0);
        Self {
            p2: Matrix3x4::new(focal, 0.0, cx, 0.0, 0.0, focal, cy, 0.0, 0.0, 0.0, 1.0, 0.0),
            r0_rect: Mat3::identity(),
            // A rotation: always invertible.
            camera_from_sensor: Transform3::from_parts(camera_from_sensor, Vec3::zeros())
                .unwrap_or_else(|_| Transform3::identity()),
        }
    }

    /// Sensor → rectified camera (the frame of KITTI/VoD labels).
    pub fn rect_from_sensor(&self) -> Transform3 {
        let r0 = Transform3::from_parts(self.r0_rect, Vec3::zeros()).unwrap_or_else(|_| Transform3::identity());
        r0.compose(&self.camera_from_sensor)
    }

    /// Rectified camera → sensor.
    pub fn sensor_from_rect(&self) -> Transform3 {
        self.rect_from_sensor().inverse()
    }

    /// Projects a sensor-frame point into the image. Returns `None` behind the camera
    /// (non-positive depth), where a pinhole projection is meaningless; the official code
    /// has no depth check, which makes no difference for a forward-looking radar.
    pub fn project(&self, p_sensor: &Vec3) -> Option<Pixel> {
        let q = self.rect_from_sensor().apply(p_sensor);
        self.project_rect(&q)
    }

    /// Projects a point given in rectified camera coordinates.
    pub fn project_rect(&self, q: &Vec3) -> Option<Pixel> {
        let h = self.p2 * Vector4::new(q.x, q.y, q.z, 1.0);
        if h.z.is_nan() || h.z <= 0.0 {
            return None;
        }
        let pixel = Pixel {
            u: h.x / h.z,
            v: h.y / h.z,
        };
        (pixel.u.is_finite() && pixel.v.is_finite()).then_some(pixel)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A camera looking along the sensor's x axis (x forward, y left, z up): 1000 px focal
    /// length, principal point (960, 600). The real VoD calibration is tested in `cmflow-vod`.
    fn forward_camera() -> Calibration {
        Calibration {
            p2: Matrix3x4::new(1000.0, 0.0, 960.0, 0.0, 0.0, 1000.0, 600.0, 0.0, 0.0, 0.0, 1.0, 0.0),
            r0_rect: Mat3::identity(),
            camera_from_sensor: Transform3::from_parts(
                Mat3::new(0.0, -1.0, 0.0, 0.0, 0.0, -1.0, 1.0, 0.0, 0.0),
                Vec3::new(0.0, 0.5, 0.0),
            )
            .unwrap(),
        }
    }

    #[test]
    fn projection_follows_the_pinhole_model() {
        // Camera coordinates of (10, 1, 2): x = −1, y = −2 + 0.5, z = 10.
        let px = forward_camera().project(&Vec3::new(10.0, 1.0, 2.0)).unwrap();
        assert!((px.u - (960.0 - 100.0)).abs() < 1e-9, "u = {}", px.u);
        assert!((px.v - (600.0 - 150.0)).abs() < 1e-9, "v = {}", px.v);
        assert!(px.in_image_rounded(1936, 1216));
    }

    #[test]
    fn behind_camera_is_none() {
        assert!(forward_camera().project(&Vec3::new(-10.0, 0.0, 0.0)).is_none());
    }

    #[test]
    fn fov_bounds_are_one_based_inclusive() {
        let edge = Pixel { u: 1936.2, v: 1.4 };
        assert!(edge.in_image_rounded(1936, 1216));
        assert!(!Pixel { u: 1936.6, v: 5.0 }.in_image_rounded(1936, 1216));
        assert!(!Pixel { u: 0.4, v: 5.0 }.in_image_rounded(1936, 1216));
    }
}
