//! Hand-made VoD layouts for tests and benchmarks: frames with known ego poses, known boxes and
//! radar points, written with the real VoD rig calibration through the `vod` writers.

use std::collections::BTreeMap;
use std::path::Path;

use cmflow_geometry::{Mat3, OrientedBox, Transform3, Vec3, rot_z};
use cmflow_vod::{
    ClipRange, ClipSet, FrameId, FramePoses, LabelColumns, ObjectClass, ObjectLabel, RadarPoint, VodError, VodLayout,
    rig, write_calib, write_jpeg, write_labels, write_pose, write_radar_bin,
};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// One labelled object in one frame, its box in that frame's radar coordinates.
#[derive(Clone, Debug)]
pub struct FixtureObject {
    pub track_id: i64,
    pub class: ObjectClass,
    pub bbox: OrientedBox,
}

/// One frame of a fixture.
#[derive(Clone, Debug)]
pub struct FixtureFrame {
    pub frame: FrameId,
    pub odom_from_radar: Transform3,
    pub points: Vec<RadarPoint>,
    pub objects: Vec<FixtureObject>,
}

/// Radar → LiDAR rotation of the VoD rig (box yaw is about the LiDAR z axis).
pub fn radar_from_lidar_rotation() -> Mat3 {
    (rig::radar_calibration().camera_from_sensor.inverse() * rig::lidar_calibration().camera_from_sensor).rotation()
}

/// A turn about the LiDAR's vertical axis, in radar coordinates. Labels can only express boxes
/// upright in the LiDAR frame, so fixture motions turn about this axis.
pub fn lidar_yaw(angle: f64) -> Mat3 {
    let r = radar_from_lidar_rotation();
    r * rot_z(angle) * r.try_inverse().unwrap_or_else(Mat3::identity)
}

/// An upright box (in the LiDAR sense) at `centre` with heading `yaw` and size `l w h`.
pub fn upright_box(centre: Vec3, yaw: f64, size: Vec3) -> OrientedBox {
    OrientedBox {
        centre,
        rotation: radar_from_lidar_rotation() * rot_z(yaw),
        extent: size,
    }
}

/// A radar point at `p` with the given radial velocity.
pub fn radar_point(p: Vec3, v_r: f32) -> RadarPoint {
    RadarPoint {
        x: p.x as f32,
        y: p.y as f32,
        z: p.z as f32,
        rcs: 5.0,
        v_r,
        v_r_compensated: 0.0,
        time: 0.0,
    }
}

/// Writes the frames as a VoD layout (radar scans, both calibs, poses, labels with track ids
/// and, when `images`, a plain JPEG of VoD size per frame).
pub fn write_layout(root: &Path, frames: &[FixtureFrame], images: bool) -> Result<(), VodError> {
    let layout = VodLayout::new(root);
    let radar = rig::radar_calibration();
    let lidar = rig::lidar_calibration();
    let camera_from_radar = radar.camera_from_sensor;
    let r_rl = radar_from_lidar_rotation();
    let (w, h) = rig::IMAGE_SIZE;
    let gray = vec![128u8; (w * h * 3) as usize];
    for f in frames {
        write_radar_bin(&layout.radar_scan(f.frame), &f.points)?;
        write_calib(&layout.radar_calib(f.frame), &radar)?;
        write_calib(&layout.lidar_calib(f.frame), &lidar)?;
        write_pose(
            &layout.pose(f.frame),
            &FramePoses {
                odom_from_camera: f.odom_from_radar * camera_from_radar.inverse(),
                map_from_camera: None,
                utm_from_camera: None,
            },
        )?;
        let labels: Vec<ObjectLabel> = f
            .objects
            .iter()
            .filter_map(|o| {
                let cam = o.bbox.to_camera_label(&camera_from_radar, &r_rl)?;
                Some(ObjectLabel {
                    class: o.class.clone(),
                    track_id: o.track_id,
                    truncated: 0.0,
                    occluded: 0.0,
                    alpha: 0.0,
                    bbox: [0.0; 4],
                    h: cam.h,
                    w: cam.w,
                    l: cam.l,
                    location: cam.location.into(),
                    rotation_y: cam.rotation_y,
                    score: 1.0,
                })
            })
            .collect();
        write_labels(&layout.label(f.frame), &labels, LabelColumns::TrackingGt)?;
        if images {
            write_jpeg(&layout.image(f.frame), w, h, &gray, 50)?;
        }
    }
    Ok(())
}

/// A split file with one clip per split, from consecutive frame ranges.
pub fn split_file(root: &Path, clips: &[(&str, FrameId, FrameId, &str)]) -> Result<ClipSet, String> {
    let mut ranges = BTreeMap::new();
    let (mut train, mut val, mut test) = (Vec::new(), Vec::new(), Vec::new());
    for &(name, first, last, split) in clips {
        ranges.insert(name.to_owned(), ClipRange { first, last });
        match split {
            "train" => train.push(name.to_owned()),
            "val" => val.push(name.to_owned()),
            _ => test.push(name.to_owned()),
        }
    }
    let set = ClipSet::new(ranges, train, val, test)?;
    set.write(&root.join("splits.toml")).map_err(|e| e.to_string())?;
    Ok(set)
}

/// A drive: `frames` frames from `first`, the ego moving forward at 4 m/s with a slight turn,
/// `objects` cars moving at various speeds (some parked), `points` radar returns per frame
/// (a quarter on objects, the rest on static background in the camera view).
pub fn drive(first: FrameId, frames: usize, objects: usize, points: usize, seed: u64) -> Vec<FixtureFrame> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let dt = 0.1;
    let background: Vec<Vec3> = (0..points * 4)
        .map(|_| {
            let x: f64 = rng.random_range(3.0..80.0);
            let y: f64 = rng.random_range(-0.5..0.5) * x;
            Vec3::new(x, y, rng.random_range(-1.5..2.5))
        })
        .collect();
    let cars: Vec<(Vec3, f64, Vec3)> = (0..objects)
        .map(|k| {
            let x: f64 = rng.random_range(8.0..40.0);
            let start = Vec3::new(x, rng.random_range(-0.3..0.3) * x, -0.5);
            let speed = if k % 3 == 0 { 0.0 } else { rng.random_range(1.0..10.0) };
            (start, rng.random_range(-3.1..3.1), Vec3::new(speed, 0.0, 0.0))
        })
        .collect();
    (0..frames)
        .map(|i| {
            let t = i as f64 * dt;
            let ego = Transform3::from_parts(lidar_yaw(0.02 * t), Vec3::new(4.0 * t, 0.1 * t * t, 0.0))
                .unwrap_or_else(|_| Transform3::identity());
            let radar_from_odom = ego.inverse();
            let mut pts: Vec<RadarPoint> = Vec::with_capacity(points);
            let mut objs = Vec::new();
            for (k, (start, yaw, vel)) in cars.iter().enumerate() {
                let heading = rot_z(*yaw);
                let centre_odom = start + heading * vel * t;
                let centre = radar_from_odom.apply(&centre_odom);
                let bbox = upright_box(centre, yaw - 0.02 * t, Vec3::new(4.0, 1.8, 1.5));
                for j in 0..(points / 4 / objects.max(1)) {
                    let local = Vec3::new(
                        ((j * 7 % 11) as f64 / 11.0 - 0.5) * 3.6,
                        ((j * 5 % 7) as f64 / 7.0 - 0.5) * 1.6,
                        ((j * 3 % 5) as f64 / 5.0 - 0.5) * 1.3,
                    );
                    pts.push(radar_point(bbox.centre + bbox.rotation * local, 0.0));
                }
                objs.push(FixtureObject {
                    track_id: k as i64 + 1,
                    class: ObjectClass::Car,
                    bbox,
                });
            }
            let offset = i * points % background.len();
            for j in 0..points.saturating_sub(pts.len()) {
                let p = background[(offset + j) % background.len()];
                pts.push(radar_point(radar_from_odom.apply(&p), -4.0));
            }
            FixtureFrame {
                frame: first + i as FrameId,
                odom_from_radar: ego,
                points: pts,
                objects: objs,
            }
        })
        .collect()
}
