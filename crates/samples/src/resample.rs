//! Seeded resampling of a cloud to a fixed point count (SPEC §1.9): fewer points than the
//! target → all of them, then the rest drawn uniformly with replacement; otherwise the target
//! count drawn without replacement.

use rand::{Rng, SeedableRng, seq::index};
use rand_chacha::ChaCha8Rng;

use crate::Sample;

/// A random stream for one (seed, epoch, sample) so that every draw is reproducible and
/// independent of the order in which samples are visited (parallel loaders stay deterministic).
pub fn sample_rng(seed: u64, epoch: u64, sample_index: u64) -> ChaCha8Rng {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    rng.set_stream(epoch.wrapping_mul(0x9E37_79B9_7F4A_7C15) ^ sample_index);
    rng
}

/// Indices that resample `n` points to `target`; empty when `n` or `target` is 0.
pub fn resample_indices(n: usize, target: usize, rng: &mut impl Rng) -> Vec<usize> {
    if n == 0 || target == 0 {
        return Vec::new();
    }
    if n < target {
        let mut out: Vec<usize> = (0..n).collect();
        out.extend((n..target).map(|_| rng.random_range(0..n)));
        out
    } else {
        index::sample(rng, n, target).into_vec()
    }
}

/// Resamples both clouds of a sample to `target` points (independently, pc1 first); every
/// per-point field of pc1 follows pc1's indices.
pub fn resample_sample(sample: &Sample, target: usize, rng: &mut impl Rng) -> Sample {
    let i1 = resample_indices(sample.pc1.len(), target, rng);
    let i2 = resample_indices(sample.pc2.len(), target, rng);
    fn pick<T: Clone>(v: &[T], idx: &[usize]) -> Vec<T> {
        idx.iter().map(|&i| v[i].clone()).collect()
    }
    Sample {
        info: sample.info.clone(),
        pc1: pick(&sample.pc1, &i1),
        pc2: pick(&sample.pc2, &i2),
        radar2_from_radar1: sample.radar2_from_radar1,
        gt_flow: sample.gt_flow.as_ref().map(|v| pick(v, &i1)),
        gt_static: sample.gt_static.as_ref().map(|v| pick(v, &i1)),
        fg_mask: sample.fg_mask.as_ref().map(|v| pick(v, &i1)),
        fg_flow: sample.fg_flow.as_ref().map(|v| pick(v, &i1)),
        fg_score: sample.fg_score.as_ref().map(|v| pick(v, &i1)),
        gt_fg: sample.gt_fg.as_ref().map(|v| pick(v, &i1)),
        gt_class: sample.gt_class.as_ref().map(|v| pick(v, &i1)),
        radar_uv: sample.radar_uv.as_ref().map(|v| pick(v, &i1)),
        opt_flow: sample.opt_flow.as_ref().map(|v| pick(v, &i1)),
        opt_valid: sample.opt_valid.as_ref().map(|v| pick(v, &i1)),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn counts_and_coverage() {
        let mut rng = sample_rng(1234, 0, 0);
        let small = resample_indices(100, 256, &mut rng);
        assert_eq!(small.len(), 256);
        assert_eq!(&small[..100], &(0..100).collect::<Vec<_>>()[..]);
        assert!(small.iter().all(|&i| i < 100));
        let large = resample_indices(400, 256, &mut rng);
        let mut unique = large.clone();
        unique.sort_unstable();
        unique.dedup();
        assert_eq!(unique.len(), 256, "drawn without replacement");
        assert!(resample_indices(0, 256, &mut rng).is_empty());
    }

    #[test]
    fn same_seed_same_draw_and_streams_differ() {
        let a = resample_indices(300, 256, &mut sample_rng(7, 2, 5));
        let b = resample_indices(300, 256, &mut sample_rng(7, 2, 5));
        let c = resample_indices(300, 256, &mut sample_rng(7, 2, 6));
        let d = resample_indices(300, 256, &mut sample_rng(7, 3, 5));
        assert_eq!(a, b);
        assert_ne!(a, c);
        assert_ne!(a, d);
    }
}
