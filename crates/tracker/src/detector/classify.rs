//! A size-based class guess and a confidence score for fitted boxes.

use cmflow_vod::ObjectClass;
use serde::{Deserialize, Serialize};

/// Size limits and typical size of one class, metres, as `[length, width, height]`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct SizePrior {
    /// A KITTI class name (`Car`, `Pedestrian`, `Cyclist`, ...).
    pub class: String,
    pub min: [f64; 3],
    pub max: [f64; 3],
    pub mean: [f64; 3],
    pub sigma: [f64; 3],
}

/// Priors for VoD's three tracked classes. Ranges are generous because a LiDAR often sees
/// only part of an object; the score prefers typical sizes.
pub fn default_priors() -> Vec<SizePrior> {
    vec![
        SizePrior {
            class: "Car".into(),
            min: [2.5, 1.3, 1.0],
            max: [6.5, 2.6, 2.5],
            mean: [4.2, 1.8, 1.55],
            sigma: [0.9, 0.3, 0.3],
        },
        SizePrior {
            class: "Pedestrian".into(),
            // No lower bound on the footprint: beyond 30 m a person is a few columns of
            // points, a sheet with no measurable depth.
            min: [0.0, 0.0, 1.0],
            max: [1.2, 1.0, 2.1],
            mean: [0.6, 0.5, 1.7],
            sigma: [0.3, 0.25, 0.2],
        },
        SizePrior {
            class: "Cyclist".into(),
            min: [1.2, 0.3, 1.0],
            max: [2.4, 1.2, 2.2],
            mean: [1.8, 0.65, 1.7],
            sigma: [0.35, 0.25, 0.2],
        },
    ]
}

/// How typical a size is for a prior, in (0, 1]: a Gaussian on the size differences. A
/// LiDAR sees part of an object's footprint but never more than all of it, so a footprint
/// side shorter than typical is not held against the class (a distant pedestrian is a sheet
/// of points with no depth); the height, ground to top, is seen whole.
fn size_fit(size: &[f64; 3], prior: &SizePrior) -> f64 {
    let z2: f64 = (0..3)
        .map(|k| {
            let d = size[k] - prior.mean[k];
            let d = if k < 2 { d.max(0.0) } else { d };
            (d / prior.sigma[k].max(1e-3)).powi(2)
        })
        .sum();
    (-0.5 * z2).exp()
}

/// The best-fitting class whose limits contain `size` (`[length, width, height]`), with
/// its score: size fit × point support `n / (n + support_half)`, in (0, 1]. `None` means
/// "unknown": no class fits, so the cluster is skipped.
pub fn classify(size: &[f64; 3], points: usize, support_half: f64, priors: &[SizePrior]) -> Option<(ObjectClass, f64)> {
    let support = points as f64 / (points as f64 + support_half.max(0.0));
    priors
        .iter()
        .filter(|p| (0..3).all(|k| size[k] >= p.min[k] && size[k] <= p.max[k]))
        .map(|p| (p, size_fit(size, p)))
        .max_by(|a, b| a.1.total_cmp(&b.1))
        .map(|(p, fit)| (ObjectClass::from_name(&p.class), (fit * support).clamp(1e-3, 1.0)))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sizes_map_to_classes() {
        let priors = default_priors();
        let class = |s: [f64; 3]| classify(&s, 100, 10.0, &priors).map(|c| c.0);
        assert_eq!(class([4.3, 1.8, 1.5]), Some(ObjectClass::Car));
        assert_eq!(class([0.6, 0.5, 1.75]), Some(ObjectClass::Pedestrian));
        assert_eq!(class([1.8, 0.6, 1.7]), Some(ObjectClass::Cyclist));
        assert_eq!(class([12.0, 2.5, 3.5]), None);
        assert_eq!(class([0.5, 0.5, 0.4]), None);
        let (_, typical) = classify(&[4.2, 1.8, 1.55], 100, 10.0, &priors).unwrap();
        let (_, sparse) = classify(&[4.2, 1.8, 1.55], 5, 10.0, &priors).unwrap();
        assert!(typical > 0.9 && sparse < typical && sparse > 0.0);
    }
}
