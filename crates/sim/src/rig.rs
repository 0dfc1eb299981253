//! The sensor rig: View-of-Delft's real calibration (SPEC §7.4) and where the sensors sit
//! on the ego vehicle.
//!
//! The vehicle frame is the LiDAR frame: x forward, y left, z up, level with the ground
//! (the ego pose is `world_from_lidar`, a yaw about the vertical plus a position at
//! [`LIDAR_HEIGHT_M`] above the ground). The camera and the radar hang off it through the
//! calibration matrices exactly as VoD ships them, so every transform that `prepare` builds
//! from the written calib files and poses reproduces the simulator's own geometry.

use cmflow_geometry::{Calibration, Mat3, Transform3, Vec3};

/// VoD's full image size (width, height).
pub const VOD_IMAGE_SIZE: (u32, u32) = cmflow_vod::rig::IMAGE_SIZE;
/// Height of the LiDAR origin above the ground, metres. With the calibration this puts the
/// camera at 1.40 m and the radar (behind the front bumper) at 0.60 m.
pub const LIDAR_HEIGHT_M: f64 = 1.75;

/// Image size for a scale factor relative to VoD's 1936 × 1216 (at least 8 × 8).
pub fn scaled_image_size(scale: f64) -> (u32, u32) {
    let w = (f64::from(VOD_IMAGE_SIZE.0) * scale).round().max(8.0) as u32;
    let h = (f64::from(VOD_IMAGE_SIZE.1) * scale).round().max(8.0) as u32;
    (w, h)
}

/// The rig at one image resolution.
#[derive(Clone, Debug)]
pub struct Rig {
    /// The radar calib file's content (P2 scaled to the image).
    pub radar_calib: Calibration,
    /// The LiDAR calib file's content (same P2).
    pub lidar_calib: Calibration,
    pub image_width: u32,
    pub image_height: u32,
    pub lidar_from_camera: Transform3,
    pub camera_from_radar: Transform3,
    pub lidar_from_radar: Transform3,
    /// The rotation part of `radar_from_lidar`, as `prepare` forms it from the two calib
    /// files (`OrientedBox::from_camera_label`'s `sensor_from_lidar_rotation`).
    pub radar_from_lidar_rotation: Mat3,
    /// Inverse intrinsics, for casting a ray through a pixel.
    pub fx: f64,
    pub fy: f64,
    pub cx: f64,
    pub cy: f64,
}

impl Rig {
    /// The VoD rig with the image scaled by `scale`: fx and cx scale with the width ratio,
    /// fy and cy with the height ratio (pixel centres at integer coordinates).
    pub fn vod(scale: f64) -> Result<Self, crate::SimError> {
        let (w, h) = scaled_image_size(scale);
        let sx = f64::from(w) / f64::from(VOD_IMAGE_SIZE.0);
        let sy = f64::from(h) / f64::from(VOD_IMAGE_SIZE.1);
        let mut p2 = cmflow_vod::rig::camera_projection();
        for c in 0..4 {
            p2[(0, c)] *= sx;
            p2[(1, c)] *= sy;
        }
        let camera_from_radar = cmflow_vod::rig::radar_calibration().camera_from_sensor;
        let camera_from_lidar = cmflow_vod::rig::lidar_calibration().camera_from_sensor;
        let radar_calib = Calibration {
            p2,
            r0_rect: Mat3::identity(),
            camera_from_sensor: camera_from_radar,
        };
        let lidar_calib = Calibration {
            p2,
            r0_rect: Mat3::identity(),
            camera_from_sensor: camera_from_lidar,
        };
        let lidar_from_camera = camera_from_lidar.inverse();
        let lidar_from_radar = lidar_from_camera.compose(&camera_from_radar);
        let radar_from_lidar_rotation = radar_calib
            .sensor_from_rect()
            .compose(&lidar_calib.rect_from_sensor())
            .rotation();
        Ok(Self {
            radar_calib,
            lidar_calib,
            image_width: w,
            image_height: h,
            lidar_from_camera,
            camera_from_radar,
            lidar_from_radar,
            radar_from_lidar_rotation,
            fx: p2[(0, 0)],
            fy: p2[(1, 1)],
            cx: p2[(0, 2)],
            cy: p2[(1, 2)],
        })
    }

    /// `world_from_lidar` for a vehicle at ground position `(x, y)` heading `yaw`.
    pub fn world_from_lidar(x: f64, y: f64, yaw: f64) -> Transform3 {
        Transform3::from_parts(cmflow_geometry::rot_z(yaw), Vec3::new(x, y, LIDAR_HEIGHT_M))
            .unwrap_or_else(|_| Transform3::identity())
    }

    pub fn world_from_camera(&self, world_from_lidar: &Transform3) -> Transform3 {
        world_from_lidar.compose(&self.lidar_from_camera)
    }

    pub fn world_from_radar(&self, world_from_lidar: &Transform3) -> Transform3 {
        world_from_lidar.compose(&self.lidar_from_radar)
    }

    /// Camera-frame direction of the ray through pixel `(u, v)` (not normalised).
    pub fn pixel_ray(&self, u: f64, v: f64) -> Vec3 {
        Vec3::new((u - self.cx) / self.fx, (v - self.cy) / self.fy, 1.0)
    }

    /// Projects a camera-frame point; `None` behind the camera.
    pub fn project_camera(&self, q: &Vec3) -> Option<(f64, f64)> {
        (q.z > 1e-6).then(|| (self.fx * q.x / q.z + self.cx, self.fy * q.y / q.z + self.cy))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn constants_match_the_shared_vod_calibration_files() {
        let dir = cmflow_vod::shared_or_skip!().join("data/vod-cmflow");
        let rig = Rig::vod(1.0).unwrap();
        for (file, calib) in [
            ("vod_radar_calib.txt", &rig.radar_calib),
            ("vod_lidar_calib.txt", &rig.lidar_calib),
        ] {
            let read = cmflow_vod::read_calib(&dir.join(file)).unwrap();
            assert_eq!(read.p2, calib.p2, "{file}");
            assert_eq!(read.r0_rect, calib.r0_rect, "{file}");
            assert_eq!(
                read.camera_from_sensor.to_row_major(),
                calib.camera_from_sensor.to_row_major(),
                "{file}"
            );
        }
    }

    #[test]
    fn sensor_heights_and_scaled_intrinsics() {
        let rig = Rig::vod(1.0).unwrap();
        let pose = Rig::world_from_lidar(0.0, 0.0, 0.0);
        let cam = rig.world_from_camera(&pose).translation();
        let radar = rig.world_from_radar(&pose).translation();
        assert!((cam.z - 1.40).abs() < 0.02 && (cam.x - 0.96).abs() < 0.02, "{cam}");
        assert!((radar.z - 0.60).abs() < 0.02 && (radar.x - 2.5).abs() < 0.02, "{radar}");
        // The same 3D point lands on the same relative image position at any scale.
        let q = Vec3::new(1.0, 0.5, 10.0);
        let full = rig.project_camera(&q).unwrap();
        let small = Rig::vod(0.25).unwrap();
        let (w, h) = (small.image_width, small.image_height);
        assert_eq!((w, h), (484, 304));
        let s = small.project_camera(&q).unwrap();
        assert!((s.0 / f64::from(w) - full.0 / 1936.0).abs() < 1e-9);
        assert!((s.1 / f64::from(h) - full.1 / 1216.0).abs() < 1e-9);
        // The calib's projection agrees with the rig's.
        let p = small.radar_calib.project(&Vec3::new(10.0, 0.0, 0.0)).unwrap();
        let c = small.camera_from_radar.apply(&Vec3::new(10.0, 0.0, 0.0));
        let r = small.project_camera(&c).unwrap();
        assert!((p.u - r.0).abs() < 1e-9 && (p.v - r.1).abs() < 1e-9);
    }
}
