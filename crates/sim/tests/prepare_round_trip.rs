//! `simulate → prepare`: the ground truth `prepare` derives from the written boxes and poses
//! (compat = fixed) matches the simulator's exact ground truth per point.

use cmflow_geometry::{BoxCentre, OrientedBox, Vec3};
use cmflow_samples::{PrepareConfig, PrepareOptions, SampleStore, prepare};
use cmflow_sim::{Preset, SimConfig, read_frame_gt, simulate};
use cmflow_vod::{ClipSet, Split, VodLayout, read_calib, read_labels, read_radar_bin};

#[test]
fn prepared_ground_truth_matches_the_simulator() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("sim");
    let config = SimConfig::preset(Preset::Tiny, 11)
        .merged_with_toml("[clips]\nlengths = [4, 16, 16]\n", "test")
        .unwrap();
    simulate(&config, &out, &|_, _| {}).unwrap();
    let store = dir.path().join("store");
    let options = PrepareOptions {
        root: out.clone(),
        store: store.clone(),
        splits: vec![Split::Val, Split::Test],
        clips: ClipSet::read(&out.join("splits.toml")).unwrap(),
        tracks: None,
        flow: None,
        config: PrepareConfig::default(),
    };
    prepare(&options, &|_| {}).unwrap();

    let store = SampleStore::new(&store);
    let layout = VodLayout::new(&out);
    let (mut in_box, mut sq_err_sum, mut max_err) = (0usize, 0.0f64, 0.0f64);
    let (mut agree, mut compared, mut moving) = (0usize, 0usize, 0usize);
    for split in [Split::Val, Split::Test] {
        let manifest = store.read_manifest(split).unwrap();
        assert_eq!(manifest.samples.len(), 15);
        for entry in &manifest.samples {
            let sample = store.load(split, entry).unwrap();
            let raw = read_radar_bin(&layout.radar_scan(entry.frame1)).unwrap().points;
            let truth = read_frame_gt(&out, entry.frame1).unwrap();
            // The boxes `prepare` uses: frame-1 labels whose track id also has a frame-2 label.
            let radar = read_calib(&layout.radar_calib(entry.frame1)).unwrap();
            let lidar = read_calib(&layout.lidar_calib(entry.frame1)).unwrap();
            let r_rl = (radar.camera_from_sensor.inverse() * lidar.camera_from_sensor).rotation();
            let next_ids: Vec<i64> = read_labels(&layout.label(entry.frame2))
                .unwrap()
                .iter()
                .map(|l| l.track_id)
                .collect();
            let boxes: Vec<OrientedBox> = read_labels(&layout.label(entry.frame1))
                .unwrap()
                .iter()
                .filter(|l| next_ids.contains(&l.track_id))
                .map(|l| {
                    OrientedBox::from_camera_label(
                        &l.camera_box(),
                        &radar.sensor_from_rect(),
                        &r_rl,
                        BoxCentre::BottomCentre,
                    )
                })
                .collect();
            assert_eq!(truth.points.len(), raw.len());
            // pc1 is the filtered raw cloud, in order: walk both to pair each point with its truth.
            let mut k = 0;
            for (i, p) in sample.pc1.iter().enumerate() {
                while [raw[k].x, raw[k].y, raw[k].z] != [p[0], p[1], p[2]] {
                    k += 1;
                }
                let t = &truth.points[k];
                if t.ghost {
                    continue;
                }
                let f = sample.gt_flow.as_ref().unwrap()[i];
                let prepared_static = sample.gt_static.as_ref().unwrap()[i] == 1;
                compared += 1;
                agree += usize::from(prepared_static != t.moving);
                moving += usize::from(t.moving);
                let q = Vec3::new(f64::from(p[0]), f64::from(p[1]), f64::from(p[2]));
                if boxes.iter().any(|b| b.contains(&q)) {
                    let err =
                        ((f[0] - t.flow[0]).powi(2) + (f[1] - t.flow[1]).powi(2) + (f[2] - t.flow[2]).powi(2)).sqrt();
                    in_box += 1;
                    sq_err_sum += f64::from(err);
                    max_err = max_err.max(f64::from(err));
                }
            }
        }
    }
    let epe = sq_err_sum / in_box.max(1) as f64;
    let agreement = agree as f64 / compared as f64;
    eprintln!(
        "{compared} points, {moving} truly moving, {in_box} inside boxes: EPE {epe:.4} m (max {max_err:.4}), mask agreement {:.2} %",
        100.0 * agreement
    );
    assert!(moving > 20, "the scene should have moving points");
    assert!(in_box > 20);
    assert!(epe < 0.01, "EPE {epe}");
    assert!(agreement >= 0.99, "agreement {agreement}");
}
