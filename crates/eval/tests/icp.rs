//! ICP recovers a known rigid motion on a structured synthetic scene.

use cmflow_eval::ego::{ego_errors, transform_from_f32};
use cmflow_eval::{IcpConfig, icp, rigid_flow_f32};
use cmflow_geometry::{Transform3, Vec3, rot_z};

/// Deterministic pseudo-random numbers in [0, 1) (a 64-bit LCG), so the scene is irregular
/// enough that nearest neighbours do not alias onto a grid.
struct Lcg(u64);

impl Lcg {
    fn next(&mut self) -> f64 {
        self.0 = self
            .0
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        (self.0 >> 11) as f64 / (1u64 << 53) as f64
    }
}

/// A street scene in front of the sensor: two building fronts at different angles, a back
/// wall, poles and a car-sized box, sampled sparsely like a radar scan.
fn scene() -> Vec<[f32; 3]> {
    let mut rng = Lcg(7);
    let mut pts = Vec::new();
    for _ in 0..120 {
        let (s, h) = (rng.next(), rng.next());
        pts.push([4.0 + 20.0 * s, -6.0 + 1.5 * s, -1.0 + 3.0 * h]);
        let (s, h) = (rng.next(), rng.next());
        pts.push([6.0 + 16.0 * s, 7.0 + 2.0 * s, -1.0 + 3.0 * h]);
    }
    for _ in 0..60 {
        let (s, h) = (rng.next(), rng.next());
        pts.push([24.0 - 1.0 * s, -6.0 + 14.0 * s, -1.0 + 3.0 * h]);
    }
    for (px, py) in [(8.0, 3.0), (12.0, -3.5), (16.0, 2.0), (19.0, 5.5)] {
        for _ in 0..12 {
            let (a, h) = (rng.next() * std::f64::consts::TAU, rng.next());
            pts.push([px + 0.15 * a.cos(), py + 0.15 * a.sin(), -1.0 + 4.0 * h]);
        }
    }
    for _ in 0..40 {
        let (u, v) = (rng.next(), rng.next());
        pts.push([10.0 + 4.0 * u, 0.5 + 1.8 * v, -0.5 + 0.3 * rng.next()]);
    }
    pts.into_iter().map(|p| p.map(|v| v as f32)).collect()
}

#[test]
fn recovers_forward_motion_with_yaw() {
    // The radar moves 1.2 m forward and turns 2° left: T (frame 1 → frame 2) = D⁻¹.
    let motion = Transform3::from_parts(rot_z(2f64.to_radians()), Vec3::new(1.2, 0.0, 0.0)).unwrap();
    let truth = motion.inverse();
    let t: [f32; 16] = truth.to_row_major().map(|v| v as f32);
    let pc1 = scene();
    let pc2: Vec<[f32; 3]> = pc1
        .iter()
        .zip(rigid_flow_f32(&pc1, &t))
        .map(|(p, f)| [0, 1, 2].map(|k| p[k] + f[k]))
        .collect();
    let result = icp(&pc1, &pc2, &IcpConfig::default()).unwrap();
    eprintln!("{result:?}");
    let est = transform_from_f32(&result.transform).unwrap();
    let e = ego_errors(&est, &truth);
    assert!(
        e.rae_deg.to_radians() < 1e-3,
        "rotation error {} rad",
        e.rae_deg.to_radians()
    );
    assert!(e.rte_m < 1e-2, "translation error {} m", e.rte_m);
    assert!(result.converged, "{result:?}");
    assert!(result.iterations > 1 && result.iterations <= 50);
    assert_eq!(result.inliers, pc1.len());
    assert!(result.inlier_rmse_m < 1e-3, "{result:?}");
}

#[test]
fn identical_clouds_converge_immediately_to_identity() {
    let pc = scene();
    let result = icp(&pc, &pc, &IcpConfig::default()).unwrap();
    let e = ego_errors(&transform_from_f32(&result.transform).unwrap(), &Transform3::identity());
    assert!(e.rte_m < 1e-5 && e.rae_deg < 1e-4);
    assert!(result.converged && result.iterations <= 2, "{result:?}");
}
