//! `prepare` on hand-made layouts with known motion: ground truth, compat switch, bad input,
//! resumability.

use std::path::Path;

use cmflow_geometry::{Transform3, Vec3};
use cmflow_samples::fixture::{self, FixtureFrame, FixtureObject, lidar_yaw, radar_point, upright_box};
use cmflow_samples::{PrepareConfig, PrepareError, PrepareOptions, Progress, Sample, SampleStore, prepare};
use cmflow_supervision::Compat;
use cmflow_vod::{ClipSet, ObjectClass, Split, VodLayout};

/// Two frames: the ego drives 0.6 m forward and turns 0.03 rad; a car moves 0.9 m along its
/// heading and turns 0.04 rad (in the odom frame); a parked car; a car whose track ends.
struct TwoFrames {
    frames: Vec<FixtureFrame>,
    ego: [Transform3; 2],
    car_motion_odom: Transform3,
    /// Indices of pc1 (after filtering, order kept) in the lower and upper half of the car.
    lower: Vec<usize>,
    upper: Vec<usize>,
    parked: Vec<usize>,
    vanishing: Vec<usize>,
    background: Vec<usize>,
}

fn two_frames() -> TwoFrames {
    let ego1 = Transform3::from_parts(lidar_yaw(0.1), Vec3::new(5.0, 2.0, 0.0)).unwrap();
    let ego2 = ego1 * Transform3::from_parts(lidar_yaw(0.03), Vec3::new(0.6, 0.01, 0.0)).unwrap();
    let size = Vec3::new(4.0, 1.8, 1.6);
    let car1 = upright_box(Vec3::new(15.0, 1.0, -0.4), 0.3, size);
    let car1_odom = car1.transformed(&ego1);
    let car_motion_odom = {
        let c = car1_odom.centre;
        let to_origin = Transform3::from_parts(cmflow_geometry::Mat3::identity(), -c).unwrap();
        let back = Transform3::from_parts(
            cmflow_geometry::Mat3::identity(),
            c + car1_odom.rotation.column(0) * 0.9,
        )
        .unwrap();
        back * Transform3::from_parts(lidar_yaw(0.04), Vec3::zeros()).unwrap() * to_origin
    };
    let car2 = car1_odom.transformed(&car_motion_odom).transformed(&ego2.inverse());
    let parked1 = upright_box(Vec3::new(25.0, -4.0, -0.5), -0.2, size);
    let parked2 = parked1.transformed(&(ego2.inverse() * ego1));
    let gone1 = upright_box(Vec3::new(30.0, 6.0, -0.5), 1.0, size);

    let mut points = Vec::new();
    let idx = |points: &mut Vec<_>, p: Vec3| {
        points.push(radar_point(p, 0.0));
        points.len() - 1
    };
    let local = |b: &cmflow_geometry::OrientedBox, x: f64, y: f64, z: f64| b.centre + b.rotation * Vec3::new(x, y, z);
    let lower: Vec<usize> = [(-1.5, 0.5, -0.6), (0.0, -0.7, -0.3), (1.8, 0.0, -0.1)]
        .iter()
        .map(|&(x, y, z)| idx(&mut points, local(&car1, x, y, z)))
        .collect();
    let upper: Vec<usize> = [(-1.0, 0.2, 0.2), (1.0, -0.3, 0.7)]
        .iter()
        .map(|&(x, y, z)| idx(&mut points, local(&car1, x, y, z)))
        .collect();
    let parked: Vec<usize> = [(0.0, 0.0, -0.5), (1.0, 0.5, -0.2)]
        .iter()
        .map(|&(x, y, z)| idx(&mut points, local(&parked1, x, y, z)))
        .collect();
    let vanishing: Vec<usize> = [(0.0, 0.0, -0.5)]
        .iter()
        .map(|&(x, y, z)| idx(&mut points, local(&gone1, x, y, z)))
        .collect();
    let background: Vec<usize> = [
        Vec3::new(40.0, -10.0, 1.0),
        Vec3::new(8.0, 3.0, -1.0),
        Vec3::new(60.0, 20.0, 2.0),
    ]
    .iter()
    .map(|p| idx(&mut points, *p))
    .collect();
    // Filtered out: behind the FoV, above the height band, and a NaN (dropped by the reader).
    points.push(radar_point(Vec3::new(5.0, 30.0, 0.0), 0.0));
    points.push(radar_point(Vec3::new(20.0, 0.0, 3.5), 0.0));
    points.push(radar_point(Vec3::new(f64::NAN, 0.0, 0.0), 0.0));

    let frame2_points = vec![radar_point(Vec3::new(10.0, 0.0, 0.0), 0.0); 4];
    let obj = |track_id, bbox| FixtureObject {
        track_id,
        class: ObjectClass::Car,
        bbox,
    };
    TwoFrames {
        frames: vec![
            FixtureFrame {
                frame: 100,
                odom_from_radar: ego1,
                points,
                objects: vec![obj(7, car1), obj(8, parked1), obj(9, gone1)],
            },
            FixtureFrame {
                frame: 101,
                odom_from_radar: ego2,
                points: frame2_points,
                objects: vec![obj(8, parked2), obj(7, car2)],
            },
        ],
        ego: [ego1, ego2],
        car_motion_odom,
        lower,
        upper,
        parked,
        vanishing,
        background,
    }
}

fn options(root: &Path, store: &Path, clips: ClipSet, compat: Compat) -> PrepareOptions {
    PrepareOptions {
        root: root.to_owned(),
        store: store.to_owned(),
        splits: vec![Split::Test],
        clips,
        tracks: None,
        flow: None,
        config: PrepareConfig {
            compat,
            image_size: Some([1936, 1216]),
            ..PrepareConfig::default()
        },
    }
}

fn quiet(_: Progress) {}

fn v(p: &[f32]) -> Vec3 {
    Vec3::new(p[0] as f64, p[1] as f64, p[2] as f64)
}

#[test]
fn ground_truth_of_a_known_motion_in_both_compat_settings() {
    let fx = two_frames();
    let dir = tempfile::tempdir().unwrap();
    let root = dir.path().join("vod");
    fixture::write_layout(&root, &fx.frames, false).unwrap();
    let clips = fixture::split_file(&root, &[("c", 100, 101, "test")]).unwrap();
    let radar2_from_radar1 = fx.ego[1].inverse() * fx.ego[0];
    let box_flow = fx.ego[1].inverse() * fx.car_motion_odom * fx.ego[0];

    for compat in [Compat::Fixed, Compat::Official] {
        let store = dir.path().join(format!("store-{compat:?}"));
        let report = prepare(&options(&root, &store, clips.clone(), compat), &quiet).unwrap();
        assert_eq!(report.dropped_non_finite, 1);
        assert_eq!(report.boxes.unmatched, 1, "the track that ends is skipped");
        let sample = Sample::read(&SampleStore::new(&store).sample_path(Split::Test, "c", 100, 101)).unwrap();
        assert_eq!(sample.pc1.len(), 11, "FoV, height and NaN filters");
        let t: Vec<f64> = sample.radar2_from_radar1.iter().map(|x| *x as f64).collect();
        let t = Transform3::from_row_major(&t).unwrap();
        assert!((t.matrix() - radar2_from_radar1.matrix()).abs().max() < 1e-6);

        let flow = sample.gt_flow.as_ref().unwrap();
        let stat = sample.gt_static.as_ref().unwrap();
        let moving: Vec<usize> = match compat {
            Compat::Fixed => fx.lower.iter().chain(&fx.upper).copied().collect(),
            // The official code takes the bottom centre as the centre: the upper half falls out.
            Compat::Official => fx.lower.clone(),
        };
        for i in 0..sample.pc1.len() {
            let p = v(&sample.pc1[i]);
            let expected = if moving.contains(&i) {
                box_flow.apply(&p) - p
            } else {
                radar2_from_radar1.apply(&p) - p
            };
            let err = (v(&flow[i]) - expected).norm();
            assert!(err < 1e-5, "{compat:?} point {i}: flow error {err}");
            assert_eq!(stat[i] == 0, moving.contains(&i), "{compat:?} point {i} moving flag");
        }
        for i in fx.parked.iter().chain(&fx.vanishing).chain(&fx.background) {
            assert_eq!(stat[*i], 1);
        }
        let manifest = SampleStore::new(&store).read_manifest(Split::Test).unwrap();
        assert_eq!(manifest.samples.len(), 1);
        assert_eq!(manifest.samples[0].moving, Some(moving.len()));
        assert_eq!(manifest.config.compat, compat);
    }
}

#[test]
fn no_moving_points_in_a_labelled_split_fails_loudly() {
    let mut fx = two_frames();
    // Remove the moving car: everything left is static.
    for f in &mut fx.frames {
        f.objects.retain(|o| o.track_id != 7);
    }
    let dir = tempfile::tempdir().unwrap();
    let root = dir.path().join("vod");
    fixture::write_layout(&root, &fx.frames, false).unwrap();
    let clips = fixture::split_file(&root, &[("c", 100, 101, "test")]).unwrap();
    let err = prepare(&options(&root, &dir.path().join("s"), clips, Compat::Fixed), &quiet).unwrap_err();
    assert!(
        matches!(err, PrepareError::NoMovingPoints { split: Split::Test, .. }),
        "{err}"
    );
    assert!(err.to_string().contains("#16"));
}

#[test]
fn bad_input_gives_errors_that_name_the_file() {
    let fx = two_frames();
    let dir = tempfile::tempdir().unwrap();
    type Damage = fn(&VodLayout);
    let cases: [(&str, Damage); 5] = [
        ("truncated", |l| std::fs::write(l.radar_scan(101), [0u8; 29]).unwrap()),
        ("missing calib", |l| std::fs::remove_file(l.radar_calib(100)).unwrap()),
        ("malformed pose", |l| {
            std::fs::write(l.pose(101), "{\"odomToCamera\": [1, 2,\n").unwrap()
        }),
        ("missing label", |l| std::fs::remove_file(l.label(101)).unwrap()),
        ("label columns", |l| {
            std::fs::write(l.label(100), "Car 1 0 0\n").unwrap()
        }),
    ];
    for (k, (what, damage)) in cases.iter().enumerate() {
        let root = dir.path().join(format!("vod{k}"));
        fixture::write_layout(&root, &fx.frames, false).unwrap();
        let clips = fixture::split_file(&root, &[("c", 100, 101, "test")]).unwrap();
        let layout = VodLayout::new(&root);
        damage(&layout);
        let store = dir.path().join(format!("store{k}"));
        let err = prepare(&options(&root, &store, clips, Compat::Fixed), &quiet)
            .unwrap_err()
            .to_string();
        assert!(err.contains(&root.display().to_string()), "{what}: {err}");
        assert!(
            !store.join("test/c/00100_00101.safetensors").exists(),
            "{what}: no partial output"
        );
        assert!(!store.join("test/manifest.json").exists(), "{what}: no manifest");
    }
}

#[test]
fn empty_frames_are_skipped_and_counted() {
    let mut fx = two_frames();
    fx.frames.push(FixtureFrame {
        frame: 102,
        odom_from_radar: fx.ego[1],
        points: vec![radar_point(Vec3::new(-5.0, 0.0, 0.0), 0.0)],
        objects: Vec::new(),
    });
    let dir = tempfile::tempdir().unwrap();
    let root = dir.path().join("vod");
    fixture::write_layout(&root, &fx.frames, false).unwrap();
    let clips = fixture::split_file(&root, &[("c", 100, 102, "test")]).unwrap();
    let report = prepare(&options(&root, &dir.path().join("s"), clips, Compat::Fixed), &quiet).unwrap();
    assert_eq!(report.summaries[0].pairs, 1);
    assert_eq!(report.summaries[0].skipped_empty, 1);
}

#[test]
fn rerun_resumes_and_rejects_a_changed_config() {
    let frames = fixture::drive(0, 12, 3, 120, 5);
    let dir = tempfile::tempdir().unwrap();
    let root = dir.path().join("vod");
    fixture::write_layout(&root, &frames, false).unwrap();
    let clips = fixture::split_file(&root, &[("a", 0, 5, "val"), ("b", 6, 11, "test")]).unwrap();
    let store = dir.path().join("store");
    let mut opts = options(&root, &store, clips, Compat::Fixed);
    opts.splits = vec![Split::Val, Split::Test];
    let first = prepare(&opts, &quiet).unwrap();
    assert_eq!((first.written, first.reused), (10, 0));
    let sample_path = SampleStore::new(&store).sample_path(Split::Test, "b", 8, 9);
    let before = std::fs::read(&sample_path).unwrap();
    // A killed run: one sample gone, one manifest gone.
    std::fs::remove_file(SampleStore::new(&store).sample_path(Split::Val, "a", 2, 3)).unwrap();
    std::fs::remove_file(SampleStore::new(&store).manifest_path(Split::Test)).unwrap();
    let second = prepare(&opts, &quiet).unwrap();
    assert_eq!((second.written, second.reused), (1, 9));
    assert_eq!(std::fs::read(&sample_path).unwrap(), before, "deterministic output");
    assert_eq!(first.summaries, second.summaries);
    // A store from an older cmflow: its prepare.toml lacks a section that today's defaults fill.
    let config_path = SampleStore::new(&store).config_path();
    let written = std::fs::read_to_string(&config_path).unwrap();
    let older = written.replace("[doppler_check]\nenabled = true\nmin_separation = 0.15\n", "");
    assert_ne!(older, written, "{written}");
    std::fs::write(&config_path, older).unwrap();
    assert!(matches!(
        prepare(&opts, &quiet),
        Err(PrepareError::ConfigMismatch { .. })
    ));
    std::fs::write(&config_path, written).unwrap();
    opts.config.moving_threshold = 0.1;
    assert!(matches!(
        prepare(&opts, &quiet),
        Err(PrepareError::ConfigMismatch { .. })
    ));
}

#[test]
fn train_split_with_lidar_tracks_stores_foreground_labels() {
    let fx = two_frames();
    let dir = tempfile::tempdir().unwrap();
    let root = dir.path().join("vod");
    fixture::write_layout(&root, &fx.frames, false).unwrap();
    let clips = fixture::split_file(&root, &[("c", 100, 101, "train")]).unwrap();
    // The annotated boxes rewritten as AB3DMOT tracks (17 columns, score 0.6), in
    // label_track_pre's CLIP/FRAME.txt layout.
    let tracks = dir.path().join("tracks");
    for frame in [100, 101] {
        let mut labels = cmflow_vod::read_labels(&VodLayout::new(&root).label(frame)).unwrap();
        for l in &mut labels {
            l.score = 0.6;
            l.truncated = -1.0;
        }
        let path = tracks.join("c").join(format!("{frame:05}.txt"));
        cmflow_vod::write_labels(&path, &labels, cmflow_vod::LabelColumns::Ab3dmot).unwrap();
    }
    let store = dir.path().join("store");
    let mut opts = options(&root, &store, clips, Compat::Fixed);
    opts.splits = vec![Split::Train];
    opts.tracks = Some(cmflow_samples::TrackSource::Precomputed(tracks.clone()));
    let report = prepare(&opts, &quiet).unwrap();
    let sample = Sample::read(&SampleStore::new(&store).sample_path(Split::Train, "c", 100, 101)).unwrap();
    // The fixture has annotations for every frame, so the train sample also carries ground
    // truth, and prepare scores the pseudo labels against it.
    assert!(sample.gt_static.is_some() && sample.gt_fg.is_some());
    let quality = report.quality.expect("quality report");
    let lidar = quality.lidar.expect("LiDAR label scored");
    assert_eq!((lidar.true_moving, lidar.false_moving, lidar.missed_moving), (5, 0, 0));
    assert_eq!(quality.foreground.unwrap().recall(), Some(1.0));
    assert!(quality.foreground_flow_epe.unwrap() < 1e-5);
    let fg = sample.fg_mask.as_ref().unwrap();
    let score = sample.fg_score.as_ref().unwrap();
    let in_tracked_boxes: Vec<usize> = fx.lower.iter().chain(&fx.upper).chain(&fx.parked).copied().collect();
    for i in 0..sample.pc1.len() {
        assert_eq!(fg[i] == 1, in_tracked_boxes.contains(&i), "point {i}");
        assert_eq!(score[i], if fg[i] == 1 { 0.6 } else { 0.0 });
    }
    let box_flow = fx.ego[1].inverse() * fx.car_motion_odom * fx.ego[0];
    let p = v(&sample.pc1[fx.upper[0]]);
    assert!((v(&sample.fg_flow.as_ref().unwrap()[fx.upper[0]]) - (box_flow.apply(&p) - p)).norm() < 1e-5);

    // A frame without a track file has no objects (tracks are optional per frame).
    std::fs::remove_file(tracks.join("c/00101.txt")).unwrap();
    let store2 = dir.path().join("store2");
    opts.store = store2.clone();
    prepare(&opts, &quiet).unwrap();
    let sample = Sample::read(&SampleStore::new(&store2).sample_path(Split::Train, "c", 100, 101)).unwrap();
    assert!(sample.fg_mask.unwrap().iter().all(|m| *m == 0));
}
