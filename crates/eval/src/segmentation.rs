//! Motion-segmentation metrics of SPEC §5 (acc, mIoU, sen) with **static as the positive
//! class**, as the official code counts them (1 = static in `gt_static`, `true` = static in
//! the prediction).
//!
//! Two mIoUs, because the official metric treats an absent class in a way a reader may not
//! expect (SPEC §5):
//! - `miou` is the official value, the one the paper's Table 3 reports: each IoU's denominator
//!   gets the official ε = 1e-10 and nothing else, so a class absent from both the prediction
//!   and the truth scores 0, and an all-static frame predicted all-static scores 0.5;
//! - `miou_present` scores such an absent class 1.0 (the prediction is perfect for it), so a
//!   perfect prediction always scores 1.0.
//!
//! Neither gives NaN; sen (static recall) is undefined without ground-truth static points and
//! is `None`.

use serde::{Deserialize, Serialize};

/// Confusion counts, positive = static.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct Confusion {
    /// Predicted static, truly static.
    pub tp: usize,
    /// Predicted static, truly moving.
    pub fp: usize,
    /// Predicted moving, truly moving.
    pub tn: usize,
    /// Predicted moving, truly static.
    pub fn_: usize,
}

impl Confusion {
    /// Counts a predicted mask (`true` = static) against `gt_static` (1 = static). Panics on a
    /// length mismatch.
    pub fn new(pred_static: &[bool], gt_static: &[u8]) -> Self {
        assert_eq!(pred_static.len(), gt_static.len(), "masks differ in length");
        let mut c = Self::default();
        for (p, g) in pred_static.iter().zip(gt_static) {
            match (*p, *g != 0) {
                (true, true) => c.tp += 1,
                (true, false) => c.fp += 1,
                (false, false) => c.tn += 1,
                (false, true) => c.fn_ += 1,
            }
        }
        c
    }

    /// Number of points counted.
    pub fn total(&self) -> usize {
        self.tp + self.fp + self.tn + self.fn_
    }
}

/// Segmentation metrics of one frame.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct SegMetrics {
    /// (TP + TN) / total.
    pub acc: f64,
    /// The official mIoU: ½ (TP / (TP + FP + FN + ε) + TN / (TN + FP + FN + ε)), ε = 1e-10,
    /// so a class in neither mask contributes 0.
    pub miou: f64,
    /// ½ (IoU_static + IoU_moving) with the IoUs below: a class in neither mask contributes 1.
    pub miou_present: f64,
    /// TP / (TP + FP + FN); 1.0 when static is in neither mask.
    pub iou_static: f64,
    /// TN / (TN + FP + FN); 1.0 when moving is in neither mask.
    pub iou_moving: f64,
    /// TP / (TP + FN), static recall; `None` without ground-truth static points.
    pub sen: Option<f64>,
}

/// The ε the official code adds to each IoU's denominator.
const OFFICIAL_IOU_EPS: f64 = 1e-10;

fn iou(hits: usize, wrong: usize) -> f64 {
    if hits + wrong == 0 {
        1.0
    } else {
        hits as f64 / (hits + wrong) as f64
    }
}

fn official_iou(hits: usize, wrong: usize) -> f64 {
    hits as f64 / ((hits + wrong) as f64 + OFFICIAL_IOU_EPS)
}

/// acc, mIoU and sen from confusion counts; `None` for an empty confusion (no points).
pub fn seg_metrics(c: &Confusion) -> Option<SegMetrics> {
    if c.total() == 0 {
        return None;
    }
    let iou_static = iou(c.tp, c.fp + c.fn_);
    let iou_moving = iou(c.tn, c.fp + c.fn_);
    Some(SegMetrics {
        acc: (c.tp + c.tn) as f64 / c.total() as f64,
        miou: 0.5 * (official_iou(c.tp, c.fp + c.fn_) + official_iou(c.tn, c.fp + c.fn_)),
        miou_present: 0.5 * (iou_static + iou_moving),
        iou_static,
        iou_moving,
        sen: (c.tp + c.fn_ > 0).then(|| c.tp as f64 / (c.tp + c.fn_) as f64),
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn hand_computed_confusion() {
        // pred: S S S M M S ; gt: S S M M S S  → TP 3, FP 1, TN 1, FN 1.
        let pred = [true, true, true, false, false, true];
        let gt = [1, 1, 0, 0, 1, 1];
        let c = Confusion::new(&pred, &gt);
        assert_eq!(
            c,
            Confusion {
                tp: 3,
                fp: 1,
                tn: 1,
                fn_: 1
            }
        );
        let m = seg_metrics(&c).unwrap();
        assert!((m.acc - 4.0 / 6.0).abs() < 1e-12);
        assert!((m.iou_static - 3.0 / 5.0).abs() < 1e-12);
        assert!((m.iou_moving - 1.0 / 3.0).abs() < 1e-12);
        assert!((m.miou - 0.5 * (0.6 + 1.0 / 3.0)).abs() < 1e-9);
        assert!((m.miou_present - 0.5 * (0.6 + 1.0 / 3.0)).abs() < 1e-12);
        assert!((m.sen.unwrap() - 0.75).abs() < 1e-12);
    }

    #[test]
    fn empty_moving_class_scores_zero_officially_and_one_when_present_only() {
        // An all-static prediction on an all-static frame: moving is in neither mask. The
        // official mIoU gives the absent class 0 (so 0.5 in all), ours 1.
        let m = seg_metrics(&Confusion::new(&[true; 4], &[1; 4])).unwrap();
        assert_eq!(
            (m.iou_static, m.iou_moving, m.miou_present, m.acc),
            (1.0, 1.0, 1.0, 1.0)
        );
        assert!((m.miou - 0.5).abs() < 1e-9, "official mIoU {}", m.miou);
        assert_eq!(m.sen, Some(1.0));
        // All-static prediction on a frame with one moving point: moving IoU is 0 either way.
        let m = seg_metrics(&Confusion::new(&[true; 4], &[1, 1, 1, 0])).unwrap();
        assert_eq!(m.iou_moving, 0.0);
        assert!((m.miou_present - 0.5 * 0.75).abs() < 1e-12);
        assert!((m.miou - 0.5 * 0.75).abs() < 1e-9);
    }

    #[test]
    fn sen_is_none_without_static_truth() {
        let m = seg_metrics(&Confusion::new(&[true, false], &[0, 0])).unwrap();
        assert_eq!(m.sen, None);
        assert_eq!(m.iou_static, 0.0);
        assert!((m.acc - 0.5).abs() < 1e-12);
        assert!(seg_metrics(&Confusion::default()).is_none());
    }
}
