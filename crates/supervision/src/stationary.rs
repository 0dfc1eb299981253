//! Stationary-track freezing: a LiDAR track whose object does not move in the world gets one
//! fixed box for as long as it stands still.
//!
//! Why: S^l calls a foreground point moving when its box flow differs from the rigid (ego)
//! flow by ≥ 0.05 m (SPEC §3.6). A detector's boxes on a parked car jitter by a few
//! centimetres from scan to scan (the visible part of the car changes as the ego passes), and
//! on the simulator's demo log that jitter alone has a median of 4.6 cm: about half the points
//! on parked cars came out "moving". A person looking at the track would call the car parked,
//! because over a few frames it goes nowhere. So we estimate each track's world speed over a
//! short window and, on a run of frames where it stays below `max_speed`, replace the boxes
//! by a single world-fixed box (their mean position, seen from each frame). Its box flow is
//! then the ego motion, and S^l is static there. Moving tracks are not touched.

use std::collections::BTreeMap;

use cmflow_geometry::{Transform3, Vec3};
use cmflow_tracker::transform_camera_box;
use cmflow_vod::ObjectLabel;
use serde::{Deserialize, Serialize};

/// When a track counts as standing still.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct StationaryTrackParams {
    /// Off: tracks are used as given (the official pipeline).
    pub enabled: bool,
    /// World speed below which a track is stationary, m/s. 0.5 m/s is SPEC's 0.05 m per
    /// 0.1 s frame, the same line that separates moving from static ground truth.
    pub max_speed: f64,
    /// The speed at a frame is the displacement across the track's boxes within ± this many
    /// seconds, divided by their time span.
    pub half_window: f64,
}

impl Default for StationaryTrackParams {
    fn default() -> Self {
        Self {
            enabled: true,
            max_speed: 0.5,
            half_window: 0.25,
        }
    }
}

/// Where one box of a track sits: frame index and position in that frame's label list.
#[derive(Clone, Copy, Debug)]
struct Occurrence {
    frame: usize,
    index: usize,
}

/// Replaces the boxes of stationary stretches of every track by a world-fixed box. `labels[k]`
/// are the tracks of frame k (camera coordinates), `world_from_camera[k]` and `times[k]`
/// (seconds) that frame's pose and time. Returns how many boxes were replaced.
pub fn freeze_stationary_tracks(
    labels: &mut [Vec<ObjectLabel>],
    world_from_camera: &[Transform3],
    times: &[f64],
    params: &StationaryTrackParams,
) -> usize {
    if !params.enabled || labels.len() != world_from_camera.len() || labels.len() != times.len() {
        return 0;
    }
    let mut frozen = 0;
    for occurrences in tracks_of(labels).values() {
        let still = stationary_flags(labels, occurrences, world_from_camera, times, params);
        for run in runs(&still) {
            frozen += freeze_run(labels, &occurrences[run], world_from_camera);
        }
    }
    frozen
}

/// Every track id's boxes in frame order.
fn tracks_of(labels: &[Vec<ObjectLabel>]) -> BTreeMap<i64, Vec<Occurrence>> {
    let mut tracks: BTreeMap<i64, Vec<Occurrence>> = BTreeMap::new();
    for (frame, boxes) in labels.iter().enumerate() {
        for (index, b) in boxes.iter().enumerate() {
            tracks.entry(b.track_id).or_default().push(Occurrence { frame, index });
        }
    }
    // A frame that repeats an id makes the track ambiguous; leave such tracks alone.
    tracks.retain(|_, occ| occ.windows(2).all(|w| w[0].frame < w[1].frame));
    tracks
}

fn world_location(labels: &[Vec<ObjectLabel>], o: Occurrence, world_from_camera: &[Transform3]) -> Vec3 {
    world_from_camera[o.frame].apply(&Vec3::from(labels[o.frame][o.index].location))
}

/// For each occurrence: is the track's windowed world speed below `max_speed`? It needs at
/// least three boxes in the window to be judged.
fn stationary_flags(
    labels: &[Vec<ObjectLabel>],
    occurrences: &[Occurrence],
    world_from_camera: &[Transform3],
    times: &[f64],
    params: &StationaryTrackParams,
) -> Vec<bool> {
    let centres: Vec<Vec3> = occurrences
        .iter()
        .map(|&o| world_location(labels, o, world_from_camera))
        .collect();
    let time = |i: usize| times[occurrences[i].frame];
    let judged: Vec<Option<bool>> = (0..occurrences.len())
        .map(|i| {
            let in_window = |j: &usize| (time(*j) - time(i)).abs() <= params.half_window + 1e-9;
            let first = (0..=i).find(in_window).unwrap_or(i);
            let last = (i..occurrences.len()).rev().find(in_window).unwrap_or(i);
            let span = time(last) - time(first);
            (last >= first + 2 && span > 0.0).then(|| (centres[last] - centres[first]).norm() / span < params.max_speed)
        })
        .collect();
    fill_from_nearest(&judged)
}

/// Occurrences that could not be judged (a track's first or last box after a gap) take the
/// verdict of the nearest judged one; with none judged, the track counts as moving.
fn fill_from_nearest(judged: &[Option<bool>]) -> Vec<bool> {
    (0..judged.len())
        .map(|i| {
            let before = judged[..=i].iter().rev().position(Option::is_some);
            let after = judged[i..].iter().position(Option::is_some);
            match (before, after) {
                (Some(b), Some(a)) if a < b => judged[i + a],
                (Some(b), _) => judged[i - b],
                (None, Some(a)) => judged[i + a],
                (None, None) => None,
            }
            .unwrap_or(false)
        })
        .collect()
}

/// Maximal runs of at least two consecutive `true`s.
fn runs(flags: &[bool]) -> Vec<std::ops::Range<usize>> {
    let mut out = Vec::new();
    let mut start = None;
    for (i, &f) in flags.iter().chain(std::iter::once(&false)).enumerate() {
        match (f, start) {
            (true, None) => start = Some(i),
            (false, Some(s)) => {
                if i - s >= 2 {
                    out.push(s..i);
                }
                start = None;
            }
            _ => {}
        }
    }
    out
}

/// One box for the whole run: the middle box's heading, the run's mean size and mean world
/// position, expressed in each frame's camera coordinates.
fn freeze_run(labels: &mut [Vec<ObjectLabel>], run: &[Occurrence], world_from_camera: &[Transform3]) -> usize {
    let reference = run[run.len() / 2];
    let camera_ref_from_world = world_from_camera[reference.frame].inverse();
    let n = run.len() as f64;
    let mut location = Vec3::zeros();
    let (mut h, mut w, mut l) = (0.0, 0.0, 0.0);
    for &o in run {
        let b = &labels[o.frame][o.index];
        location += camera_ref_from_world.apply(&world_location(labels, o, world_from_camera)) / n;
        (h, w, l) = (h + b.h / n, w + b.w / n, l + b.l / n);
    }
    let mut fixed = labels[reference.frame][reference.index].camera_box();
    (fixed.location, fixed.h, fixed.w, fixed.l) = (location, h, w, l);
    for &o in run {
        let camera_from_ref = world_from_camera[o.frame]
            .inverse()
            .compose(&world_from_camera[reference.frame]);
        let b = transform_camera_box(&fixed, &camera_from_ref);
        let label = &mut labels[o.frame][o.index];
        (label.h, label.w, label.l) = (b.h, b.w, b.l);
        label.location = [b.location.x, b.location.y, b.location.z];
        label.rotation_y = b.rotation_y;
    }
    run.len()
}

#[cfg(test)]
mod tests {
    use super::*;
    use cmflow_geometry::rot_z;
    use cmflow_vod::ObjectClass;

    fn label(id: i64, location: Vec3, rotation_y: f64) -> ObjectLabel {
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
            location: [location.x, location.y, location.z],
            rotation_y,
            score: 1.0,
        }
    }

    /// Ego drives along camera z at 5 m/s; world = first camera frame.
    fn ego_poses(frames: usize) -> Vec<Transform3> {
        (0..frames)
            .map(|k| Transform3::from_parts(rot_z(0.0), Vec3::new(0.0, 0.0, 0.5 * k as f64)).unwrap())
            .collect()
    }

    #[test]
    fn parked_car_gets_one_world_fixed_box_and_a_moving_car_is_untouched() {
        let frames = 10;
        let poses = ego_poses(frames);
        let times: Vec<f64> = (0..frames).map(|k| 0.1 * k as f64).collect();
        let mut labels: Vec<Vec<ObjectLabel>> = (0..frames)
            .map(|k| {
                let camera_from_world = poses[k].inverse();
                // Parked at world (3, 1.5, 20) with ±3 cm jitter; the other drives at 8 m/s.
                let jitter = 0.03 * if k % 2 == 0 { 1.0 } else { -1.0 };
                let parked = camera_from_world.apply(&Vec3::new(3.0 + jitter, 1.5, 20.0 - jitter));
                let moving = camera_from_world.apply(&Vec3::new(-3.0, 1.5, 10.0 + 0.8 * k as f64));
                vec![label(1, parked, 0.1 + jitter), label(2, moving, 0.0)]
            })
            .collect();
        let original = labels.clone();
        let frozen = freeze_stationary_tracks(&mut labels, &poses, &times, &StationaryTrackParams::default());
        assert_eq!(frozen, frames, "every box of the parked car, none of the moving one");
        for k in 0..frames {
            let world = poses[k].apply(&Vec3::from(labels[k][0].location));
            assert!(
                (world - Vec3::new(3.0, 1.5, 20.0)).norm() < 0.02,
                "frame {k}: {world:?}"
            );
            assert!((labels[k][0].rotation_y - labels[0][0].rotation_y).abs() < 1e-12);
            assert_eq!(labels[k][1], original[k][1]);
        }
    }

    #[test]
    fn disabled_or_inconsistent_inputs_change_nothing() {
        let poses = ego_poses(4);
        let times = [0.0, 0.1, 0.2, 0.3];
        let mut labels: Vec<Vec<ObjectLabel>> = (0..4).map(|_| vec![label(1, Vec3::new(0.0, 1.0, 9.0), 0.0)]).collect();
        let before = labels.clone();
        let off = StationaryTrackParams {
            enabled: false,
            ..Default::default()
        };
        assert_eq!(freeze_stationary_tracks(&mut labels, &poses, &times, &off), 0);
        assert_eq!(
            freeze_stationary_tracks(&mut labels, &poses[..3], &times, &Default::default()),
            0
        );
        assert_eq!(labels, before);
    }

    #[test]
    fn unjudged_boxes_take_the_nearest_verdict() {
        let judged = [None, Some(true), None, None, Some(false), None];
        assert_eq!(fill_from_nearest(&judged), [true, true, true, false, false, false]);
        assert_eq!(fill_from_nearest(&[None, None]), [false, false]);
    }

    #[test]
    fn runs_need_two_consecutive_frames() {
        assert_eq!(runs(&[true, false, true, true, true, false, true]), vec![2..5]);
        assert_eq!(runs(&[true, true]), vec![0..2]);
        assert!(runs(&[]).is_empty());
    }
}
