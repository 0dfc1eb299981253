//! End-to-end checks of the simulator on small runs: determinism, labels against the truth,
//! radar statistics, and the dense optical-flow ground truth.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use cmflow_geometry::{BoxCentre, OrientedBox, Vec3, rot_z};
use cmflow_sim::{Preset, SimConfig, read_ego_gt, read_frame_gt, read_true_pose, simulate};
use cmflow_vod::{ClipSet, Split, VodLayout, read_calib, read_flo, read_labels, read_lidar_bin, read_radar_bin};

fn files(root: &Path) -> BTreeMap<PathBuf, Vec<u8>> {
    let mut out = BTreeMap::new();
    let mut stack = vec![root.to_path_buf()];
    while let Some(dir) = stack.pop() {
        for entry in std::fs::read_dir(&dir).unwrap() {
            let path = entry.unwrap().path();
            if path.is_dir() {
                stack.push(path);
            } else {
                out.insert(
                    path.strip_prefix(root).unwrap().to_path_buf(),
                    std::fs::read(&path).unwrap(),
                );
            }
        }
    }
    out
}

fn tiny(seed: u64) -> (tempfile::TempDir, SimConfig) {
    let dir = tempfile::tempdir().unwrap();
    let config = SimConfig::preset(Preset::Tiny, seed);
    simulate(&config, dir.path(), &|_, _| {}).unwrap();
    (dir, config)
}

#[test]
fn same_seed_gives_byte_identical_trees_and_the_vod_layout() {
    let (a, config) = tiny(11);
    let b = tempfile::tempdir().unwrap();
    // A different thread count must not change anything.
    rayon::ThreadPoolBuilder::new()
        .num_threads(1)
        .build()
        .unwrap()
        .install(|| simulate(&config, b.path(), &|_, _| {}).unwrap());
    let (fa, fb) = (files(a.path()), files(b.path()));
    assert_eq!(fa.keys().collect::<Vec<_>>(), fb.keys().collect::<Vec<_>>());
    for (path, bytes) in &fa {
        assert!(bytes == &fb[path], "{} differs", path.display());
    }
    let (c, _) = tiny(12);
    assert_ne!(files(c.path()), fa, "another seed gives another log");

    // Layout: every frame of every clip has its files; the split file names the clips.
    let layout = VodLayout::new(a.path());
    let clips = ClipSet::read(&a.path().join("splits.toml")).unwrap();
    let mut frames = Vec::new();
    for split in Split::ALL {
        let of = clips.clips_of(split);
        assert_eq!(of.len(), 1, "tiny has one clip per split");
        frames.extend(of[0].1.frames());
    }
    frames.sort_unstable();
    assert_eq!(frames, (0..24).collect::<Vec<_>>(), "gap-free global numbering");
    let times = cmflow_vod::read_timestamps(&layout.timestamps()).unwrap();
    assert_eq!(times.len(), 24);
    for &f in &frames {
        for p in [
            layout.radar_scan(f),
            layout.radar_calib(f),
            layout.lidar_scan(f),
            layout.lidar_calib(f),
            layout.image(f),
            layout.pose(f),
            layout.label(f),
        ] {
            assert!(p.is_file(), "{} missing", p.display());
        }
        let radar = read_radar_bin(&layout.radar_scan(f)).unwrap().points;
        let gt = read_frame_gt(a.path(), f).unwrap();
        assert_eq!(gt.points.len(), radar.len());
        // The image size in the JPEG header matches the calib's principal point scale.
        let (w, h) = cmflow_vod::image_size(&layout.image(f)).unwrap();
        let calib = read_calib(&layout.radar_calib(f)).unwrap();
        assert!((calib.p2[(0, 2)] / f64::from(w) - 961.272442 / 1936.0).abs() < 1e-9);
        assert!((calib.p2[(1, 2)] / f64::from(h) - 624.89592 / 1216.0).abs() < 1e-9);
    }
}

#[test]
fn labels_reproduce_the_true_boxes_and_ego_motion_matches_the_poses() {
    let (dir, _) = tiny(5);
    let layout = VodLayout::new(dir.path());
    let mut checked = 0;
    for f in 0..24 {
        let calib = read_calib(&layout.radar_calib(f)).unwrap();
        let lidar = read_calib(&layout.lidar_calib(f)).unwrap();
        let radar_from_lidar = calib.sensor_from_rect().compose(&lidar.rect_from_sensor()).rotation();
        let gt = read_frame_gt(dir.path(), f).unwrap();
        let labels = read_labels(&layout.label(f)).unwrap();
        assert_eq!(labels.len(), gt.meta.objects.iter().filter(|o| o.labelled).count());
        for label in &labels {
            let truth = gt.meta.objects.iter().find(|o| o.track_id == label.track_id).unwrap();
            let b = OrientedBox::from_camera_label(
                &label.camera_box(),
                &calib.sensor_from_rect(),
                &radar_from_lidar,
                BoxCentre::BottomCentre,
            );
            assert!((b.centre - Vec3::from(truth.centre_radar)).norm() < 1e-6);
            let rotation = radar_from_lidar * rot_z(truth.yaw_lidar);
            assert!((b.rotation - rotation).abs().max() < 1e-6);
            checked += 1;
        }
        // The true ego transform is what the true poses imply (SPEC §1.3).
        if let Some(t) = read_ego_gt(dir.path(), f).unwrap() {
            let p1 = read_true_pose(dir.path(), f)
                .unwrap()
                .compose(&calib.camera_from_sensor);
            let p2 = read_true_pose(dir.path(), f + 1)
                .unwrap()
                .compose(&calib.camera_from_sensor);
            let expected = p2.inverse().compose(&p1);
            assert!((t.matrix() - expected.matrix()).abs().max() < 1e-9);
            // The recorded pose is close to the truth, and its relative motion very close.
            let rec1 = cmflow_vod::read_pose(&layout.pose(f))
                .unwrap()
                .unwrap()
                .odom_from_camera;
            let rec2 = cmflow_vod::read_pose(&layout.pose(f + 1))
                .unwrap()
                .unwrap()
                .odom_from_camera;
            let rec = rec2
                .compose(&calib.camera_from_sensor)
                .inverse()
                .compose(&rec1.compose(&calib.camera_from_sensor));
            let far = Vec3::new(80.0, 10.0, 0.0);
            assert!((rec.apply(&far) - t.apply(&far)).norm() < 0.03);
            assert!((rec1.translation() - read_true_pose(dir.path(), f).unwrap().translation()).norm() < 0.2);
        }
    }
    assert!(checked > 10, "only {checked} labels checked");
}

#[test]
fn radar_statistics_land_in_the_vod_bands() {
    let dir = tempfile::tempdir().unwrap();
    let mut config = SimConfig::preset(Preset::Demo, 3);
    config.clips.lengths = vec![40; 4];
    config.clips.splits = vec![Split::Train, Split::Train, Split::Val, Split::Test];
    config.camera.enabled = false;
    config.lidar.enabled = false;
    let s = simulate(&config, dir.path(), &|_, _| {}).unwrap();
    println!("{s}");
    let median = s.points_per_frame[2] as f64;
    assert!((222.0 * 0.75..=222.0 * 1.25).contains(&median), "median {median}");
    assert!(
        (0.05..=0.15).contains(&s.fraction_moving),
        "moving {}",
        s.fraction_moving
    );
    assert!((15.0..=35.0).contains(&s.median_range_m), "range {}", s.median_range_m);
    assert!(s.fraction_beyond_50m > 0.08 && s.max_range_m > 90.0);
    assert!(
        s.fraction_ghost > 0.0 && s.fraction_ghost < 0.25,
        "ghosts {}",
        s.fraction_ghost
    );
    assert!(s.box_mask_agreement >= 0.99, "agreement {}", s.box_mask_agreement);
    assert!(s.box_flow_mean_error_m < 0.01);
    // v_r: static points ahead of a forward-moving car approach the sensor; the compensated
    // radial velocity of a clean static return is precise (σ 0.01 m/s), and only the returns
    // flagged as Doppler outliers in `sim_gt/` carry the heavy tail.
    let layout = VodLayout::new(dir.path());
    let (mut approaching, mut static_ahead) = (0, 0);
    let (mut real, mut outliers, mut large_outliers) = (0usize, 0usize, 0usize);
    for f in 0..40 {
        let gt = read_frame_gt(dir.path(), f).unwrap();
        let pts = read_radar_bin(&layout.radar_scan(f)).unwrap().points;
        for (p, g) in pts.iter().zip(&gt.points) {
            if g.ghost {
                assert!(!g.doppler_outlier && !g.micro_doppler && g.object_id == -1);
                continue;
            }
            real += 1;
            outliers += usize::from(g.doppler_outlier);
            if g.doppler_outlier {
                large_outliers += usize::from(p.v_r_compensated.abs() > 0.3);
                continue;
            }
            assert!(
                !g.micro_doppler || (g.object_id >= 0 && g.moving),
                "micro-Doppler off a mover"
            );
            if !g.moving {
                assert!(
                    p.v_r_compensated.abs() < 0.06,
                    "clean static return at {}",
                    p.v_r_compensated
                );
            }
            if !g.moving && gt.meta.ego_speed_mps >= 2.0 && p.x > 10.0 && p.y.abs() < p.x * 0.3 {
                static_ahead += 1;
                approaching += usize::from(p.v_r < 0.0);
            }
        }
    }
    assert!(approaching as f64 > 0.95 * static_ahead as f64 && static_ahead > 100);
    let rate = outliers as f64 / real as f64;
    assert!(
        (config.radar.doppler_outlier_rate - rate).abs() < 0.02,
        "outlier rate {rate}"
    );
    // Laplace with a 1 m/s scale: P(|e| > 0.3) = e^-0.3 ≈ 0.74 (less a little, for static
    // returns whose compensated velocity is the error itself).
    let tail = large_outliers as f64 / outliers as f64;
    assert!((0.65..0.82).contains(&tail), "outlier tail {tail}");
}

#[test]
fn optical_flow_gt_matches_the_reprojected_motion_of_static_lidar_points() {
    let dir = tempfile::tempdir().unwrap();
    let mut config = SimConfig::preset(Preset::Tiny, 9);
    config.clips.lengths = vec![3, 3, 3];
    config.camera.scale = 0.25;
    simulate(&config, dir.path(), &|_, _| {}).unwrap();
    let layout = VodLayout::new(dir.path());
    let mut errors = Vec::new();
    for f in [0, 1, 3, 4] {
        let flow = read_flo(&dir.path().join(format!("sim_gt/flow/{:05}.flo", f))).unwrap();
        let lidar = read_calib(&layout.lidar_calib(f)).unwrap();
        let radar = read_calib(&layout.radar_calib(f)).unwrap();
        let gt = read_frame_gt(dir.path(), f).unwrap();
        let odom1 = read_true_pose(dir.path(), f).unwrap();
        let odom2 = read_true_pose(dir.path(), f + 1).unwrap();
        let cam2_from_cam1 = odom2.inverse().compose(&odom1);
        let radar_from_lidar = radar.sensor_from_rect().compose(&lidar.rect_from_sensor());
        let radar_from_lidar_rot = radar_from_lidar.rotation();
        let boxes: Vec<OrientedBox> = gt
            .meta
            .objects
            .iter()
            .map(|o| OrientedBox {
                centre: Vec3::from(o.centre_radar),
                rotation: radar_from_lidar_rot * rot_z(o.yaw_lidar),
                extent: Vec3::from(o.size) + Vec3::repeat(0.5),
            })
            .collect();
        for p in read_lidar_bin(&layout.lidar_scan(f)).unwrap().points {
            let p = Vec3::new(f64::from(p.x), f64::from(p.y), f64::from(p.z));
            if boxes.iter().any(|b| b.contains(&radar_from_lidar.apply(&p))) {
                continue; // points on objects move with them
            }
            let q1 = lidar.rect_from_sensor().apply(&p);
            let (Some(px1), Some(px2)) = (lidar.project_rect(&q1), lidar.project_rect(&cam2_from_cam1.apply(&q1)))
            else {
                continue;
            };
            let (x, y) = (px1.u.round(), px1.v.round());
            if x < 0.0 || y < 0.0 || x >= f64::from(flow.width) || y >= f64::from(flow.height) {
                continue;
            }
            // Expected flow of pixel (x, y): the LiDAR point's motion, shifted by the
            // sub-pixel offset between the point and the pixel centre.
            let (du, dv) = flow.at(x as u32, y as u32);
            let eu = px2.u - px1.u;
            let ev = px2.v - px1.v;
            errors.push(((f64::from(du) - eu).powi(2) + (f64::from(dv) - ev).powi(2)).sqrt());
        }
    }
    errors.sort_by(f64::total_cmp);
    assert!(errors.len() > 500, "{} points", errors.len());
    let median = errors[errors.len() / 2];
    let p80 = errors[errors.len() * 8 / 10];
    assert!(median < 0.1 && p80 < 0.5, "median {median} px, p80 {p80} px");
}

/// `tj4d-like` is as dense as TJ4DRadSet's radar (2,300–3,200 returns a frame there), an order
/// of magnitude above the VoD-like presets, and its TJ4D layout reads back frame for frame.
#[test]
fn the_tj4d_like_preset_is_dense_and_writes_the_tj4d_layout() {
    let dir = tempfile::tempdir().unwrap();
    let mut config = SimConfig::preset(Preset::Tj4dLike, 1);
    config.clips.lengths = vec![2, 2, 2];
    config.gt.optical_flow = false;
    let summary = cmflow_sim::simulate_into(&config, dir.path(), cmflow_sim::OutputLayout::Tj4d, &|_, _| {}).unwrap();
    let [_, median, _] = summary.raw_points_per_frame;
    assert!((1_800..=3_500).contains(&median), "{median} raw returns a frame");
    let log = cmflow_vod::tj4d::Tj4dLayout::new(dir.path());
    let clips = log.clips().unwrap();
    let frames: Vec<u32> = Split::ALL
        .iter()
        .flat_map(|s| clips.clips_of(*s))
        .flat_map(|(_, r)| r.frames())
        .collect();
    assert_eq!(frames.len(), 6);
    for frame in frames {
        let scan = cmflow_vod::tj4d::read_tj4d_radar(&log.radar_scan(frame)).unwrap();
        assert!(scan.points.len() > 1_000, "frame {frame}: {}", scan.points.len());
        read_calib(&log.calib(frame)).unwrap();
        read_labels(&log.labels(frame)).unwrap();
    }
    assert!(!dir.path().join("radar").exists(), "no VoD folders in a TJ4D log");
}
