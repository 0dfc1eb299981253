//! Per-split statistics printed by `prepare` and `inspect`.

use serde::{Deserialize, Serialize};

use cmflow_vod::Split;

use crate::ManifestEntry;

/// Min / median / max / mean of a count.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Distribution {
    pub min: usize,
    pub median: f64,
    pub max: usize,
    pub mean: f64,
}

impl Distribution {
    /// Of a list of counts (all zeros for an empty list).
    pub fn of(values: &[usize]) -> Self {
        if values.is_empty() {
            return Self::default();
        }
        let mut sorted = values.to_vec();
        sorted.sort_unstable();
        let n = sorted.len();
        let median = if n % 2 == 1 {
            sorted[n / 2] as f64
        } else {
            (sorted[n / 2 - 1] + sorted[n / 2]) as f64 / 2.0
        };
        Self {
            min: sorted[0],
            median,
            max: sorted[n - 1],
            mean: sorted.iter().sum::<usize>() as f64 / n as f64,
        }
    }
}

/// What a split of the store holds.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct SplitSummary {
    pub split: Split,
    pub clips: usize,
    pub pairs: usize,
    /// Points per frame (pc1 of each sample) after the FoV and height filter.
    pub points_per_frame: Distribution,
    /// Moving points / all pc1 points; `None` when the split has no ground truth.
    pub moving_fraction: Option<f64>,
    pub moving_points: usize,
    /// Samples with LiDAR-track foreground labels, and the foreground fraction of their points.
    pub foreground_fraction: Option<f64>,
    /// Pairs whose ego motion used a filled-in pose.
    pub pose_filled_pairs: usize,
    /// Pairs skipped because a cloud was empty after filtering.
    pub skipped_empty: usize,
}

impl SplitSummary {
    /// Summarises manifest entries.
    pub fn from_entries(split: Split, entries: &[ManifestEntry], skipped_empty: usize) -> Self {
        let counts: Vec<usize> = entries.iter().map(|e| e.n1).collect();
        let labelled: Vec<&ManifestEntry> = entries.iter().filter(|e| e.moving.is_some()).collect();
        let moving_points: usize = labelled.iter().filter_map(|e| e.moving).sum();
        let labelled_total: usize = labelled.iter().map(|e| e.n1).sum();
        let tracked: Vec<&ManifestEntry> = entries.iter().filter(|e| e.foreground.is_some()).collect();
        let fg: usize = tracked.iter().filter_map(|e| e.foreground).sum();
        let tracked_total: usize = tracked.iter().map(|e| e.n1).sum();
        let mut clips: Vec<&str> = entries.iter().map(|e| e.clip.as_str()).collect();
        clips.dedup();
        Self {
            split,
            clips: clips.len(),
            pairs: entries.len(),
            points_per_frame: Distribution::of(&counts),
            moving_fraction: (!labelled.is_empty()).then(|| moving_points as f64 / labelled_total.max(1) as f64),
            moving_points,
            foreground_fraction: (!tracked.is_empty()).then(|| fg as f64 / tracked_total.max(1) as f64),
            pose_filled_pairs: entries.iter().filter(|e| e.pose_filled).count(),
            skipped_empty,
        }
    }
}

impl std::fmt::Display for SplitSummary {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let p = &self.points_per_frame;
        write!(
            f,
            "{:<5} {:>3} clips {:>6} pairs   points/frame min {} median {} max {} (mean {:.1})",
            self.split.name(),
            self.clips,
            self.pairs,
            p.min,
            p.median,
            p.max,
            p.mean
        )?;
        match self.moving_fraction {
            Some(m) => write!(f, "   moving {:.1} % ({} points)", 100.0 * m, self.moving_points)?,
            None => write!(f, "   moving n/a (no ground truth)")?,
        }
        if let Some(fg) = self.foreground_fraction {
            write!(f, "   track foreground {:.1} %", 100.0 * fg)?;
        }
        if self.skipped_empty > 0 {
            write!(f, "   skipped {} empty pair(s)", self.skipped_empty)?;
        }
        if self.pose_filled_pairs > 0 {
            write!(f, "   {} pair(s) with a filled-in pose", self.pose_filled_pairs)?;
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn distribution() {
        let d = Distribution::of(&[5, 1, 3, 10]);
        assert_eq!((d.min, d.median, d.max, d.mean), (1, 4.0, 10, 4.75));
        assert_eq!(Distribution::of(&[]).max, 0);
    }
}
