//! Nearest-neighbour queries over a fixed 3D point set (kd-tree from `kiddo`).

use std::num::NonZero;

use kiddo::{ImmutableKdTree, SquaredEuclidean};

use crate::Vec3;

/// Why an index cannot be built.
#[derive(Debug, thiserror::Error)]
pub enum NeighborError {
    #[error("cannot index non-finite point {index}")]
    NonFinite { index: usize },
    #[error("kd-tree construction failed: {0}")]
    Build(String),
}

/// One neighbour: index into the indexed points and Euclidean distance.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Neighbor {
    pub index: usize,
    pub distance: f64,
}

/// A kd-tree over a point set, queried by nearest, k-nearest and radius.
pub struct PointIndex {
    tree: Option<ImmutableKdTree<f64, 3>>,
}

impl PointIndex {
    /// Indexes `points`; an empty set gives an index that answers every query with nothing.
    pub fn new(points: &[Vec3]) -> Result<Self, NeighborError> {
        if let Some(index) = points.iter().position(|p| !p.iter().all(|v| v.is_finite())) {
            return Err(NeighborError::NonFinite { index });
        }
        if points.is_empty() {
            return Ok(Self { tree: None });
        }
        let raw: Vec<[f64; 3]> = points.iter().map(|p| [p.x, p.y, p.z]).collect();
        let tree = ImmutableKdTree::new_from_slice(&raw).map_err(|e| NeighborError::Build(format!("{e:?}")))?;
        Ok(Self { tree: Some(tree) })
    }

    /// The nearest indexed point, or `None` for an empty index.
    pub fn nearest(&self, q: &Vec3) -> Option<Neighbor> {
        let tree = self.tree.as_ref()?;
        let hit = tree
            .query(&[q.x, q.y, q.z])
            .nearest_one::<SquaredEuclidean<f64>>()
            .execute();
        Some(Neighbor {
            index: hit.item as usize,
            distance: hit.distance.sqrt(),
        })
    }

    /// The `k` nearest points, closest first (fewer when the index holds fewer).
    pub fn k_nearest(&self, q: &Vec3, k: usize) -> Vec<Neighbor> {
        let (Some(tree), Some(k)) = (self.tree.as_ref(), NonZero::new(k)) else {
            return Vec::new();
        };
        tree.query(&[q.x, q.y, q.z])
            .nearest_n::<SquaredEuclidean<f64>>(k)
            .execute()
            .into_iter()
            .map(|hit| Neighbor {
                index: hit.item as usize,
                distance: hit.distance.sqrt(),
            })
            .collect()
    }

    /// Every point within `radius` (inclusive), closest first.
    pub fn within(&self, q: &Vec3, radius: f64) -> Vec<Neighbor> {
        let Some(tree) = self.tree.as_ref() else {
            return Vec::new();
        };
        tree.query(&[q.x, q.y, q.z])
            .within::<SquaredEuclidean<f64>>(radius * radius)
            .execute()
            .into_iter()
            .map(|hit| Neighbor {
                index: hit.item as usize,
                distance: hit.distance.sqrt(),
            })
            .collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn brute_force(points: &[Vec3], q: &Vec3) -> usize {
        (0..points.len())
            .min_by(|&a, &b| (points[a] - q).norm().total_cmp(&(points[b] - q).norm()))
            .unwrap()
    }

    #[test]
    fn matches_brute_force() {
        let points: Vec<Vec3> = (0..200)
            .map(|i| {
                let f = i as f64;
                Vec3::new((f * 1.7).sin() * 10.0, (f * 0.31).cos() * 10.0, (f * 2.3).sin())
            })
            .collect();
        let index = PointIndex::new(&points).unwrap();
        for j in 0..20 {
            let q = Vec3::new(j as f64 - 10.0, 0.5 * j as f64 - 5.0, 0.1);
            let hit = index.nearest(&q).unwrap();
            assert_eq!(hit.index, brute_force(&points, &q));
            let knn = index.k_nearest(&q, 6);
            assert_eq!(knn.len(), 6);
            assert_eq!(knn[0].index, hit.index);
            assert!(knn.windows(2).all(|w| w[0].distance <= w[1].distance));
            // A radius between the 5th and 6th neighbour keeps the boundary away from rounding.
            let r = 0.5 * (knn[4].distance + knn[5].distance);
            let inside = index.within(&q, r);
            let expected = points.iter().filter(|p| (*p - q).norm() <= r).count();
            assert_eq!(inside.len(), expected);
            assert_eq!(expected, 5);
        }
    }

    #[test]
    fn empty_and_bad_inputs() {
        let index = PointIndex::new(&[]).unwrap();
        assert!(index.nearest(&Vec3::zeros()).is_none());
        assert!(index.k_nearest(&Vec3::zeros(), 3).is_empty());
        assert!(PointIndex::new(&[Vec3::new(f64::NAN, 0.0, 0.0)]).is_err());
    }
}
