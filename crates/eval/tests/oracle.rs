//! The baselines on a `Sample`: the ego-motion oracle is exact on static points and wrong by
//! exactly the object motion on moving ones; ICP on a static scene matches the oracle.

use cmflow_eval::{IcpConfig, Summary, ego_oracle, evaluate_sample, icp_baseline, rigid_flow_f32};
use cmflow_geometry::{Transform3, Vec3, rot_z};
use cmflow_samples::{Sample, SampleInfo};

fn sample(pose_filled: bool) -> Sample {
    let motion = Transform3::from_parts(rot_z(0.01), Vec3::new(1.0, 0.1, 0.0)).unwrap();
    let t: [f32; 16] = motion.inverse().to_row_major().map(|v| v as f32);
    // A ring of static points plus two moving ones.
    let pc1: Vec<[f32; 5]> = (0..40)
        .map(|i| {
            let a = i as f32 * 0.15 - 3.0;
            let r = 8.0 + (i % 7) as f32;
            [r * a.cos().abs(), r * a.sin(), 0.1 * (i % 5) as f32, 1.0, 0.0]
        })
        .collect();
    let xyz = cmflow_samples::cloud_xyz(&pc1);
    let mut gt_flow = rigid_flow_f32(&xyz, &t);
    let mut gt_static = vec![1u8; pc1.len()];
    for i in [3, 17] {
        gt_flow[i][1] += 0.4;
        gt_static[i] = 0;
    }
    let pc2: Vec<[f32; 5]> = pc1
        .iter()
        .zip(&gt_flow)
        .map(|(p, f)| [p[0] + f[0], p[1] + f[1], p[2] + f[2], p[3], p[4]])
        .collect();
    let info = SampleInfo {
        id: "test/00001_00002".into(),
        clip: "test".into(),
        frame1: 1,
        frame2: 2,
        dt: 0.1,
        pose_filled,
    };
    let mut s = Sample::new(info, pc1, pc2, t);
    s.gt_flow = Some(gt_flow);
    s.gt_static = Some(gt_static);
    s
}

#[test]
fn three_way_classes_use_the_object_motion_not_the_ego_motion() {
    // Points 3 and 17 move (0.4 m in 0.1 s); points 0–5 are inside boxes: 0, 1, 2, 4, 5 are a
    // parked object (its flow is the ego's 1 m per frame, yet it is foreground-static).
    let mut s = sample(false);
    let mut fg = vec![0u8; s.pc1.len()];
    fg[..6].fill(1);
    fg[17] = 1;
    s.gt_fg = Some(fg);
    let m = evaluate_sample(&s, &ego_oracle(&s)).unwrap();
    assert_eq!((m.n_bs, m.n_fs, m.n_fd), (Some(33), Some(5), Some(2)));
    assert!(m.epe_bs.unwrap() < 1e-6 && m.epe_fs.unwrap() < 1e-6);
    assert!((m.epe_fd.unwrap() - 0.4).abs() < 1e-5);
}

#[test]
fn oracle_is_exact_on_static_points() {
    let s = sample(false);
    let m = evaluate_sample(&s, &ego_oracle(&s)).unwrap();
    assert!(m.srne.unwrap() < 1e-6);
    assert!((m.epe - 2.0 * 0.4 / 40.0).abs() < 1e-5, "EPE {}", m.epe);
    assert!(m.rte_m.unwrap() < 1e-9 && m.rae_deg.unwrap() < 1e-9);
    assert_eq!(m.seg_acc, Some(38.0 / 40.0));
    assert_eq!(m.sen, Some(1.0));
    assert_eq!(m.n_moving, 2);
}

#[test]
fn filled_pose_is_excluded_from_ego_metrics() {
    let s = sample(true);
    let m = evaluate_sample(&s, &ego_oracle(&s)).unwrap();
    assert_eq!((m.rte_m, m.ego_trusted), (None, false));
    let summary = Summary::from_frames(&[m]).unwrap();
    assert_eq!((summary.rte_m, summary.counts.ego_excluded_frames), (None, 1));
}

#[test]
fn icp_baseline_matches_the_oracle_on_a_mostly_static_scene() {
    let s = sample(false);
    let (prediction, result) = icp_baseline(&s, &IcpConfig::default()).unwrap();
    let m = evaluate_sample(&s, &prediction).unwrap();
    // Two moving points pull the fit slightly; the static error stays small.
    assert!(m.rte_m.unwrap() < 0.05, "RTE {} ({result:?})", m.rte_m.unwrap());
    assert!(m.srne.unwrap() < 0.02, "SRNE {}", m.srne.unwrap());
    let mut no_truth = s.clone();
    no_truth.gt_flow = None;
    let err = evaluate_sample(&no_truth, &prediction).unwrap_err().to_string();
    assert!(err.contains("test/00001_00002") && err.contains("gt_flow"), "{err}");
}
