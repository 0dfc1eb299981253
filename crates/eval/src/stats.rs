//! Statistics over seeds: mean, sample standard deviation, the 95 % Student-t confidence
//! interval of the mean, and paired differences against a reference (the study's verdicts).
//!
//! The t quantiles are a table (two-sided 95 %, t₀.₉₇₅ with ν = 1…30 degrees of freedom, to
//! four decimals, as printed in every statistics text; beyond 30 the normal 1.96 is within
//! 2 %), rather than a dependency on a statistics crate for one function.

use serde::{Deserialize, Serialize};

/// t₀.₉₇₅ for ν = 1…30.
const T_975: [f64; 30] = [
    12.7062, 4.3027, 3.1824, 2.7764, 2.5706, 2.4469, 2.3646, 2.3060, 2.2622, 2.2281, 2.2010, 2.1788, 2.1604, 2.1448,
    2.1314, 2.1199, 2.1098, 2.1009, 2.0930, 2.0860, 2.0796, 2.0739, 2.0687, 2.0639, 2.0595, 2.0555, 2.0518, 2.0484,
    2.0452, 2.0423,
];

/// The median of `values` (the mean of the middle two for an even count); `None` when empty.
pub fn median(mut values: Vec<f64>) -> Option<f64> {
    if values.is_empty() {
        return None;
    }
    values.sort_by(f64::total_cmp);
    let n = values.len();
    Some(if n % 2 == 1 {
        values[n / 2]
    } else {
        0.5 * (values[n / 2 - 1] + values[n / 2])
    })
}

/// The two-sided 95 % quantile of Student's t with `dof` degrees of freedom (`None` for 0).
pub fn t_quantile_975(dof: usize) -> Option<f64> {
    match dof {
        0 => None,
        d if d <= T_975.len() => Some(T_975[d - 1]),
        _ => Some(1.96),
    }
}

/// Mean, spread and 95 % interval of a metric over seeds.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct SeedStats {
    pub n: usize,
    pub mean: f64,
    /// Sample standard deviation (n − 1); `None` for a single value.
    pub sd: Option<f64>,
    /// `mean ± t₀.₉₇₅(n−1) · sd / √n`; `None` for a single value.
    pub ci95: Option<(f64, f64)>,
}

impl SeedStats {
    /// `None` without values; non-finite values are refused the same way (a diverged run must
    /// be looked at, not averaged).
    pub fn of(values: &[f64]) -> Option<Self> {
        if values.is_empty() || values.iter().any(|v| !v.is_finite()) {
            return None;
        }
        let n = values.len();
        let mean = values.iter().sum::<f64>() / n as f64;
        let sd = (n > 1).then(|| (values.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / (n - 1) as f64).sqrt());
        let ci95 = sd.zip(t_quantile_975(n - 1)).map(|(sd, t)| {
            let half = t * sd / (n as f64).sqrt();
            (mean - half, mean + half)
        });
        Some(Self { n, mean, sd, ci95 })
    }

    /// `mean ± sd [lo, hi]` with `decimals` decimals.
    pub fn display(&self, decimals: usize) -> String {
        match (self.sd, self.ci95) {
            (Some(sd), Some((lo, hi))) => {
                format!("{:.d$} ± {:.d$} [{:.d$}, {:.d$}]", self.mean, sd, lo, hi, d = decimals)
            }
            _ => format!("{:.d$} (one run)", self.mean, d = decimals),
        }
    }
}

/// Which way a paired interval points.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub enum Verdict {
    /// The interval excludes zero in the expected direction.
    Reproduced,
    /// The interval excludes zero the other way.
    Contradicted,
    /// The interval contains zero and lies wholly within ±δ of it: evidence that the effect is
    /// smaller than δ, not a lack of evidence.
    Absent,
    /// None of these: the interval contains zero and reaches beyond ±δ, or there are too few
    /// pairs for one.
    Inconclusive,
}

impl std::fmt::Display for Verdict {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(match self {
            Self::Reproduced => "reproduced",
            Self::Contradicted => "contradicted",
            Self::Absent => "absent",
            Self::Inconclusive => "inconclusive",
        })
    }
}

/// Per-seed differences `candidate − reference` over the seeds both have, and their stats.
/// `pairs` are `(seed, candidate, reference)`.
pub fn paired_difference(pairs: &[(u64, f64, f64)]) -> Option<SeedStats> {
    let diffs: Vec<f64> = pairs.iter().map(|(_, c, r)| c - r).collect();
    SeedStats::of(&diffs)
}

/// The verdict of a paired difference when the finding says it should be negative
/// (`expect_lower`, e.g. an EPE that a method lowers) or positive.
pub fn verdict(diff: &SeedStats, expect_lower: bool) -> Verdict {
    let Some((lo, hi)) = diff.ci95 else {
        return Verdict::Inconclusive;
    };
    let lower = hi < 0.0;
    let higher = lo > 0.0;
    match (lower, higher) {
        (true, _) if expect_lower => Verdict::Reproduced,
        (_, true) if !expect_lower => Verdict::Reproduced,
        (true, _) | (_, true) => Verdict::Contradicted,
        _ => Verdict::Inconclusive,
    }
}

/// [`verdict`] with an equivalence margin `delta` (> 0, the metric's units): an interval that
/// contains zero but lies wholly within `[−δ, δ]` is [`Verdict::Absent`].
pub fn verdict_with_margin(diff: &SeedStats, expect_lower: bool, delta: f64) -> Verdict {
    match (verdict(diff, expect_lower), diff.ci95) {
        (Verdict::Inconclusive, Some((lo, hi))) if delta > 0.0 && lo >= -delta && hi <= delta => Verdict::Absent,
        (v, _) => v,
    }
}

/// The fewest seeds `n ≥ 2` whose 95 % interval half-width `t₀.₉₇₅(n−1) · sd / √n` is at most
/// `half_width`, for paired differences with standard deviation `sd`; `None` beyond
/// `max_seeds` (or for a non-positive width). The power calculation of a study plan.
pub fn seeds_for_half_width(sd: f64, half_width: f64, max_seeds: usize) -> Option<usize> {
    if !(sd.is_finite() && half_width.is_finite() && half_width > 0.0 && sd >= 0.0) {
        return None;
    }
    (2..=max_seeds).find(|&n| t_quantile_975(n - 1).is_some_and(|t| t * sd / (n as f64).sqrt() <= half_width))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn four_verdicts_from_hand_computed_intervals() {
        // Differences −1, 0, 1, 2 (lower is better): mean 0.5, sd √(5/3), half width 2.0543:
        // [−1.5543, 2.5543].
        let d = SeedStats::of(&[-1.0, 0.0, 1.0, 2.0]).unwrap();
        let (lo, hi) = d.ci95.unwrap();
        assert!((lo + 1.5543).abs() < 1e-4 && (hi - 2.5543).abs() < 1e-4);
        assert_eq!(verdict_with_margin(&d, true, 3.0), Verdict::Absent);
        assert_eq!(verdict_with_margin(&d, true, 2.5), Verdict::Inconclusive);
        // −2, −3, −4, −5: mean −3.5, the same half width: [−5.5543, −1.4457].
        let better = SeedStats::of(&[-2.0, -3.0, -4.0, -5.0]).unwrap();
        assert_eq!(verdict_with_margin(&better, true, 10.0), Verdict::Reproduced);
        assert_eq!(verdict_with_margin(&better, false, 10.0), Verdict::Contradicted);
        // One seed has no interval: never absent.
        assert_eq!(
            verdict_with_margin(&SeedStats::of(&[0.0]).unwrap(), true, 1.0),
            Verdict::Inconclusive
        );
    }

    #[test]
    fn seeds_from_the_half_width() {
        // sd 1, width 1: n = 7 gives 2.4469 / √7 = 0.925 ≤ 1; n = 6 gives 2.5706 / √6 = 1.049.
        assert_eq!(seeds_for_half_width(1.0, 1.0, 100), Some(7));
        // The first study's headline: paired sd 0.0116 m and a 5 % margin of 0.18 m: 0.009 m.
        // n = 9: 2.3060 · 0.0116 / 3 = 0.00892.
        assert_eq!(seeds_for_half_width(0.0116, 0.009, 100), Some(9));
        assert_eq!(seeds_for_half_width(1.0, 0.01, 100), None);
        assert_eq!(seeds_for_half_width(1.0, 0.0, 100), None);
        assert_eq!(seeds_for_half_width(0.0, 0.1, 100), Some(2));
    }

    #[test]
    fn hand_computed_interval() {
        // Values 1, 2, 3, 4: mean 2.5, sd √(5/3) = 1.2910, t₀.₉₇₅(3) = 3.1824,
        // half width 3.1824 · 1.2910 / 2 = 2.0543.
        let s = SeedStats::of(&[1.0, 2.0, 3.0, 4.0]).unwrap();
        assert_eq!(s.n, 4);
        assert!((s.mean - 2.5).abs() < 1e-12);
        assert!((s.sd.unwrap() - (5.0f64 / 3.0).sqrt()).abs() < 1e-12);
        let (lo, hi) = s.ci95.unwrap();
        assert!(
            (lo - (2.5 - 2.05426)).abs() < 1e-4 && (hi - (2.5 + 2.05426)).abs() < 1e-4,
            "{lo} {hi}"
        );
        assert_eq!(s.display(2), "2.50 ± 1.29 [0.45, 4.55]");
    }

    #[test]
    fn single_and_bad_values() {
        let s = SeedStats::of(&[0.25]).unwrap();
        assert_eq!((s.sd, s.ci95), (None, None));
        assert_eq!(s.display(3), "0.250 (one run)");
        assert!(SeedStats::of(&[]).is_none());
        assert!(SeedStats::of(&[1.0, f64::NAN]).is_none());
        assert_eq!(t_quantile_975(0), None);
        assert_eq!(t_quantile_975(1), Some(12.7062));
        assert_eq!(t_quantile_975(100), Some(1.96));
    }

    #[test]
    fn paired_verdicts() {
        // The candidate is lower by 0.10 ± 0.01 on every seed: reproduced when lower is expected.
        let pairs = [(1, 0.40, 0.51), (2, 0.42, 0.51), (3, 0.41, 0.52)];
        let d = paired_difference(&pairs).unwrap();
        assert!((d.mean + 0.1033).abs() < 1e-3, "{d:?}");
        assert_eq!(verdict(&d, true), Verdict::Reproduced);
        assert_eq!(verdict(&d, false), Verdict::Contradicted);
        // Differences of both signs: inconclusive.
        let mixed = paired_difference(&[(1, 0.4, 0.5), (2, 0.6, 0.5), (3, 0.45, 0.5)]).unwrap();
        assert_eq!(verdict(&mixed, true), Verdict::Inconclusive);
        // One pair gives no interval.
        let one = paired_difference(&[(1, 0.1, 0.5)]).unwrap();
        assert_eq!(verdict(&one, true), Verdict::Inconclusive);
    }
}
