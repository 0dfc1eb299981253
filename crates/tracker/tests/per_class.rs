//! Per-class settings where the choice matters (issue #17): a pedestrian crowd, where the
//! pedestrian setting keeps identities that the car setting swaps, and a fast cyclist whose
//! boxes do not overlap from frame to frame, kept by the centre distance and lost by GIoU.

use std::collections::BTreeMap;

use cmflow_tracker::synthetic::{LabelledSequence, fast_crossing_cyclist, zebra_crossing};
use cmflow_tracker::{
    ClassTrackerConfig, TrackedBox, TrackerConfig, centre_distance_3d, giou_3d, iou_3d, track_sequence,
};

/// How a tracker's ids followed the true objects of a sequence.
#[derive(Debug, Default, PartialEq, Eq)]
struct Identities {
    /// An object's track id differs from the one it had when last reported.
    changes: usize,
    /// A track id moves from one object to another: a swap, the worst error for box flow
    /// (one object's motion is read from another's boxes).
    swaps: usize,
    /// Detected objects without a reported track.
    unreported: usize,
}

/// Follows ids frame by frame: each detected object takes the reported track within 0.3 m of
/// its detection (detections jitter by 5 cm; neighbours are ≥ 0.8 m apart).
fn identities(sequence: &LabelledSequence, tracked: &[Vec<TrackedBox>]) -> Identities {
    let mut score = Identities::default();
    let (mut id_of, mut owner) = (BTreeMap::new(), BTreeMap::new());
    for ((detections, truth), tracks) in sequence.frames.iter().zip(&sequence.truth).zip(tracked) {
        for (d, &object) in detections.iter().zip(truth) {
            let near = |t: &&TrackedBox| (t.camera_box.location - d.camera_box.location).norm() < 0.3;
            let Some(track) = tracks.iter().find(near) else {
                score.unreported += 1;
                continue;
            };
            score.changes += usize::from(id_of.insert(object, track.id).is_some_and(|id| id != track.id));
            score.swaps += usize::from(owner.insert(track.id, object).is_some_and(|o| o != object));
        }
    }
    score
}

/// The most consecutive frames any object went undetected.
fn longest_hidden_run(sequence: &LabelledSequence, objects: usize) -> usize {
    let (mut run, mut longest) = (vec![0; objects], 0);
    for truth in &sequence.truth {
        for (object, r) in run.iter_mut().enumerate() {
            *r = if truth.contains(&object) { 0 } else { *r + 1 };
            longest = longest.max(*r);
        }
    }
    longest
}

fn run(sequence: &LabelledSequence, config: &TrackerConfig) -> Identities {
    let tracked = track_sequence(&sequence.frames, None, config).expect("valid config, no poses");
    identities(sequence, &tracked)
}

/// Six people cross in two opposite lanes, hiding each other for a few frames as they pass.
/// The car setting (`max_age` 2) ends a track after two hidden frames; the new track has no
/// velocity and is unconfirmed for two frames (`min_hits` 3), and when its person is hidden
/// again it takes the detection of the person walking behind: the id moves to a neighbour.
/// The pedestrian setting (greedy, GIoU ≥ −0.4, `max_age` 4, `min_hits` 1) carries each
/// track through the occlusion on its learnt velocity and hands the returning person back
/// the same id. (A person hidden for more than `max_age − 1` = 3 frames gets a new id with
/// either setting; such crowds, seed 6 here, are left out.)
#[test]
fn crowd_keeps_identities_with_the_pedestrian_setting_and_swaps_them_with_the_car_setting() {
    let per_class = TrackerConfig::default();
    let car = TrackerConfig::single(ClassTrackerConfig::car());
    let (mut crowds, mut car_changes, mut car_swaps) = (0, 0, 0);
    for seed in 0..12 {
        let crowd = zebra_crossing(70, seed);
        let longest = longest_hidden_run(&crowd, 6);
        assert!(longest >= 2, "seed {seed}: the crowd must hide people for 2+ frames");
        if longest > 3 {
            continue;
        }
        crowds += 1;
        let kept = run(&crowd, &per_class);
        assert_eq!(kept, Identities::default(), "seed {seed}: pedestrian setting");
        let lost = run(&crowd, &car);
        assert!(
            lost.changes >= 4 && lost.unreported > 0,
            "seed {seed}: car setting {lost:?}"
        );
        car_changes += lost.changes;
        car_swaps += lost.swaps;
    }
    assert!(crowds >= 10, "only {crowds} crowds with short occlusions");
    // Not only new ids after an occlusion: ids pass from one person to another.
    assert!(
        car_swaps >= 5 && car_changes >= 50,
        "{car_swaps} swaps, {car_changes} changes"
    );
    let seed_4 = run(&zebra_crossing(70, 4), &car);
    assert_eq!((seed_4.changes, seed_4.swaps), (8, 3), "{seed_4:?}");
}

/// A cyclist crossing ahead while the camera drives towards it, tracked in camera
/// coordinates: consecutive boxes are 1.58 m apart, 1.5 m of it across the 0.6 m wide box, so
/// they never overlap (GIoU −0.47). A new track has no velocity yet, so its first prediction
/// is where it started: the car setting's GIoU ≥ −0.2 rejects the next box, starts a new
/// track every frame and never reaches `min_hits`; the cyclist setting's centre distance
/// (< 2 m) keeps one track, which then learns the motion.
#[test]
fn fast_cyclist_is_kept_by_the_distance_metric_and_lost_by_the_car_setting() {
    let frames = fast_crossing_cyclist(20);
    for pair in frames.windows(2) {
        let (a, b) = (&pair[0][0].camera_box, &pair[1][0].camera_box);
        assert_eq!(iou_3d(a, b), 0.0);
        assert!(giou_3d(a, b) < -0.4 && centre_distance_3d(a, b) < 1.6);
    }
    let ids = |config: &TrackerConfig| -> Vec<Vec<u64>> {
        let tracked = track_sequence(&frames, None, config).expect("valid config, no poses");
        tracked.iter().map(|f| f.iter().map(|t| t.id).collect()).collect()
    };
    // Per-class: one id in every frame (reported from the first frame: AB3DMOT's warm-up).
    assert_eq!(ids(&TrackerConfig::default()), vec![vec![1]; 20]);
    // Car setting: a new id in each warm-up frame, then nothing.
    let car = ids(&TrackerConfig::single(ClassTrackerConfig::car()));
    assert_eq!(car[..3], [vec![1], vec![2], vec![3]]);
    assert!(car[3..].iter().all(Vec::is_empty), "{car:?}");
}
