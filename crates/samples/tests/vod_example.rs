//! The sample path on the real VoD frames of `../shared/data/vod-example`.

use cmflow_geometry::Vec3;
use cmflow_samples::frame::{AnnotationFile, FrameRequest};
use cmflow_samples::{PrepareConfig, build_sample, load_frame};
use cmflow_vod::{VodLayout, read_calib, read_pose, read_radar_bin, testing};

fn layout() -> Option<VodLayout> {
    testing::shared_dir().map(|shared| VodLayout::new(shared.join("data/vod-example")))
}

#[test]
fn real_frame_filters_and_pairs_with_itself() {
    let Some(layout) = layout() else { return };
    let config = PrepareConfig::default();
    let req = FrameRequest {
        frame: 549,
        odom_from_camera: read_pose(&layout.pose(549)).unwrap().unwrap().odom_from_camera,
        pose_filled: false,
        annotations: Some(AnnotationFile {
            path: layout.label(549),
            required: true,
        }),
        tracks: None,
        time: None,
        config: &config,
    };
    let frame = load_frame(&layout, &req).unwrap();
    assert_eq!(frame.raw_points, 322);
    let calib = read_calib(&layout.radar_calib(549)).unwrap();
    let raw = read_radar_bin(&layout.radar_scan(549)).unwrap().points;
    let expected = raw
        .iter()
        .filter(|p| {
            let q = Vec3::new(p.x as f64, p.y as f64, p.z as f64);
            let px = calib.project(&q).unwrap();
            let (u, v) = (px.u.round(), px.v.round());
            u > 0.0 && u <= 1936.0 && v > 0.0 && v <= 1216.0 && (-3.0..=3.0).contains(&q.z)
        })
        .count();
    assert_eq!(frame.points.len(), expected);
    assert!(expected > 100 && expected < 322, "{expected} points after the filter");
    assert_eq!(
        frame.annotations.as_ref().unwrap().labels.len(),
        std::fs::read_to_string(layout.label(549)).unwrap().lines().count()
    );

    // These example labels come from VoD's plain release: column 2 holds 0/1, not track ids.
    let (_, stats, _) = build_sample("x", &frame, &frame, 0.1, None, &config);
    assert!(stats.duplicate_ids > 0, "{stats:?}");

    // With unique ids, a frame paired with itself has identity ego motion and every box matched
    // with itself: zero flow, all static; and the real boxes do contain radar points.
    let mut frame = frame;
    for (i, label) in frame.annotations.as_mut().unwrap().labels.iter_mut().enumerate() {
        label.track_id = i as i64;
    }
    let (sample, stats, _) = build_sample("x", &frame, &frame, 0.1, None, &config);
    assert_eq!(stats.duplicate_ids, 0);
    let sample = sample.unwrap();
    assert!(stats.accepted > 0, "{stats:?}");
    assert!(sample.gt_flow.unwrap().iter().flatten().all(|v| v.abs() < 1e-5));
    assert!(sample.gt_static.unwrap().iter().all(|s| *s == 1));
}

/// The radar's own ego-velocity fit on the three real frames: most returns are static, the
/// inliers' Doppler residual is centimetres per second, and the fitted velocity agrees with the
/// one VoD's own ego compensation (`v_r − v_r_compensated`) implies.
#[test]
fn doppler_fit_on_real_frames_agrees_with_the_odometer() {
    let Some(shared) = testing::shared_dir() else { return };
    let request = cmflow_samples::RadarStatsRequest {
        root: shared.join("data/vod-example"),
        clips: None,
        split: None,
        frames: None,
        prepare: PrepareConfig::default(),
        params: cmflow_samples::RadarStatsParams::default(),
    };
    let stats = cmflow_samples::radar_stats(&request).unwrap();
    eprintln!(
        "Doppler fit: {} frames ({} failed), inliers {:?}, residual σ {:?} m/s, vs odometer {:?} m/s",
        stats.doppler_fit_frames,
        stats.doppler_fit_failures,
        stats.doppler_inlier_share,
        stats.doppler_residual_sigma_mps,
        stats.doppler_vs_odometer_mps
    );
    assert_eq!((stats.doppler_fit_frames, stats.doppler_fit_failures), (3, 0));
    let inliers = stats.doppler_inlier_share.unwrap();
    assert!(inliers.p10 > 0.6, "{inliers:?}");
    let sigma = stats.doppler_residual_sigma_mps.unwrap();
    assert!(sigma.p90 < 0.05, "{sigma:?}");
    let off = stats.doppler_vs_odometer_mps.unwrap();
    assert!(off.p90 < 0.05, "{off:?}");
}
