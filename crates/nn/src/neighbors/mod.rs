//! Neighbour search outside autodiff (SPEC §2.1): index-order ball query and kNN, plain Rust,
//! parallel over the batch. Results are *global* row indices into a `[B·N, C]` (or `[B·M, C]`)
//! tensor so that grouping is one differentiable `select` on the flattened features.

use rayon::prelude::*;

mod grid;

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
    // Parallel over the queries (a batch of one cloud still keeps every core busy); the scan
    // stops at the k-th hit, which is cheaper than a grid for the radii the network uses.
    let starts: Vec<usize> = (0..points.len()).step_by(QUERY_CHUNK).collect();
    let parts: Vec<Vec<u32>> = starts
        .par_iter()
        .map(|&start| {
            let end = (start + QUERY_CHUNK).min(points.len());
            let mut out = Vec::with_capacity((end - start) * k);
            for qi in start..end {
                ball_query_one(points, qi, r2, k, &mut out);
            }
            out
        })
        .collect();
    parts.concat()
}

/// Appends the `k` ball-query slots of point `qi` to `out`.
fn ball_query_one(points: &[[f32; 3]], qi: usize, r2: f32, k: usize, out: &mut Vec<u32>) {
    let q = &points[qi];
    let start = out.len();
    for (j, p) in points.iter().enumerate() {
        if dist2(q, p) < r2 {
            out.push(j as u32);
            if out.len() - start == k {
                return;
            }
        }
    }
    // A NaN point is within no radius, not even of itself; fall back to itself.
    let first = out.get(start).copied().unwrap_or(qi as u32);
    while out.len() - start < k {
        out.push(first);
    }
}

/// The `k` nearest points of `reference` for every query point, sorted by distance (ties by
/// index), as `[Q · k]` local indices. With fewer than `k` reference points the list is padded
/// by cycling through the ones there are (nearest first); an empty reference gives an empty
/// result. Equal to [`knn_brute_force`] for any input; large finite clouds are searched on a
/// grid ([`grid`]), in parallel over the queries.
pub fn knn(queries: &[[f32; 3]], reference: &[[f32; 3]], k: usize) -> Vec<u32> {
    if k == 0 || reference.len() <= k || queries.len() * reference.len() < GRID_MIN_PAIRS {
        return knn_brute_force(queries, reference, k);
    }
    let Some(grid) = grid::CellGrid::new(reference, k) else {
        return knn_brute_force(queries, reference, k);
    };
    let parts: Vec<Vec<u32>> = queries
        .par_chunks(QUERY_CHUNK)
        .map(|chunk| {
            let mut scratch = Vec::new();
            let mut out = Vec::with_capacity(chunk.len() * k);
            for q in chunk {
                if q.iter().all(|v| v.is_finite()) {
                    grid.nearest(q, k, &mut scratch, &mut out);
                } else {
                    out.extend(knn_brute_force(std::slice::from_ref(q), reference, k));
                }
            }
            out
        })
        .collect();
    parts.concat()
}

/// For every query, the reference points strictly within `radius` (f32 squared distance below
/// `radius²`) as (index, squared distance), in index order: a grid search equal to scanning every
/// point, in parallel over the queries. A non-finite point is within no radius.
pub fn within_radius(queries: &[[f32; 3]], reference: &[[f32; 3]], radius: f32) -> Vec<Vec<(u32, f32)>> {
    let finite: Vec<[f32; 3]>;
    // Non-finite reference points can be dropped up front (no distance to them is below r²),
    // keeping their indices through `original`.
    let (reference, original): (&[[f32; 3]], Option<Vec<u32>>) = if reference.iter().flatten().all(|v| v.is_finite()) {
        (reference, None)
    } else {
        let kept: Vec<u32> = (0..reference.len() as u32)
            .filter(|&j| reference[j as usize].iter().all(|v| v.is_finite()))
            .collect();
        finite = kept.iter().map(|&j| reference[j as usize]).collect();
        (&finite, Some(kept))
    };
    let Some(grid) = grid::CellGrid::new(reference, POINTS_PER_RADIUS_CELL) else {
        return vec![Vec::new(); queries.len()];
    };
    queries
        .par_iter()
        .map(|q| {
            let mut hits = Vec::new();
            if q.iter().all(|v| v.is_finite()) {
                grid.within(q, radius, &mut hits);
            }
            if let Some(original) = &original {
                for hit in &mut hits {
                    hit.0 = original[hit.0 as usize];
                }
            }
            hits
        })
        .collect()
}

/// The grid's aim for radius queries: a few points per cell.
const POINTS_PER_RADIUS_CELL: usize = 8;

/// Below this many query × reference pairs the brute force is as quick as building a grid.
const GRID_MIN_PAIRS: usize = 128 * 128;
/// Queries per parallel task (the order of the output does not depend on it).
const QUERY_CHUNK: usize = 256;

/// [`knn`] by scanning every reference point: the definition the grid search reproduces.
pub fn knn_brute_force(queries: &[[f32; 3]], reference: &[[f32; 3]], k: usize) -> Vec<u32> {
    let mut out = Vec::with_capacity(queries.len() * k);
    if reference.is_empty() || k == 0 {
        return Vec::new();
    }
    let mut order: Vec<(f32, u32)> = Vec::with_capacity(reference.len());
    for q in queries {
        order.clear();
        order.extend(reference.iter().enumerate().map(|(j, p)| (dist2(q, p), j as u32)));
        let take = k.min(order.len());
        sorted_nearest(&mut order, take);
        for s in 0..k {
            out.push(order[s % take].1);
        }
    }
    out
}

/// Moves the `k` smallest (distance, index) pairs to the front of `candidates`, sorted, and
/// returns the k-th distance (`1 ≤ k ≤ candidates.len()`).
fn sorted_nearest(candidates: &mut [(f32, u32)], k: usize) -> f32 {
    let cmp = |a: &(f32, u32), b: &(f32, u32)| a.0.total_cmp(&b.0).then(a.1.cmp(&b.1));
    if k < candidates.len() {
        candidates.select_nth_unstable_by(k - 1, cmp);
    }
    candidates[..k].sort_unstable_by(cmp);
    candidates[k - 1].0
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

    /// Radar-like clouds: flat, clustered, padded by repeating points, with far outliers.
    fn radar_like(n: usize, seed: u64) -> Vec<[f32; 3]> {
        use rand::{Rng, SeedableRng};
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
        let mut pts: Vec<[f32; 3]> = (0..n)
            .map(|i| match i % 5 {
                // A dense cluster (a car), a wide spread, a line of equal x.
                0 => [
                    10.0 + rng.random::<f32>(),
                    2.0 * rng.random::<f32>(),
                    0.5 * rng.random::<f32>(),
                ],
                1 => [12.5, rng.random::<f32>() * 8.0, 0.0],
                4 if i % 45 == 4 => [250.0 * rng.random::<f32>(), -80.0, 3.0],
                _ => [
                    50.0 * rng.random::<f32>(),
                    50.0 * rng.random::<f32>() - 25.0,
                    4.0 * rng.random::<f32>() - 2.0,
                ],
            })
            .collect();
        // Padding repeats the first points, as the store's resampling does.
        let repeats: Vec<[f32; 3]> = pts.iter().take(n / 4).copied().collect();
        pts.extend(repeats);
        pts
    }

    #[test]
    fn grid_search_equals_the_brute_force() {
        for (n, seed) in [(300, 1), (1000, 2), (2048, 3)] {
            let reference = radar_like(n, seed);
            let mut queries = radar_like(n / 2, seed + 10);
            // Queries on reference points (ties at distance zero) and far from every point.
            queries.extend(reference.iter().step_by(7).copied());
            queries.push([-500.0, 900.0, 40.0]);
            for k in [1, 4, 8, 16, 33] {
                assert_eq!(
                    knn(&queries, &reference, k),
                    knn_brute_force(&queries, &reference, k),
                    "n = {n}, k = {k}"
                );
            }
            assert_eq!(
                knn(&reference, &reference, 8),
                knn_brute_force(&reference, &reference, 8)
            );
        }
    }

    #[test]
    fn grid_search_on_degenerate_clouds() {
        // One position repeated; one line; a non-finite point or query (brute-force order).
        let same = vec![[1.0f32, 2.0, 3.0]; 400];
        let q = radar_like(200, 5);
        assert_eq!(knn(&q, &same, 5), knn_brute_force(&q, &same, 5));
        let line: Vec<[f32; 3]> = (0..500).map(|i| [i as f32 * 0.01, 0.0, 0.0]).collect();
        assert_eq!(knn(&q, &line, 6), knn_brute_force(&q, &line, 6));
        let mut with_nan = line.clone();
        with_nan[17] = [f32::NAN, 0.0, 0.0];
        assert_eq!(knn(&q, &with_nan, 6), knn_brute_force(&q, &with_nan, 6));
        let mut bad_queries = q.clone();
        bad_queries[3] = [0.0, f32::INFINITY, 0.0];
        assert_eq!(knn(&bad_queries, &line, 6), knn_brute_force(&bad_queries, &line, 6));
    }

    #[test]
    fn radius_search_equals_a_scan() {
        let reference = radar_like(1500, 8);
        let mut queries = radar_like(400, 9);
        queries.push([f32::NAN, 0.0, 0.0]);
        let mut with_nan = reference.clone();
        with_nan[5] = [0.0, f32::NAN, 1.0];
        for (cloud, radius) in [(&reference, 0.7f32), (&reference, 4.0), (&with_nan, 2.5)] {
            let found = within_radius(&queries, cloud, radius);
            for (q, hits) in queries.iter().zip(&found) {
                let scan: Vec<(u32, f32)> = cloud
                    .iter()
                    .enumerate()
                    .map(|(j, p)| (j as u32, dist2(q, p)))
                    .filter(|&(_, d)| d < radius * radius)
                    .collect();
                assert_eq!(hits, &scan);
            }
        }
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
