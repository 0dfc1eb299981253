//! Neighbour search outside autodiff (SPEC §2.1): index-order ball query and kNN, plain Rust,
//! parallel over the batch. Results are *global* row indices into a `[B·N, C]` (or `[B·M, C]`)
//! tensor so that grouping is one differentiable `select` on the flattened features.

use rayon::prelude::*;

/// Squared Euclidean distance in `f32`, the metric of the official CUDA kernels.
#[inline]
fn dist2(a: &[f32; 3], b: &[f32; 3]) -> f32 {
    let dx = a[0] - b[0];
    let dy = a[1] - b[1];
    let dz = a[2] - b[2];
    dx * dx + dy * dy + dz * dz
}

/// Ball query of one cloud against itself, index-order semantics of the official kernel: for
/// each query point, scan the points in index order, keep the first `k` with squared distance
/// strictly below `radius²`, and pad the remaining slots with the first one found. The query
/// point itself is always within the radius, so at least one index is found.
///
/// Returns `[N · k]` local indices, row-major over (query, slot).
pub fn ball_query(points: &[[f32; 3]], radius: f32, k: usize) -> Vec<u32> {
    let r2 = radius * radius;
    let mut out = Vec::with_capacity(points.len() * k);
    for (qi, q) in points.iter().enumerate() {
        let start = out.len();
        for (j, p) in points.iter().enumerate() {
            if dist2(q, p) < r2 {
                out.push(j as u32);
                if out.len() - start == k {
                    break;
                }
            }
        }
        // A NaN point is within no radius, not even of itself; fall back to itself.
        let first = out.get(start).copied().unwrap_or(qi as u32);
        while out.len() - start < k {
            out.push(first);
        }
    }
    out
}

/// The `k` nearest points of `reference` for every query point, sorted by distance (ties by
/// index), as `[Q · k]` local indices. With fewer than `k` reference points the list is padded
/// by cycling through the ones there are (nearest first); an empty reference gives an empty
/// result.
pub fn knn(queries: &[[f32; 3]], reference: &[[f32; 3]], k: usize) -> Vec<u32> {
    let mut out = Vec::with_capacity(queries.len() * k);
    if reference.is_empty() {
        return Vec::new();
    }
    let mut order: Vec<(f32, u32)> = Vec::with_capacity(reference.len());
    for q in queries {
        order.clear();
        order.extend(reference.iter().enumerate().map(|(j, p)| (dist2(q, p), j as u32)));
        let take = k.min(order.len());
        let cmp = |a: &(f32, u32), b: &(f32, u32)| a.0.total_cmp(&b.0).then(a.1.cmp(&b.1));
        if take < order.len() {
            order.select_nth_unstable_by(take - 1, cmp);
        }
        order[..take].sort_unstable_by(cmp);
        for s in 0..k {
            out.push(order[s % take].1);
        }
    }
    out
}

/// Neighbour lists of one batch, as global row indices (`b · N + j`).
#[derive(Clone, Debug, PartialEq)]
pub struct BatchNeighbors {
    /// Per encoder scale: `[B · N · k_s]` ball-query neighbours of pc1 in pc1.
    pub ball1: Vec<Vec<u32>>,
    /// Per encoder scale: `[B · M · k_s]` ball-query neighbours of pc2 in pc2.
    pub ball2: Vec<Vec<u32>>,
    /// `[B · N · k_cost]` nearest pc2 points of every pc1 point (rows of pc2).
    pub knn12: Vec<u32>,
    /// `[B · N · k_cost]` nearest pc1 points of every pc1 point, itself included.
    pub knn11: Vec<u32>,
}

/// Which neighbour lists the network needs.
#[derive(Clone, Debug, PartialEq)]
pub struct NeighborSpec {
    pub radii: Vec<f32>,
    pub ks: Vec<usize>,
    pub k_cost: usize,
    /// Use plain kNN instead of the index-order ball query in the encoders (SPEC §11, item 26).
    pub knn_grouping: bool,
}

fn per_batch<F>(clouds: &[Vec<[f32; 3]>], offset: usize, f: F) -> Vec<u32>
where
    F: Fn(&[[f32; 3]]) -> Vec<u32> + Sync,
{
    let parts: Vec<Vec<u32>> = clouds.par_iter().map(|c| f(c)).collect();
    let mut out = Vec::with_capacity(parts.iter().map(Vec::len).sum());
    for (b, part) in parts.into_iter().enumerate() {
        let base = (b * offset) as u32;
        out.extend(part.into_iter().map(|i| i + base));
    }
    out
}

impl NeighborSpec {
    /// Computes every list for a batch of clouds with equal sizes within pc1 and within pc2.
    pub fn compute(&self, pc1: &[Vec<[f32; 3]>], pc2: &[Vec<[f32; 3]>]) -> BatchNeighbors {
        let n = pc1.first().map_or(0, Vec::len);
        let m = pc2.first().map_or(0, Vec::len);
        let group = |clouds: &[Vec<[f32; 3]>], size: usize| -> Vec<Vec<u32>> {
            self.radii
                .iter()
                .zip(&self.ks)
                .map(|(&r, &k)| {
                    per_batch(clouds, size, |c| {
                        if self.knn_grouping {
                            knn(c, c, k)
                        } else {
                            ball_query(c, r, k)
                        }
                    })
                })
                .collect()
        };
        let k = self.k_cost;
        let pairs: Vec<_> = pc1.iter().zip(pc2).collect();
        let parts: Vec<Vec<u32>> = pairs.par_iter().map(|(a, b)| knn(a, b, k)).collect();
        let mut knn12 = Vec::with_capacity(pc1.len() * n * k);
        for (b, part) in parts.into_iter().enumerate() {
            let base = (b * m) as u32;
            knn12.extend(part.into_iter().map(|i| i + base));
        }
        BatchNeighbors {
            ball1: group(pc1, n),
            ball2: group(pc2, m),
            knn12,
            knn11: per_batch(pc1, n, |c| knn(c, c, k)),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ball_query_keeps_index_order_and_pads_with_first() {
        // Point 0 at the origin; 1 far away; 2, 3, 4 near the origin in index order.
        let pts = [
            [0.0, 0.0, 0.0],
            [10.0, 0.0, 0.0],
            [0.5, 0.0, 0.0],
            [0.1, 0.0, 0.0],
            [0.9, 0.0, 0.0],
        ];
        let idx = ball_query(&pts, 1.0, 3);
        // Query 0: first three within r in index order (0, 2, 3), not the nearest (0, 3, 2).
        assert_eq!(&idx[0..3], &[0, 2, 3]);
        // Query 1: only itself; padded with itself.
        assert_eq!(&idx[3..6], &[1, 1, 1]);
        // Query 4 (x = 0.9): 0 is at distance 0.9 < 1, 2 and 3 too.
        assert_eq!(&idx[12..15], &[0, 2, 3]);
        // Strictly below r²: a point exactly at the radius is excluded.
        let edge = ball_query(&[[0.0, 0.0, 0.0], [1.0, 0.0, 0.0]], 1.0, 2);
        assert_eq!(edge, vec![0, 0, 1, 1]);
        // Padding uses the first found index, not the query itself.
        let pad = ball_query(&[[0.0, 0.0, 0.0], [0.2, 0.0, 0.0]], 1.0, 4);
        assert_eq!(&pad[4..8], &[0, 1, 0, 0]);
    }

    #[test]
    fn knn_is_sorted_and_pads_small_clouds() {
        let reference = [[3.0, 0.0, 0.0], [1.0, 0.0, 0.0], [2.0, 0.0, 0.0], [0.0, 0.0, 0.0]];
        let idx = knn(&[[0.1, 0.0, 0.0]], &reference, 3);
        assert_eq!(idx, vec![3, 1, 2]);
        let few = knn(&[[0.0, 0.0, 0.0]], &reference[..2], 5);
        assert_eq!(few, vec![1, 0, 1, 0, 1]);
        assert!(knn(&[[0.0; 3]], &[], 3).is_empty());
    }

    #[test]
    fn batch_indices_are_global() {
        let c1 = vec![vec![[0.0, 0.0, 0.0], [1.0, 0.0, 0.0]]; 2];
        let c2 = vec![vec![[0.0, 0.0, 0.0], [5.0, 0.0, 0.0], [0.5, 0.0, 0.0]]; 2];
        let spec = NeighborSpec {
            radii: vec![2.0],
            ks: vec![2],
            k_cost: 2,
            knn_grouping: false,
        };
        let nb = spec.compute(&c1, &c2);
        assert_eq!(nb.ball1[0], vec![0, 1, 0, 1, 2, 3, 2, 3]);
        assert_eq!(nb.ball2[0].len(), 12);
        assert_eq!(&nb.knn12[..4], &[0, 2, 2, 0]);
        assert_eq!(&nb.knn12[4..], &[3, 5, 5, 3]);
        assert_eq!(nb.knn11, vec![0, 1, 1, 0, 2, 3, 3, 2]);
    }
}
