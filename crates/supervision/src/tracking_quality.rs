//! How a clip's tracks agree with its annotated boxes: matches, misses, false tracks and
//! identity switches over all objects, and recall and precision on the objects that move
//! (the ones the LiDAR cue S^l exists for) within the annotated range.
//!
//! Boxes are matched per frame by the closest bottom centres within 2 m, greedily. An
//! annotated object moves in a frame when its box, followed by track id into the next frame,
//! moves more than SPEC §1.5's 0.05 m in the odometry frame; a track moves likewise.

use std::collections::HashMap;

use cmflow_geometry::{Transform3, Vec3};
use cmflow_vod::ObjectLabel;

use crate::{MOVING_THRESHOLD_M, moves_beyond_rigid};

/// The figures of one clip or, summed, of a split.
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
    /// Annotated boxes of moving objects within [`MOVING_RANGE_M`] (frames with a next frame).
    pub moving_annotated: usize,
    /// Those with a track matched (recall = `moving_matched / moving_annotated`).
    pub moving_matched: usize,
    /// Moving tracks within [`MOVING_RANGE_M`].
    pub moving_tracks: usize,
    /// Those matched to a moving annotated object (precision = `… / moving_tracks`).
    pub moving_tracks_true: usize,
}

impl TrackingQuality {
    /// Annotated boxes without a track.
    pub fn missed(&self) -> usize {
        self.annotated - self.matched
    }

    /// Share of moving annotated objects that a track found.
    pub fn moving_recall(&self) -> Option<f64> {
        (self.moving_annotated > 0).then(|| self.moving_matched as f64 / self.moving_annotated as f64)
    }

    /// Share of moving tracks that are a moving annotated object.
    pub fn moving_precision(&self) -> Option<f64> {
        (self.moving_tracks > 0).then(|| self.moving_tracks_true as f64 / self.moving_tracks as f64)
    }
}

impl std::ops::AddAssign for TrackingQuality {
    fn add_assign(&mut self, o: Self) {
        self.annotated += o.annotated;
        self.matched += o.matched;
        self.false_tracks += o.false_tracks;
        self.id_switches += o.id_switches;
        self.moving_annotated += o.moving_annotated;
        self.moving_matched += o.moving_matched;
        self.moving_tracks += o.moving_tracks;
        self.moving_tracks_true += o.moving_tracks_true;
    }
}

/// Matching distance between a track's and an annotation's bottom centre.
const MATCH_DISTANCE_M: f64 = 2.0;
/// Moving objects count within this distance from the camera (VoD annotates to 50 m).
pub const MOVING_RANGE_M: f64 = 50.0;

/// Compares tracks with annotations frame by frame; `world_from_camera` (one per frame) says
/// which objects move. Without poses (empty slice) no object counts as moving.
pub fn tracking_quality(
    tracks: &[Vec<ObjectLabel>],
    annotations: &[Vec<ObjectLabel>],
    world_from_camera: &[Transform3],
) -> TrackingQuality {
    let mut q = TrackingQuality::default();
    let mut last_match: HashMap<i64, i64> = HashMap::new();
    for (k, (tracked, truth)) in tracks.iter().zip(annotations).enumerate() {
        q.annotated += truth.len();
        let moving = |boxes: &[Vec<ObjectLabel>]| moving_flags(boxes, world_from_camera, k);
        let (truth_moves, track_moves) = (moving(annotations), moving(tracks));
        let matches = match_boxes(truth, tracked);
        let mut matched_track = vec![false; tracked.len()];
        for &(i, j) in &matches {
            matched_track[j] = true;
            if let Some(previous) = last_match.insert(truth[i].track_id, tracked[j].track_id)
                && previous != tracked[j].track_id
            {
                q.id_switches += 1;
            }
        }
        q.matched += matches.len();
        q.false_tracks += matched_track.iter().filter(|m| !**m).count();
        q.moving_annotated += truth_moves.iter().filter(|m| **m).count();
        q.moving_tracks += track_moves.iter().filter(|m| **m).count();
        q.moving_matched += matches.iter().filter(|(i, _)| truth_moves[*i]).count();
        q.moving_tracks_true += matches
            .iter()
            .filter(|(i, j)| truth_moves[*i] && track_moves[*j])
            .count();
    }
    q
}

/// Greedy matching by bottom-centre distance: `(annotation, track)` index pairs.
fn match_boxes(truth: &[ObjectLabel], tracked: &[ObjectLabel]) -> Vec<(usize, usize)> {
    let mut pairs: Vec<(f64, usize, usize)> = Vec::new();
    for (i, a) in truth.iter().enumerate() {
        for (j, t) in tracked.iter().enumerate() {
            let d = (location(a) - location(t)).norm();
            if d < MATCH_DISTANCE_M {
                pairs.push((d, i, j));
            }
        }
    }
    pairs.sort_by(|a, b| a.0.total_cmp(&b.0));
    let (mut used_a, mut used_t) = (vec![false; truth.len()], vec![false; tracked.len()]);
    let mut out = Vec::new();
    for (_, i, j) in pairs {
        if !used_a[i] && !used_t[j] {
            used_a[i] = true;
            used_t[j] = true;
            out.push((i, j));
        }
    }
    out
}

/// For each box of frame `k`: within range, and its track id's box in frame `k + 1` is
/// more than 0.05 m away in the world.
fn moving_flags(frames: &[Vec<ObjectLabel>], world_from_camera: &[Transform3], k: usize) -> Vec<bool> {
    let boxes = &frames[k];
    let (Some(next), Some(here), Some(there)) = (
        frames.get(k + 1),
        world_from_camera.get(k),
        world_from_camera.get(k + 1),
    ) else {
        return vec![false; boxes.len()];
    };
    boxes
        .iter()
        .map(|b| {
            let p = location(b);
            p.x.hypot(p.z) < MOVING_RANGE_M
                && next.iter().find(|n| n.track_id == b.track_id).is_some_and(|n| {
                    // In the world frame a static object's rigid flow is zero.
                    let world_flow = there.apply(&location(n)) - here.apply(&p);
                    moves_beyond_rigid(&world_flow, &Vec3::zeros(), MOVING_THRESHOLD_M)
                })
        })
        .collect()
}

fn location(b: &ObjectLabel) -> Vec3 {
    Vec3::from(b.location)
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
        let q = tracking_quality(&tracks, &truth, &[]);
        assert_eq!(q.annotated, 6);
        assert_eq!(q.matched, 5);
        assert_eq!(q.missed(), 1);
        assert_eq!(q.false_tracks, 1);
        assert_eq!(q.id_switches, 1, "object 1 went from track 11 to 14");
        assert_eq!((q.moving_annotated, q.moving_tracks), (0, 0), "no poses: nothing moves");
    }

    #[test]
    fn moving_recall_and_precision_follow_the_world_motion() {
        // The camera drives 1 m per frame along z. Object 1 stands still in the world (its
        // camera-frame z shrinks by 1 m), object 2 drives with the camera (it moves 1 m),
        // object 3 drives too but 60 m away (out of range).
        let poses: Vec<Transform3> = (0..3)
            .map(|k| {
                Transform3::from_parts(cmflow_geometry::Mat3::identity(), Vec3::new(0.0, 0.0, f64::from(k))).unwrap()
            })
            .collect();
        let truth: Vec<Vec<ObjectLabel>> = (0..3)
            .map(|k| {
                let k = f64::from(k);
                vec![label(1, 0.0, 20.0 - k), label(2, 4.0, 15.0), label(3, 0.0, 60.0)]
            })
            .collect();
        // Tracks: object 2 found in frames 0 and 2 only; object 1 found and jittering 0.3 m
        // per frame (a false mover); a moving false track far from everything.
        let tracks: Vec<Vec<ObjectLabel>> = (0..3)
            .map(|k| {
                let kf = f64::from(k);
                let mut v = vec![label(11, 0.3 * kf, 20.0 - kf), label(19, -10.0, 10.0 + kf)];
                if k != 1 {
                    v.push(label(12, 4.0, 15.1));
                }
                v
            })
            .collect();
        let q = tracking_quality(&tracks, &truth, &poses);
        // Frames 0 and 1 have a next frame: object 2 moves in both.
        assert_eq!(q.moving_annotated, 2);
        assert_eq!(q.moving_matched, 1, "frame 1 missed object 2");
        assert_eq!(q.moving_recall(), Some(0.5));
        // Moving tracks: 11 (jitter) and 19 in frames 0 and 1; 12 in frame 0 has no frame-1
        // box, so it does not count as moving.
        assert_eq!(q.moving_tracks, 4);
        assert_eq!(q.moving_tracks_true, 0);
        assert_eq!(q.moving_precision(), Some(0.0));
    }
}
