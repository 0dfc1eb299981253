//! How good the pseudo labels are, measured against ground truth where both exist (the train
//! split of a simulated log, or any split with annotations). This is how a user learns whether
//! their sensors give usable supervision.

use serde::{Deserialize, Serialize};

use cmflow_geometry::{Transform3, Vec3};
use cmflow_supervision::tracking_quality::TrackingQuality;
use cmflow_supervision::{MotionLabelParams, motion_labels};

use crate::Sample;

/// Confusion counts of a moving/static pseudo label against the true motion, **positive =
/// moving** (the label's job is to find movers). Not `cmflow_eval::Confusion`, whose positive
/// class is static as the official segmentation metric counts it. Ratios with an empty
/// denominator are `None`, never NaN.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct LabelConfusion {
    pub true_moving: usize,
    pub false_moving: usize,
    pub missed_moving: usize,
    pub true_static: usize,
}

impl LabelConfusion {
    fn add(&mut self, predicted_moving: bool, truly_moving: bool) {
        match (predicted_moving, truly_moving) {
            (true, true) => self.true_moving += 1,
            (true, false) => self.false_moving += 1,
            (false, true) => self.missed_moving += 1,
            (false, false) => self.true_static += 1,
        }
    }

    fn ratio(a: usize, b: usize) -> Option<f64> {
        (b > 0).then(|| a as f64 / b as f64)
    }

    /// IoU of the moving class.
    pub fn moving_iou(&self) -> Option<f64> {
        Self::ratio(
            self.true_moving,
            self.true_moving + self.false_moving + self.missed_moving,
        )
    }

    /// IoU of the static class.
    pub fn static_iou(&self) -> Option<f64> {
        Self::ratio(
            self.true_static,
            self.true_static + self.false_moving + self.missed_moving,
        )
    }

    /// Mean of the two IoUs; `None` unless both are defined.
    pub fn miou(&self) -> Option<f64> {
        Some((self.moving_iou()? + self.static_iou()?) / 2.0)
    }

    /// Moving precision and recall.
    pub fn precision(&self) -> Option<f64> {
        Self::ratio(self.true_moving, self.true_moving + self.false_moving)
    }
    pub fn recall(&self) -> Option<f64> {
        Self::ratio(self.true_moving, self.true_moving + self.missed_moving)
    }
}

/// Pseudo-label quality over a set of samples.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct PseudoLabelQuality {
    pub samples: usize,
    pub points: usize,
    /// S^v (odometer radial velocity), S^l (LiDAR tracks), S (fused) against the true motion.
    pub radial: LabelConfusion,
    pub lidar: Option<LabelConfusion>,
    pub fused: LabelConfusion,
    /// S^fg against the annotated foreground (positive = foreground).
    pub foreground: Option<LabelConfusion>,
    /// Mean end-point error of F^fg on points that are foreground in both, metres.
    pub foreground_flow_epe: Option<f64>,
    /// Fraction of points with a valid camera cue (projection in the image, finite flow).
    pub camera_valid: Option<f64>,
    /// Tracker against annotations (this run's clips).
    pub tracking: Option<TrackingQuality>,
}

fn xyz(p: &[f32; 5]) -> Vec3 {
    Vec3::new(f64::from(p[0]), f64::from(p[1]), f64::from(p[2]))
}

/// Scores the pseudo labels of every sample that has ground truth; `None` when none has.
pub fn pseudo_label_quality<'a>(
    samples: impl IntoIterator<Item = &'a Sample>,
    params: &MotionLabelParams,
) -> Option<PseudoLabelQuality> {
    let mut q = PseudoLabelQuality::default();
    let (mut lidar, mut fg) = (LabelConfusion::default(), LabelConfusion::default());
    let (mut have_lidar, mut epe_sum, mut epe_n) = (false, 0.0, 0usize);
    let (mut camera_valid, mut camera_points) = (0usize, 0usize);
    for s in samples {
        let (Some(gt_static), Some(gt_flow)) = (&s.gt_static, &s.gt_flow) else {
            continue;
        };
        let Ok(t) = Transform3::from_row_major_f32(&s.radar2_from_radar1) else {
            continue;
        };
        q.samples += 1;
        q.points += s.pc1.len();
        let points: Vec<Vec3> = s.pc1.iter().map(xyz).collect();
        let v_r: Vec<f64> = s.pc1.iter().map(|p| f64::from(p[4])).collect();
        let fg_mask: Vec<bool> = s
            .fg_mask
            .as_ref()
            .map_or(Vec::new(), |m| m.iter().map(|v| *v == 1).collect());
        let fg_flow: Vec<Vec3> = s.fg_flow.as_ref().map_or(Vec::new(), |f| {
            f.iter()
                .map(|v| Vec3::new(v[0].into(), v[1].into(), v[2].into()))
                .collect()
        });
        let labels = motion_labels(&points, &v_r, &t, s.info.dt, &fg_mask, &fg_flow, params);
        for (i, &gt) in gt_static.iter().enumerate() {
            let truly_moving = gt == 0;
            q.radial.add(!labels.radial_static[i], truly_moving);
            q.fused.add(!labels.fused_static[i], truly_moving);
            if !fg_mask.is_empty() {
                have_lidar = true;
                lidar.add(labels.lidar_moving[i], truly_moving);
            }
        }
        if let (Some(gt_fg), false) = (&s.gt_fg, fg_mask.is_empty()) {
            for i in 0..points.len() {
                fg.add(fg_mask[i], gt_fg[i] == 1);
                if fg_mask[i] && gt_fg[i] == 1 {
                    let g = gt_flow[i];
                    epe_sum += (fg_flow[i] - Vec3::new(g[0].into(), g[1].into(), g[2].into())).norm();
                    epe_n += 1;
                }
            }
        }
        if let Some(valid) = &s.opt_valid {
            camera_valid += valid.iter().filter(|v| **v == 1).count();
            camera_points += valid.len();
        }
    }
    if q.samples == 0 {
        return None;
    }
    q.lidar = have_lidar.then_some(lidar);
    q.foreground = (fg != LabelConfusion::default()).then_some(fg);
    q.foreground_flow_epe = (epe_n > 0).then(|| epe_sum / epe_n as f64);
    q.camera_valid = (camera_points > 0).then(|| camera_valid as f64 / camera_points as f64);
    Some(q)
}

impl std::fmt::Display for PseudoLabelQuality {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let percent = |v: Option<f64>, decimals: usize| match v {
            Some(v) => format!("{:.*}", decimals, 100.0 * v),
            None => "n/a".to_owned(),
        };
        let pct = |v: Option<f64>| percent(v, 1);
        writeln!(
            f,
            "Pseudo-label quality against ground truth ({} samples, {} points):\n",
            self.samples, self.points
        )?;
        // Two decimals and the raw counts: fusion changes a handful of points, and a user
        // comparing S with S^v should see by how many.
        let pct2 = |v: Option<f64>| percent(v, 2);
        writeln!(
            f,
            "| label | moving IoU | static IoU | mIoU | moving precision | moving recall | moving found | false moving | moving missed |"
        )?;
        writeln!(f, "| --- | --- | --- | --- | --- | --- | --- | --- | --- |")?;
        let mut row = |name: &str, c: &LabelConfusion| {
            writeln!(
                f,
                "| {name} | {} | {} | {} | {} | {} | {} | {} | {} |",
                pct2(c.moving_iou()),
                pct2(c.static_iou()),
                pct2(c.miou()),
                pct(c.precision()),
                pct(c.recall()),
                c.true_moving,
                c.false_moving,
                c.missed_moving
            )
        };
        row("S^v (odometer radial velocity)", &self.radial)?;
        if let Some(l) = &self.lidar {
            row("S^l (LiDAR tracks)", l)?;
        }
        row("S (fused)", &self.fused)?;
        if let Some(fg) = &self.foreground {
            writeln!(
                f,
                "\nS^fg (in a tracked box) vs annotated foreground: precision {} %, recall {} %",
                pct(fg.precision()),
                pct(fg.recall())
            )?;
        }
        if let Some(epe) = self.foreground_flow_epe {
            writeln!(f, "F^fg (box flow) EPE on true foreground points: {epe:.3} m")?;
        }
        if let Some(c) = self.camera_valid {
            writeln!(f, "camera cue valid on {} % of points", pct(Some(c)))?;
        }
        if let Some(t) = &self.tracking {
            writeln!(
                f,
                "tracker vs annotations: {} annotated boxes, {} missed, {} false tracks, {} ID switches",
                t.annotated,
                t.missed(),
                t.false_tracks,
                t.id_switches
            )?;
            writeln!(
                f,
                "moving objects within 50 m: recall {} % ({} of {} annotated boxes), precision {} % ({} of {} moving tracks)",
                pct(t.moving_recall()),
                t.moving_matched,
                t.moving_annotated,
                pct(t.moving_precision()),
                t.moving_tracks_true,
                t.moving_tracks
            )?;
        }
        Ok(())
    }
}
