//! Scene-flow metrics of SPEC §5 used for validation (EPE, AccS, AccR, RNE). Each is computed per
//! frame and then averaged over frames. (The eval crate will take these over.)

use serde::{Deserialize, Serialize};

/// Sensor resolution (Δr [m], Δθ elevation [rad], Δφ azimuth [rad]).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Resolution {
    pub range: f64,
    pub elevation: f64,
    pub azimuth: f64,
}

pub const RADAR_RES: Resolution = Resolution {
    range: 0.2,
    elevation: 1.5 * std::f64::consts::PI / 180.0,
    azimuth: 1.5 * std::f64::consts::PI / 180.0,
};
pub const LIDAR_RES: Resolution = Resolution {
    range: 0.04,
    elevation: 0.4 * std::f64::consts::PI / 180.0,
    azimuth: 0.08 * std::f64::consts::PI / 180.0,
};

/// `sqrt(x_res + y_res + z_res)` of SPEC §5 (the official sum, not an L2 norm).
pub fn cartesian_resolution(p: [f64; 3], res: Resolution) -> f64 {
    let r = (p[0] * p[0] + p[1] * p[1] + p[2] * p[2]).sqrt();
    let theta = if r > 0.0 {
        (p[2] / r).clamp(-1.0, 1.0).asin()
    } else {
        0.0
    };
    let phi = p[1].atan2(p[0]);
    let (st, ct) = theta.sin_cos();
    let (sp, cp) = phi.sin_cos();
    let x = (cp * ct).abs() * res.range + (r * st * cp).abs() * res.elevation + (r * ct * sp).abs() * res.azimuth;
    let y = (sp * ct).abs() * res.range + (r * sp * st).abs() * res.elevation + (r * ct * cp).abs() * res.azimuth;
    let z = st.abs() * res.range + (r * ct).abs() * res.elevation;
    (x + y + z).sqrt()
}

/// ρ = res_radar / res_lidar at a point.
pub fn resolution_ratio(p: [f64; 3]) -> f64 {
    cartesian_resolution(p, RADAR_RES) / cartesian_resolution(p, LIDAR_RES)
}

/// Per-frame scene-flow metrics.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct FlowMetrics {
    pub epe: f64,
    pub acc_s: f64,
    pub acc_r: f64,
    pub rne: f64,
}

/// Metrics of one frame: `points` are the pc1 positions, `pred` and `gt` flows.
pub fn frame_metrics(points: &[[f32; 3]], pred: &[[f32; 3]], gt: &[[f32; 3]]) -> FlowMetrics {
    let n = points.len().min(pred.len()).min(gt.len());
    if n == 0 {
        return FlowMetrics::default();
    }
    let mut m = FlowMetrics::default();
    for i in 0..n {
        let d: Vec<f64> = (0..3).map(|k| (pred[i][k] - gt[i][k]) as f64).collect();
        let e = (d.iter().map(|v| v * v).sum::<f64>() + 1e-20).sqrt();
        let g = (gt[i].iter().map(|&v| (v as f64).powi(2)).sum::<f64>() + 1e-20).sqrt();
        let rel = e / g;
        m.epe += e;
        m.acc_s += f64::from(e <= 0.05 || rel <= 0.05);
        m.acc_r += f64::from(e <= 0.10 || rel <= 0.10);
        m.rne += e / resolution_ratio(points[i].map(f64::from));
    }
    let nf = n as f64;
    FlowMetrics {
        epe: m.epe / nf,
        acc_s: m.acc_s / nf,
        acc_r: m.acc_r / nf,
        rne: m.rne / nf,
    }
}

/// Running average of per-frame metrics.
#[derive(Clone, Copy, Debug, Default)]
pub struct MetricsMean {
    sum: FlowMetrics,
    frames: usize,
}

impl MetricsMean {
    pub fn add(&mut self, m: FlowMetrics) {
        self.sum.epe += m.epe;
        self.sum.acc_s += m.acc_s;
        self.sum.acc_r += m.acc_r;
        self.sum.rne += m.rne;
        self.frames += 1;
    }

    pub fn frames(&self) -> usize {
        self.frames
    }

    pub fn mean(&self) -> FlowMetrics {
        let n = self.frames.max(1) as f64;
        FlowMetrics {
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

    #[test]
    fn resolution_ratio_is_in_the_test_range() {
        // SPEC §5: ρ on test points ranges 2.28–2.62 with mean 2.48.
        for p in [
            [10.0, 0.0, 0.0],
            [30.0, 10.0, 1.0],
            [60.0, -20.0, -2.0],
            [5.0, 3.0, 0.5],
        ] {
            let rho = resolution_ratio(p);
            assert!((2.2..2.7).contains(&rho), "ρ({p:?}) = {rho}");
        }
        // On the x axis at 10 m: radar x=0.2, y=10·1.5°, z=10·1.5°; LiDAR 0.04, 10·0.08°, 10·0.4°.
        let d = std::f64::consts::PI / 180.0;
        let radar = (0.2 + 10.0 * 1.5 * d + 10.0 * 1.5 * d).sqrt();
        let lidar = (0.04 + 10.0 * 0.08 * d + 10.0 * 0.4 * d).sqrt();
        assert!((resolution_ratio([10.0, 0.0, 0.0]) - radar / lidar).abs() < 1e-12);
    }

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
