//! Flow at radar pixels: bilinear (`compat = "fixed"`) versus the official lookup.

use cmflow_optflow::{FlowField, FlowSampling, sample_bilinear, sample_official};

/// du = 10·x + 0.5, dv = −(100·y) − 3 on a 6 × 4 field: linear, so bilinear sampling is
/// exact, and every pixel's pair is recognisable.
fn crafted() -> FlowField {
    let (w, h) = (6u32, 4u32);
    let data = (0..w * h)
        .flat_map(|i| {
            let (x, y) = ((i % w) as f32, (i / w) as f32);
            [10.0 * x + 0.5, -100.0 * y - 3.0]
        })
        .collect();
    FlowField {
        width: w,
        height: h,
        data,
    }
}

#[test]
fn bilinear_interpolates_between_pixel_centres() {
    let f = crafted();
    let (du, dv) = sample_bilinear(&f, 2.25, 1.5).unwrap();
    assert!((du - 23.0).abs() < 1e-5 && (dv + 153.0).abs() < 1e-4, "{du} {dv}");
    // At a pixel centre it is that pixel's flow.
    assert_eq!(sample_bilinear(&f, 3.0, 2.0), Some(f.at(3, 2)));
    // The outer half pixel takes the border value; beyond it is outside.
    assert_eq!(sample_bilinear(&f, -0.4, 0.0), Some(f.at(0, 0)));
    assert_eq!(sample_bilinear(&f, 5.45, 3.45), Some(f.at(5, 3)));
    for (u, v) in [(-0.6, 1.0), (5.5, 1.0), (1.0, -0.51), (1.0, 3.5), (f64::NAN, 1.0)] {
        assert_eq!(sample_bilinear(&f, u, v), None, "({u}, {v})");
    }
}

#[test]
fn bilinear_refuses_non_finite_flow_nearby() {
    let mut f = crafted();
    f.data[(2 * 6 + 3) * 2 + 1] = f32::NAN; // pixel (3, 2)
    assert_eq!(sample_bilinear(&f, 2.5, 1.5), None);
    assert!(sample_bilinear(&f, 1.0, 1.0).is_some());
}

#[test]
fn official_reads_one_pixel_up_left_with_swapped_channels() {
    let f = crafted();
    // Projection (3.4, 2.6) rounds to (3, 3); the official code reads [v − 1, u − 1] =
    // pixel (2, 2) and stores (dv, du).
    let (du, dv) = f.at(2, 2);
    assert_eq!(sample_official(&f, 3.4, 2.6), Some((dv, du)));
    assert_eq!(FlowSampling::Official.sample(&f, 3.4, 2.6), Some((dv, du)));
    // Versus the fixed sampling at the same projection.
    let fixed = FlowSampling::Bilinear.sample(&f, 3.4, 2.6).unwrap();
    assert!((fixed.0 - 34.5).abs() < 1e-4 && (fixed.1 + 263.0).abs() < 1e-3);
    // Half-way values round to even, like numpy.
    assert_eq!(sample_official(&f, 2.5, 1.5), Some((f.at(1, 1).1, f.at(1, 1).0)));
    // The 1-based range is 1..=width, 1..=height.
    assert_eq!(sample_official(&f, 1.0, 1.0), Some((f.at(0, 0).1, f.at(0, 0).0)));
    assert_eq!(sample_official(&f, 6.0, 4.0), Some((f.at(5, 3).1, f.at(5, 3).0)));
    for (u, v) in [(0.4, 2.0), (6.6, 2.0), (2.0, 0.2), (2.0, 4.6)] {
        assert_eq!(sample_official(&f, u, v), None, "({u}, {v})");
    }
    assert_eq!(FlowSampling::default(), FlowSampling::Bilinear);
}
