//! The validation metrics of training (EPE, AccS, AccR, RNE; SPEC §5), computed by the eval
//! crate's per-point errors so that training and `cmflow eval` score the same way. Each is
//! computed per frame and then averaged over frames.

use serde::{Deserialize, Serialize};

use cmflow_eval::PointErrors;
use cmflow_eval::flow::passes;

/// Per-frame scene-flow metrics.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct ValidationMetrics {
    pub epe: f64,
    pub acc_s: f64,
    pub acc_r: f64,
    pub rne: f64,
}

/// Metrics of one frame: `points` are the pc1 positions, `pred` and `gt` flows (the shortest
/// length of the three is used).
pub fn frame_metrics(points: &[[f32; 3]], pred: &[[f32; 3]], gt: &[[f32; 3]]) -> ValidationMetrics {
    let n = points.len().min(pred.len()).min(gt.len());
    if n == 0 {
        return ValidationMetrics::default();
    }
    let e = PointErrors::new(&points[..n], &pred[..n], &gt[..n]);
    let mean = |f: &dyn Fn(usize) -> f64| (0..n).map(f).sum::<f64>() / n as f64;
    ValidationMetrics {
        epe: mean(&|i| e.epe[i]),
        acc_s: mean(&|i| f64::from(u8::from(passes(e.epe[i], e.gt_norm[i], 0.05)))),
        acc_r: mean(&|i| f64::from(u8::from(passes(e.epe[i], e.gt_norm[i], 0.10)))),
        rne: mean(&|i| e.epe[i] / e.rho[i]),
    }
}

/// Running average of per-frame metrics.
#[derive(Clone, Copy, Debug, Default)]
pub struct MetricsMean {
    sum: ValidationMetrics,
    frames: usize,
}

impl MetricsMean {
    pub fn add(&mut self, m: ValidationMetrics) {
        self.sum.epe += m.epe;
        self.sum.acc_s += m.acc_s;
        self.sum.acc_r += m.acc_r;
        self.sum.rne += m.rne;
        self.frames += 1;
    }

    pub fn mean(&self) -> ValidationMetrics {
        let n = self.frames.max(1) as f64;
        ValidationMetrics {
            epe: self.sum.epe / n,
            acc_s: self.sum.acc_s / n,
            acc_r: self.sum.acc_r / n,
            rne: self.sum.rne / n,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use cmflow_eval::resolution_ratio;

    #[test]
    fn frame_metrics_hand_computed() {
        let pts = [[10.0, 0.0, 0.0], [10.0, 0.0, 0.0]];
        let gt = [[1.0, 0.0, 0.0], [0.0, 0.0, 0.0]];
        let pred = [[1.0, 0.0, 0.0], [0.0, 0.3, 0.4]];
        let m = frame_metrics(&pts, &pred, &gt);
        assert!((m.epe - 0.25).abs() < 1e-6);
        assert!((m.acc_s - 0.5).abs() < 1e-12);
        assert!((m.rne - 0.25 / resolution_ratio([10.0, 0.0, 0.0])).abs() < 1e-6);
    }
}
