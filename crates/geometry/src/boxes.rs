//! Oriented 3D boxes, and the conversion of KITTI/VoD camera-frame labels into a sensor frame.

use crate::{Mat3, Transform3, TransformError, Vec3, rot_z};

/// Where the label's location sits on the box (SPEC §9 item 2, §11).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
pub enum BoxCentre {
    /// The KITTI/VoD convention: the location is the bottom centre, so the box centre is
    /// `h/2` above it along the box's own vertical axis (cmflow's default, `compat = "fixed"`).
    #[default]
    BottomCentre,
    /// The official CMFlow code's reading: the location is taken as the box centre.
    LocationIsCentre,
}

/// A box as a KITTI/VoD label gives it: dimensions `h w l`, location `x y z` in the
/// (rectified) camera frame and `rotation_y`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct CameraBox {
    pub h: f64,
    pub w: f64,
    pub l: f64,
    pub location: Vec3,
    pub rotation_y: f64,
}

/// An oriented box: centre, axes (columns of `rotation`, i.e. `sensor_from_box`) and full
/// extents along those axes (`l` along x, `w` along y, `h` along z).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct OrientedBox {
    pub centre: Vec3,
    pub rotation: Mat3,
    pub extent: Vec3,
}

impl OrientedBox {
    /// Converts a camera-frame label into the sensor frame exactly as SPEC §1.4:
    /// centre `sensor_from_camera · location`, rotation `R_sensor_lidar · Rz(−(rot + π/2))`,
    /// extent `(l, w, h)`; with [`BoxCentre::BottomCentre`] the centre is then raised by
    /// `h/2` along the box's z axis (LiDAR up).
    pub fn from_camera_label(
        label: &CameraBox,
        sensor_from_camera: &Transform3,
        sensor_from_lidar_rotation: &Mat3,
        centre: BoxCentre,
    ) -> Self {
        let rotation = sensor_from_lidar_rotation * rot_z(-(label.rotation_y + std::f64::consts::FRAC_PI_2));
        let mut c = sensor_from_camera.apply(&label.location);
        if centre == BoxCentre::BottomCentre {
            c += rotation.column(2) * (label.h / 2.0);
        }
        Self {
            centre: c,
            rotation,
            extent: Vec3::new(label.l, label.w, label.h),
        }
    }

    /// The inverse of [`Self::from_camera_label`] with [`BoxCentre::BottomCentre`], for boxes
    /// whose rotation is `R_sensor_lidar · Rz(ψ)` (upright in the LiDAR frame): the KITTI label
    /// (bottom-centre location in camera coordinates, `rotation_y = −ψ − π/2`) that converts
    /// back to this box. Returns `None` when `sensor_from_lidar_rotation` is singular.
    pub fn to_camera_label(
        &self,
        camera_from_sensor: &Transform3,
        sensor_from_lidar_rotation: &Mat3,
    ) -> Option<CameraBox> {
        let in_lidar = sensor_from_lidar_rotation.try_inverse()? * self.rotation;
        let yaw = in_lidar[(1, 0)].atan2(in_lidar[(0, 0)]);
        let bottom = self.centre - self.rotation.column(2) * (self.extent.z / 2.0);
        Some(CameraBox {
            h: self.extent.z,
            w: self.extent.y,
            l: self.extent.x,
            location: camera_from_sensor.apply(&bottom),
            rotation_y: -yaw - std::f64::consts::FRAC_PI_2,
        })
    }

    /// Inclusive point-in-box test: `|(p − c)·axis_k| ≤ extent_k / 2` for every axis.
    pub fn contains(&self, p: &Vec3) -> bool {
        let d = p - self.centre;
        (0..3).all(|k| d.dot(&self.rotation.column(k)).abs() <= self.extent[k] / 2.0)
    }

    /// The box pose `[R | c]` (`sensor_from_box`).
    pub fn pose(&self) -> Result<Transform3, TransformError> {
        Transform3::from_parts(self.rotation, self.centre)
    }

    /// The eight corners, in the sensor frame.
    pub fn corners(&self) -> [Vec3; 8] {
        let half = self.extent / 2.0;
        let mut out = [Vec3::zeros(); 8];
        for (i, corner) in out.iter_mut().enumerate() {
            let sign = |bit: usize| if i & (1 << bit) == 0 { -1.0 } else { 1.0 };
            let local = Vec3::new(sign(0) * half.x, sign(1) * half.y, sign(2) * half.z);
            *corner = self.centre + self.rotation * local;
        }
        out
    }

    /// The same box seen from another frame: `target_from_self · box`.
    pub fn transformed(&self, target_from_source: &Transform3) -> Self {
        Self {
            centre: target_from_source.apply(&self.centre),
            rotation: target_from_source.rotation() * self.rotation,
            extent: self.extent,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn label(rot: f64) -> CameraBox {
        CameraBox {
            h: 2.0,
            w: 1.0,
            l: 4.0,
            location: Vec3::new(0.0, 1.0, 10.0),
            rotation_y: rot,
        }
    }

    /// Camera axes (x right, y down, z forward) expressed in a sensor frame whose axes are
    /// x forward, y left, z up.
    fn sensor_from_camera() -> Transform3 {
        Transform3::from_parts(Mat3::new(0.0, 0.0, 1.0, -1.0, 0.0, 0.0, 0.0, -1.0, 0.0), Vec3::zeros()).unwrap()
    }

    #[test]
    fn bottom_centre_is_raised_by_half_height() {
        let fixed = OrientedBox::from_camera_label(
            &label(0.0),
            &sensor_from_camera(),
            &Mat3::identity(),
            BoxCentre::BottomCentre,
        );
        let official = OrientedBox::from_camera_label(
            &label(0.0),
            &sensor_from_camera(),
            &Mat3::identity(),
            BoxCentre::LocationIsCentre,
        );
        // Camera (0, 1, 10) is 10 m ahead, 1 m below: sensor (10, 0, −1).
        assert!((official.centre - Vec3::new(10.0, 0.0, -1.0)).norm() < 1e-12);
        assert!((fixed.centre - Vec3::new(10.0, 0.0, 0.0)).norm() < 1e-12);
        assert!(fixed.contains(&Vec3::new(10.0, 0.0, 0.9)));
        assert!(!official.contains(&Vec3::new(10.0, 0.0, 0.9)));
    }

    #[test]
    fn heading_follows_kitti_rotation_y() {
        // rotation_y = −π/2: yaw_lidar = 0, so the length runs along sensor x.
        let b = OrientedBox::from_camera_label(
            &label(-std::f64::consts::FRAC_PI_2),
            &sensor_from_camera(),
            &Mat3::identity(),
            BoxCentre::BottomCentre,
        );
        assert!(b.contains(&Vec3::new(11.9, 0.0, 0.0)));
        assert!(!b.contains(&Vec3::new(10.0, 1.9, 0.0)));
        // rotation_y = 0: yaw −π/2, the length runs along sensor y.
        let b = OrientedBox::from_camera_label(
            &label(0.0),
            &sensor_from_camera(),
            &Mat3::identity(),
            BoxCentre::BottomCentre,
        );
        assert!(b.contains(&Vec3::new(10.0, 1.9, 0.0)));
        assert!(!b.contains(&Vec3::new(11.9, 0.0, 0.0)));
    }

    #[test]
    fn camera_label_round_trip() {
        let tilt = nalgebra::Rotation3::from_euler_angles(0.01, -0.02, 0.005).into_inner();
        let sensor_from_camera = sensor_from_camera();
        let b = OrientedBox {
            centre: Vec3::new(12.0, -3.0, 0.2),
            rotation: tilt * rot_z(0.8),
            extent: Vec3::new(4.2, 1.8, 1.5),
        };
        let label = b.to_camera_label(&sensor_from_camera.inverse(), &tilt).unwrap();
        let back = OrientedBox::from_camera_label(&label, &sensor_from_camera, &tilt, BoxCentre::BottomCentre);
        assert!((back.centre - b.centre).norm() < 1e-12);
        assert!((back.rotation - b.rotation).abs().max() < 1e-12);
        assert_eq!(back.extent, b.extent);
    }

    #[test]
    fn contains_is_inclusive_and_corners_are_inside() {
        let b = OrientedBox {
            centre: Vec3::new(1.0, 2.0, 3.0),
            rotation: rot_z(0.7),
            extent: Vec3::new(4.0, 2.0, 1.0),
        };
        for c in b.corners() {
            let nudged = b.centre + (c - b.centre) * (1.0 - 1e-9);
            assert!(b.contains(&nudged));
            let outside = b.centre + (c - b.centre) * 1.01;
            assert!(!b.contains(&outside));
        }
        let moved = b.transformed(&Transform3::from_parts(rot_z(0.2), Vec3::new(1.0, 0.0, 0.0)).unwrap());
        let p = b.centre + b.rotation * Vec3::new(1.9, 0.9, 0.4);
        let t = Transform3::from_parts(rot_z(0.2), Vec3::new(1.0, 0.0, 0.0)).unwrap();
        assert!(moved.contains(&t.apply(&p)));
    }
}
