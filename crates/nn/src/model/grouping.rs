//! The neighbour lists of one encoder scale on the device: slot-major rows, the distinct
//! (centre, neighbour) pairs and their multiplicities (SPEC §2.1), and the max over slots.

use burn::prelude::*;

use crate::kernels::training::PairIndex;

/// One scale's neighbour lists for a batch of clouds of `R` points in total, on the device.
#[derive(Clone, Debug)]
pub struct Grouping {
    /// Neighbours per centre.
    pub k: usize,
    /// `[k·R]` slot-major neighbour rows (entry `s·R + i` is the `s`-th neighbour of row `i`).
    pub slots: Tensor<1, Int>,
    /// `[U]` the neighbour row of each distinct (centre, neighbour) pair.
    pub rows_j: Tensor<1, Int>,
    /// `[U]` the centre row of each pair.
    pub rows_i: Tensor<1, Int>,
    /// `[1, U]` how many of the `k` slots each pair fills.
    pub weight: Tensor<2>,
    /// The same multiplicities on the host.
    pub weight_host: std::sync::Arc<[f32]>,
    /// `rows_j`, `rows_i` and `pad` on the host, for the fused inference kernels.
    pub host: std::sync::Arc<HostGrouping>,
    /// `[k·R]` slot-major: the pair (row of `U`) each slot holds.
    pub pad: Tensor<1, Int>,
}

impl Grouping {
    /// From query-major lists `[R·k]` (row `i`'s k neighbours together).
    pub fn new(query_major: &[u32], k: usize, device: &Device) -> Self {
        let r = query_major.len().checked_div(k).unwrap_or(0);
        let mut slots = vec![0i64; r * k];
        let mut pad = vec![0i64; r * k];
        let (mut rows_j, mut rows_i, mut weight) = (Vec::new(), Vec::new(), Vec::new());
        // first[i·k + s]: the pair of slot (i, s), or the slot that first held the same row.
        let mut pair_of = vec![usize::MAX; r * k];
        // Pairs centre by centre, each centre's in the order of their first slot: a centre's
        // pairs are one contiguous range of rows, which the max over slots reads in one sweep.
        for i in 0..r {
            for s in 0..k {
                let list = &query_major[i * k..(i + 1) * k];
                let j = list[s];
                slots[s * r + i] = i64::from(j);
                let pair = match list[..s].iter().position(|&p| p == j) {
                    Some(t) => pair_of[i * k + t],
                    None => {
                        rows_j.push(i64::from(j));
                        rows_i.push(i as i64);
                        weight.push(0.0f32);
                        rows_j.len() - 1
                    }
                };
                pair_of[i * k + s] = pair;
                weight[pair] += 1.0;
                pad[s * r + i] = pair as i64;
            }
        }
        let u = rows_j.len();
        let host = |v: &[i64]| v.iter().map(|&i| i as u32).collect::<Vec<u32>>();
        let host = std::sync::Arc::new(HostGrouping {
            pairs: std::sync::Arc::new(PairIndex::new(host(&rows_j), host(&rows_i), r, r)),
            pad: host(&pad),
        });
        let int = |v: Vec<i64>| {
            let n = v.len();
            Tensor::<1, Int>::from_data(TensorData::new(v, [n]), device)
        };
        Self {
            k,
            slots: int(slots),
            rows_j: int(rows_j),
            rows_i: int(rows_i),
            weight: Tensor::from_data(TensorData::new(weight.clone(), [1, u]), device),
            weight_host: weight.into(),
            host,
            pad: int(pad),
        }
    }

    /// Distinct (centre, neighbour) pairs.
    pub fn pairs(&self) -> usize {
        self.rows_j.dims()[0]
    }
}

/// [`Grouping`]'s index lists on the host (row numbers fit in `u32`: a batch has at most a few
/// hundred thousand rows): the pairs with their inverses (for the backward of the training
/// kernels) and the slots' pairs.
#[derive(Debug, Default)]
pub struct HostGrouping {
    pub pairs: std::sync::Arc<PairIndex>,
    pub pad: Vec<u32>,
}

/// A slot-major neighbour list `[k·R]` (entry `s·R + i` is the `s`-th neighbour of row `i`) on
/// the device, and on the host as (neighbour, centre) pairs for the fused training kernels.
#[derive(Clone, Debug)]
pub struct SlotList {
    pub k: usize,
    pub index: Tensor<1, Int>,
    pub host: std::sync::Arc<PairIndex>,
}

impl SlotList {
    /// From query-major lists `[R·k]`, the neighbours rows of a tensor of `rows` rows.
    pub fn new(query_major: &[u32], k: usize, rows: usize, device: &Device) -> Self {
        let slots = super::slot_major(query_major, k);
        let r = query_major.len().checked_div(k).unwrap_or(0);
        let n = slots.len();
        let host: Vec<u32> = slots.iter().map(|&i| i as u32).collect();
        Self {
            k,
            index: Tensor::<1, Int>::from_data(TensorData::new(slots, [n]), device),
            host: std::sync::Arc::new(PairIndex::slots(host, r, rows)),
        }
    }
}

/// Max over the leading axis of a slot-major `[k·R, C]` tensor → `[R, C]`.
///
/// Without autodiff it halves the slot axis with element-wise maxima (contiguous halves; 2–4×
/// faster than burn-flex's `max_dim`, which reduces a leading axis one element at a time); with
/// autodiff it uses `max_dim`, whose backward is cheaper than that of `max_pair`.
pub fn max_slots(h: Tensor<2>, k: usize, r: usize) -> Tensor<2> {
    let [_, c] = h.dims();
    let rc = r * c;
    let mut x = h.reshape([k, rc]);
    if x.device().is_autodiff() {
        return x.max_dim(0).reshape([r, c]);
    }
    let mut k = k;
    while k > 1 {
        let half = k / 2;
        let mut m = x
            .clone()
            .slice([0..half, 0..rc])
            .max_pair(x.clone().slice([half..2 * half, 0..rc]));
        if k % 2 == 1 {
            // The odd slot joins every row (max is idempotent).
            m = m.max_pair(x.clone().slice([k - 1..k, 0..rc]));
        }
        x = m;
        k = half;
    }
    x.reshape([r, c])
}
