//! The AB3DMOT-style tracker: predict, associate, update, birth and death, with one set of
//! tracks per class, each following its class's setting ([`TrackerConfig`]).

use std::collections::BTreeMap;
use std::f64::consts::{FRAC_PI_2, PI};

use cmflow_geometry::{CameraBox, Transform3, Vec3};
use cmflow_vod::ObjectClass;

use crate::config::{ClassTrackerConfig, TrackerConfig};
use crate::detection::{Detection, TrackedBox, transform_camera_box, wrap_angle};
use crate::error::{Result, TrackerError};
use crate::kalman::{ConstantVelocityKalman, KalmanConfig, Measurement, YAW};

#[derive(Clone, Debug)]
struct Track {
    id: u64,
    class: ObjectClass,
    filter: ConstantVelocityKalman,
    hits: u32,
    /// Consecutive frames without a matched detection (AB3DMOT's `time_since_update`).
    misses: u32,
    confirmed: bool,
    /// The score of the detection that last updated the track: what AB3DMOT reports as a
    /// track's confidence (its `trk.info`, replaced at every update).
    score: f64,
}

fn measurement_of(b: &CameraBox) -> Measurement {
    Measurement::from_column_slice(&[b.location.x, b.location.y, b.location.z, b.rotation_y, b.l, b.w, b.h])
}

impl Track {
    fn camera_box(&self) -> CameraBox {
        let x = &self.filter.x;
        CameraBox {
            location: Vec3::new(x[0], x[1], x[2]),
            rotation_y: x[YAW],
            l: x[4].max(0.0),
            w: x[5].max(0.0),
            h: x[6].max(0.0),
        }
    }

    /// Corrects the filter with a matched detection's box (in the tracking frame).
    fn correct(&mut self, b: &CameraBox, score: f64, kalman: &KalmanConfig) {
        let mut z = measurement_of(b);
        z[YAW] = align_yaw(z[YAW], self.filter.x[YAW]);
        self.filter.update(&z, kalman);
        self.hits += 1;
        self.misses = 0;
        self.score = score;
    }

    /// The track as reported: box and velocity back in the current camera frame when the
    /// tracker works in a world frame.
    fn reported(&self, camera_from_reference: Option<&Transform3>) -> TrackedBox {
        let b = self.camera_box();
        let v = Vec3::new(self.filter.x[7], self.filter.x[8], self.filter.x[9]);
        let (camera_box, velocity) = match camera_from_reference {
            Some(t) => (transform_camera_box(&b, t), t.apply_vector(&v)),
            None => (b, v),
        };
        TrackedBox {
            id: self.id,
            class: self.class.clone(),
            camera_box,
            score: self.score,
            velocity,
        }
    }
}

/// Makes the measured yaw agree with the predicted one up to ±90° by flipping it by π when
/// needed, then expresses it next to the prediction so the filter never sees a 2π jump.
/// Detectors (and LiDAR box fitting in particular) often confuse a box's front and back;
/// flipping the measurement, rather than the state as AB3DMOT does, keeps each track's
/// heading continuous, so box-to-box motion (the box flow) contains no spurious half turn.
pub fn align_yaw(measured: f64, predicted: f64) -> f64 {
    let mut diff = wrap_angle(measured - predicted);
    if diff.abs() > FRAC_PI_2 {
        diff = wrap_angle(diff + PI);
    }
    predicted + diff
}

/// One frame's usable detections and their boxes in the tracking frame.
struct FrameBoxes<'a> {
    detections: Vec<&'a Detection>,
    boxes: Vec<CameraBox>,
}

/// The tracks of one class and the setting they follow. AB3DMOT runs a separate tracker per
/// class; here the classes share the frame count, the ego-motion reference and the id
/// counter, so one sequence's ids stay unique over all classes.
#[derive(Clone, Debug)]
struct ClassTracks {
    setting: ClassTrackerConfig,
    tracks: Vec<Track>,
}

impl ClassTracks {
    fn new(setting: &ClassTrackerConfig) -> Self {
        Self {
            setting: setting.clone(),
            tracks: Vec::new(),
        }
    }

    /// Predicts, associates the detections `indices` of `frame` with the predictions and
    /// corrects the matched tracks; returns the indices left for new tracks.
    fn associate_and_update(&mut self, indices: &[usize], frame: &FrameBoxes, kalman: &KalmanConfig) -> Vec<usize> {
        for track in &mut self.tracks {
            track.filter.predict(kalman);
        }
        let similarity = self.similarity(indices, &frame.boxes);
        let s = &self.setting;
        let floor = s.metric.floor(s.threshold);
        let assignment = s
            .matching
            .associate(&similarity, self.tracks.len(), indices.len(), floor);
        for &(t, j) in &assignment.matches {
            let d = indices[j];
            self.tracks[t].correct(&frame.boxes[d], frame.detections[d].score, kalman);
        }
        for &t in &assignment.unmatched_tracks {
            self.tracks[t].misses += 1;
        }
        assignment.unmatched_detections.iter().map(|&j| indices[j]).collect()
    }

    /// Row-major `tracks × detections` affinities, −∞ where the threshold forbids a pair.
    fn similarity(&self, indices: &[usize], boxes: &[CameraBox]) -> Vec<f64> {
        let (metric, threshold) = (self.setting.metric, self.setting.threshold);
        let mut out = Vec::with_capacity(self.tracks.len() * indices.len());
        for track in &self.tracks {
            let predicted = track.camera_box();
            out.extend(
                indices
                    .iter()
                    .map(|&d| metric.gated_affinity(&predicted, &boxes[d], threshold)),
            );
        }
        out
    }

    /// Ends tracks missed `max_age` times in a row and reports the confirmed ones that a
    /// detection updated in this frame (every updated one during the warm-up frames).
    fn report(&mut self, frame_count: u64, camera_from_reference: Option<&Transform3>, out: &mut Vec<TrackedBox>) {
        let max_age = self.setting.max_age.max(1);
        let min_hits = self.setting.min_hits;
        self.tracks.retain(|t| t.misses < max_age);
        let warm_up = frame_count <= u64::from(min_hits);
        for track in &mut self.tracks {
            track.confirmed |= track.hits >= min_hits;
            if track.misses == 0 && (track.confirmed || warm_up) {
                out.push(track.reported(camera_from_reference));
            }
        }
    }
}

/// A multi-object tracker over one sequence, one set of tracks per class.
#[derive(Clone, Debug)]
pub struct Tracker {
    config: TrackerConfig,
    /// By class name (one entry, `""`, when not class-aware); ordered, so runs repeat.
    classes: BTreeMap<String, ClassTracks>,
    next_id: u64,
    frame_count: u64,
    /// `world_from_camera` of the first frame that came with a pose; tracks live in that
    /// frame's camera coordinates (a KITTI-like frame, so "upright about y" still holds).
    reference_from_world: Option<Transform3>,
    /// The last `reference_from_camera`, reused for frames without a pose.
    last_reference_from_camera: Transform3,
    dropped_invalid: usize,
}

impl Tracker {
    /// A tracker with these settings; see [`TrackerConfig::validate`] (a nonsensical
    /// threshold simply admits no pair).
    pub fn new(config: TrackerConfig) -> Self {
        let next_id = config.first_id;
        Self {
            config,
            classes: BTreeMap::new(),
            next_id,
            frame_count: 0,
            reference_from_world: None,
            last_reference_from_camera: Transform3::identity(),
            dropped_invalid: 0,
        }
    }

    pub fn config(&self) -> &TrackerConfig {
        &self.config
    }

    /// Tracks alive now, confirmed or not, over all classes.
    pub fn live_tracks(&self) -> usize {
        self.classes.values().map(|c| c.tracks.len()).sum()
    }

    /// Detections with non-finite numbers or negative sizes passed to [`Self::update`].
    pub fn dropped_invalid(&self) -> usize {
        self.dropped_invalid
    }

    /// Processes one frame. `world_from_camera` is the camera pose of this frame in any
    /// fixed world frame (VoD's `odom_from_camera`); with it, tracks are predicted in the
    /// world so the ego vehicle's motion does not look like object motion. A frame without
    /// a pose reuses the previous frame's pose. Each class is associated with its own
    /// setting. Returns the confirmed tracks that a detection updated in this frame, in this
    /// frame's camera coordinates, sorted by id.
    pub fn update(&mut self, detections: &[Detection], world_from_camera: Option<&Transform3>) -> Vec<TrackedBox> {
        self.frame_count += 1;
        let reference_from_camera = self.reference_from_camera(world_from_camera);
        let frame = self.frame_boxes(detections, reference_from_camera.as_ref());
        let by_class = self.group_by_class(&frame.detections);
        let mut births = Vec::new();
        for (key, group) in &mut self.classes {
            let indices = by_class.get(key.as_str()).map_or(&[][..], Vec::as_slice);
            births.extend(group.associate_and_update(indices, &frame, &self.config.kalman));
        }
        // Detection order, so ids are handed out as one tracker over all classes would.
        births.sort_unstable();
        for d in births {
            self.start_track(frame.detections[d], &frame.boxes[d]);
        }
        let camera_from_reference = reference_from_camera.map(|t| t.inverse());
        let mut out = Vec::new();
        for group in self.classes.values_mut() {
            group.report(self.frame_count, camera_from_reference.as_ref(), &mut out);
        }
        out.sort_by_key(|t| t.id);
        out
    }

    /// This frame's `reference_from_camera`, or `None` while no frame has had a pose (then
    /// tracking happens in camera coordinates).
    fn reference_from_camera(&mut self, world_from_camera: Option<&Transform3>) -> Option<Transform3> {
        let reference_from_camera = match world_from_camera {
            Some(world_from_camera) => {
                let reference_from_world = *self
                    .reference_from_world
                    .get_or_insert_with(|| world_from_camera.inverse());
                reference_from_world.compose(world_from_camera)
            }
            None => self.last_reference_from_camera,
        };
        self.last_reference_from_camera = reference_from_camera;
        self.reference_from_world.is_some().then_some(reference_from_camera)
    }

    /// Drops (and counts) invalid detections and expresses the others in the tracking frame.
    fn frame_boxes<'a>(
        &mut self,
        detections: &'a [Detection],
        reference_from_camera: Option<&Transform3>,
    ) -> FrameBoxes<'a> {
        let valid: Vec<&Detection> = detections.iter().filter(|d| d.is_valid()).collect();
        if valid.len() < detections.len() {
            let dropped = detections.len() - valid.len();
            self.dropped_invalid += dropped;
            tracing::warn!("dropped {dropped} detections with non-finite or negative values");
        }
        let boxes = valid
            .iter()
            .map(|d| match reference_from_camera {
                Some(t) => transform_camera_box(&d.camera_box, t),
                None => d.camera_box,
            })
            .collect();
        FrameBoxes {
            detections: valid,
            boxes,
        }
    }

    /// The detections of each class (by index into `detections`), making the track set of
    /// a class seen for the first time.
    fn group_by_class<'d>(&mut self, detections: &[&'d Detection]) -> BTreeMap<&'d str, Vec<usize>> {
        let mut by_class: BTreeMap<&str, Vec<usize>> = BTreeMap::new();
        for (i, d) in detections.iter().enumerate() {
            let key = self.class_key(&d.class);
            self.ensure_class(key, &d.class);
            by_class.entry(key).or_default().push(i);
        }
        by_class
    }

    /// The track set a class belongs to: its own name, or one set for all when not
    /// class-aware.
    fn class_key<'c>(&self, class: &'c ObjectClass) -> &'c str {
        if self.config.class_aware { class.name() } else { "" }
    }

    /// Makes the track set of `key` when `class` is seen for the first time, with the
    /// setting the class selects.
    fn ensure_class(&mut self, key: &str, class: &ObjectClass) {
        if !self.classes.contains_key(key) {
            let group = ClassTracks::new(self.config.for_class(class));
            self.classes.insert(key.to_owned(), group);
        }
    }

    fn start_track(&mut self, detection: &Detection, b: &CameraBox) {
        let track = Track {
            id: self.next_id,
            class: detection.class.clone(),
            filter: ConstantVelocityKalman::new(&measurement_of(b), &self.config.kalman),
            hits: 1,
            misses: 0,
            confirmed: false,
            score: detection.score,
        };
        self.next_id += 1;
        let key = self.class_key(&detection.class).to_owned();
        let config = &self.config;
        let group = self
            .classes
            .entry(key)
            .or_insert_with(|| ClassTracks::new(config.for_class(&detection.class)));
        group.tracks.push(track);
    }
}

/// Tracks a whole sequence: `frames[k]` are the detections of frame k and, when given,
/// `world_from_camera[k]` its camera pose. Checks the config first. Returns the tracked
/// boxes of every frame.
pub fn track_sequence(
    frames: &[Vec<Detection>],
    world_from_camera: Option<&[Transform3]>,
    config: &TrackerConfig,
) -> Result<Vec<Vec<TrackedBox>>> {
    config.validate()?;
    if let Some(poses) = world_from_camera
        && poses.len() != frames.len()
    {
        return Err(TrackerError::Input(format!(
            "{} poses for {} frames",
            poses.len(),
            frames.len()
        )));
    }
    let mut tracker = Tracker::new(config.clone());
    let out = frames
        .iter()
        .enumerate()
        .map(|(k, dets)| tracker.update(dets, world_from_camera.map(|p| &p[k])))
        .collect();
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::affinity::AssociationMetric;

    fn car(x: f64, z: f64, ry: f64) -> Detection {
        Detection {
            class: ObjectClass::Car,
            camera_box: CameraBox {
                h: 1.5,
                w: 1.8,
                l: 4.0,
                location: Vec3::new(x, 1.6, z),
                rotation_y: ry,
            },
            score: 0.9,
        }
    }

    fn id_near(out: &[TrackedBox], x: f64, z: f64) -> Option<u64> {
        out.iter()
            .find(|t| (t.camera_box.location.x - x).hypot(t.camera_box.location.z - z) < 0.5)
            .map(|t| t.id)
    }

    #[test]
    fn two_frame_scene_associates_by_overlap() {
        let mut tracker = Tracker::new(TrackerConfig::default());
        let first = tracker.update(&[car(0.0, 10.0, 0.0), car(5.0, 20.0, 0.0)], None);
        assert_eq!(first.iter().map(|t| t.id).collect::<Vec<_>>(), [1, 2]);
        // Frame 2: both moved a little, listed in the other order, plus a newcomer.
        let second = tracker.update(&[car(5.3, 20.2, 0.0), car(30.0, 40.0, 0.0), car(0.2, 10.4, 0.0)], None);
        assert_eq!(id_near(&second, 0.2, 10.4), Some(1));
        assert_eq!(id_near(&second, 5.3, 20.2), Some(2));
        assert_eq!(id_near(&second, 30.0, 40.0), Some(3));
        // The update lands between prediction and measurement, much nearer the measurement.
        let t1 = second.iter().find(|t| t.id == 1).unwrap();
        assert!((t1.camera_box.location.z - 10.4).abs() < 0.05);
    }

    #[test]
    fn birth_needs_min_hits_after_warm_up() {
        let mut tracker = Tracker::new(TrackerConfig::default());
        for _ in 0..5 {
            tracker.update(&[car(0.0, 10.0, 0.0)], None);
        }
        // A newcomer at frame 6 is reported from its third hit on.
        let reported: Vec<bool> = (0..4)
            .map(|_| {
                let out = tracker.update(&[car(0.0, 10.0, 0.0), car(8.0, 30.0, 0.0)], None);
                id_near(&out, 8.0, 30.0).is_some()
            })
            .collect();
        assert_eq!(reported, [false, false, true, true]);
    }

    #[test]
    fn track_survives_one_miss_and_dies_after_max_age() {
        let config = TrackerConfig::default();
        assert_eq!(config.for_class(&ObjectClass::Car).max_age, 2);
        let mut tracker = Tracker::new(config);
        let at = |k: usize| car(0.0, 10.0 + 0.5 * k as f64, 0.0);
        for k in 0..6 {
            tracker.update(&[at(k)], None);
        }
        // One missed frame: coasting, not reported, still alive.
        assert!(tracker.update(&[], None).is_empty());
        assert_eq!(tracker.live_tracks(), 1);
        let back = tracker.update(&[at(7)], None);
        assert_eq!(back.len(), 1);
        assert_eq!(back[0].id, 1);
        // Two consecutive misses (max_age): the track dies and a reappearance is new.
        tracker.update(&[], None);
        tracker.update(&[], None);
        assert_eq!(tracker.live_tracks(), 0);
        tracker.update(&[at(10)], None);
        tracker.update(&[at(11)], None);
        let reborn = tracker.update(&[at(12)], None);
        assert_eq!(reborn.len(), 1);
        assert_eq!(reborn[0].id, 2);
    }

    #[test]
    fn ids_persist_through_a_crossing() {
        // Two cars driving towards each other in adjacent lanes, 1 m apart (their 1.8 m wide
        // footprints overlap as they pass): the velocity learnt by the filter keeps the ids.
        let mut tracker = Tracker::new(TrackerConfig::default());
        let mut ids = Vec::new();
        for k in 0..21 {
            let a = car(-10.0 + k as f64, 20.0, 0.0);
            let b = car(10.0 - k as f64, 21.0, 0.0);
            let out = tracker.update(&[b, a], None);
            ids.push((
                id_near(&out, -10.0 + k as f64, 20.0),
                id_near(&out, 10.0 - k as f64, 21.0),
            ));
        }
        assert!(ids.iter().all(|&p| p == (Some(2), Some(1))), "{ids:?}");
    }

    #[test]
    fn orientation_flip_is_absorbed() {
        let mut tracker = Tracker::new(TrackerConfig::default());
        for _ in 0..4 {
            tracker.update(&[car(0.0, 10.0, 3.0)], None);
        }
        // The detector now reports the back as the front (3.0 − π), and then a yaw across
        // the ±π seam (−3.1 is 0.18 rad from 3.0).
        let flipped = tracker.update(&[car(0.0, 10.0, 3.0 - PI)], None);
        assert_eq!(flipped.len(), 1);
        assert!((flipped[0].camera_box.rotation_y - 3.0).abs() < 1e-6, "{flipped:?}");
        let seam = tracker.update(&[car(0.0, 10.0, -3.1)], None);
        let ry = seam[0].camera_box.rotation_y;
        assert!(ry > -PI && ry <= PI);
        assert!(
            wrap_angle(ry - 3.0).abs() < 0.2 && wrap_angle(ry + 3.1).abs() < 0.1,
            "{ry}"
        );
        assert_eq!(align_yaw(0.1 + PI, 0.1), 0.1);
        assert!((align_yaw(-3.1, 3.1) - (3.1 + 0.0831853)).abs() < 1e-6);
    }

    #[test]
    fn ego_motion_is_compensated_with_poses() {
        // The camera drives forward 1.5 m per frame past a parked car: in camera coordinates
        // the car comes 1.5 m closer each frame, in the world it stands still.
        let poses: Vec<Transform3> = (0..8)
            .map(|k| {
                Transform3::from_parts(cmflow_geometry::Mat3::identity(), Vec3::new(0.0, 0.0, 1.5 * k as f64)).unwrap()
            })
            .collect();
        let frames: Vec<Vec<Detection>> = (0..8).map(|k| vec![car(2.0, 30.0 - 1.5 * k as f64, 0.0)]).collect();
        let with = track_sequence(&frames, Some(&poses), &TrackerConfig::default()).unwrap();
        let without = track_sequence(&frames, None, &TrackerConfig::default()).unwrap();
        let last_with = &with[7][0];
        let last_without = &without[7][0];
        assert!(last_with.velocity.norm() < 0.05, "{:?}", last_with.velocity);
        assert!(
            (last_without.velocity.z + 1.5).abs() < 0.2,
            "{:?}",
            last_without.velocity
        );
        // Output is back in the current camera frame either way.
        assert!((last_with.camera_box.location.z - (30.0 - 10.5)).abs() < 0.05);
        assert!(with.iter().all(|f| f.len() == 1 && f[0].id == 1));
        let err = track_sequence(&frames, Some(&poses[..3]), &TrackerConfig::default());
        assert!(matches!(err, Err(TrackerError::Input(_))));
    }

    #[test]
    fn classes_and_invalid_detections() {
        let mut tracker = Tracker::new(TrackerConfig::default());
        tracker.update(&[car(0.0, 10.0, 0.0)], None);
        let mut walker = car(0.0, 10.0, 0.0);
        walker.class = ObjectClass::Pedestrian;
        let out = tracker.update(&[walker.clone()], None);
        assert_eq!(out.len(), 1);
        assert_eq!((out[0].id, &out[0].class), (2, &ObjectClass::Pedestrian));

        let mut bad = car(0.0, 10.0, 0.0);
        bad.camera_box.h = f64::NAN;
        let mut negative = car(3.0, 10.0, 0.0);
        negative.camera_box.w = -1.0;
        tracker.update(&[bad, negative, walker], None);
        assert_eq!(tracker.dropped_invalid(), 2);

        // IoU metric: a far detection cannot match.
        let iou = TrackerConfig::single(ClassTrackerConfig {
            metric: AssociationMetric::Iou3d,
            threshold: 0.01,
            ..ClassTrackerConfig::car()
        });
        let mut tracker = Tracker::new(iou);
        tracker.update(&[car(0.0, 10.0, 0.0)], None);
        let out = tracker.update(&[car(6.0, 10.0, 0.0)], None);
        assert_eq!(out[0].id, 2);
    }
}
