//! The LiDAR cue: per-frame object tracks of a clip, from precomputed tracks, external
//! detections tracked by cmflow, or cmflow's own LiDAR detector + tracker; and how well
//! tracks agree with annotated boxes when those exist.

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
/// frames' recorded poses, used for the tracker's ego-motion compensation.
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

/// How tracks agree with annotated boxes over a clip (boxes matched per frame by the closest
/// bottom centres within 2 m, greedily).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub struct TrackingQuality {
    /// Annotated boxes, over all frames.
    pub annotated: usize,
    /// Annotated boxes with a track matched.
    pub matched: usize,
    /// Tracks without an annotated box.
    pub false_tracks: usize,
    /// Times an annotated object's matched track id changed from its previous match.
    pub id_switches: usize,
}

impl TrackingQuality {
    /// Annotated boxes without a track.
    pub fn missed(&self) -> usize {
        self.annotated - self.matched
    }
}

impl std::ops::AddAssign for TrackingQuality {
    fn add_assign(&mut self, o: Self) {
        self.annotated += o.annotated;
        self.matched += o.matched;
        self.false_tracks += o.false_tracks;
        self.id_switches += o.id_switches;
    }
}

/// Matching distance between a track's and an annotation's bottom centre.
const MATCH_DISTANCE_M: f64 = 2.0;

/// Compares tracks with annotations frame by frame.
pub fn tracking_quality(tracks: &[Vec<ObjectLabel>], annotations: &[Vec<ObjectLabel>]) -> TrackingQuality {
    let mut q = TrackingQuality::default();
    let mut last_match: std::collections::HashMap<i64, i64> = std::collections::HashMap::new();
    for (tracked, truth) in tracks.iter().zip(annotations) {
        q.annotated += truth.len();
        let mut pairs: Vec<(f64, usize, usize)> = Vec::new();
        for (i, a) in truth.iter().enumerate() {
            for (j, t) in tracked.iter().enumerate() {
                let d = distance(a, t);
                if d < MATCH_DISTANCE_M {
                    pairs.push((d, i, j));
                }
            }
        }
        pairs.sort_by(|a, b| a.0.total_cmp(&b.0));
        let (mut used_a, mut used_t) = (vec![false; truth.len()], vec![false; tracked.len()]);
        for (_, i, j) in pairs {
            if used_a[i] || used_t[j] {
                continue;
            }
            used_a[i] = true;
            used_t[j] = true;
            q.matched += 1;
            if let Some(previous) = last_match.insert(truth[i].track_id, tracked[j].track_id)
                && previous != tracked[j].track_id
            {
                q.id_switches += 1;
            }
        }
        q.false_tracks += used_t.iter().filter(|u| !**u).count();
    }
    q
}

fn distance(a: &ObjectLabel, b: &ObjectLabel) -> f64 {
    let d: f64 = (0..3).map(|k| (a.location[k] - b.location[k]).powi(2)).sum();
    d.sqrt()
}

#[cfg(test)]
mod tests {
    use super::*;
    use cmflow_vod::ObjectClass;

    fn label(id: i64, x: f64, z: f64) -> ObjectLabel {
        ObjectLabel {
            class: ObjectClass::Car,
            track_id: id,
            truncated: 0.0,
            occluded: 0.0,
            alpha: 0.0,
            bbox: [0.0; 4],
            h: 1.5,
            w: 1.8,
            l: 4.0,
            location: [x, 1.5, z],
            rotation_y: 0.0,
            score: 1.0,
        }
    }

    #[test]
    fn quality_counts_matches_misses_and_switches() {
        let truth = vec![vec![label(1, 0.0, 10.0), label(2, 5.0, 20.0)]; 3];
        let tracks = vec![
            vec![label(11, 0.2, 10.1), label(12, 5.0, 20.5)],
            vec![label(11, 0.1, 10.0), label(13, 30.0, 30.0)],
            vec![label(14, 0.0, 10.2), label(12, 5.1, 19.8)],
        ];
        let q = tracking_quality(&tracks, &truth);
        assert_eq!(q.annotated, 6);
        assert_eq!(q.matched, 5);
        assert_eq!(q.missed(), 1);
        assert_eq!(q.false_tracks, 1);
        assert_eq!(q.id_switches, 1, "object 1 went from track 11 to 14");
    }
}
