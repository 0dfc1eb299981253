//! ρ on real VoD radar frames (the example frames in the shared data folder).

use cmflow_eval::resolution_ratio;
use cmflow_samples::filter_radar_points;
use cmflow_vod::{VodLayout, image_size, read_calib, read_radar_bin};

/// The example frames shipped in `data/vod-example`.
const FRAMES: [u32; 3] = [549, 1047, 1201];

/// SPEC §5: on test points ρ ranges 2.28–2.62 with mean 2.48. The points used here are
/// those a sample keeps (SPEC §1.2): every point of the three example scans that projects
/// into the camera image (rounded pixel) with −3 ≤ z ≤ 3 m, pooled over the frames.
#[test]
fn mean_rho_on_real_radar_points_is_about_2_48() {
    let layout = VodLayout::new(cmflow_vod::shared_or_skip!().join("data/vod-example"));
    let mut rho = Vec::new();
    let mut raw = 0;
    for frame in FRAMES {
        let scan = read_radar_bin(&layout.radar_scan(frame)).expect("radar scan");
        let calib = read_calib(&layout.radar_calib(frame)).expect("radar calib");
        let size = image_size(&layout.image(frame)).expect("image");
        raw += scan.points.len();
        let kept = filter_radar_points(&scan.points, &calib, size, (-3.0, 3.0));
        rho.extend(
            kept.iter()
                .map(|p| resolution_ratio(cmflow_samples::point_xyz(p).map(f64::from))),
        );
    }
    assert!(rho.len() > 100, "only {} of {raw} points kept", rho.len());
    let mean = rho.iter().sum::<f64>() / rho.len() as f64;
    let (min, max) = rho
        .iter()
        .fold((f64::MAX, f64::MIN), |(lo, hi), r| (lo.min(*r), hi.max(*r)));
    eprintln!(
        "ρ over {} of {raw} points: mean {mean:.4}, min {min:.4}, max {max:.4}",
        rho.len()
    );
    assert!((2.40..=2.56).contains(&mean), "mean ρ {mean}");
    // The range of SPEC's test points, with a small margin for points nearer than 1 m.
    assert!(min > 2.2 && max < 2.7, "ρ range {min}–{max}");
}
