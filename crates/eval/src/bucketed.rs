//! Bucketed, speed-normalised EPE: the Argoverse 2 scene-flow challenge's metric since 2024
//! (Khatri, Vedder et al., "I Can't Believe It's Not Scene Flow!", ECCV 2024), on radar.
//!
//! Points are split by semantic class ([`FlowClass`], from the annotated box a point lies in)
//! and by speed (the object's own motion: ground-truth flow minus the recorded ego motion's
//! rigid flow, over `dt`) into 50 buckets: 49 of equal width from 0 to 10 m/s and one above.
//! Over every point of a split, each (class, bucket) cell keeps its mean EPE and mean object
//! displacement. A class scores a **static EPE** (the mean EPE of its slowest bucket, metres)
//! and a **dynamic normalised EPE** (over its other non-empty buckets, the mean of the cell's
//! EPE divided by its mean displacement: dimensionless, 1.0 is as bad as predicting no motion
//! for that object). The overall figures are the means over the classes that have a value.

use serde::{Deserialize, Serialize};

pub use cmflow_supervision::FlowClass;

/// Upper edge of the last finite speed bucket (m/s); faster points share one open bucket.
pub const BUCKET_MAX_SPEED_MPS: f64 = 10.0;
/// Speed buckets in all (the last one open-ended).
pub const SPEED_BUCKETS: usize = 50;

const CLASSES: usize = FlowClass::ALL.len();

/// The bucket of a speed (m/s): `[0, w)`, `[w, 2w)`, … with `w = 10 / 49` m/s, then `[10, ∞)`.
pub fn speed_bucket(speed_mps: f64) -> usize {
    let width = BUCKET_MAX_SPEED_MPS / (SPEED_BUCKETS - 1) as f64;
    if speed_mps.is_nan() || speed_mps < 0.0 {
        return 0;
    }
    ((speed_mps / width).floor() as usize).min(SPEED_BUCKETS - 1)
}

/// Sums per (class, speed bucket), for any number of frames; merge frames with [`Self::add`].
#[derive(Clone, Debug, PartialEq)]
pub struct BucketSums {
    epe: Vec<f64>,
    displacement: Vec<f64>,
    count: Vec<u64>,
}

impl Default for BucketSums {
    fn default() -> Self {
        Self {
            epe: vec![0.0; CLASSES * SPEED_BUCKETS],
            displacement: vec![0.0; CLASSES * SPEED_BUCKETS],
            count: vec![0; CLASSES * SPEED_BUCKETS],
        }
    }
}

impl BucketSums {
    /// One frame: per-point `epe` (m), ground-truth object flow (m), `gt_class` values and the
    /// frame interval `dt` (s). A class value no [`FlowClass`] has counts as background.
    pub fn of_frame(epe: &[f64], object_flow: &[[f32; 3]], gt_class: &[u8], dt: f64) -> Self {
        let mut sums = Self::default();
        for ((e, f), c) in epe.iter().zip(object_flow).zip(gt_class) {
            let displacement = f.iter().map(|v| f64::from(*v).powi(2)).sum::<f64>().sqrt();
            let class = FlowClass::from_u8(*c).unwrap_or(FlowClass::Background) as usize;
            let cell = class * SPEED_BUCKETS + speed_bucket(displacement / dt);
            sums.epe[cell] += e;
            sums.displacement[cell] += displacement;
            sums.count[cell] += 1;
        }
        sums
    }

    pub fn add(&mut self, other: &Self) {
        for (a, b) in self.epe.iter_mut().zip(&other.epe) {
            *a += b;
        }
        for (a, b) in self.displacement.iter_mut().zip(&other.displacement) {
            *a += b;
        }
        for (a, b) in self.count.iter_mut().zip(&other.count) {
            *a += b;
        }
    }

    /// The per-class and overall figures.
    pub fn summary(&self) -> BucketedEpe {
        let classes: Vec<ClassBucketedEpe> = FlowClass::ALL
            .iter()
            .map(|&class| {
                let row = class as usize * SPEED_BUCKETS;
                let cell = |b: usize| {
                    let n = self.count[row + b];
                    (n > 0).then(|| (self.epe[row + b] / n as f64, self.displacement[row + b] / n as f64, n))
                };
                let static_cell = cell(0);
                let dynamic: Vec<(f64, f64, u64)> = (1..SPEED_BUCKETS).filter_map(cell).collect();
                ClassBucketedEpe {
                    class: class.name().to_owned(),
                    static_epe: static_cell.map(|(e, _, _)| e),
                    dynamic_normalised: mean(dynamic.iter().map(|(e, d, _)| e / d)),
                    n_static: static_cell.map_or(0, |(_, _, n)| n),
                    n_dynamic: dynamic.iter().map(|(_, _, n)| n).sum(),
                }
            })
            .collect();
        BucketedEpe {
            mean_static_epe: mean(classes.iter().filter_map(|c| c.static_epe)),
            mean_dynamic_normalised: mean(classes.iter().filter_map(|c| c.dynamic_normalised)),
            classes,
        }
    }
}

fn mean(values: impl Iterator<Item = f64>) -> Option<f64> {
    let (sum, n) = values.fold((0.0, 0usize), |(s, n), v| (s + v, n + 1));
    (n > 0).then(|| sum / n as f64)
}

/// One class's bucketed EPE; `None` where the class has no point of that kind.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ClassBucketedEpe {
    pub class: String,
    /// Mean EPE (m) of the class's points in the slowest bucket.
    pub static_epe: Option<f64>,
    /// Mean over the other non-empty buckets of mean EPE / mean object displacement.
    pub dynamic_normalised: Option<f64>,
    pub n_static: u64,
    pub n_dynamic: u64,
}

/// The bucketed EPE of a split: every class and the means over classes.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct BucketedEpe {
    pub classes: Vec<ClassBucketedEpe>,
    pub mean_static_epe: Option<f64>,
    pub mean_dynamic_normalised: Option<f64>,
}

/// A Markdown table, one row per method: each class's static EPE and dynamic normalised EPE
/// (`static / dynamic`, `–` where empty), then the means.
pub fn bucketed_table(rows: &[(&str, &BucketedEpe)]) -> String {
    let fmt = |v: Option<f64>, digits: usize| v.map_or("–".to_owned(), |v| format!("{v:.digits$}"));
    let mut s = String::from("| Method |");
    for class in FlowClass::ALL {
        s.push_str(&format!(" {} |", class.name()));
    }
    s.push_str(" mean static EPE [m] ↓ | mean dynamic norm. EPE ↓ |\n| :--- |");
    s.push_str(&" ---: |".repeat(CLASSES + 2));
    s.push('\n');
    for (name, b) in rows {
        s.push_str(&format!("| {name} |"));
        for c in &b.classes {
            s.push_str(&format!(
                " {} / {} |",
                fmt(c.static_epe, 3),
                fmt(c.dynamic_normalised, 3)
            ));
        }
        s.push_str(&format!(
            " {} | {} |\n",
            fmt(b.mean_static_epe, 4),
            fmt(b.mean_dynamic_normalised, 4)
        ));
    }
    s
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn buckets_have_the_documented_edges() {
        let w = 10.0 / 49.0;
        assert_eq!(speed_bucket(0.0), 0);
        assert_eq!(speed_bucket(0.99 * w), 0);
        assert_eq!(speed_bucket(1.01 * w), 1);
        assert_eq!(speed_bucket(9.99), 48);
        assert_eq!(speed_bucket(10.0), 49);
        assert_eq!(speed_bucket(250.0), 49);
        assert_eq!(speed_bucket(f64::NAN), 0);
    }

    #[test]
    fn hand_computed_split() {
        // dt = 0.1 s. Background: two static points (EPE 0.1, 0.3). Car: one static (EPE 0.2),
        // two at 5 m/s (0.5 m displacement, bucket 24; EPE 0.1 and 0.3 → 0.2 / 0.5 = 0.4) and
        // one at 1 m/s (bucket 4; EPE 0.05 / 0.1 m = 0.5). Pedestrian: one at 1.5 m/s
        // (bucket 7; EPE 0.15 / 0.15 m = 1.0), in a second frame.
        let frame1 = BucketSums::of_frame(
            &[0.1, 0.3, 0.2, 0.1, 0.3, 0.05],
            &[
                [0.0; 3],
                [0.0; 3],
                [0.001, 0.0, 0.0],
                [0.5, 0.0, 0.0],
                [0.0, 0.5, 0.0],
                [0.1, 0.0, 0.0],
            ],
            &[0, 0, 1, 1, 1, 1],
            0.1,
        );
        let frame2 = BucketSums::of_frame(&[0.15], &[[0.0, 0.0, 0.15]], &[3], 0.1);
        let mut all = frame1.clone();
        all.add(&frame2);
        let b = all.summary();
        // Flows are f32, so displacements hold to about 1e-7.
        let close = |a: Option<f64>, e: f64| assert!((a.unwrap() - e).abs() < 1e-6, "{a:?} vs {e}");
        close(b.classes[0].static_epe, 0.2);
        assert_eq!(b.classes[0].dynamic_normalised, None);
        close(b.classes[1].static_epe, 0.2);
        close(b.classes[1].dynamic_normalised, (0.4 + 0.5) / 2.0);
        assert_eq!((b.classes[1].n_static, b.classes[1].n_dynamic), (1, 3));
        close(b.classes[3].dynamic_normalised, 1.0);
        assert_eq!(b.classes[3].static_epe, None);
        assert_eq!(b.classes[2].static_epe, None);
        close(b.mean_static_epe, 0.2);
        close(b.mean_dynamic_normalised, (0.45 + 1.0) / 2.0);
        let table = bucketed_table(&[("m", &b)]);
        assert!(
            table.contains("| m | 0.200 / – | 0.200 / 0.450 | – / – | – / 1.000 | – / – | 0.2000 | 0.7250 |"),
            "{table}"
        );
    }
}
