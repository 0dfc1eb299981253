//! The LiDAR cue: per-frame object tracks of a clip, from precomputed tracks, external
//! detections tracked by cmflow, or cmflow's own LiDAR detector + tracker (how well they
//! agree with annotated boxes is [`crate::tracking_quality`]).
//!
//! Detections are tracked per class, each class with its own setting from
//! [`TrackerConfig`] (AB3DMOT's KITTI settings by default). With VoD's class names:
//!
//! | VoD class | setting |
//! | --- | --- |
//! | `Car` | Car: Hungarian, GIoU ≥ −0.2, `min_hits` 3, `max_age` 2 |
//! | `Pedestrian` | Pedestrian: greedy, GIoU ≥ −0.4, `min_hits` 1, `max_age` 4 |
//! | `Cyclist` (VoD's box covers bicycle and rider), `rider`, `bicycle` | Cyclist: Hungarian, centre distance < 2 m, `min_hits` 3, `max_age` 4 |
//! | any other (`truck`, `moped_scooter`, ...) | `default` (the car setting) |
//!
//! `rider` (the person on a bicycle, annotated as well as the `Cyclist` box around both) and
//! `bicycle` (an unridden one) take the cyclist setting through `TrackerConfig::aliases` but
//! keep their own tracks, so a rider never competes with its own `Cyclist` box for one track.
//! cmflow's detector only emits `Car`, `Pedestrian` and `Cyclist`.

use std::path::PathBuf;

use cmflow_geometry::Transform3;
use cmflow_tracker::{
    Detection, DetectorConfig, ImageSize, ReadOptions, TrackerConfig, detect, read_ab3dmot_detections,
    read_kitti_detection_dir, track_sequence, tracked_to_label,
};
use cmflow_vod::{FrameId, ObjectLabel, VodLayout, frame_name, read_calib, read_labels, read_lidar_bin};

/// Where the LiDAR object tracks of the train split come from.
#[derive(Clone, Debug)]
pub enum TrackSource {
    /// Tracks made elsewhere, CMFlow's `label_track_pre` layout: `DIR/<clip>/<frame>.txt`
    /// (17-column AB3DMOT lines); a missing file means no objects.
    Precomputed(PathBuf),
    /// Detections made elsewhere, tracked by cmflow: `DIR/<clip>.txt` (AB3DMOT's
    /// comma-separated detection layout), else `DIR/<clip>/<frame>.txt` or `DIR/<frame>.txt`
    /// (KITTI object lines with a score).
    Detections { dir: PathBuf, min_score: f64 },
    /// cmflow's classical LiDAR detector on `lidar/training/velodyne`, then the tracker.
    Detector(DetectorConfig),
}

/// Why the tracks of a clip could not be made.
#[derive(Debug, thiserror::Error)]
pub enum LidarError {
    #[error(transparent)]
    Vod(#[from] cmflow_vod::VodError),
    #[error(transparent)]
    Tracker(#[from] cmflow_tracker::TrackerError),
}

/// The tracks of one clip, as labels per frame (camera coordinates, like annotations).
#[derive(Clone, Debug, Default)]
pub struct ClipTracks {
    pub labels: Vec<Vec<ObjectLabel>>,
    /// Detections fed to the tracker (0 for precomputed tracks).
    pub detections: usize,
    /// Detections dropped for NaN or negative sizes.
    pub dropped_detections: usize,
    /// Frames without LiDAR points (no detections there).
    pub frames_without_lidar: usize,
}

/// Makes (or reads) the tracks of `frames` (one clip, in order). `world_from_camera` are the
/// frames' recorded poses, used for the tracker's ego-motion compensation. Every class is
/// tracked with its own setting of `tracker` (see the module docs for VoD's classes).
pub fn clip_tracks(
    layout: &VodLayout,
    clip: &str,
    frames: &[FrameId],
    world_from_camera: &[Transform3],
    source: &TrackSource,
    tracker: &TrackerConfig,
) -> Result<ClipTracks, LidarError> {
    let mut out = ClipTracks::default();
    let detections: Vec<Vec<Detection>> = match source {
        TrackSource::Precomputed(dir) => {
            for &frame in frames {
                let path = dir.join(clip).join(format!("{}.txt", frame_name(frame)));
                out.labels.push(match read_labels(&path) {
                    Ok(labels) => labels,
                    Err(e) if e.is_missing() => Vec::new(),
                    Err(e) => return Err(e.into()),
                });
            }
            return Ok(out);
        }
        TrackSource::Detections { dir, min_score } => {
            let options = ReadOptions { min_score: *min_score };
            let per_clip = dir.join(format!("{clip}.txt"));
            let set = if per_clip.is_file() {
                read_ab3dmot_detections(&per_clip, &options)?
            } else if dir.join(clip).is_dir() {
                read_kitti_detection_dir(&dir.join(clip), &options)?
            } else {
                read_kitti_detection_dir(dir, &options)?
            };
            out.dropped_detections = set.dropped.invalid;
            set.dense(frames)
        }
        TrackSource::Detector(config) => {
            let mut all = Vec::with_capacity(frames.len());
            for &frame in frames {
                let path = layout.lidar_scan(frame);
                let points = match read_lidar_bin(&path) {
                    Ok(scan) => scan.points,
                    Err(e) if e.is_missing() => Vec::new(),
                    Err(e) => return Err(e.into()),
                };
                if points.is_empty() {
                    tracing::warn!(
                        "{}: no LiDAR points (or no file); no objects in this frame",
                        path.display()
                    );
                    out.frames_without_lidar += 1;
                    all.push(Vec::new());
                    continue;
                }
                let calib = read_calib(&layout.lidar_calib(frame))?;
                all.push(detect(&points, &calib, config));
            }
            all
        }
    };
    out.detections = detections.iter().map(Vec::len).sum();
    let tracked = track_sequence(&detections, Some(world_from_camera), tracker)?;
    let image = ImageSize { width: 0, height: 0 };
    out.labels = tracked
        .iter()
        .map(|boxes| boxes.iter().map(|t| tracked_to_label(t, None, image)).collect())
        .collect();
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;
    use cmflow_geometry::{Mat3, Vec3};
    use cmflow_tracker::ClassTrackerConfig;
    use std::collections::{BTreeMap, BTreeSet};

    /// VoD classes crossing the road at their own depths (5 m apart) while the camera drives
    /// forward 1 m per frame; every object is hidden in frames 6–8, three frames in a row.
    const CLASSES: [&str; 6] = ["Car", "Pedestrian", "Cyclist", "rider", "bicycle", "truck"];
    const FRAMES: u32 = 16;

    fn kitti_line(class: &str, x: f64, z: f64) -> String {
        format!("{class} 0 0 0 -1 -1 -1 -1 1.6 0.6 1.8 {x} 1.6 {z} 0 0.9\n")
    }

    /// Writes the detections as per-frame KITTI files under `dir/clip/`.
    fn write_crossing(dir: &std::path::Path) -> Vec<Transform3> {
        let clip = dir.join("clip");
        std::fs::create_dir_all(&clip).unwrap();
        for k in 0..FRAMES {
            let visible = !(6..=8).contains(&k);
            let lines: String = CLASSES
                .iter()
                .enumerate()
                .filter(|_| visible)
                .map(|(i, class)| kitti_line(class, -6.0 + 0.4 * f64::from(k), 15.0 + 5.0 * i as f64 - f64::from(k)))
                .collect();
            std::fs::write(clip.join(format!("{}.txt", frame_name(k))), lines).unwrap();
        }
        (0..FRAMES)
            .map(|k| Transform3::from_parts(Mat3::identity(), Vec3::new(0.0, 0.0, f64::from(k))).unwrap())
            .collect()
    }

    /// The track ids each class was reported with over the clip.
    fn ids_by_class(tracker: &TrackerConfig) -> BTreeMap<String, BTreeSet<i64>> {
        let dir = tempfile::tempdir().unwrap();
        let poses = write_crossing(dir.path());
        let source = TrackSource::Detections {
            dir: dir.path().to_owned(),
            min_score: f64::NEG_INFINITY,
        };
        let frames: Vec<FrameId> = (0..FRAMES).collect();
        let layout = VodLayout::new(dir.path());
        let tracks = clip_tracks(&layout, "clip", &frames, &poses, &source, tracker).unwrap();
        let mut ids: BTreeMap<String, BTreeSet<i64>> = BTreeMap::new();
        for label in tracks.labels.iter().flatten() {
            ids.entry(label.class.name().to_owned())
                .or_default()
                .insert(label.track_id);
        }
        ids
    }

    #[test]
    fn vod_classes_take_their_class_settings() {
        // Pedestrian and the cyclist classes (`max_age` 4) outlive three hidden frames and
        // keep one id; Car and truck (car setting, `max_age` 2) come back with a new one.
        let per_class = ids_by_class(&TrackerConfig::default());
        let counts: Vec<usize> = CLASSES.iter().map(|c| per_class[*c].len()).collect();
        assert_eq!(counts, [2, 1, 1, 1, 1, 2], "{per_class:?}");
        // The single car setting: every class gets a new id after the gap.
        let single = ids_by_class(&TrackerConfig::single(ClassTrackerConfig::car()));
        assert!(CLASSES.iter().all(|c| single[*c].len() == 2), "{single:?}");
        // Ids are unique over the classes of a clip.
        let all: Vec<i64> = per_class.values().flatten().copied().collect();
        assert_eq!(all.len(), all.iter().collect::<BTreeSet<_>>().len());
    }
}
