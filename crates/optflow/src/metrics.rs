//! Optical-flow quality: average endpoint error and outlier rates.

use cmflow_vod::FlowField;

use crate::error::{FlowError, Result};

/// Endpoint-error statistics over the pixels compared.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ImageFlowMetrics {
    /// Mean of `‖w_est − w_gt‖₂` (px).
    pub aepe: f64,
    /// Fraction of pixels with endpoint error > 3 px.
    pub outliers_3px: f64,
    /// KITTI's Fl: fraction with endpoint error > 3 px **and** > 5 % of `‖w_gt‖`.
    pub fl: f64,
    /// Number of pixels compared.
    pub count: usize,
}

/// Compares `estimate` with `truth` on the pixels where `valid` (if given) is true and
/// the ground truth is finite. A non-finite estimate at such a pixel counts as an infinite
/// error (an outlier; AEPE becomes infinite), so a broken estimator cannot look good.
/// Errors on size mismatch; with no pixel to compare, the rates are NaN and `count` is 0.
pub fn flow_metrics(estimate: &FlowField, truth: &FlowField, valid: Option<&[bool]>) -> Result<ImageFlowMetrics> {
    let n = truth.width as usize * truth.height as usize;
    if (estimate.width, estimate.height) != (truth.width, truth.height) {
        return Err(FlowError::SizeMismatch {
            what: "flow estimate",
            got_w: estimate.width as usize,
            got_h: estimate.height as usize,
            want_w: truth.width as usize,
            want_h: truth.height as usize,
        });
    }
    if estimate.data.len() != n * 2 || truth.data.len() != n * 2 {
        return Err(FlowError::InvalidInput(
            "flow buffer size does not match width × height × 2".into(),
        ));
    }
    if let Some(mask) = valid
        && mask.len() != n
    {
        return Err(FlowError::InvalidInput(format!(
            "validity mask has {} entries, expected {n}",
            mask.len()
        )));
    }
    let (mut sum, mut count, mut outliers, mut fl) = (0.0f64, 0usize, 0usize, 0usize);
    for i in 0..n {
        if valid.is_some_and(|m| !m[i]) {
            continue;
        }
        let (gu, gv) = (truth.data[2 * i] as f64, truth.data[2 * i + 1] as f64);
        if !(gu.is_finite() && gv.is_finite()) {
            continue;
        }
        let (eu, ev) = (estimate.data[2 * i] as f64, estimate.data[2 * i + 1] as f64);
        let epe = ((eu - gu).powi(2) + (ev - gv).powi(2)).sqrt();
        let epe = if epe.is_nan() { f64::INFINITY } else { epe };
        sum += epe;
        count += 1;
        if epe > 3.0 {
            outliers += 1;
            if epe > 0.05 * (gu * gu + gv * gv).sqrt() {
                fl += 1;
            }
        }
    }
    let c = count as f64;
    Ok(ImageFlowMetrics {
        aepe: sum / c,
        outliers_3px: outliers as f64 / c,
        fl: fl as f64 / c,
        count,
    })
}

/// A mask that leaves out a `margin`-pixel frame around the image, where flow estimates
/// are least reliable (pixels leave the view).
pub fn border_mask(width: u32, height: u32, margin: u32) -> Vec<bool> {
    let (w, h) = (width as usize, height as usize);
    let m = margin as usize;
    (0..w * h)
        .map(|i| {
            let (x, y) = (i % w, i / w);
            x >= m && y >= m && x + m < w && y + m < h
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn aepe_outliers_and_fl_on_a_crafted_pair() {
        let truth = FlowField {
            width: 4,
            height: 1,
            data: vec![0.0, 0.0, 100.0, 0.0, 1.0, 1.0, f32::NAN, 0.0],
        };
        let estimate = FlowField {
            width: 4,
            height: 1,
            // errors: 5 (outlier, > 5 % of 0), 4 (outlier, < 5 % of 100), 0, ignored (NaN gt)
            data: vec![3.0, 4.0, 104.0, 0.0, 1.0, 1.0, 9.0, 9.0],
        };
        let m = flow_metrics(&estimate, &truth, None).unwrap();
        assert_eq!(m.count, 3);
        assert!((m.aepe - 3.0).abs() < 1e-12);
        assert!((m.outliers_3px - 2.0 / 3.0).abs() < 1e-12);
        assert!((m.fl - 1.0 / 3.0).abs() < 1e-12);
        let mask = [false, true, true, true];
        let m = flow_metrics(&estimate, &truth, Some(&mask)).unwrap();
        assert_eq!(m.count, 2);
        assert!((m.aepe - 2.0).abs() < 1e-12);
        assert_eq!(m.fl, 0.0);
        assert!(flow_metrics(&estimate, &truth, Some(&[true])).is_err());
        let other = FlowField {
            width: 2,
            height: 2,
            data: vec![0.0; 8],
        };
        assert!(flow_metrics(&other, &truth, None).is_err());
    }

    #[test]
    fn border_mask_leaves_out_the_frame() {
        let m = border_mask(5, 4, 1);
        assert_eq!(m.iter().filter(|&&v| v).count(), 3 * 2);
        assert!(!m[0] && m[6] && !m[19]);
    }
}
