//! The pre-#17 behaviour stays available: with one setting for every class
//! ([`TrackerConfig::single`]), a mixed-class sequence is tracked exactly as the single-setting
//! tracker did. The golden file was written by that tracker (commit 12f2b67) on this scene.

use cmflow_geometry::{CameraBox, Mat3, Transform3, Vec3};
use cmflow_tracker::synthetic::{SplitMix, detection_sequence};
use cmflow_tracker::{
    ClassTrackerConfig, Detection, TrackerConfig, VOD_IMAGE_SIZE, track_sequence, write_kitti_tracking,
};
use cmflow_vod::ObjectClass;

const FRAMES: usize = 40;

/// Six cars in lanes, four pedestrians walking across and two cyclists riding along, with
/// position noise and one detection in eight missed; the camera drives forward 0.5 m/frame.
fn mixed_scene() -> (Vec<Vec<Detection>>, Vec<Transform3>) {
    let mut frames = detection_sequence(6, FRAMES, 0.1, 11);
    let mut rng = SplitMix(5);
    let walkers: Vec<(ObjectClass, Vec3, Vec3, [f64; 3])> = (0..6)
        .map(|k| {
            let (class, velocity, size) = if k < 4 {
                (ObjectClass::Pedestrian, Vec3::new(0.12, 0.0, 0.02), [0.8, 0.6, 1.7])
            } else {
                (ObjectClass::Cyclist, Vec3::new(0.0, 0.0, 0.6), [1.8, 0.6, 1.7])
            };
            let start = Vec3::new(-6.0 + 3.0 * k as f64, 1.6, 12.0 + 2.5 * k as f64);
            (class, start, velocity, size)
        })
        .collect();
    for (f, frame) in frames.iter_mut().enumerate() {
        frame.retain(|_| rng.unit() > 0.125);
        for (class, start, velocity, [l, w, h]) in &walkers {
            if rng.unit() < 0.125 {
                continue;
            }
            let mut location = start + velocity * f as f64;
            location.x += rng.uniform(-0.08, 0.08);
            location.z += rng.uniform(-0.08, 0.08);
            frame.push(Detection {
                class: class.clone(),
                camera_box: CameraBox {
                    h: *h,
                    w: *w,
                    l: *l,
                    location,
                    rotation_y: -std::f64::consts::FRAC_PI_2 + rng.uniform(-0.1, 0.1),
                },
                score: rng.uniform(0.3, 1.0),
            });
        }
    }
    let poses = (0..FRAMES)
        .map(|k| Transform3::from_parts(Mat3::identity(), Vec3::new(0.0, 0.0, 0.5 * k as f64)))
        .collect::<Result<Vec<_>, _>>()
        .expect("a rotation-free pose is valid");
    (frames, poses)
}

fn tracked_text(config: &TrackerConfig) -> String {
    let (frames, poses) = mixed_scene();
    let tracked = track_sequence(&frames, Some(&poses), config).expect("poses match frames");
    let per_frame: Vec<(u32, Vec<_>)> = (0u32..).zip(tracked).collect();
    let dir = tempfile::tempdir().expect("temp dir");
    let path = dir.path().join("mixed.txt");
    write_kitti_tracking(&path, &per_frame, None, VOD_IMAGE_SIZE).expect("write tracks");
    std::fs::read_to_string(&path).expect("read tracks")
}

#[test]
fn single_car_setting_reproduces_the_single_setting_tracker() {
    let golden = include_str!("data/single_setting_golden.txt");
    let text = tracked_text(&TrackerConfig::single(ClassTrackerConfig::car()));
    assert!(
        text == golden,
        "output differs from the single-setting tracker's:\n{text}"
    );
}

#[test]
fn per_class_defaults_change_pedestrian_and_cyclist_tracks_only() {
    let golden = include_str!("data/single_setting_golden.txt");
    let text = tracked_text(&TrackerConfig::default());
    let of_class = |t: &str, class: &str| -> Vec<String> {
        t.lines()
            .filter(|l| l.split(' ').nth(2) == Some(class))
            .map(str::to_owned)
            .collect()
    };
    // Cars keep the car setting, so their boxes are the same (ids may shift, since the other
    // classes now start and end tracks differently); the other classes change.
    let strip_id = |lines: Vec<String>| -> Vec<String> {
        lines
            .iter()
            .map(|l| {
                l.split(' ')
                    .enumerate()
                    .filter(|(i, _)| *i != 1)
                    .map(|(_, w)| w)
                    .collect::<Vec<_>>()
                    .join(" ")
            })
            .collect()
    };
    assert_eq!(strip_id(of_class(&text, "Car")), strip_id(of_class(golden, "Car")));
    assert_ne!(of_class(&text, "Pedestrian"), of_class(golden, "Pedestrian"));
    assert_ne!(of_class(&text, "Cyclist"), of_class(golden, "Cyclist"));
}
