use super::*;
use crate::batch::{tensor2, tensor3};

pub(super) fn dev() -> Device {
    Device::flex()
}

pub(super) fn v(t: Tensor<1>) -> f32 {
    t.into_scalar::<f32>()
}

pub(super) fn close(a: f32, b: f32) {
    assert!((a - b).abs() < 1e-5, "{a} vs {b}");
}

#[test]
fn chamfer_hand_computed() {
    let d = dev();
    let w = tensor3(&[vec![[0.0, 0.0, 0.0], [1.0, 0.0, 0.0]]], &d);
    let p2 = tensor3(&[vec![[0.0, 0.0, 0.5], [3.0, 0.0, 0.0]]], &d);
    // d1 = [0.25, 1.25], d2 = [0.25, 4]; relu(d − 0.01) means: 0.74 + 2.115.
    close(
        v(chamfer(
            w.clone(),
            p2.clone(),
            tensor2(&[vec![1.0, 1.0]], &d),
            tensor2(&[vec![1.0, 1.0]], &d),
        )),
        2.855,
    );
    // Masked-out entries count as zeros in the mean.
    close(
        v(chamfer(
            w,
            p2,
            tensor2(&[vec![1.0, 0.0]], &d),
            tensor2(&[vec![1.0, 1.0]], &d),
        )),
        0.12 + 2.115,
    );
}

#[test]
fn density_masks_hand_computed() {
    // One point far from everything: density exp(−100/2)/2.5 ≈ 0 → outlier.
    let (m1, m2) = targets::density_masks(&[[0.0, 0.0, 0.0], [10.0, 0.0, 0.0]], &[[0.0, 0.0, 1.0]]);
    assert_eq!(m1, vec![1.0, 0.0]);
    // dens21 = (e^{−0.5} + e^{−50.5}) / 2 / 2.5 ≈ 0.121 > 0.005.
    assert_eq!(m2, vec![1.0]);
}

#[test]
fn smoothness_hand_computed() {
    let d = dev();
    let flow = tensor3(&[vec![[0.0, 0.0, 0.0], [3.0, 4.0, 0.0]]], &d);
    let idx = Tensor::<1, Int>::from_data(TensorData::new(vec![1i64, 0], [2]), &d);
    let w = Tensor::<2>::from_data(TensorData::new(vec![2.0f32, 0.5], [2, 1]), &d);
    // (2·5 + 0.5·5) / 2
    close(v(smoothness(flow, idx, w)), 6.25);
}

#[test]
fn smooth_neighbors_drop_self_and_weights_sum_to_n() {
    let pts: Vec<[f32; 3]> = (0..12).map(|i| [i as f32 * 0.3, (i % 3) as f32, 0.0]).collect();
    let (idx, w) = targets::smooth_neighbors(&pts);
    assert_eq!(idx.len(), 12 * targets::SMOOTH_K);
    for i in 0..12 {
        assert!(!idx[i * 8..(i + 1) * 8].contains(&(i as u32)));
    }
    let total: f32 = w.iter().sum();
    assert!((total - 12.0).abs() < 1e-4);
    // Relative weights are exp(exp(−d²/α)): between 1 and e.
    let (lo, hi) = w.iter().fold((f32::MAX, 0.0f32), |(a, b), &x| (a.min(x), b.max(x)));
    assert!(hi / lo <= std::f32::consts::E + 1e-4);
}

#[test]
fn radial_hand_computed() {
    let d = dev();
    let flow = tensor3(&[vec![[1.0, 0.0, 0.0], [0.0, 1.0, 0.0]]], &d);
    let unit = tensor3(&[vec![[1.0, 0.0, 0.0], [0.6, 0.8, 0.0]]], &d);
    let target = tensor2(&[vec![0.5, 0.0]], &d);
    close(v(radial(flow, unit, target)), 0.65);
}

#[test]
fn ego_hand_computed() {
    let d = dev();
    let r = Tensor::<3>::from_data(
        TensorData::new(vec![1.0f32, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0], [1, 3, 3]),
        &d,
    );
    let t = tensor2(&[vec![1.0, 0.0, 0.0]], &d);
    let p = tensor3(&[vec![[1.0, 2.0, 3.0], [0.0, 0.0, 0.0]]], &d);
    let target = tensor3(&[vec![[1.0, 3.0, 3.0], [0.0, 1.0, 0.0]]], &d);
    close(v(ego(r, t, p, target)), 2f32.sqrt());
}

#[test]
fn segmentation_hand_computed_and_guarded() {
    let d = dev();
    let logit = tensor2(&[vec![0.0, 3f32.ln()]], &d);
    // moving: −ln(1 − σ(0)) = ln 2; static: −ln σ(ln 3) = −ln 0.75.
    let expect = 0.5 * (2f32.ln() - 0.75f32.ln());
    close(v(segmentation(logit.clone(), tensor2(&[vec![0.0, 1.0]], &d))), expect);
    // No moving point: that class contributes 0, not NaN.
    close(
        v(segmentation(logit, tensor2(&[vec![1.0, 1.0]], &d))),
        0.5 * 0.5 * (2f32.ln() - 0.75f32.ln()),
    );
    // Saturated logits: logs clamp at −100 like BCELoss.
    let extreme = tensor2(&[vec![500.0, -500.0]], &d);
    close(v(segmentation(extreme, tensor2(&[vec![0.0, 1.0]], &d))), 100.0);
}

#[test]
fn lidar_and_optical_hand_computed_and_empty() {
    let d = dev();
    let flow = tensor3(&[vec![[0.0; 3], [0.0; 3]]], &d);
    let fg = tensor3(&[vec![[1.0, 0.0, 0.0], [5.0, 5.0, 5.0]]], &d);
    close(
        v(lidar_flow(flow.clone(), fg.clone(), tensor2(&[vec![1.0, 0.0]], &d))),
        1.0,
    );
    close(v(lidar_flow(flow.clone(), fg, tensor2(&[vec![0.0, 0.0]], &d))), 0.0);
    // Ray along the optical axis, point (3, 4, 10): distance 5, dead zone 0.25.
    let pos = tensor3(&[vec![[3.0, 4.0, 10.0], [0.0, 0.0, 5.0]]], &d);
    let rays = tensor3(&[vec![[0.0, 0.0, 1.0], [0.0, 0.0, 1.0]]], &d);
    let eye = Tensor::<2>::eye(3, &d);
    let zero = Tensor::<1>::zeros([3], &d);
    close(
        v(optical(
            pos.clone(),
            flow.clone(),
            rays.clone(),
            tensor2(&[vec![1.0, 1.0]], &d),
            eye.clone(),
            zero.clone(),
        )),
        4.75 / 2.0,
    );
    close(
        v(optical(pos, flow, rays, tensor2(&[vec![0.0, 0.0]], &d), eye, zero)),
        0.0,
    );
}

#[test]
fn supervision_switch_parses_the_ablation_rows() {
    for (s, o, l, c) in [
        ("none", false, false, false),
        ("o", true, false, false),
        ("o,l", true, true, false),
        ("o,c", true, false, true),
        ("o,l,c", true, true, true),
    ] {
        let sup: Supervision = s.parse().unwrap();
        assert_eq!((sup.odometer, sup.lidar, sup.camera), (o, l, c));
        assert_eq!(sup.to_string(), s);
    }
    assert!("l".parse::<Supervision>().is_err());
    assert!("o,x".parse::<Supervision>().is_err());
    for (s, l, c) in [("d", false, false), ("d,l", true, false), ("d,l,c", true, true)] {
        let sup: Supervision = s.parse().unwrap();
        assert_eq!((sup.odometer, sup.doppler, sup.lidar, sup.camera), (false, true, l, c));
        assert!(sup.has_ego_cue() && !sup.is_self_supervised());
        assert_eq!(sup.to_string(), s);
        let json = serde_json::to_string(&sup).unwrap();
        assert_eq!(serde_json::from_str::<Supervision>(&json).unwrap(), sup);
    }
    // The odometer's configs do not mention the Doppler: earlier config.json files compare equal.
    assert!(!serde_json::to_string(&Supervision::ALL).unwrap().contains("doppler"));
    assert!("o,d".parse::<Supervision>().is_err());
    for (s, set) in [
        ("jgwtf", SelfSupervisedLosses::Jgwtf),
        ("pointpwc", SelfSupervisedLosses::Pointpwc),
    ] {
        let sup: Supervision = s.parse().unwrap();
        assert_eq!(sup.self_supervised, set);
        assert!(sup.is_self_supervised() && !sup.odometer);
        assert_eq!(sup.to_string(), s);
        // Other loss sets are written out; RaFlow's is not, so earlier configs compare equal.
        let json = serde_json::to_string(&sup).unwrap();
        assert_eq!(serde_json::from_str::<Supervision>(&json).unwrap(), sup);
    }
    let none = serde_json::to_string(&Supervision::NONE).unwrap();
    assert!(!none.contains("self_supervised"), "{none}");
    assert!("o,jgwtf".parse::<Supervision>().is_err());
}

#[test]
fn official_optical_flow_end_pixel_is_u_plus_dv() {
    // SPEC §9 item 1: the official pipeline stores (dv, du) and its loss adds it as (du, dv),
    // so the end pixel is (u + dv, v + du); fixed gives (u + du, v + dv). The store's cue and
    // the loss's end pixel together must produce exactly that (the two must not cancel).
    use cmflow_geometry::{Calibration, Mat3, Transform3, Vec3};
    use cmflow_supervision::{Compat, camera::camera_cue};
    use nalgebra::Matrix3x4;
    let calib = Calibration {
        p2: Matrix3x4::new(100.0, 0.0, 32.0, 0.0, 0.0, 100.0, 24.0, 0.0, 0.0, 0.0, 1.0, 0.0),
        r0_rect: Mat3::identity(),
        camera_from_sensor: Transform3::from_parts(
            Mat3::new(0.0, -1.0, 0.0, 0.0, 0.0, -1.0, 1.0, 0.0, 0.0),
            Vec3::zeros(),
        )
        .unwrap(),
    };
    let (du, dv) = (3.0f32, 7.0f32);
    let flow = cmflow_vod::FlowField {
        width: 64,
        height: 48,
        data: std::iter::repeat_n([du, dv], 64 * 48).flatten().collect(),
    };
    let points = [Vec3::new(10.0, -0.5, 0.3)]; // pixel (37, 21)
    let end = |compat| {
        let cue = camera_cue(&points, &calib, &flow, compat);
        assert!(cue.valid[0]);
        (cue.pixel[0], targets::flow_end_pixel(cue.pixel[0], cue.flow[0]))
    };
    let (px, fixed) = end(Compat::Fixed);
    assert_eq!(fixed, [(px[0] + du) as f64, (px[1] + dv) as f64]);
    let (px, official) = end(Compat::Official);
    assert_eq!(official, [(px[0] + dv) as f64, (px[1] + du) as f64]);
}

#[test]
fn sparse_nearest_distances_equal_the_dense_minimum() {
    // Value and gradient (for both clouds) of the host-argmin formulation against the dense
    // [B, N, M] minimum, on clouds large enough for the grid search.
    use rand::{Rng, SeedableRng};
    let ad = Device::flex().autodiff();
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(4);
    let mut cloud = |n: usize| -> Vec<[f32; 3]> {
        (0..n)
            .map(|_| {
                [
                    40.0 * rng.random::<f32>(),
                    30.0 * rng.random::<f32>() - 15.0,
                    2.0 * rng.random::<f32>(),
                ]
            })
            .collect()
    };
    let (a, b) = (vec![cloud(300), cloud(300)], vec![cloud(260), cloud(260)]);
    let values = |t: Tensor<3>| t.into_data().try_to_vec::<f32>().unwrap();
    for (reduce_over, sparse_pair) in [(2, false), (1, true)] {
        let ta = tensor3(&a, &ad).require_grad();
        let tb = tensor3(&b, &ad).require_grad();
        let dense = squared_distances(ta.clone(), tb.clone()).min_dim(reduce_over).mean();
        let sparse = if sparse_pair {
            nearest_squared_distances(tb.clone(), ta.clone()).mean()
        } else {
            nearest_squared_distances(ta.clone(), tb.clone()).mean()
        };
        close(v(dense.clone()), v(sparse.clone()));
        let (gd, gs) = (dense.backward(), sparse.backward());
        for x in [&ta, &tb] {
            let (d, s) = (values(x.grad(&gd).unwrap()), values(x.grad(&gs).unwrap()));
            let worst = d.iter().zip(&s).map(|(p, q)| (p - q).abs()).fold(0.0f32, f32::max);
            assert!(worst < 1e-6, "gradient differs by {worst}");
        }
    }
}

#[test]
fn density_masks_equal_the_full_sum() {
    // The cut-off density against the sum over every point (SPEC §3.1), on clouds whose
    // densities straddle the threshold.
    use rand::{Rng, SeedableRng};
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(6);
    let mut cloud = |n: usize, spread: f32| -> Vec<[f32; 3]> {
        (0..n)
            .map(|_| {
                [
                    spread * rng.random::<f32>(),
                    spread * rng.random::<f32>(),
                    rng.random::<f32>(),
                ]
            })
            .collect()
    };
    let full = |queries: &[[f32; 3]], set: &[[f32; 3]]| -> Vec<f32> {
        queries
            .iter()
            .map(|q| {
                let sum: f64 = set
                    .iter()
                    .map(|p| {
                        let v = [q[0] - p[0], q[1] - p[1], q[2] - p[2]];
                        (-((v[0] * v[0] + v[1] * v[1] + v[2] * v[2]) as f64) / 2.0).exp()
                    })
                    .sum();
                f32::from(sum / set.len() as f64 / 2.5 > 0.005)
            })
            .collect()
    };
    let (mut inliers, mut outliers) = (0, 0);
    for spread in [5.0, 20.0, 30.0, 120.0] {
        let (p1, p2) = (cloud(700, spread), cloud(650, spread));
        let (m1, m2) = targets::density_masks(&p1, &p2);
        assert_eq!(m1, full(&p1, &p2), "spread {spread}");
        assert_eq!(m2, full(&p2, &p1), "spread {spread}");
        let kept = m1.iter().filter(|&&m| m > 0.0).count();
        (inliers, outliers) = (inliers + kept, outliers + m1.len() - kept);
    }
    // Both decisions occur, so the comparison means something.
    assert!(
        inliers > 100 && outliers > 100,
        "{inliers} inliers, {outliers} outliers"
    );
}
