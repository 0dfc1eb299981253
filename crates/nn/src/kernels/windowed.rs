//! The set conv's max over slots and the scatter of its backward, one window of pairs at a time
//! (the grouped chain evaluated in windows, `model::windowed_chain`).
//!
//! A window is a range of pair rows `[a, b)`; windows come in ascending order and cover all
//! pairs. A centre's range of pairs may straddle two windows, so the results carry over from
//! one window to the next: the running maximum, the "winner already found" mask of the max's
//! backward, the scatter's per-target cursor. Each result is the same sequence of operations on
//! the same values as the one-pass kernel of `kernels::training`, so the same bits.

use rayon::prelude::*;

use super::BLOCK_ROWS;
use super::select;
use super::training::InverseIndex;

/// The centres whose ranges overlap the window `[a, b)`: `i0..i1`.
fn centres_in(ranges: &InverseIndex, a: usize, b: usize) -> (usize, usize) {
    let r = ranges.rows();
    let off = &ranges.offsets;
    let i0 = off[1..].partition_point(|&o| (o as usize) <= a);
    let i1 = off[..r].partition_point(|&o| (o as usize) < b);
    (i0, i1.max(i0))
}

/// Folds the window's rows `x` (`[b − a, C]`, pairs `a..b`) into the running maximum `out`
/// (`[R, C]`, started at −∞) of each centre's range, as `training::range_max` does in one pass.
pub fn range_max_window(x: &[f32], c: usize, ranges: &InverseIndex, a: usize, out: &mut [f32]) {
    let b = a + x.len() / c.max(1);
    let (i0, i1) = centres_in(ranges, a, b);
    out[i0 * c..i1 * c]
        .par_chunks_mut(BLOCK_ROWS * c.max(1))
        .enumerate()
        .for_each(|(blk, acc_rows)| {
            for (n, acc) in acc_rows.chunks_exact_mut(c).enumerate() {
                let i = i0 + blk * BLOCK_ROWS + n;
                let lo = (ranges.offsets[i] as usize).max(a);
                let hi = (ranges.offsets[i + 1] as usize).min(b);
                for u in lo..hi {
                    let xr = &x[(u - a) * c..(u - a + 1) * c];
                    for ch in 0..c {
                        acc[ch] = acc[ch].max(xr[ch]);
                    }
                }
            }
        });
}

/// The window's part of `training::range_max_backward`: the gradient `g` of each output value
/// (`[R, C]`, masked where the ReLU cut when `relu`) goes to the first row of its centre's range
/// holding the maximum `m`; `found` (`[R, C]`, all 0 before the first window) remembers the
/// values whose winner an earlier window held. Returns the window's `[b − a, C]` gradient.
pub fn range_max_backward_window(
    (g, m): (&[f32], &[f32]),
    x: &[f32],
    c: usize,
    ranges: &InverseIndex,
    a: usize,
    relu: bool,
    found: &mut [u8],
) -> Vec<f32> {
    let len = x.len() / c.max(1);
    let b = a + len;
    let (i0, i1) = centres_in(ranges, a, b);
    let mut dx = vec![0.0f32; len * c];
    // Blocks of centres, each with its rows of dx and of `found`.
    let mut parts = Vec::new();
    let (mut rest_dx, mut rest_found) = (&mut dx[..], &mut found[i0 * c..i1 * c]);
    for first in (i0..i1).step_by(BLOCK_ROWS) {
        let last = (first + BLOCK_ROWS).min(i1);
        let lo = (ranges.offsets[first] as usize).max(a);
        let hi = (ranges.offsets[last] as usize).min(b);
        let (head, tail) = std::mem::take(&mut rest_dx).split_at_mut((hi - lo) * c);
        let (fh, ft) = std::mem::take(&mut rest_found).split_at_mut((last - first) * c);
        parts.push((first, last, lo, head, fh));
        rest_dx = tail;
        rest_found = ft;
    }
    parts.into_par_iter().for_each(|(first, last, base, out, found)| {
        let mut pass = vec![0.0f32; c];
        for i in first..last {
            let (gr, mr) = (&g[i * c..(i + 1) * c], &m[i * c..(i + 1) * c]);
            let seen = &mut found[(i - first) * c..(i - first + 1) * c];
            for ch in 0..c {
                pass[ch] = if relu && mr[ch] <= 0.0 { 0.0 } else { gr[ch] };
            }
            let lo = (ranges.offsets[i] as usize).max(a);
            let hi = (ranges.offsets[i + 1] as usize).min(b);
            for u in lo..hi {
                let xr = &x[(u - a) * c..(u - a + 1) * c];
                let o = &mut out[(u - base) * c..(u - base + 1) * c];
                for ch in 0..c {
                    let hit = u8::from(xr[ch] == mr[ch]) & (seen[ch] ^ 1);
                    seen[ch] |= hit;
                    o[ch] = select(hit == 1, pass[ch], 0.0);
                }
            }
        }
    });
    dx
}

/// Adds the window's `w ⊙ x` (both `[b − a, C]`, slot-major rows `a..b` of `k` slots × `r`
/// centres) to the slot sums `out` (`[r, C]`, started at 0), as
/// `training::slot_weighted_sum` adds the slots, in ascending order.
pub fn slot_weighted_sum_window(out: &mut [f32], w: &[f32], x: &[f32], c: usize, r: usize, a: usize) {
    let b = a + w.len() / c.max(1);
    out.par_chunks_mut(BLOCK_ROWS * c.max(1))
        .enumerate()
        .for_each(|(blk, rows)| {
            for (n, acc) in rows.chunks_exact_mut(c).enumerate() {
                let i = blk * BLOCK_ROWS + n;
                let mut p = if a > i { i + (a - i).div_ceil(r) * r } else { i };
                while p < b {
                    let (wr, xr) = (&w[(p - a) * c..(p - a + 1) * c], &x[(p - a) * c..(p - a + 1) * c]);
                    for ch in 0..c {
                        acc[ch] += wr[ch] * xr[ch];
                    }
                    p += r;
                }
            }
        });
}

/// The window's rows of `training::slot_weighted_sum_dw` (ungathered): `g[p mod r] ⊙ x[p]` for
/// the slot-major rows `p` in `a..b` (`x` holds them).
pub fn slot_product_window(g: &[f32], x: &[f32], c: usize, r: usize, a: usize) -> Vec<f32> {
    let mut out = vec![0.0f32; x.len()];
    out.par_chunks_mut(BLOCK_ROWS * c.max(1))
        .enumerate()
        .for_each(|(blk, rows)| {
            for (n, o) in rows.chunks_exact_mut(c).enumerate() {
                let q = blk * BLOCK_ROWS + n;
                let i = (a + q) % r;
                let (gr, xr) = (&g[i * c..(i + 1) * c], &x[q * c..(q + 1) * c]);
                for ch in 0..c {
                    o[ch] = gr[ch] * xr[ch];
                }
            }
        });
    out
}

/// The backward of a gather (`out[u] = x[index[u]]`) accumulated window by window: each target
/// row sums its sources in ascending order, as `training::scatter_rows` does in one pass.
#[derive(Debug)]
pub struct RowScatter {
    acc: Vec<f32>,
    /// Per target, the next of its members (positions in `inverse.members`) not yet added.
    cursor: Vec<u32>,
    c: usize,
}

impl RowScatter {
    pub fn new(inverse: &InverseIndex, c: usize) -> Self {
        let rows = inverse.rows();
        Self {
            acc: vec![0.0; rows * c],
            cursor: inverse.offsets[..rows].to_vec(),
            c,
        }
    }

    /// Adds the window's gradient rows `g` (`[b − a, C]`, pairs `a..b`) to their targets.
    pub fn add(&mut self, g: &[f32], inverse: &InverseIndex, a: usize) {
        let c = self.c;
        let b = a + g.len() / c.max(1);
        self.acc
            .par_chunks_mut(BLOCK_ROWS * c.max(1))
            .zip(self.cursor.par_chunks_mut(BLOCK_ROWS))
            .enumerate()
            .for_each(|(blk, (acc_rows, cursors))| {
                for (n, (acc, cur)) in acc_rows.chunks_exact_mut(c).zip(cursors.iter_mut()).enumerate() {
                    let end = inverse.offsets[blk * BLOCK_ROWS + n + 1];
                    while *cur < end {
                        let u = inverse.members[*cur as usize] as usize;
                        if u >= b {
                            break;
                        }
                        debug_assert!(u >= a, "RowScatter: windows out of order");
                        let gr = &g[(u - a) * c..(u - a + 1) * c];
                        for ch in 0..c {
                            acc[ch] += gr[ch];
                        }
                        *cur += 1;
                    }
                }
            });
    }

    /// `sign ·` the sums, `[targets, C]`.
    pub fn finish(self, sign: f32) -> Vec<f32> {
        self.acc.into_iter().map(|v| sign * v).collect()
    }
}

#[cfg(test)]
mod tests {
    use super::super::training::{range_max, range_max_backward, scatter_rows};
    use super::*;

    /// Centre ranges of lengths 0..=6 (some empty), 300 centres, and values with many ties.
    fn setup() -> (InverseIndex, Vec<f32>, usize) {
        let c = 3;
        let mut offsets = vec![0u32];
        for i in 0..300u32 {
            offsets.push(offsets[i as usize] + (i * 5 + 3) % 7);
        }
        let total = *offsets.last().unwrap_or(&0) as usize;
        let ranges = InverseIndex {
            offsets,
            members: (0..total as u32).collect(),
        };
        let x = (0..total * c).map(|v| ((v * 13 + 5) % 11) as f32 - 5.0).collect();
        (ranges, x, c)
    }

    #[test]
    fn windowed_max_and_its_backward_match_the_one_pass_kernels() {
        let (ranges, x, c) = setup();
        let r = ranges.rows();
        let total = x.len() / c;
        let whole = range_max(&x, c, &ranges);
        let g: Vec<f32> = (0..r * c).map(|v| v as f32 * 0.5 - 7.0).collect();
        let dx_whole = range_max_backward(&g, &whole, &x, c, &ranges, true);
        for window in [1, 5, 64, total] {
            let mut max = vec![f32::NEG_INFINITY; r * c];
            for a in (0..total).step_by(window) {
                let b = (a + window).min(total);
                range_max_window(&x[a * c..b * c], c, &ranges, a, &mut max);
            }
            assert_eq!(max, whole, "window {window}: maximum");
            let mut found = vec![0u8; r * c];
            let mut dx = Vec::new();
            for a in (0..total).step_by(window) {
                let b = (a + window).min(total);
                dx.extend(range_max_backward_window(
                    (&g, &whole),
                    &x[a * c..b * c],
                    c,
                    &ranges,
                    a,
                    true,
                    &mut found,
                ));
            }
            assert_eq!(dx, dx_whole, "window {window}: backward");
        }
    }

    #[test]
    fn windowed_slot_sums_match_the_one_pass_kernels() {
        use super::super::training::{slot_weighted_sum, slot_weighted_sum_dw};
        let (k, r, c) = (5, 37, 3);
        let w: Vec<f32> = (0..k * r * c).map(|v| ((v * 7 % 23) as f32).cos()).collect();
        let x: Vec<f32> = (0..k * r * c).map(|v| ((v * 5 % 19) as f32).sin()).collect();
        let g: Vec<f32> = (0..r * c).map(|v| v as f32 * 0.25 - 3.0).collect();
        let bits = |v: &[f32]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
        let whole = slot_weighted_sum(&w, &x, c, k, r, None);
        let whole_dw = slot_weighted_sum_dw(&g, &x, c, r, k * r, None);
        for window in [1, 10, 64, k * r] {
            let (mut sums, mut dw) = (vec![0.0f32; r * c], Vec::new());
            for a in (0..k * r).step_by(window) {
                let b = (a + window).min(k * r);
                slot_weighted_sum_window(&mut sums, &w[a * c..b * c], &x[a * c..b * c], c, r, a);
                dw.extend(slot_product_window(&g, &x[a * c..b * c], c, r, a));
            }
            assert_eq!(bits(&sums), bits(&whole), "window {window}: sums");
            assert_eq!(bits(&dw), bits(&whole_dw), "window {window}: products");
        }
    }

    #[test]
    fn windowed_scatter_matches_the_one_pass_kernel() {
        let c = 2;
        let index: Vec<u32> = (0..1000u32).map(|u| (u * 37 + u / 3) % 90).collect();
        let inverse = InverseIndex::new(&index, 95);
        let g: Vec<f32> = (0..1000 * c).map(|v| ((v * 31 % 17) as f32).sin()).collect();
        let whole = scatter_rows(&g, c, &inverse, -1.0);
        for window in [1, 7, 256, 1000] {
            let mut s = RowScatter::new(&inverse, c);
            for a in (0..1000).step_by(window) {
                let b = (a + window).min(1000);
                s.add(&g[a * c..b * c], &inverse, a);
            }
            let bits = |v: &[f32]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
            assert_eq!(bits(&s.finish(-1.0)), bits(&whole), "window {window}");
        }
    }
}
