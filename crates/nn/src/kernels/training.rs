//! The kernels behind the training-mode fused operations of `model::fused_train`: the backward
//! of a product with bias and activation, the set conv's gather − centre and its backward, and
//! the max over neighbour slots that remembers its winners.
//!
//! burn composes each of these from several operations, each a single-threaded pass over the
//! network's largest tensors (`[U, C]`, U up to k·B·N rows), and its product outputs are
//! zero-filled and then copied once more; the backward of `select` and `max_dim` scatter one
//! element at a time. Here each is one or two passes over fixed blocks of rows, in parallel.
//!
//! Reductions over rows (`Σ g`, `xᵀ·g`) sum fixed blocks and combine the partial results in
//! block order, and scatters over rows (the backward of a gather) are turned into gathers over
//! the inverse index, each output row summing its sources in ascending order. So every result
//! is the same for any number of threads, which the bit-exact `--resume` relies on.

use std::mem::MaybeUninit;

use rayon::prelude::*;

use super::{Act, BLOCK_ROWS, add_block_sums, assert_rows, fill_blocks, select};

/// Rows per block of a reduction over rows through a product (`xᵀ·g`). Fixed, so the partial
/// products and the order they are added in are too.
const PRODUCT_BLOCK_ROWS: usize = 2048;

/// A window of rows whose length is a multiple of this starts a new block of every reduction
/// over rows (batch-norm sums, `xᵀ·g`), so reductions accumulated window by window give the
/// bits of one pass over all rows.
pub const REDUCTION_ALIGN: usize = PRODUCT_BLOCK_ROWS;
const _: () = assert!(REDUCTION_ALIGN.is_multiple_of(BLOCK_ROWS));

/// `g ⊙ act'(y)`: the gradient before the activation (`gy` itself when there is none).
pub fn act_backward(gy: &[f32], y: &[f32], c: usize, act: Act) -> Vec<f32> {
    assert_rows("act_backward", gy.len(), c);
    assert_eq!(
        gy.len(),
        y.len(),
        "act_backward: the gradient and the output differ in length"
    );
    if act == Act::None {
        return gy.to_vec();
    }
    with_act_grad!(act, |d| {
        // SAFETY: every element of every block is written (`o` zips with equally long rows).
        unsafe {
            fill_blocks(gy.len(), c, |first, out| {
                let range = first * c..first * c + out.len();
                for ((o, &g), &y) in out.iter_mut().zip(&gy[range.clone()]).zip(&y[range]) {
                    o.write(d(y, g));
                }
            })
        }
    })
}

/// Per-column sums of `g` (`[rows, C]`): f32 within a block of rows, f64 across blocks, in block
/// order.
pub fn column_sums(g: &[f32], c: usize) -> Vec<f32> {
    let mut sums = vec![0.0f64; 2 * c];
    add_column_sums(&mut sums, g, c);
    sums[..c].iter().map(|&v| v as f32).collect()
}

/// Adds [`column_sums`]' f64 sums of `g`'s rows to `total[..c]` (`total` is `[2·C]`; the second
/// half stays 0), in block order.
pub fn add_column_sums(total: &mut [f64], g: &[f32], c: usize) {
    assert_rows("column_sums", g.len(), c);
    add_block_sums(total, g, c, |_, block| {
        let mut s = vec![0.0f32; c];
        for row in block.chunks_exact(c) {
            for (s, &v) in s.iter_mut().zip(row) {
                *s += v;
            }
        }
        s.into_iter()
            .map(f64::from)
            .chain(std::iter::repeat_n(0.0, c))
            .collect()
    });
}

/// One product `dst (m×n) = lhs (m×k) · rhs (k×n)` on this thread, overwriting `dst`. Each
/// operand is given by its pointer and (column, row) strides in elements, so transposes are
/// free.
///
/// # Safety
/// Every element `(i, l)` of `lhs` at `lhs + i·rs + l·cs` (and likewise for `rhs`) must be in
/// bounds, and `dst` must hold `m` rows of stride `n`.
pub(super) unsafe fn gemm_serial(
    m: usize,
    n: usize,
    k: usize,
    dst: *mut f32,
    lhs: (*const f32, isize, isize),
    rhs: (*const f32, isize, isize),
) {
    if m == 0 || n == 0 {
        return;
    }
    if k == 0 {
        // SAFETY: the caller guarantees `dst` holds m·n values.
        unsafe { std::ptr::write_bytes(dst, 0, m * n) };
        return;
    }
    // SAFETY: forwarded from the caller; `read_dst = false`, so gemm only writes `dst`.
    unsafe {
        gemm::gemm(
            m,
            n,
            k,
            dst,
            1,
            n as isize,
            false,
            lhs.0,
            lhs.1,
            lhs.2,
            rhs.0,
            rhs.1,
            rhs.2,
            0.0f32,
            1.0f32,
            false,
            false,
            false,
            gemm::Parallelism::None,
        );
    }
}

/// `g · wᵀ` for `g`: `[m, n]`, `w`: `[k, n]` (row-major): the input gradient of `x·w`. Blocks
/// of rows in parallel, each one product on its thread.
pub fn matmul_rhs_transposed(g: &[f32], w: &[f32], m: usize, n: usize, k: usize) -> Vec<f32> {
    assert!(
        g.len() == m * n && w.len() == k * n,
        "matmul_rhs_transposed: sizes disagree"
    );
    if m * k == 0 {
        return vec![0.0; m * k];
    }
    // SAFETY: each block of `rows` whole rows of `k` values is written in full by one product
    // (`gemm_serial` overwrites its destination); `g`'s rows `first..first + rows` and all of
    // `w` (read as `wᵀ`: element (l, j) at `j·n + l`) are in bounds.
    unsafe {
        fill_blocks(m * k, k, |first, out| {
            let rows = out.len() / k;
            let dst = out.as_mut_ptr().cast::<f32>();
            let lhs = (g.as_ptr().add(first * n), 1, n as isize);
            let rhs = (w.as_ptr(), n as isize, 1);
            gemm_serial(rows, k, n, dst, lhs, rhs);
        })
    }
}

/// `xᵀ · g` for `x`: `[m, k]`, `g`: `[m, n]`: the weight gradient of `x·w` (`[k, n]`). The sum
/// over rows runs over fixed blocks of rows in parallel, added in block order.
pub fn matmul_lhs_transposed(x: &[f32], g: &[f32], m: usize, k: usize, n: usize) -> Vec<f32> {
    let mut total = vec![0.0f32; k * n];
    add_matmul_lhs_transposed(&mut total, x, g, m, k, n);
    total
}

/// Adds `xᵀ · g` to `total` (`[k, n]`), block by block in block order: adding consecutive
/// windows of rows (each a whole number of `REDUCTION_ALIGN` rows long but the last) one
/// after another gives the bits of [`matmul_lhs_transposed`] over all the rows.
pub fn add_matmul_lhs_transposed(total: &mut [f32], x: &[f32], g: &[f32], m: usize, k: usize, n: usize) {
    assert!(
        x.len() == m * k && g.len() == m * n && total.len() == k * n,
        "matmul_lhs_transposed: sizes disagree"
    );
    let parts: Vec<Vec<f32>> = (0..m.div_ceil(PRODUCT_BLOCK_ROWS))
        .into_par_iter()
        .map(|b| {
            let first = b * PRODUCT_BLOCK_ROWS;
            let rows = PRODUCT_BLOCK_ROWS.min(m - first);
            let mut part: Vec<MaybeUninit<f32>> = Vec::with_capacity(k * n);
            // SAFETY: `part` has room for the k×n product, which `gemm_serial` writes in full;
            // `x`'s rows `first..first + rows`, read as their transpose (element (l, i) at
            // `i·k + l`), and `g`'s same rows are in bounds.
            unsafe {
                part.set_len(k * n);
                let lhs = (x.as_ptr().add(first * k), k as isize, 1);
                let rhs = (g.as_ptr().add(first * n), 1, n as isize);
                gemm_serial(k, n, rows, part.as_mut_ptr().cast(), lhs, rhs);
                std::mem::transmute::<Vec<MaybeUninit<f32>>, Vec<f32>>(part)
            }
        })
        .collect();
    for part in parts {
        for (t, v) in total.iter_mut().zip(part) {
            *t += v;
        }
    }
}

/// The inverse of an index list: for each of `rows` targets, the positions that point at it, in
/// ascending order (compressed rows: `members[offsets[r]..offsets[r + 1]]`).
#[derive(Clone, Debug, Default, PartialEq)]
pub struct InverseIndex {
    pub offsets: Vec<u32>,
    pub members: Vec<u32>,
}

impl InverseIndex {
    /// Inverts `index` (each entry `< rows`; panics otherwise, callers check ranges first).
    pub fn new(index: &[u32], rows: usize) -> Self {
        let mut offsets = vec![0u32; rows + 1];
        for &t in index {
            offsets[t as usize + 1] += 1;
        }
        for r in 0..rows {
            offsets[r + 1] += offsets[r];
        }
        let mut next: Vec<u32> = offsets[..rows].to_vec();
        let mut members = vec![0u32; index.len()];
        for (pos, &t) in index.iter().enumerate() {
            let slot = &mut next[t as usize];
            members[*slot as usize] = pos as u32;
            *slot += 1;
        }
        Self { offsets, members }
    }

    /// Targets.
    pub fn rows(&self) -> usize {
        self.offsets.len().saturating_sub(1)
    }
}

/// Pairs of rows: entry `u` joins row `rows_j[u]` of one tensor with row `rows_i[u]` of another
/// (a set conv's (neighbour, centre) pairs, or a cost volume's slots), with both inverses for
/// the backward.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct PairIndex {
    pub rows_j: Vec<u32>,
    pub rows_i: Vec<u32>,
    pub inverse_j: InverseIndex,
    pub inverse_i: InverseIndex,
}

impl PairIndex {
    /// The pairs of `rows_j` and `rows_i` (equal lengths), inverted over at least `min_j` and
    /// `min_i` targets (more where an index points past them).
    pub fn new(rows_j: Vec<u32>, rows_i: Vec<u32>, min_j: usize, min_i: usize) -> Self {
        assert_eq!(rows_j.len(), rows_i.len(), "PairIndex: index lists differ in length");
        let targets = |idx: &[u32], min: usize| idx.iter().map(|&v| v as usize + 1).max().unwrap_or(0).max(min);
        Self {
            inverse_j: InverseIndex::new(&rows_j, targets(&rows_j, min_j)),
            inverse_i: InverseIndex::new(&rows_i, targets(&rows_i, min_i)),
            rows_j,
            rows_i,
        }
    }

    /// The slots of a slot-major neighbour list `[k·R]` as pairs (neighbour row, centre row
    /// `p mod R`), the neighbours inverted over at least `rows_j` targets.
    pub fn slots(list: Vec<u32>, r: usize, rows_j: usize) -> Self {
        let centres = (0..list.len()).map(|p| (p % r.max(1)) as u32).collect();
        Self::new(list, centres, rows_j, r)
    }

    /// Pairs.
    pub fn len(&self) -> usize {
        self.rows_j.len()
    }

    pub fn is_empty(&self) -> bool {
        self.rows_j.is_empty()
    }
}

/// `out[u] = act(p[rows_j[u]] + sign·q[rows_i[u]])` (rows of `C`); indices must be rows of `p`
/// and `q`. With `sign = −1` and no activation it is exactly the set conv's gather − centre.
pub fn gather_combine(
    p: &[f32],
    q: &[f32],
    c: usize,
    (rows_j, rows_i): (&[u32], &[u32]),
    sign: f32,
    act: Act,
) -> Vec<f32> {
    assert_eq!(
        rows_j.len(),
        rows_i.len(),
        "gather_combine: index lists differ in length"
    );
    with_act!(act, |f| {
        // SAFETY: every row `o` of every block is written in full.
        unsafe {
            fill_blocks(rows_j.len() * c, c, |first, out| {
                for (u, o) in out.chunks_exact_mut(c).enumerate() {
                    let (j, i) = (rows_j[first + u] as usize, rows_i[first + u] as usize);
                    let (pr, qr, o) = (&p[j * c..(j + 1) * c], &q[i * c..(i + 1) * c], &mut o[..c]);
                    for ch in 0..c {
                        o[ch].write(f(pr[ch] + sign * qr[ch]));
                    }
                }
            })
        }
    })
}

/// `out[i] = Σ_s w[s·R + i] ⊙ x[j(s·R + i)]` over the `k` slots of each of `r` rows, where
/// `j` is `gather` (a slot-major list of rows of `x`) or the identity (`x` is `[k·R, C]`).
/// Slots are added in order.
pub fn slot_weighted_sum(w: &[f32], x: &[f32], c: usize, k: usize, r: usize, gather: Option<&[u32]>) -> Vec<f32> {
    assert_eq!(w.len(), k * r * c, "slot_weighted_sum: weights are not [k·R, C]");
    // SAFETY: every row of every block is written in full (`acc` is copied whole).
    unsafe {
        fill_blocks(r * c, c, |first, out| {
            let mut acc = vec![0.0f32; c];
            for (n, o) in out.chunks_exact_mut(c).enumerate() {
                let i = first + n;
                acc.fill(0.0);
                let acc = &mut acc[..c];
                for s in 0..k {
                    let p = s * r + i;
                    let j = gather.map_or(p, |g| g[p] as usize);
                    let (wr, xr) = (&w[p * c..(p + 1) * c], &x[j * c..(j + 1) * c]);
                    for ch in 0..c {
                        acc[ch] += wr[ch] * xr[ch];
                    }
                }
                for (o, &v) in o.iter_mut().zip(acc.iter()) {
                    o.write(v);
                }
            }
        })
    }
}

/// The gradient of [`slot_weighted_sum`] with respect to `w`: `dw[p] = g[p mod R] ⊙ x[j(p)]`.
pub fn slot_weighted_sum_dw(
    g: &[f32],
    x: &[f32],
    c: usize,
    r: usize,
    slots: usize,
    gather: Option<&[u32]>,
) -> Vec<f32> {
    // SAFETY: every row of every block is written in full.
    unsafe {
        fill_blocks(slots * c, c, |first, out| {
            for (n, o) in out.chunks_exact_mut(c).enumerate() {
                let p = first + n;
                let j = gather.map_or(p, |g| g[p] as usize);
                let (gr, xr, o) = (&g[(p % r) * c..(p % r + 1) * c], &x[j * c..(j + 1) * c], &mut o[..c]);
                for ch in 0..c {
                    o[ch].write(gr[ch] * xr[ch]);
                }
            }
        })
    }
}

/// The gradient of [`slot_weighted_sum`] with respect to a gathered `x`: for each row of `x`,
/// `Σ g[p mod R] ⊙ w[p]` over the slots `p` that read it (`inverse`, ascending).
pub fn slot_weighted_sum_dx(g: &[f32], w: &[f32], c: usize, r: usize, inverse: &InverseIndex) -> Vec<f32> {
    // SAFETY: every row of every block is written in full (`acc` is copied whole).
    unsafe {
        fill_blocks(inverse.rows() * c, c, |first, out| {
            let mut acc = vec![0.0f32; c];
            for (n, o) in out.chunks_exact_mut(c).enumerate() {
                let row = first + n;
                acc.fill(0.0);
                let acc = &mut acc[..c];
                let (a, z) = (inverse.offsets[row] as usize, inverse.offsets[row + 1] as usize);
                for &p in &inverse.members[a..z] {
                    let p = p as usize;
                    let (gr, wr) = (&g[(p % r) * c..(p % r + 1) * c], &w[p * c..(p + 1) * c]);
                    for ch in 0..c {
                        acc[ch] += gr[ch] * wr[ch];
                    }
                }
                for (o, &v) in o.iter_mut().zip(acc.iter()) {
                    o.write(v);
                }
            }
        })
    }
}

/// The backward of a gather `out[u] = x[index[u]]`: `dx[r] = sign · Σ g[u]` over the `u` with
/// `index[u] = r`, ascending (the order of burn's sequential `select` backward, so the sums
/// agree bit for bit).
pub fn scatter_rows(g: &[f32], c: usize, inverse: &InverseIndex, sign: f32) -> Vec<f32> {
    assert_rows("scatter_rows", g.len().max(c), c);
    // SAFETY: every element of every row of every block is written (`acc` is copied in full).
    unsafe {
        fill_blocks(inverse.rows() * c, c, |first, out| {
            let mut acc = vec![0.0f32; c];
            for (n, o) in out.chunks_exact_mut(c).enumerate() {
                let r = first + n;
                acc.fill(0.0);
                let (a, z) = (inverse.offsets[r] as usize, inverse.offsets[r + 1] as usize);
                for &u in &inverse.members[a..z] {
                    let (gr, acc) = (&g[u as usize * c..(u as usize + 1) * c], &mut acc[..c]);
                    for ch in 0..c {
                        acc[ch] += gr[ch];
                    }
                }
                for (o, &v) in o.iter_mut().zip(&acc) {
                    o.write(sign * v);
                }
            }
        })
    }
}

/// The max over each output row's candidate rows of `x`, which are one contiguous range
/// (`ranges.members` is the identity: a grouping's pairs stored centre by centre), before any
/// activation: the same values as [`super::gather_max`] over the slots that the ranges' rows
/// fill. A plain running max, which vectorises; the backward finds the winners again.
pub fn range_max(x: &[f32], c: usize, ranges: &InverseIndex) -> Vec<f32> {
    let r = ranges.rows();
    // SAFETY: every row of every block is written in full (`acc` is copied whole).
    unsafe {
        fill_blocks(r * c, c, |first, out| {
            let mut acc = vec![f32::NEG_INFINITY; c];
            for (n, o) in out.chunks_exact_mut(c).enumerate() {
                let i = first + n;
                acc.fill(f32::NEG_INFINITY);
                let acc = &mut acc[..c];
                for u in ranges.offsets[i] as usize..ranges.offsets[i + 1] as usize {
                    let xr = &x[u * c..(u + 1) * c];
                    for ch in 0..c {
                        acc[ch] = acc[ch].max(xr[ch]);
                    }
                }
                for (o, &v) in o.iter_mut().zip(acc.iter()) {
                    o.write(v);
                }
            }
        })
    }
}

/// The backward of [`range_max`] followed by ReLU when `relu`: each output value's gradient
/// `g` goes to the first row of its range that holds the maximum `m` (burn's `max_dim` picks
/// one winner too), masked where the ReLU cut (`m ≤ 0`); every other value gets 0.
///
/// Parallel over blocks of output rows: their ranges are disjoint and contiguous, so each block
/// writes its own rows of `dx`.
pub fn range_max_backward(g: &[f32], m: &[f32], x: &[f32], c: usize, ranges: &InverseIndex, relu: bool) -> Vec<f32> {
    let r = ranges.rows();
    assert!(
        g.len() == r * c && m.len() == r * c,
        "range_max_backward: gradient or maximum not [R, C]"
    );
    let total = ranges.offsets[r] as usize;
    assert_eq!(x.len(), total * c, "range_max_backward: the ranges do not cover x");
    let mut dx: Vec<f32> = Vec::with_capacity(total * c);
    // Split dx into the blocks' row ranges.
    let mut parts: Vec<(usize, &mut [MaybeUninit<f32>])> = Vec::new();
    let mut rest = &mut dx.spare_capacity_mut()[..total * c];
    for first in (0..r).step_by(BLOCK_ROWS) {
        let last = (first + BLOCK_ROWS).min(r);
        let len = (ranges.offsets[last] - ranges.offsets[first]) as usize * c;
        let (head, tail) = rest.split_at_mut(len);
        parts.push((first, head));
        rest = tail;
    }
    parts.into_par_iter().for_each(|(first, out)| {
        let base = ranges.offsets[first] as usize;
        // Per channel: 1 until the first maximum is found. Integer masks and selects, no
        // branches, so the inner loop vectorises.
        let (mut open, mut pass) = (vec![1u32; c], vec![0.0f32; c]);
        for i in first..(first + BLOCK_ROWS).min(r) {
            let (gr, mr) = (&g[i * c..(i + 1) * c], &m[i * c..(i + 1) * c]);
            let (open, pass) = (&mut open[..c], &mut pass[..c]);
            open.fill(1);
            for ch in 0..c {
                pass[ch] = if relu && mr[ch] <= 0.0 { 0.0 } else { gr[ch] };
            }
            for u in ranges.offsets[i] as usize..ranges.offsets[i + 1] as usize {
                let xr = &x[u * c..(u + 1) * c];
                let o = &mut out[(u - base) * c..(u - base + 1) * c];
                for ch in 0..c {
                    let hit = u32::from(xr[ch] == mr[ch]) & open[ch];
                    open[ch] &= hit ^ 1;
                    o[ch].write(select(hit == 1, pass[ch], 0.0));
                }
            }
        }
    });
    // SAFETY: the blocks' ranges cover all `total` rows, each written in full above.
    unsafe { dx.set_len(total * c) };
    dx
}

#[cfg(test)]
mod tests {
    use super::*;

    fn lcg(seed: &mut u64) -> f32 {
        *seed = seed.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
        ((*seed >> 40) as f32 / (1u64 << 24) as f32) * 2.0 - 1.0
    }

    fn random(n: usize, seed: u64) -> Vec<f32> {
        let mut s = seed;
        (0..n).map(|_| lcg(&mut s)).collect()
    }

    fn max_abs_diff(a: &[f32], b: &[f64]) -> f64 {
        assert_eq!(a.len(), b.len());
        a.iter()
            .zip(b)
            .map(|(&a, &b)| (f64::from(a) - b).abs())
            .fold(0.0, f64::max)
    }

    #[test]
    fn products_with_a_transposed_operand_match_their_definition() {
        // m spans several blocks of both kinds, with a ragged last block.
        let (m, k, n) = (5000, 7, 5);
        let (x, g, w) = (random(m * k, 1), random(m * n, 2), random(k * n, 3));
        let dw = matmul_lhs_transposed(&x, &g, m, k, n);
        let want: Vec<f64> = (0..k * n)
            .map(|e| {
                let (a, j) = (e / n, e % n);
                (0..m).map(|i| f64::from(x[i * k + a]) * f64::from(g[i * n + j])).sum()
            })
            .collect();
        assert!(
            max_abs_diff(&dw, &want) < 1e-3,
            "xᵀg off by {}",
            max_abs_diff(&dw, &want)
        );
        let dx = matmul_rhs_transposed(&g, &w, m, n, k);
        let want: Vec<f64> = (0..m * k)
            .map(|e| {
                let (i, a) = (e / k, e % k);
                (0..n).map(|j| f64::from(g[i * n + j]) * f64::from(w[a * n + j])).sum()
            })
            .collect();
        assert!(
            max_abs_diff(&dx, &want) < 1e-5,
            "gwᵀ off by {}",
            max_abs_diff(&dx, &want)
        );
    }

    #[test]
    fn products_do_not_depend_on_the_thread_count() {
        let (m, k, n) = (9000, 6, 4);
        let (x, g) = (random(m * k, 4), random(m * n, 5));
        let one = rayon::ThreadPoolBuilder::new().num_threads(1).build().expect("pool");
        let three = rayon::ThreadPoolBuilder::new().num_threads(3).build().expect("pool");
        let a = one.install(|| matmul_lhs_transposed(&x, &g, m, k, n));
        let b = three.install(|| matmul_lhs_transposed(&x, &g, m, k, n));
        assert_eq!(a, b);
        assert_eq!(one.install(|| column_sums(&g, n)), three.install(|| column_sums(&g, n)));
    }

    #[test]
    fn column_sums_and_activation_gradients_match_their_definition() {
        let g = random(3000 * 3, 6);
        let want: Vec<f64> = (0..3)
            .map(|ch| g.iter().skip(ch).step_by(3).map(|&v| f64::from(v)).sum())
            .collect();
        assert!(max_abs_diff(&column_sums(&g, 3), &want) < 1e-4);
        let y = [1.0, 0.0, -2.0, 3.0];
        let gy = [1.0, 2.0, 3.0, 4.0];
        assert_eq!(act_backward(&gy, &y, 2, Act::Relu), vec![1.0, 0.0, 0.0, 4.0]);
        assert_eq!(act_backward(&gy, &y, 2, Act::Leaky(0.5)), vec![1.0, 1.0, 1.5, 4.0]);
        assert_eq!(act_backward(&gy, &y, 2, Act::None), gy.to_vec());
    }

    #[test]
    fn scatter_is_the_adjoint_of_the_gather() {
        // ⟨gather(x), g⟩ = ⟨x, scatter(g)⟩ for random x, g and a random index with repeats and
        // rows nobody points at.
        let (rows, c, len) = (700, 3, 2000);
        let mut s = 9u64;
        let index: Vec<u32> = (0..len).map(|_| ((lcg(&mut s) + 1.0) * 0.5 * 600.0) as u32).collect();
        let (x, g) = (random(rows * c, 7), random(len * c, 8));
        let inverse = InverseIndex::new(&index, rows);
        assert_eq!(inverse.rows(), rows);
        let dx = scatter_rows(&g, c, &inverse, -1.0);
        let lhs: f64 = (0..len * c)
            .map(|e| f64::from(x[index[e / c] as usize * c + e % c]) * f64::from(g[e]))
            .sum();
        let rhs: f64 = x.iter().zip(&dx).map(|(&a, &b)| f64::from(a) * f64::from(b)).sum();
        assert!((lhs + rhs).abs() < 1e-3, "{lhs} vs {}", -rhs);
        assert!(
            dx[(rows - 1) * c..].iter().all(|&v| v == 0.0),
            "rows past 600 get nothing"
        );
    }

    #[test]
    fn range_max_and_its_backward_pick_the_first_maximum() {
        // Two output rows: row 0 ← x rows {0, 1}, row 1 ← {2, 3}.
        let x = [1.0, -5.0, 2.0, -6.0, 0.5, 7.0, 0.5, 8.0];
        let owner = [0, 0, 1, 1];
        let ranges = InverseIndex::new(&owner, 2);
        let m = range_max(&x, 2, &ranges);
        assert_eq!(m, vec![2.0, -5.0, 0.5, 8.0]);
        assert_eq!(m, super::super::gather_max(&x, 2, &[0, 2, 1, 3], 2, false));
        let dx = range_max_backward(&[1.0, 2.0, 3.0, 4.0], &m, &x, 2, &ranges, true);
        // Row 0's second channel is cut by the ReLU; the tie in row 1 goes to the first row.
        assert_eq!(dx, vec![0.0, 0.0, 1.0, 0.0, 3.0, 0.0, 0.0, 4.0]);
        let dx = range_max_backward(&[1.0, 2.0, 3.0, 4.0], &m, &x, 2, &ranges, false);
        assert_eq!(dx, vec![0.0, 2.0, 1.0, 0.0, 3.0, 0.0, 0.0, 4.0]);
    }

    #[test]
    fn combined_gathers_and_slot_sums_match_their_definition() {
        let (r, k, c, rows_x) = (5, 3, 2, 4);
        let mut s = 11u64;
        let list: Vec<u32> = (0..k * r).map(|_| ((lcg(&mut s) + 1.0) * 0.5 * 3.99) as u32).collect();
        let pairs = PairIndex::slots(list.clone(), r, rows_x);
        assert_eq!(pairs.inverse_j.rows(), rows_x);
        let (p, q) = (random(rows_x * c, 12), random(r * c, 13));
        let y = gather_combine(&p, &q, c, (&pairs.rows_j, &pairs.rows_i), 1.0, Act::Leaky(0.1));
        for u in 0..k * r {
            for ch in 0..c {
                let v = p[list[u] as usize * c + ch] + q[(u % r) * c + ch];
                assert_eq!(y[u * c + ch], v.max(0.1 * v));
            }
        }
        let (w, x, g) = (random(k * r * c, 14), random(rows_x * c, 15), random(r * c, 16));
        let out = slot_weighted_sum(&w, &x, c, k, r, Some(&list));
        let want: Vec<f64> = (0..r * c)
            .map(|e| {
                let (i, ch) = (e / c, e % c);
                (0..k)
                    .map(|s| {
                        let p = s * r + i;
                        f64::from(w[p * c + ch]) * f64::from(x[list[p] as usize * c + ch])
                    })
                    .sum()
            })
            .collect();
        assert!(max_abs_diff(&out, &want) < 1e-6);
        // Adjoint checks: ⟨d out, g⟩ along w and x equals ⟨dw, δw⟩, ⟨dx, δx⟩ (the sum is
        // bilinear, so the directional derivative is the sum with the direction in place).
        let (dw, dx) = (
            slot_weighted_sum_dw(&g, &x, c, r, k * r, Some(&list)),
            slot_weighted_sum_dx(&g, &w, c, r, &pairs.inverse_j),
        );
        let (delta_w, delta_x) = (random(k * r * c, 17), random(rows_x * c, 18));
        let dot = |a: &[f32], b: &[f32]| a.iter().zip(b).map(|(&a, &b)| f64::from(a) * f64::from(b)).sum::<f64>();
        let along_w = dot(&slot_weighted_sum(&delta_w, &x, c, k, r, Some(&list)), &g);
        let along_x = dot(&slot_weighted_sum(&w, &delta_x, c, k, r, Some(&list)), &g);
        assert!((along_w - dot(&dw, &delta_w)).abs() < 1e-5);
        assert!((along_x - dot(&dx, &delta_x)).abs() < 1e-5);
    }
}
