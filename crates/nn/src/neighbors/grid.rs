//! Exact k-nearest-neighbour search over a uniform grid of the reference cloud.
//!
//! The brute-force [`super::knn_brute_force`] defines the answer: the `k` reference points of
//! smallest f32 squared distance, ties by index. A query here looks only at the grid cells
//! within a search radius ρ of it; when the k-th candidate lies strictly inside ρ, every point at
//! least as close is among the candidates, so the answer (ties included) is the brute force's.
//! Otherwise ρ doubles, until the search box covers the grid and every point is a candidate.
//! Hand-rolled rather than a kd-tree crate: it must reproduce the brute force bit for bit (the
//! official kernels' f32 metric and index tie rule), and padded clouds repeat points many times,
//! which kd-tree buckets have failed on (DESIGN.md, "Neighbour search").

use super::{dist2, sorted_nearest};

/// Points per occupied cell the grid aims at (a few times `k` keeps the boxes small).
const POINTS_PER_CELL: usize = 8;
/// Relative slack of the search box over ρ: covers the rounding of cell indices and distances.
const BOX_SLACK: f32 = 1e-4;

/// The reference points bucketed by cell, each cell's points in index order.
pub(super) struct CellGrid<'a> {
    points: &'a [[f32; 3]],
    origin: [f32; 3],
    cell: f32,
    dims: [usize; 3],
    /// `order[starts[c]..starts[c + 1]]`: the points of cell `c` (x fastest, then y, then z).
    starts: Vec<u32>,
    order: Vec<u32>,
    /// The largest coordinate magnitude: scales the rounding slack of a search box.
    scale: f32,
}

impl<'a> CellGrid<'a> {
    /// `None` when a point is not finite (the brute force defines NaN's order) or the cloud is
    /// empty.
    pub(super) fn new(points: &'a [[f32; 3]], k: usize) -> Option<Self> {
        if points.is_empty() || points.iter().flatten().any(|v| !v.is_finite()) {
            return None;
        }
        let mut lo = points[0];
        let mut hi = points[0];
        for p in points {
            for c in 0..3 {
                lo[c] = lo[c].min(p[c]);
                hi[c] = hi[c].max(p[c]);
            }
        }
        let extent: [f32; 3] = std::array::from_fn(|c| hi[c] - lo[c]);
        let (cell, dims) = cell_size(extent, points.len().div_ceil(POINTS_PER_CELL.max(k / 2)));
        let scale = lo.iter().chain(&hi).fold(0.0f32, |m, v| m.max(v.abs()));
        let mut grid = Self {
            points,
            origin: lo,
            cell,
            dims,
            starts: Vec::new(),
            order: Vec::new(),
            scale,
        };
        grid.bucket();
        Some(grid)
    }

    fn cell_coord(&self, v: f32, axis: usize) -> usize {
        let c = ((v - self.origin[axis]) / self.cell).floor();
        // Saturating float-to-int casts: below the grid → 0, beyond it → the last cell.
        (c.max(0.0) as usize).min(self.dims[axis] - 1)
    }

    fn cell_of(&self, p: &[f32; 3]) -> usize {
        let [x, y, z] = std::array::from_fn(|a| self.cell_coord(p[a], a));
        x + self.dims[0] * (y + self.dims[1] * z)
    }

    /// Counting sort of the point indices by cell (stable, so index order within a cell).
    fn bucket(&mut self) {
        let cells = self.dims.iter().product::<usize>();
        let cell_ids: Vec<usize> = self.points.iter().map(|p| self.cell_of(p)).collect();
        let mut starts = vec![0u32; cells + 1];
        for &c in &cell_ids {
            starts[c + 1] += 1;
        }
        for c in 0..cells {
            starts[c + 1] += starts[c];
        }
        let mut next = starts.clone();
        let mut order = vec![0u32; self.points.len()];
        for (i, &c) in cell_ids.iter().enumerate() {
            order[next[c] as usize] = i as u32;
            next[c] += 1;
        }
        self.starts = starts;
        self.order = order;
    }

    /// The `k` nearest points of `q` (`q` finite, `k ≤` the cloud's size), sorted by
    /// (distance, index), appended to `out`; `scratch` is reused between queries.
    pub(super) fn nearest(&self, q: &[f32; 3], k: usize, scratch: &mut Vec<(f32, u32)>, out: &mut Vec<u32>) {
        let mut rho = self.cell;
        loop {
            let slack = BOX_SLACK * (self.scale + q.iter().fold(0.0f32, |m, v| m.max(v.abs())) + rho);
            let (covers_all, ranges) = self.search_box(q, rho + slack);
            scratch.clear();
            for z in ranges[2].clone() {
                for y in ranges[1].clone() {
                    let row = self.dims[0] * (y + self.dims[1] * z);
                    let (a, b) = (self.starts[row + ranges[0].start], self.starts[row + ranges[0].end]);
                    scratch.extend(
                        self.order[a as usize..b as usize]
                            .iter()
                            .map(|&j| (dist2(q, &self.points[j as usize]), j)),
                    );
                }
            }
            if scratch.len() >= k {
                let kth = sorted_nearest(scratch, k);
                if covers_all || kth < rho * rho {
                    out.extend(scratch[..k].iter().map(|&(_, j)| j));
                    return;
                }
            }
            rho *= 2.0;
        }
    }

    /// Appends the points strictly within `radius` of `q` (f32 squared distance below
    /// `radius²`), as (index, squared distance), to `out` in index order.
    pub(super) fn within(&self, q: &[f32; 3], radius: f32, out: &mut Vec<(u32, f32)>) {
        let start = out.len();
        let slack = BOX_SLACK * (self.scale + q.iter().fold(0.0f32, |m, v| m.max(v.abs())) + radius);
        let (_, ranges) = self.search_box(q, radius + slack);
        let r2 = radius * radius;
        for z in ranges[2].clone() {
            for y in ranges[1].clone() {
                let row = self.dims[0] * (y + self.dims[1] * z);
                let (a, b) = (self.starts[row + ranges[0].start], self.starts[row + ranges[0].end]);
                for &j in &self.order[a as usize..b as usize] {
                    let d = dist2(q, &self.points[j as usize]);
                    if d < r2 {
                        out.push((j, d));
                    }
                }
            }
        }
        out[start..].sort_unstable_by_key(|&(j, _)| j);
    }

    /// The cell ranges of the box `q ± r` per axis (x's as one run of cells), and whether the
    /// box holds the whole grid.
    fn search_box(&self, q: &[f32; 3], r: f32) -> (bool, [std::ops::Range<usize>; 3]) {
        let ranges: [std::ops::Range<usize>; 3] =
            std::array::from_fn(|a| self.cell_coord(q[a] - r, a)..self.cell_coord(q[a] + r, a) + 1);
        let covers_all = ranges
            .iter()
            .zip(&self.dims)
            .all(|(range, &d)| range.start == 0 && range.end == d);
        (covers_all, ranges)
    }
}

/// The cell edge and grid dimensions: shrink a cell from the whole extent until the grid has at
/// least `target` cells, so flat (radar-like) clouds get as many cells as round ones.
fn cell_size(extent: [f32; 3], target: usize) -> (f32, [usize; 3]) {
    let largest = extent.iter().fold(0.0f32, |m, &e| m.max(e));
    let dims_of = |cell: f32| -> [usize; 3] { std::array::from_fn(|a| (extent[a] / cell).floor() as usize + 1) };
    if largest <= 0.0 {
        // Every point at one position: one cell of any size.
        return (1.0, [1, 1, 1]);
    }
    let mut cell = largest;
    // 0.8^60 ≈ 1.5e-6 of the extent: the loop ends long before f32 trouble.
    for _ in 0..60 {
        let dims = dims_of(cell);
        if dims.iter().product::<usize>() >= target {
            return (cell, dims);
        }
        cell *= 0.8;
    }
    (cell, dims_of(cell))
}
