//! Reader tests on the three real View-of-Delft frames in `../shared/data/vod-example`, the
//! real CMFlow calibration and the shipped AB3DMOT tracks; and a lossless write→read round trip.

use std::path::PathBuf;

use cmflow_geometry::Vec3;
use cmflow_vod::*;

const FRAMES: [FrameId; 3] = [549, 1047, 1201];

/// The example frames, or `None` (the test is skipped, with a line saying so) on a clone
/// without the shared data folder.
fn example_layout() -> Option<VodLayout> {
    testing::shared_dir().map(|shared| VodLayout::new(shared.join("data/vod-example")))
}

#[test]
fn radar_frame_00549_has_322_points() {
    let Some(example) = example_layout() else { return };
    let scan = read_radar_bin(&example.radar_scan(549)).unwrap();
    assert_eq!(scan.points.len(), 322);
    assert_eq!(scan.dropped_non_finite, 0);
    let (lo, hi) = scan
        .points
        .iter()
        .fold((f32::MAX, f32::MIN), |(lo, hi), p| (lo.min(p.v_r), hi.max(p.v_r)));
    assert!(lo < -3.0 && hi > 18.0, "v_r range {lo}..{hi}");
}

#[test]
fn lidar_and_image_of_00549() {
    let Some(example) = example_layout() else { return };
    let scan = read_lidar_bin(&example.lidar_scan(549)).unwrap();
    assert_eq!(scan.points.len(), 167_772);
    assert_eq!(image_size(&example.image(549)).unwrap(), (1936, 1216));
}

#[test]
fn radar_calibration_projects_as_spec_says() {
    let Some(example) = example_layout() else { return };
    for frame in FRAMES {
        let calib = read_calib(&example.radar_calib(frame)).unwrap();
        let px = calib.project(&Vec3::new(10.0, 0.0, 0.0)).unwrap();
        assert!((px.u - 950.0).abs() < 0.05 && (px.v - 897.4).abs() < 0.05, "{px:?}");
    }
    let shared = shared_or_skip!().join("data/vod-cmflow");
    let radar = read_calib(&shared.join("vod_radar_calib.txt")).unwrap();
    let lidar = read_calib(&shared.join("vod_lidar_calib.txt")).unwrap();
    let radar_from_lidar = radar.camera_from_sensor.inverse() * lidar.camera_from_sensor;
    let t = radar_from_lidar.translation();
    assert!((t - Vec3::new(-2.504, -0.043, 1.176)).norm() < 0.01, "{t}");
}

#[test]
fn every_pose_rotation_is_orthonormal() {
    let Some(example) = example_layout() else { return };
    for frame in FRAMES {
        let poses = read_pose(&example.pose(frame)).unwrap().unwrap();
        for t in [
            Some(poses.odom_from_camera),
            poses.map_from_camera,
            poses.utm_from_camera,
        ] {
            let t = t.unwrap();
            assert!(t.orthonormality_error() < 1e-6, "frame {frame}");
            assert!((t.rotation().determinant() - 1.0).abs() < 1e-6);
        }
    }
}

#[test]
fn every_label_parses_with_its_track_id() {
    let Some(example) = example_layout() else { return };
    for frame in FRAMES {
        let path = example.label(frame);
        let text = std::fs::read_to_string(&path).unwrap();
        let labels = read_labels(&path).unwrap();
        assert_eq!(labels.len(), text.lines().filter(|l| !l.trim().is_empty()).count());
        for (label, line) in labels.iter().zip(text.lines()) {
            let id: i64 = line.split_whitespace().nth(1).unwrap().parse().unwrap();
            assert_eq!(label.track_id, id);
            assert!(!matches!(label.class, ObjectClass::Other(_)), "{line}");
            assert_eq!(label.score, 1.0);
        }
    }
}

#[test]
fn shipped_ab3dmot_tracks_parse() {
    let dir = shared_or_skip!().join("data/vod-cmflow/label_track_pre");
    let mut boxes = 0;
    for clip in ["delft_1", "delft_2"] {
        for entry in std::fs::read_dir(dir.join(clip)).unwrap() {
            let labels = read_labels(&entry.unwrap().path()).unwrap();
            for l in &labels {
                assert!((0.0..=1.0).contains(&l.score));
            }
            boxes += labels.len();
        }
    }
    assert!(boxes > 1000, "{boxes} boxes");
}

#[test]
fn write_then_read_is_lossless() {
    let Some(src) = example_layout() else { return };
    let dir = tempfile::tempdir().unwrap();
    let dst = VodLayout::new(dir.path());
    for frame in FRAMES {
        let radar = read_radar_bin(&src.radar_scan(frame)).unwrap().points;
        write_radar_bin(&dst.radar_scan(frame), &radar).unwrap();
        assert_eq!(read_radar_bin(&dst.radar_scan(frame)).unwrap().points, radar);
        assert_eq!(
            std::fs::read(dst.radar_scan(frame)).unwrap(),
            std::fs::read(src.radar_scan(frame)).unwrap()
        );

        let lidar = read_lidar_bin(&src.lidar_scan(frame)).unwrap().points;
        write_lidar_bin(&dst.lidar_scan(frame), &lidar).unwrap();
        assert_eq!(read_lidar_bin(&dst.lidar_scan(frame)).unwrap().points, lidar);

        for (from, to) in [
            (src.radar_calib(frame), dst.radar_calib(frame)),
            (src.lidar_calib(frame), dst.lidar_calib(frame)),
        ] {
            let calib = read_calib(&from).unwrap();
            write_calib(&to, &calib).unwrap();
            assert_eq!(read_calib(&to).unwrap(), calib);
        }

        let poses = read_pose(&src.pose(frame)).unwrap().unwrap();
        write_pose(&dst.pose(frame), &poses).unwrap();
        assert_eq!(read_pose(&dst.pose(frame)).unwrap().unwrap(), poses);

        let labels = read_labels(&src.label(frame)).unwrap();
        write_labels(&dst.label(frame), &labels, LabelColumns::TrackingGt).unwrap();
        assert_eq!(read_labels(&dst.label(frame)).unwrap(), labels);
    }
    // No temporary files are left behind by the atomic writer.
    let leftovers: Vec<PathBuf> = walk(dir.path())
        .into_iter()
        .filter(|p| p.to_string_lossy().ends_with(".tmp"))
        .collect();
    assert!(leftovers.is_empty(), "{leftovers:?}");
}

fn walk(dir: &std::path::Path) -> Vec<PathBuf> {
    let mut out = Vec::new();
    for entry in std::fs::read_dir(dir).unwrap() {
        let path = entry.unwrap().path();
        if path.is_dir() {
            out.extend(walk(&path));
        } else {
            out.push(path);
        }
    }
    out
}
