//! Pose JSON files (SPEC §7.5): three lines, `{"odomToCamera": [16]}`, `{"mapToCamera": …}`,
//! `{"UTMToCamera": …}`. Despite the names each matrix maps camera → odom/map/UTM.

use std::path::Path;

use cmflow_geometry::Transform3;
use serde_json::Value;

use crate::fsutil::{read_text, write_atomic};
use crate::{FrameId, Result, VodError, VodLayout, frame_name};

/// The poses of one frame. `odom_from_camera` is the one cmflow uses; map and UTM are kept
/// when present.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct FramePoses {
    pub odom_from_camera: Transform3,
    pub map_from_camera: Option<Transform3>,
    pub utm_from_camera: Option<Transform3>,
}

const KEYS: [&str; 3] = ["odomToCamera", "mapToCamera", "UTMToCamera"];

/// Reads a pose file. `Ok(None)` means the file exists but holds no `odomToCamera` (empty or
/// short files occur at VoD clip starts); a line that is not valid JSON, or a matrix that is
/// not 16 finite numbers forming an invertible transform, is an error naming the line.
pub fn read_pose(path: &Path) -> Result<Option<FramePoses>> {
    let text = read_text(path)?;
    let mut found: [Option<Transform3>; 3] = [None; 3];
    for (i, line) in text.lines().enumerate() {
        if line.trim().is_empty() {
            continue;
        }
        let value: Value =
            serde_json::from_str(line).map_err(|e| VodError::line(path, i + 1, format!("malformed pose JSON: {e}")))?;
        let Value::Object(map) = value else {
            return Err(VodError::line(path, i + 1, "pose line is not a JSON object"));
        };
        for (key, matrix) in map {
            let Some(slot) = KEYS.iter().position(|k| *k == key) else {
                continue;
            };
            found[slot] = Some(parse_matrix(&matrix).map_err(|m| VodError::line(path, i + 1, format!("{key}: {m}")))?);
        }
    }
    Ok(found[0].map(|odom| FramePoses {
        odom_from_camera: odom,
        map_from_camera: found[1],
        utm_from_camera: found[2],
    }))
}

fn parse_matrix(value: &Value) -> std::result::Result<Transform3, String> {
    let Value::Array(items) = value else {
        return Err("expected an array of 16 numbers".into());
    };
    let numbers: Vec<f64> = items
        .iter()
        .map(|v| v.as_f64().ok_or_else(|| format!("not a number: {v}")))
        .collect::<std::result::Result<_, _>>()?;
    Transform3::from_row_major(&numbers).map_err(|e| e.to_string())
}

/// Writes a pose file in VoD's three-line form. Absent map/UTM poses are written as the odom
/// pose so that the file stays well-formed for other readers.
pub fn write_pose(path: &Path, poses: &FramePoses) -> Result<()> {
    let mats = [
        poses.odom_from_camera,
        poses.map_from_camera.unwrap_or(poses.odom_from_camera),
        poses.utm_from_camera.unwrap_or(poses.odom_from_camera),
    ];
    let mut text = String::new();
    for (key, m) in KEYS.iter().zip(mats) {
        let line = serde_json::json!({ *key: m.to_row_major().to_vec() });
        text.push_str(&line.to_string());
        text.push('\n');
    }
    write_atomic(path, text.as_bytes())
}

/// The `odom_from_camera` pose of every frame of a clip, with the frames whose pose was
/// filled in from the nearest frame that has one.
#[derive(Clone, Debug)]
pub struct ClipPoses {
    pub odom_from_camera: Vec<Transform3>,
    /// `filled_from[i] = Some(j)`: frame `i` (index in the clip) had no pose; frame `j`'s was used.
    pub filled_from: Vec<Option<usize>>,
}

impl ClipPoses {
    /// True when frame `i`'s pose was filled in.
    pub fn is_filled(&self, i: usize) -> bool {
        self.filled_from[i].is_some()
    }
}

/// Reads the poses of `frames` (one clip, in order). A missing, empty or short pose file is
/// filled from the nearest frame that has a pose (the later one on a tie, as VoD's README
/// suggests), and every filled frame is logged; malformed files are errors; a clip without
/// any pose is an error.
pub fn read_clip_poses(layout: &VodLayout, frames: &[FrameId]) -> Result<ClipPoses> {
    let mut read = Vec::with_capacity(frames.len());
    for &frame in frames {
        let path = layout.pose(frame);
        match read_pose(&path) {
            Ok(p) => read.push(p.map(|p| p.odom_from_camera)),
            Err(e) if e.is_missing() => read.push(None),
            Err(e) => return Err(e),
        }
    }
    let have: Vec<(usize, Transform3)> = read.iter().enumerate().filter_map(|(i, p)| p.map(|p| (i, p))).collect();
    if have.is_empty() && !frames.is_empty() {
        return Err(VodError::format(
            &layout.pose(frames[0]),
            format!(
                "no frame of the clip {}..{} has a pose",
                frame_name(frames[0]),
                frame_name(frames[frames.len() - 1])
            ),
        ));
    }
    let mut poses = Vec::with_capacity(read.len());
    let mut filled_from = Vec::with_capacity(read.len());
    for (i, pose) in read.iter().enumerate() {
        match pose {
            Some(p) => {
                poses.push(*p);
                filled_from.push(None);
            }
            None => {
                let Some(&(j, nearest)) = have.iter().min_by_key(|(j, _)| (j.abs_diff(i), *j < i)) else {
                    unreachable!("a clip without poses returned an error above");
                };
                tracing::warn!(
                    "{}: no pose; using the pose of frame {}",
                    layout.pose(frames[i]).display(),
                    frame_name(frames[j])
                );
                poses.push(nearest);
                filled_from.push(Some(j));
            }
        }
    }
    Ok(ClipPoses {
        odom_from_camera: poses,
        filled_from,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use cmflow_geometry::{Vec3, rot_z};

    fn pose(x: f64) -> FramePoses {
        FramePoses {
            odom_from_camera: Transform3::from_parts(rot_z(0.1 * x), Vec3::new(x, 0.0, 0.0)).unwrap(),
            map_from_camera: None,
            utm_from_camera: None,
        }
    }

    #[test]
    fn fills_missing_and_short_files_from_the_nearest_frame() {
        let dir = tempfile::tempdir().unwrap();
        let layout = VodLayout::new(dir.path());
        // frame 10: missing; 11: empty; 12: only a map line; 13, 14: real.
        std::fs::create_dir_all(layout.pose(11).parent().unwrap()).unwrap();
        std::fs::write(layout.pose(11), "").unwrap();
        std::fs::write(
            layout.pose(12),
            "{\"mapToCamera\": [1,0,0,0,0,1,0,0,0,0,1,0,0,0,0,1]}\n",
        )
        .unwrap();
        write_pose(&layout.pose(13), &pose(13.0)).unwrap();
        write_pose(&layout.pose(14), &pose(14.0)).unwrap();
        let clip = read_clip_poses(&layout, &[10, 11, 12, 13, 14]).unwrap();
        assert_eq!(clip.filled_from, vec![Some(3), Some(3), Some(3), None, None]);
        assert_eq!(clip.odom_from_camera[0], pose(13.0).odom_from_camera);
        assert_eq!(clip.odom_from_camera[4], pose(14.0).odom_from_camera);
    }

    #[test]
    fn malformed_pose_json_names_file_and_line() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("00007.json");
        std::fs::write(
            &path,
            "{\"odomToCamera\": [1,0,0,0,0,1,0,0,0,0,1,0,0,0,0,1]}\n{\"mapToCamera\": [1, 2\n",
        )
        .unwrap();
        let err = read_pose(&path).unwrap_err().to_string();
        assert!(err.contains("00007.json:2") && err.contains("malformed"), "{err}");
        std::fs::write(&path, "{\"odomToCamera\": [1,0,0]}\n").unwrap();
        let err = read_pose(&path).unwrap_err().to_string();
        assert!(err.contains("00007.json:1") && err.contains("16"), "{err}");
    }

    #[test]
    fn clip_without_any_pose_is_an_error() {
        let dir = tempfile::tempdir().unwrap();
        let layout = VodLayout::new(dir.path());
        assert!(read_clip_poses(&layout, &[1, 2]).is_err());
    }
}
