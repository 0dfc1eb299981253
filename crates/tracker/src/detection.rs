//! The tracker's input and output records, in KITTI camera coordinates.

use cmflow_geometry::{CameraBox, Transform3, Vec3};
use cmflow_vod::ObjectClass;

/// One 3D detection: a KITTI camera-frame box (bottom-centre location, `rotation_y` about
/// the camera's y axis, which points down), its class and a confidence score. The score may
/// be any real number (an unnormalised logit is fine); the tracker only passes it through.
#[derive(Clone, Debug, PartialEq)]
pub struct Detection {
    pub class: ObjectClass,
    pub camera_box: CameraBox,
    pub score: f64,
}

impl Detection {
    /// True when every number is finite and no size is negative; anything else would poison
    /// the Kalman filter, so readers drop such detections and count them.
    pub fn is_valid(&self) -> bool {
        let b = &self.camera_box;
        let finite = [b.h, b.w, b.l, b.rotation_y, self.score]
            .iter()
            .chain(b.location.iter())
            .all(|v| v.is_finite());
        finite && b.h >= 0.0 && b.w >= 0.0 && b.l >= 0.0
    }
}

/// One confirmed track in one frame: the filtered box (in the frame's camera coordinates),
/// its persistent id, class and the score of the detection that updated it.
#[derive(Clone, Debug, PartialEq)]
pub struct TrackedBox {
    pub id: u64,
    pub class: ObjectClass,
    pub camera_box: CameraBox,
    pub score: f64,
    /// Estimated displacement per frame of the bottom centre, in the frame's camera
    /// coordinates (world motion only when poses were given).
    pub velocity: Vec3,
}

/// Wraps an angle into (−π, π].
pub fn wrap_angle(angle: f64) -> f64 {
    use std::f64::consts::{PI, TAU};
    let mut a = angle.rem_euclid(TAU); // [0, 2π)
    if a > PI {
        a -= TAU;
    }
    a
}

/// The unit heading (the box's length axis) of a KITTI `rotation_y` in camera coordinates:
/// KITTI rotates the box's x axis by `R_y(ry)`, which maps (1, 0, 0) to (cos ry, 0, −sin ry).
pub(crate) fn heading_of(rotation_y: f64) -> Vec3 {
    let (s, c) = rotation_y.sin_cos();
    Vec3::new(c, 0.0, -s)
}

/// The `rotation_y` of a camera-frame direction (its projection on the x–z ground plane).
pub(crate) fn rotation_y_of(heading: &Vec3) -> f64 {
    (-heading.z).atan2(heading.x)
}

/// The same box expressed in another camera-like frame (`target_from_source`). The box is
/// kept upright about the target's y axis: a small tilt between the frames (road pitch)
/// only moves the location, which is what tracking in a world frame needs.
pub fn transform_camera_box(b: &CameraBox, target_from_source: &Transform3) -> CameraBox {
    let heading = target_from_source.apply_vector(&heading_of(b.rotation_y));
    CameraBox {
        location: target_from_source.apply(&b.location),
        rotation_y: wrap_angle(rotation_y_of(&heading)),
        ..*b
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::f64::consts::PI;

    #[test]
    fn wrap_angle_lands_in_half_open_interval() {
        assert_eq!(wrap_angle(PI), PI);
        assert!((wrap_angle(-PI) - PI).abs() < 1e-12);
        assert!((wrap_angle(3.0 * PI / 2.0) + PI / 2.0).abs() < 1e-12);
        assert!((wrap_angle(-7.0) - (-7.0 + 2.0 * PI)).abs() < 1e-12);
    }

    #[test]
    fn heading_round_trips_and_transform_rotates_yaw() {
        for ry in [-3.0, -1.0, 0.0, 0.5, 3.1] {
            assert!((rotation_y_of(&heading_of(ry)) - ry).abs() < 1e-12);
        }
        // A rotation of the frame by +0.3 rad about camera y turns rotation_y by +0.3.
        let (s, c) = 0.3f64.sin_cos();
        let rot_y = cmflow_geometry::Mat3::new(c, 0.0, s, 0.0, 1.0, 0.0, -s, 0.0, c);
        let t = Transform3::from_parts(rot_y, Vec3::new(1.0, 0.0, 2.0)).unwrap();
        let b = CameraBox {
            h: 1.5,
            w: 1.8,
            l: 4.0,
            location: Vec3::new(0.0, 1.0, 10.0),
            rotation_y: 0.2,
        };
        let moved = transform_camera_box(&b, &t);
        assert!((moved.rotation_y - 0.5).abs() < 1e-12);
        assert!((moved.location - t.apply(&b.location)).norm() < 1e-12);
        let back = transform_camera_box(&moved, &t.inverse());
        assert!((back.rotation_y - b.rotation_y).abs() < 1e-12);
        assert!((back.location - b.location).norm() < 1e-12);
    }
}
