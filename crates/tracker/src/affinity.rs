//! How alike a predicted track box and a detected box are, by one of three metrics, and
//! which pairs a threshold admits.
//!
//! Overlap metrics (IoU, GIoU) grow with likeness; the centre distance shrinks. Association
//! wants one convention, so every metric is turned into an *affinity* (higher is better:
//! IoU, GIoU, or minus the distance) with a *floor*: a pair may match when its affinity is at
//! least the floor.

use cmflow_geometry::{CameraBox, Vec3};
use serde::{Deserialize, Serialize};

use crate::iou::{giou_3d, iou_3d};

/// How a predicted track and a detection are compared.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum AssociationMetric {
    /// 3D IoU in [0, 1] (AB3DMOT v1). A pair matches when IoU ≥ threshold.
    Iou3d,
    /// 3D generalised IoU in [−1, 1] (AB3DMOT v2). A pair matches when GIoU ≥ threshold.
    Giou3d,
    /// Euclidean distance between the 3D box centres, in metres (AB3DMOT's `dist_3d`). A pair
    /// matches when the distance is *below* the threshold; nearer is better. Unlike overlap
    /// it does not depend on the box size, so a small fast object (a cyclist seen across its
    /// path) whose boxes do not overlap from one frame to the next can still be followed.
    Distance3d,
}

impl AssociationMetric {
    /// The affinity of a pair: the IoU or GIoU, or the negated centre distance, so that
    /// higher is always better.
    pub fn affinity(self, a: &CameraBox, b: &CameraBox) -> f64 {
        match self {
            Self::Iou3d => iou_3d(a, b),
            Self::Giou3d => giou_3d(a, b),
            Self::Distance3d => -centre_distance_3d(a, b),
        }
    }

    /// The lowest affinity a `threshold` admits (the threshold itself for overlaps, minus it
    /// for the distance).
    pub fn floor(self, threshold: f64) -> f64 {
        match self {
            Self::Iou3d | Self::Giou3d => threshold,
            Self::Distance3d => -threshold,
        }
    }

    /// Whether a pair with this affinity may match under `threshold`: IoU/GIoU ≥ threshold,
    /// distance < threshold (AB3DMOT rejects a distance equal to the threshold).
    pub fn admits(self, affinity: f64, threshold: f64) -> bool {
        match self {
            Self::Iou3d | Self::Giou3d => affinity >= threshold,
            Self::Distance3d => -affinity < threshold,
        }
    }

    /// The affinity of a pair, or −∞ when the threshold does not admit it; what the
    /// association functions take, with [`Self::floor`] as their threshold.
    pub fn gated_affinity(self, a: &CameraBox, b: &CameraBox, threshold: f64) -> f64 {
        let affinity = self.affinity(a, b);
        if self.admits(affinity, threshold) {
            affinity
        } else {
            f64::NEG_INFINITY
        }
    }
}

/// The geometric centre of a box: KITTI's location is the bottom centre and y points down,
/// so the centre is `h / 2` above it. AB3DMOT averages the eight corners, which is the same
/// point; using the bottom centre instead would count a height difference only half.
pub fn box_centre(b: &CameraBox) -> Vec3 {
    b.location - Vec3::new(0.0, b.h / 2.0, 0.0)
}

/// Euclidean distance between the geometric centres of two boxes, in metres.
pub fn centre_distance_3d(a: &CameraBox, b: &CameraBox) -> f64 {
    (box_centre(a) - box_centre(b)).norm()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn boxed(x: f64, y: f64, z: f64, h: f64) -> CameraBox {
        CameraBox {
            h,
            w: 0.6,
            l: 1.8,
            location: Vec3::new(x, y, z),
            rotation_y: 0.0,
        }
    }

    #[test]
    fn distance_uses_the_geometric_centre() {
        let a = boxed(0.0, 1.6, 10.0, 1.6);
        let b = boxed(3.0, 1.6, 14.0, 1.6);
        assert!((centre_distance_3d(&a, &b) - 5.0).abs() < 1e-12);
        // Same bottom, twice the height: the centres are 0.8 m apart vertically.
        let tall = boxed(0.0, 1.6, 10.0, 3.2);
        assert!((centre_distance_3d(&a, &tall) - 0.8).abs() < 1e-12);
        assert_eq!(box_centre(&a), Vec3::new(0.0, 0.8, 10.0));
    }

    #[test]
    fn gating_follows_each_metric_direction() {
        let a = boxed(0.0, 1.6, 10.0, 1.6);
        let near = boxed(1.9, 1.6, 10.0, 1.6);
        let at = boxed(2.0, 1.6, 10.0, 1.6);
        let d = AssociationMetric::Distance3d;
        assert!((d.affinity(&a, &near) + 1.9).abs() < 1e-12);
        assert_eq!(d.floor(2.0), -2.0);
        assert!(d.admits(-1.9, 2.0) && !d.admits(-2.0, 2.0));
        assert_eq!(d.gated_affinity(&a, &at, 2.0), f64::NEG_INFINITY);
        assert!((d.gated_affinity(&a, &near, 2.0) + 1.9).abs() < 1e-12);
        let g = AssociationMetric::Giou3d;
        assert_eq!(g.floor(-0.2), -0.2);
        assert!(g.admits(-0.2, -0.2) && !g.admits(-0.21, -0.2));
        assert!((g.affinity(&a, &a) - 1.0).abs() < 1e-12);
        assert_eq!(
            AssociationMetric::Iou3d.gated_affinity(&a, &near, 0.01),
            f64::NEG_INFINITY
        );
    }
}
