//! KITTI/VoD box annotations from the true object poses.
//!
//! The label of an object is its true box: location = bottom centre in camera coordinates,
//! `rotation_y = −yaw_lidar − π/2` with `yaw_lidar` the heading about the LiDAR's z axis.
//! Because the vehicle frame *is* the LiDAR frame (level), `OrientedBox::from_camera_label`
//! with the radar calibration reproduces the true box in radar coordinates exactly, through
//! the real (slightly non-orthogonal) extrinsics.

use cmflow_geometry::{OrientedBox, Transform3, Vec3};
use cmflow_vod::ObjectLabel;

use crate::agents::{Agent, AgentClass};
use crate::rig::Rig;
use crate::scene::wrap;

/// An annotated box: the object's body grown by the label margin, standing on the ground.
#[derive(Clone, Debug)]
pub struct AnnotatedBox {
    pub track_id: i64,
    pub class: AgentClass,
    /// `(l, w, h)`.
    pub size: Vec3,
    /// Object frame: origin at the bottom centre, x forward, z up.
    pub world_from_object: Transform3,
}

impl AnnotatedBox {
    pub fn new(agent: &Agent, world_from_object: Transform3, margin: f64) -> Self {
        Self {
            track_id: agent.track_id,
            class: agent.class,
            size: Vec3::new(
                agent.size.x + 2.0 * margin,
                agent.size.y + 2.0 * margin,
                agent.size.z + margin,
            ),
            world_from_object,
        }
    }

    /// The box in a sensor frame (`sensor_from_world`): the exact truth the labels encode.
    pub fn in_sensor(&self, sensor_from_world: &Transform3) -> OrientedBox {
        let centre = self.world_from_object.apply(&Vec3::new(0.0, 0.0, self.size.z / 2.0));
        OrientedBox {
            centre: sensor_from_world.apply(&centre),
            rotation: sensor_from_world.rotation() * self.world_from_object.rotation(),
            extent: self.size,
        }
    }

    /// Heading about the LiDAR z axis for an ego at `world_from_lidar` (a pure yaw).
    pub fn yaw_lidar(&self, world_from_lidar: &Transform3) -> f64 {
        let r = self.world_from_object.rotation();
        let e = world_from_lidar.rotation();
        wrap(r[(1, 0)].atan2(r[(0, 0)]) - e[(1, 0)].atan2(e[(0, 0)]))
    }

    /// The label line for this frame, or `None` when the object is beyond `max_distance`
    /// from the camera or entirely outside the image.
    pub fn to_label(&self, rig: &Rig, world_from_lidar: &Transform3, max_distance: f64) -> Option<ObjectLabel> {
        let camera_from_world = rig.world_from_camera(world_from_lidar).inverse();
        let bottom = camera_from_world.apply(&self.world_from_object.apply(&Vec3::zeros()));
        if (bottom.x * bottom.x + bottom.z * bottom.z).sqrt() > max_distance || bottom.z <= 0.0 {
            return None;
        }
        let (w, h) = (f64::from(rig.image_width), f64::from(rig.image_height));
        let (mut u0, mut v0, mut u1, mut v1) = (f64::INFINITY, f64::INFINITY, f64::NEG_INFINITY, f64::NEG_INFINITY);
        let mut visible = false;
        for i in 0..8 {
            let local = Vec3::new(
                if i & 1 == 0 { -0.5 } else { 0.5 } * self.size.x,
                if i & 2 == 0 { -0.5 } else { 0.5 } * self.size.y,
                if i & 4 == 0 { 0.0 } else { 1.0 } * self.size.z,
            );
            let q = camera_from_world.apply(&self.world_from_object.apply(&local));
            if let Some((u, v)) = rig.project_camera(&q).filter(|_| q.z > 0.1) {
                visible |= u >= 0.0 && u < w && v >= 0.0 && v < h;
                u0 = u0.min(u);
                v0 = v0.min(v);
                u1 = u1.max(u);
                v1 = v1.max(v);
            }
        }
        if !visible {
            return None;
        }
        let yaw = self.yaw_lidar(world_from_lidar);
        let rotation_y = wrap(-yaw - std::f64::consts::FRAC_PI_2);
        let alpha = wrap(rotation_y - bottom.x.atan2(bottom.z));
        Some(ObjectLabel {
            class: self.class.object_class(),
            track_id: self.track_id,
            truncated: 0.0,
            occluded: 0.0,
            alpha,
            bbox: [
                u0.clamp(0.0, w - 1.0),
                v0.clamp(0.0, h - 1.0),
                u1.clamp(0.0, w - 1.0),
                v1.clamp(0.0, h - 1.0),
            ],
            h: self.size.z,
            w: self.size.y,
            l: self.size.x,
            location: [bottom.x, bottom.y, bottom.z],
            rotation_y,
            score: 1.0,
        })
    }
}

/// A label converted back into a radar-frame box exactly as `prepare` does.
#[cfg(test)]
pub fn label_box_in_radar(label: &ObjectLabel, rig: &Rig) -> OrientedBox {
    OrientedBox::from_camera_label(
        &label.camera_box(),
        &rig.radar_calib.sensor_from_rect(),
        &rig.radar_from_lidar_rotation,
        cmflow_geometry::BoxCentre::BottomCentre,
    )
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::agents::{Agent, AgentClass, GroundPose, Motion};
    use cmflow_vod::{LabelColumns, read_labels, write_labels};

    #[test]
    fn written_labels_reproduce_the_true_radar_box() {
        let rig = Rig::vod(0.5).unwrap();
        let dir = tempfile::tempdir().unwrap();
        for (i, (ego_yaw, obj_yaw, x, y)) in [
            (0.3, 1.1, 18.0, 3.0),
            (-2.0, 2.9, 9.0, -4.0),
            (1.0, -0.4, 30.0, 12.0),
            (3.1, -3.1, 14.0, -1.0),
        ]
        .into_iter()
        .enumerate()
        {
            let world_from_lidar = Rig::world_from_lidar(100.0, -40.0, ego_yaw);
            // Place the object ahead of the ego, in ego coordinates.
            let p = world_from_lidar.apply(&Vec3::new(x, y, 0.0));
            let agent = Agent {
                track_id: 42 + i as i64,
                class: AgentClass::Car,
                size: Vec3::new(4.3, 1.8, 1.5),
                tint: 0,
                motion: Motion::Static {
                    x: p.x,
                    y: p.y,
                    yaw: obj_yaw,
                },
            };
            let pose = GroundPose {
                x: p.x,
                y: p.y,
                yaw: obj_yaw,
            }
            .transform();
            let truth_box = AnnotatedBox::new(&agent, pose, 0.1);
            let label = truth_box.to_label(&rig, &world_from_lidar, 50.0).unwrap();
            let path = dir.path().join(format!("{i}.txt"));
            write_labels(&path, &[label], LabelColumns::TrackingGt).unwrap();
            let back = read_labels(&path).unwrap();
            assert_eq!(back[0].track_id, 42 + i as i64);
            let from_label = label_box_in_radar(&back[0], &rig);
            let radar_from_world = rig.world_from_radar(&world_from_lidar).inverse();
            let truth = truth_box.in_sensor(&radar_from_world);
            assert!((from_label.centre - truth.centre).norm() < 1e-6, "case {i}");
            assert!((from_label.rotation - truth.rotation).abs().max() < 1e-6, "case {i}");
            assert!((from_label.extent - truth.extent).norm() < 1e-12);
            let a = from_label.pose().unwrap().to_row_major();
            let b = truth.pose().unwrap().to_row_major();
            assert!(a.iter().zip(b).all(|(x, y)| (x - y).abs() < 1e-6));
        }
    }

    #[test]
    fn far_and_behind_objects_are_not_labelled() {
        let rig = Rig::vod(0.5).unwrap();
        let ego = Rig::world_from_lidar(0.0, 0.0, 0.0);
        let agent = Agent {
            track_id: 1,
            class: AgentClass::Pedestrian,
            size: Vec3::new(0.5, 0.5, 1.7),
            tint: 0,
            motion: Motion::Static {
                x: 0.0,
                y: 0.0,
                yaw: 0.0,
            },
        };
        let at = |x: f64, y: f64| {
            AnnotatedBox::new(&agent, GroundPose { x, y, yaw: 0.0 }.transform(), 0.0).to_label(&rig, &ego, 50.0)
        };
        assert!(at(20.0, 0.0).is_some());
        assert!(at(60.0, 0.0).is_none());
        assert!(at(-10.0, 0.0).is_none());
        assert!(at(5.0, 20.0).is_none());
    }
}
