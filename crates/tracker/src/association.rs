//! One-to-one association of tracks and detections: optimal (Hungarian algorithm) or greedy.

use pathfinding::kuhn_munkres::kuhn_munkres;
use pathfinding::matrix::Matrix;
use serde::{Deserialize, Serialize};

/// How tracks and detections are paired once their similarities are known.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Matching {
    /// The assignment that maximises the summed margin over the threshold ([`associate`]).
    /// Best when objects are far apart relative to their motion (cars).
    Hungarian,
    /// Best pair first, then the best of what is left ([`associate_greedy`]). In a crowd it
    /// never gives up one confident pair for two doubtful ones, which is how the optimal
    /// assignment swaps identities between neighbours (AB3DMOT's pedestrian setting).
    Greedy,
}

impl Matching {
    /// Associates with this method; see [`associate`] for the arguments.
    pub fn associate(self, similarity: &[f64], rows: usize, columns: usize, threshold: f64) -> Assignment {
        match self {
            Self::Hungarian => associate(similarity, rows, columns, threshold),
            Self::Greedy => associate_greedy(similarity, rows, columns, threshold),
        }
    }
}

/// The result of associating `rows` tracks with `columns` detections.
#[derive(Clone, Debug, Default, PartialEq, Eq)]
pub struct Assignment {
    /// `(track, detection)` pairs, sorted by track.
    pub matches: Vec<(usize, usize)>,
    pub unmatched_tracks: Vec<usize>,
    pub unmatched_detections: Vec<usize>,
}

/// Similarities are scaled to integers for `kuhn_munkres`, which needs `Ord` weights;
/// 10⁶ keeps six decimals, far finer than any IoU difference that matters.
const SCALE: f64 = 1e6;

/// Associates tracks (rows) with detections (columns) given a row-major similarity matrix.
/// A pair may match only when its similarity is at least `threshold` (NaN or −∞ forbids a
/// pair, e.g. a class mismatch). Among the allowed pairs, the assignment maximises
/// `Σ (similarity − threshold)`: each allowed pair gets a positive integer weight, every
/// other pair weight 0, and the Hungarian algorithm runs on the square zero-padded matrix;
/// a zero-weight pair in its answer means "unmatched". Unlike AB3DMOT's "assign on all
/// pairs, then reject below threshold", a forbidden pair can never steal a detection from
/// an allowed one.
pub fn associate(similarity: &[f64], rows: usize, columns: usize, threshold: f64) -> Assignment {
    debug_assert_eq!(similarity.len(), rows * columns);
    let n = rows.max(columns);
    if rows == 0 || columns == 0 || similarity.len() != rows * columns {
        return Assignment {
            matches: Vec::new(),
            unmatched_tracks: (0..rows).collect(),
            unmatched_detections: (0..columns).collect(),
        };
    }
    let mut weights = Matrix::new(n, n, 0i64);
    let mut any_allowed = false;
    for r in 0..rows {
        for c in 0..columns {
            let s = similarity[r * columns + c];
            if s >= threshold {
                // +1 so that a pair exactly at the threshold still beats "unmatched".
                weights[(r, c)] = ((s - threshold) * SCALE).round().min(1e15) as i64 + 1;
                any_allowed = true;
            }
        }
    }
    let mut matched_track = vec![false; rows];
    let mut matched_detection = vec![false; columns];
    let mut matches = Vec::new();
    if any_allowed {
        let (_, column_of_row) = kuhn_munkres(&weights);
        for (r, &c) in column_of_row.iter().enumerate().take(rows) {
            if c < columns && weights[(r, c)] > 0 {
                matches.push((r, c));
                matched_track[r] = true;
                matched_detection[c] = true;
            }
        }
    }
    Assignment {
        matches,
        unmatched_tracks: (0..rows).filter(|&r| !matched_track[r]).collect(),
        unmatched_detections: (0..columns).filter(|&c| !matched_detection[c]).collect(),
    }
}

/// Greedy association: repeatedly takes the remaining pair with the highest similarity
/// among those at or above `threshold` (NaN and −∞ forbid a pair), until no allowed pair
/// joins a free track with a free detection. Ties go to the lower track, then detection,
/// index, so the result does not depend on sort stability. Same arguments and result as
/// [`associate`]; matches are sorted by track.
pub fn associate_greedy(similarity: &[f64], rows: usize, columns: usize, threshold: f64) -> Assignment {
    debug_assert_eq!(similarity.len(), rows * columns);
    let mut pairs: Vec<(f64, usize, usize)> = Vec::new();
    if similarity.len() == rows * columns {
        for r in 0..rows {
            for c in 0..columns {
                let s = similarity[r * columns + c];
                if s >= threshold {
                    pairs.push((s, r, c));
                }
            }
        }
    }
    pairs.sort_by(|a, b| b.0.total_cmp(&a.0).then(a.1.cmp(&b.1)).then(a.2.cmp(&b.2)));
    let mut matched_track = vec![false; rows];
    let mut matched_detection = vec![false; columns];
    let mut matches = Vec::new();
    for (_, r, c) in pairs {
        if !matched_track[r] && !matched_detection[c] {
            matched_track[r] = true;
            matched_detection[c] = true;
            matches.push((r, c));
        }
    }
    matches.sort_unstable();
    Assignment {
        matches,
        unmatched_tracks: (0..rows).filter(|&r| !matched_track[r]).collect(),
        unmatched_detections: (0..columns).filter(|&c| !matched_detection[c]).collect(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn optimal_not_greedy() {
        // Greedy would take (0, 0) = 0.9 and leave track 1 with 0.1 < threshold.
        // The optimum pairs (0, 1) and (1, 0): 0.8 + 0.8.
        let sim = [0.9, 0.8, 0.8, 0.1];
        let a = associate(&sim, 2, 2, 0.3);
        assert_eq!(a.matches, vec![(0, 1), (1, 0)]);
        assert!(a.unmatched_tracks.is_empty() && a.unmatched_detections.is_empty());
    }

    #[test]
    fn greedy_takes_the_best_pair_first() {
        // The matrix of `optimal_not_greedy`: greedy keeps (0, 0) = 0.9 and leaves track 1
        // and detection 1 unmatched, because (1, 1) = 0.1 is below the threshold.
        let sim = [0.9, 0.8, 0.8, 0.1];
        let a = associate_greedy(&sim, 2, 2, 0.3);
        assert_eq!(a.matches, vec![(0, 0)]);
        assert_eq!((a.unmatched_tracks, a.unmatched_detections), (vec![1], vec![1]));
        assert_eq!(Matching::Greedy.associate(&sim, 2, 2, 0.3).matches, vec![(0, 0)]);
        assert_eq!(
            Matching::Hungarian.associate(&sim, 2, 2, 0.3).matches,
            vec![(0, 1), (1, 0)]
        );
        // Forbidden pairs, thresholds and rectangular shapes as for the Hungarian version;
        // a tie goes to the lower index.
        let sim = [0.05, f64::NEG_INFINITY, 0.7, f64::NAN, 0.5, 0.2];
        let a = associate_greedy(&sim, 2, 3, 0.1);
        assert_eq!(a.matches, vec![(0, 2), (1, 1)]);
        assert_eq!(a.unmatched_detections, vec![0]);
        let tie = associate_greedy(&[0.5, 0.5, 0.5, 0.5], 2, 2, 0.0);
        assert_eq!(tie.matches, vec![(0, 0), (1, 1)]);
        let e = associate_greedy(&[], 0, 2, 0.0);
        assert_eq!(e.unmatched_detections, vec![0, 1]);
    }

    #[test]
    fn below_threshold_and_forbidden_stay_unmatched() {
        let sim = [0.05, f64::NEG_INFINITY, 0.7, f64::NAN, 0.5, 0.2];
        let a = associate(&sim, 2, 3, 0.1);
        assert_eq!(a.matches, vec![(0, 2), (1, 1)]);
        assert_eq!(a.unmatched_detections, vec![0]);
        let none = associate(&[0.0; 6], 3, 2, 0.5);
        assert!(none.matches.is_empty());
        assert_eq!(none.unmatched_tracks, vec![0, 1, 2]);
    }

    #[test]
    fn rectangular_and_empty() {
        let sim = [0.2, 0.9, 0.4];
        let a = associate(&sim, 3, 1, -1.0);
        assert_eq!(a.matches, vec![(1, 0)]);
        assert_eq!(a.unmatched_tracks, vec![0, 2]);
        let e = associate(&[], 0, 4, 0.0);
        assert_eq!(e.unmatched_detections, vec![0, 1, 2, 3]);
    }
}
