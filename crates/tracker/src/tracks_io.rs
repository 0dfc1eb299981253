//! Writing (and reading back) tracks: one KITTI-tracking file per sequence, and per-frame
//! files in CMFlow's `label_track_pre` layout (17 columns, SPEC §7.7) that
//! `cmflow prepare --tracks DIR` reads. All writes are atomic.

use std::collections::BTreeMap;
use std::fmt::Write as _;
use std::path::Path;

use cmflow_geometry::{Calibration, CameraBox, Vec3};
use cmflow_vod::{FrameId, LabelColumns, ObjectClass, ObjectLabel, frame_name, write_atomic, write_labels};

use crate::detection::{TrackedBox, wrap_angle};
use crate::error::{Result, TrackerError};
use crate::iou::bev_corners;

/// Image size in pixels, for clipping projected 2D boxes.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct ImageSize {
    pub width: u32,
    pub height: u32,
}

/// The VoD camera image (SPEC §7.4).
pub const VOD_IMAGE_SIZE: ImageSize = ImageSize {
    width: 1936,
    height: 1216,
};

/// KITTI's observation angle: `alpha = rotation_y − atan2(x, z)`, wrapped to (−π, π].
pub fn alpha_of(b: &CameraBox) -> f64 {
    wrap_angle(b.rotation_y - b.location.x.atan2(b.location.z))
}

/// The 2D image box `[left, top, right, bottom]` of a camera-frame 3D box: the bounds of its
/// eight projected corners (with `P2`; the box is already in rectified camera coordinates),
/// clipped to the image. `None` when a corner is behind the camera (the bounds of a
/// projection through the camera plane are meaningless) or the box misses the image.
pub fn project_box_2d(b: &CameraBox, calib: &Calibration, image: ImageSize) -> Option<[f64; 4]> {
    let mut bounds = [f64::INFINITY, f64::INFINITY, f64::NEG_INFINITY, f64::NEG_INFINITY];
    for [x, z] in bev_corners(b) {
        for y in [b.location.y, b.location.y - b.h] {
            let px = calib.project_rect(&Vec3::new(x, y, z))?;
            bounds[0] = bounds[0].min(px.u);
            bounds[1] = bounds[1].min(px.v);
            bounds[2] = bounds[2].max(px.u);
            bounds[3] = bounds[3].max(px.v);
        }
    }
    let (max_u, max_v) = (f64::from(image.width) - 1.0, f64::from(image.height) - 1.0);
    let clipped = [
        bounds[0].clamp(0.0, max_u),
        bounds[1].clamp(0.0, max_v),
        bounds[2].clamp(0.0, max_u),
        bounds[3].clamp(0.0, max_v),
    ];
    (clipped[0] < clipped[2] && clipped[1] < clipped[3]).then_some(clipped)
}

fn bbox_or_unknown(b: &CameraBox, calib: Option<&Calibration>, image: ImageSize) -> [f64; 4] {
    calib.and_then(|c| project_box_2d(b, c, image)).unwrap_or([-1.0; 4])
}

/// A tracked box as a 17-column AB3DMOT label (`truncated` and `occluded` −1, as AB3DMOT
/// writes them).
pub fn tracked_to_label(t: &TrackedBox, calib: Option<&Calibration>, image: ImageSize) -> ObjectLabel {
    let b = &t.camera_box;
    ObjectLabel {
        class: t.class.clone(),
        track_id: i64::try_from(t.id).unwrap_or(i64::MAX),
        truncated: -1.0,
        occluded: -1.0,
        alpha: alpha_of(b),
        bbox: bbox_or_unknown(b, calib, image),
        h: b.h,
        w: b.w,
        l: b.l,
        location: [b.location.x, b.location.y, b.location.z],
        rotation_y: b.rotation_y,
        score: t.score,
    }
}

/// Writes one KITTI-tracking file for a sequence, one line per tracked box:
/// `frame track_id class -1 -1 alpha x1 y1 x2 y2 h w l x y z rotation_y score`. The 2D box
/// is the projected 3D box when `calib` is given, else −1s.
pub fn write_kitti_tracking(
    path: &Path,
    frames: &[(FrameId, Vec<TrackedBox>)],
    calib: Option<&Calibration>,
    image: ImageSize,
) -> Result<()> {
    let mut text = String::new();
    for (frame, tracks) in frames {
        for t in tracks {
            let b = &t.camera_box;
            let [x1, y1, x2, y2] = bbox_or_unknown(b, calib, image);
            // `{}` prints the shortest decimal that reads back to the same f64.
            let _ = writeln!(
                text,
                "{frame} {} {} -1 -1 {} {x1} {y1} {x2} {y2} {} {} {} {} {} {} {} {}",
                t.id,
                t.class.name(),
                alpha_of(b),
                b.h,
                b.w,
                b.l,
                b.location.x,
                b.location.y,
                b.location.z,
                b.rotation_y,
                t.score
            );
        }
    }
    Ok(write_atomic(path, text.as_bytes())?)
}

/// Reads a KITTI-tracking file (18 columns as written by [`write_kitti_tracking`], or 17
/// without a score, which then counts as 1). Velocities are not stored and read as zero.
pub fn read_kitti_tracking(path: &Path) -> Result<BTreeMap<FrameId, Vec<TrackedBox>>> {
    let text = std::fs::read_to_string(path).map_err(|e| TrackerError::io(path, e))?;
    let mut out: BTreeMap<FrameId, Vec<TrackedBox>> = BTreeMap::new();
    for (i, line) in text.lines().enumerate() {
        if line.trim().is_empty() {
            continue;
        }
        let (frame, tracked) = parse_tracking_line(line).map_err(|m| TrackerError::line(path, i + 1, m))?;
        out.entry(frame).or_default().push(tracked);
    }
    Ok(out)
}

fn parse_tracking_line(line: &str) -> std::result::Result<(FrameId, TrackedBox), String> {
    let tokens: Vec<&str> = line.split_whitespace().collect();
    if tokens.len() != 18 && tokens.len() != 17 {
        return Err(format!(
            "tracking line has {} columns, expected 18 (with score) or 17",
            tokens.len()
        ));
    }
    let number = |i: usize| -> std::result::Result<f64, String> {
        match tokens[i].parse::<f64>() {
            Ok(v) if v.is_finite() => Ok(v),
            _ => Err(format!("column {} is not a finite number: {:?}", i + 1, tokens[i])),
        }
    };
    let frame: FrameId = tokens[0]
        .parse()
        .map_err(|_| format!("frame (column 1) is not a frame number: {:?}", tokens[0]))?;
    let id: u64 = tokens[1]
        .parse()
        .map_err(|_| format!("track id (column 2) is not a non-negative integer: {:?}", tokens[1]))?;
    let camera_box = CameraBox {
        h: number(10)?,
        w: number(11)?,
        l: number(12)?,
        location: Vec3::new(number(13)?, number(14)?, number(15)?),
        rotation_y: number(16)?,
    };
    if camera_box.h < 0.0 || camera_box.w < 0.0 || camera_box.l < 0.0 {
        return Err("negative box size".to_owned());
    }
    Ok((
        frame,
        TrackedBox {
            id,
            class: ObjectClass::from_name(tokens[2]),
            camera_box,
            score: if tokens.len() == 18 { number(17)? } else { 1.0 },
            velocity: Vec3::zeros(),
        },
    ))
}

/// Writes `<dir>/<5-digit frame>.txt` for every given frame (an empty file for a frame
/// without tracks: SPEC §7.7's shipped folders have those too), 17 columns per box.
pub fn write_label_track_pre(
    dir: &Path,
    frames: &[(FrameId, Vec<TrackedBox>)],
    calib: Option<&Calibration>,
    image: ImageSize,
) -> Result<()> {
    for (frame, tracks) in frames {
        let labels: Vec<ObjectLabel> = tracks.iter().map(|t| tracked_to_label(t, calib, image)).collect();
        let path = dir.join(format!("{}.txt", frame_name(*frame)));
        write_labels(&path, &labels, LabelColumns::Ab3dmot)?;
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use cmflow_geometry::Transform3;

    fn vod_calib() -> Calibration {
        Calibration {
            camera_from_sensor: Transform3::identity(),
            ..cmflow_vod::rig::lidar_calibration()
        }
    }

    fn tracked(id: u64, x: f64, z: f64) -> TrackedBox {
        TrackedBox {
            id,
            class: ObjectClass::Car,
            camera_box: CameraBox {
                h: 1.5,
                w: 1.8,
                l: 4.1,
                location: Vec3::new(x, 1.6, z),
                rotation_y: 0.3,
            },
            score: 0.8125,
            velocity: Vec3::zeros(),
        }
    }

    #[test]
    fn projection_centres_a_box_ahead_and_rejects_one_behind() {
        let calib = vod_calib();
        let [x1, y1, x2, y2] = project_box_2d(&tracked(1, 0.0, 20.0).camera_box, &calib, VOD_IMAGE_SIZE).unwrap();
        assert!(x1 < 961.3 && x2 > 961.3 && y1 < y2, "{x1} {y1} {x2} {y2}");
        // Bottom at y = 1.6 m, 20 m ahead (nearest corner ≈ 18.8 m): about 625 + 1495·1.6/18.8.
        assert!((y2 - (624.9 + 1495.5 * 1.6 / 18.3)).abs() < 20.0, "{y2}");
        assert!(project_box_2d(&tracked(1, 0.0, -20.0).camera_box, &calib, VOD_IMAGE_SIZE).is_none());
        // Far to the side: in front, but outside the image.
        assert!(project_box_2d(&tracked(1, 200.0, 5.0).camera_box, &calib, VOD_IMAGE_SIZE).is_none());
        // Near the left edge: clipped to column 0.
        let clipped = project_box_2d(&tracked(1, -8.0, 10.0).camera_box, &calib, VOD_IMAGE_SIZE).unwrap();
        assert_eq!(clipped[0], 0.0);
    }

    #[test]
    fn kitti_tracking_round_trip() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("0000.txt");
        let frames = vec![
            (0, vec![tracked(1, 0.0, 20.0), tracked(2, 3.0, 30.0)]),
            (1, vec![]),
            (2, vec![tracked(2, 3.1, 30.5)]),
        ];
        write_kitti_tracking(&path, &frames, Some(&vod_calib()), VOD_IMAGE_SIZE).unwrap();
        let text = std::fs::read_to_string(&path).unwrap();
        let first = text.lines().next().unwrap();
        assert!(first.starts_with("0 1 Car -1 -1 "), "{first}");
        assert_eq!(first.split_whitespace().count(), 18);
        let back = read_kitti_tracking(&path).unwrap();
        assert_eq!(back[&0], frames[0].1);
        assert_eq!(back[&2], frames[2].1);
        assert!(!back.contains_key(&1));

        // Without a calib the 2D box is −1s.
        write_kitti_tracking(&path, &frames, None, VOD_IMAGE_SIZE).unwrap();
        let text = std::fs::read_to_string(&path).unwrap();
        let fields: Vec<&str> = text.lines().next().unwrap().split_whitespace().collect();
        assert_eq!(&fields[6..10], ["-1", "-1", "-1", "-1"]);

        std::fs::write(&path, "0 1 Car -1 -1 0 1 2 3 4 1 1 1 0 0\n").unwrap();
        let err = read_kitti_tracking(&path).unwrap_err().to_string();
        assert!(err.contains("0000.txt:1") && err.contains("15 columns"), "{err}");
    }

    #[test]
    fn kitti_tracking_golden_line() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("0001.txt");
        write_kitti_tracking(&path, &[(7, vec![tracked(1, 0.0, 20.0)])], None, VOD_IMAGE_SIZE).unwrap();
        assert_eq!(
            std::fs::read_to_string(&path).unwrap(),
            "7 1 Car -1 -1 0.3 -1 -1 -1 -1 1.5 1.8 4.1 0 1.6 20 0.3 0.8125\n"
        );
    }

    #[test]
    fn label_track_pre_round_trip_through_vod_reader() {
        let dir = tempfile::tempdir().unwrap();
        let frames = vec![(600, vec![tracked(5339, 0.0, 20.0)]), (601, vec![])];
        write_label_track_pre(dir.path(), &frames, Some(&vod_calib()), VOD_IMAGE_SIZE).unwrap();
        let labels = cmflow_vod::read_labels(&dir.path().join("00600.txt")).unwrap();
        assert_eq!(labels.len(), 1);
        let l = &labels[0];
        assert_eq!(l.track_id, 5339);
        assert_eq!((l.truncated, l.occluded), (-1.0, -1.0));
        assert_eq!(l.camera_box(), frames[0].1[0].camera_box);
        assert_eq!(l.score, 0.8125);
        assert!((l.alpha - alpha_of(&l.camera_box())).abs() < 1e-12);
        let empty = cmflow_vod::read_labels(&dir.path().join("00601.txt")).unwrap();
        assert!(empty.is_empty());
    }
}
