//! Independent random streams derived from the seed, so that each clip and frame draws its
//! own numbers: frames can then be simulated in parallel, in any order, and the output stays
//! byte-identical.

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// What a stream is used for; part of the stream key so that two uses never share numbers.
#[derive(Clone, Copy, Debug)]
#[repr(u64)]
pub(crate) enum Stream {
    Route = 1,
    Ego = 2,
    Street = 3,
    Traffic = 4,
    Poses = 5,
    Timestamps = 6,
    Radar = 7,
    Lidar = 8,
}

/// SplitMix64 finaliser: a bijective mix that spreads nearby keys over the whole range.
fn mix(mut z: u64) -> u64 {
    z = z.wrapping_add(0x9E37_79B9_7F4A_7C15);
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

/// The random stream for `(seed, clip, frame, purpose)`; `frame = u64::MAX` for per-clip
/// streams.
pub(crate) fn stream(seed: u64, clip: usize, frame: u64, purpose: Stream) -> ChaCha8Rng {
    let key = mix(mix(mix(seed) ^ clip as u64) ^ frame) ^ (purpose as u64).wrapping_mul(0xD6E8_FEB8_6659_FD93);
    ChaCha8Rng::seed_from_u64(mix(key))
}

/// A clip-level stream.
pub(crate) fn clip_stream(seed: u64, clip: usize, purpose: Stream) -> ChaCha8Rng {
    stream(seed, clip, u64::MAX, purpose)
}

/// Sampling helpers on any generator (normal by Box–Muller, since `rand_distr` is not a
/// dependency).
pub(crate) trait RngExt: Rng {
    /// Uniform in `[lo, hi]` (returns `lo` when the range is empty).
    fn uniform(&mut self, lo: f64, hi: f64) -> f64 {
        if hi > lo {
            lo + (hi - lo) * self.random::<f64>()
        } else {
            lo
        }
    }
    fn uniform_in(&mut self, r: [f64; 2]) -> f64 {
        self.uniform(r[0], r[1])
    }
    /// Standard normal.
    fn normal(&mut self) -> f64 {
        let u1: f64 = 1.0 - self.random::<f64>();
        let u2: f64 = self.random::<f64>();
        (-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos()
    }
    /// Normal with standard deviation `sigma`.
    fn gauss(&mut self, sigma: f64) -> f64 {
        if sigma > 0.0 { sigma * self.normal() } else { 0.0 }
    }
    /// Laplace (double exponential) with scale `b`: the heavy-tailed Doppler error.
    fn laplace(&mut self, b: f64) -> f64 {
        let u = self.random::<f64>() - 0.5;
        -b * u.signum() * (1.0 - 2.0 * u.abs()).max(f64::MIN_POSITIVE).ln()
    }
    /// True with probability `p`.
    fn chance(&mut self, p: f64) -> bool {
        self.random::<f64>() < p
    }
    /// Poisson-distributed count with mean `lambda` (Knuth for small means, normal beyond).
    fn poisson(&mut self, lambda: f64) -> usize {
        if lambda.is_nan() || lambda <= 0.0 {
            return 0;
        }
        if lambda > 30.0 {
            return (lambda + lambda.sqrt() * self.normal()).round().max(0.0) as usize;
        }
        let limit = (-lambda).exp();
        let mut k = 0;
        let mut p = self.random::<f64>();
        while p > limit {
            k += 1;
            p *= self.random::<f64>();
        }
        k
    }
}

impl<R: Rng + ?Sized> RngExt for R {}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn streams_are_reproducible_and_distinct() {
        let a: u64 = stream(1, 0, 5, Stream::Radar).random();
        let b: u64 = stream(1, 0, 5, Stream::Radar).random();
        let c: u64 = stream(1, 0, 6, Stream::Radar).random();
        let d: u64 = stream(1, 0, 5, Stream::Lidar).random();
        let e: u64 = stream(2, 0, 5, Stream::Radar).random();
        assert_eq!(a, b);
        assert!(a != c && a != d && a != e);
    }

    #[test]
    fn samplers_have_the_right_moments() {
        let mut r = stream(3, 0, 0, Stream::Ego);
        let n = 20_000;
        let xs: Vec<f64> = (0..n).map(|_| r.normal()).collect();
        let mean = xs.iter().sum::<f64>() / n as f64;
        let var = xs.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / n as f64;
        assert!(mean.abs() < 0.03 && (var - 1.0).abs() < 0.05);
        let p: f64 = (0..n).map(|_| r.poisson(4.0) as f64).sum::<f64>() / n as f64;
        assert!((p - 4.0).abs() < 0.1);
    }
}
