//! The summary of a run: radar statistics after cmflow's FoV and height filter (the numbers
//! issue 3 compares with VoD's test split), and checks of the written labels and poses
//! against the truth.

use serde::{Deserialize, Serialize};

use crate::frame::FrameStats;

/// Upper edges of the range histogram bins, metres (the last bin is open).
pub const RANGE_BIN_EDGES_M: [f64; 10] = [10.0, 20.0, 30.0, 40.0, 50.0, 60.0, 70.0, 80.0, 90.0, 100.0];

/// What a simulation produced.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct SimSummary {
    pub clips: usize,
    pub frames: usize,
    pub image_size: (u32, u32),
    /// Radar points per frame before the filter: min, median, max.
    pub raw_points_per_frame: [usize; 3],
    /// Radar points per frame after the filter: min, p10, median, p90, max.
    pub points_per_frame: [usize; 5],
    pub mean_points_per_frame: f64,
    /// Counts per range bin (edges at 10, 20, …, 100 m, then > 100 m).
    pub range_histogram: Vec<usize>,
    pub median_range_m: f64,
    pub fraction_beyond_30m: f64,
    pub fraction_beyond_50m: f64,
    pub max_range_m: f64,
    pub fraction_moving: f64,
    pub fraction_ghost: f64,
    /// Agreement of the moving mask that `prepare` derives from the written boxes and
    /// recorded poses with the true one (filtered points of frames with a next frame).
    pub box_mask_agreement: f64,
    /// Mean error of the box-derived flow against the true flow on non-ghost in-box points.
    pub box_flow_mean_error_m: f64,
    /// Fractions of compared points: truly moving but called static by the boxes (object
    /// annotated in both frames / not), and truly static but called moving.
    pub mask_missed_annotated: f64,
    pub mask_missed_unannotated: f64,
    pub mask_false_moving: f64,
    pub mean_ego_speed_mps: f64,
    pub seconds: f64,
}

fn quantile(sorted: &[usize], q: f64) -> usize {
    if sorted.is_empty() {
        return 0;
    }
    let i = ((sorted.len() - 1) as f64 * q).round() as usize;
    sorted[i]
}

impl SimSummary {
    pub fn from_frames(clips: usize, image_size: (u32, u32), frames: &[FrameStats], seconds: f64) -> Self {
        let mut raw: Vec<usize> = frames.iter().map(|f| f.raw_points).collect();
        raw.sort_unstable();
        let mut kept: Vec<usize> = frames.iter().map(|f| f.kept.len()).collect();
        kept.sort_unstable();
        let mut ranges: Vec<f32> = frames.iter().flat_map(|f| f.kept.iter().map(|k| k.0)).collect();
        ranges.sort_by(f32::total_cmp);
        let n = ranges.len().max(1) as f64;
        let mut histogram = vec![0; RANGE_BIN_EDGES_M.len() + 1];
        for &r in &ranges {
            let bin = RANGE_BIN_EDGES_M
                .iter()
                .position(|&e| f64::from(r) < e)
                .unwrap_or(RANGE_BIN_EDGES_M.len());
            histogram[bin] += 1;
        }
        let count = |pred: &dyn Fn(&(f32, bool, bool)) -> bool| {
            frames.iter().flat_map(|f| f.kept.iter()).filter(|k| pred(k)).count() as f64 / n
        };
        let agree: usize = frames.iter().map(|f| f.box_mask_agree).sum();
        let total: usize = frames.iter().map(|f| f.box_mask_total).sum();
        let err: f64 = frames.iter().map(|f| f.box_flow_error_sum).sum();
        let err_n: usize = frames.iter().map(|f| f.box_flow_error_count).sum();
        Self {
            clips,
            frames: frames.len(),
            image_size,
            raw_points_per_frame: [quantile(&raw, 0.0), quantile(&raw, 0.5), quantile(&raw, 1.0)],
            points_per_frame: [
                quantile(&kept, 0.0),
                quantile(&kept, 0.1),
                quantile(&kept, 0.5),
                quantile(&kept, 0.9),
                quantile(&kept, 1.0),
            ],
            mean_points_per_frame: kept.iter().sum::<usize>() as f64 / frames.len().max(1) as f64,
            range_histogram: histogram,
            median_range_m: ranges.get(ranges.len() / 2).map_or(0.0, |&r| f64::from(r)),
            fraction_beyond_30m: count(&|k| k.0 > 30.0),
            fraction_beyond_50m: count(&|k| k.0 > 50.0),
            max_range_m: ranges.last().map_or(0.0, |&r| f64::from(r)),
            fraction_moving: count(&|k| k.1),
            fraction_ghost: count(&|k| k.2),
            box_mask_agreement: if total > 0 { agree as f64 / total as f64 } else { 1.0 },
            box_flow_mean_error_m: if err_n > 0 { err / err_n as f64 } else { 0.0 },
            mask_missed_annotated: frames.iter().map(|f| f.missed_annotated).sum::<usize>() as f64
                / total.max(1) as f64,
            mask_missed_unannotated: frames.iter().map(|f| f.missed_unannotated).sum::<usize>() as f64
                / total.max(1) as f64,
            mask_false_moving: frames.iter().map(|f| f.false_moving).sum::<usize>() as f64 / total.max(1) as f64,
            mean_ego_speed_mps: frames.iter().map(|f| f.ego_speed).sum::<f64>() / frames.len().max(1) as f64,
            seconds,
        }
    }
}

impl std::fmt::Display for SimSummary {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        writeln!(
            f,
            "{} clips, {} frames, image {}×{}, {:.1} s",
            self.clips, self.frames, self.image_size.0, self.image_size.1, self.seconds
        )?;
        let [rmin, rmed, rmax] = self.raw_points_per_frame;
        writeln!(
            f,
            "radar points per frame, raw: min {rmin} / median {rmed} / max {rmax}"
        )?;
        let [min, p10, med, p90, max] = self.points_per_frame;
        writeln!(
            f,
            "radar points per frame after FoV + height filter: min {min} / p10 {p10} / median {med} / p90 {p90} / max {max} (mean {:.1}; VoD test: 84 / 148 / 222 / 330 / 522)",
            self.mean_points_per_frame
        )?;
        writeln!(
            f,
            "range: median {:.1} m, {:.1} % beyond 30 m, {:.1} % beyond 50 m, max {:.1} m (VoD: 24 m, 40 %, 19 %, 100 m)",
            self.median_range_m,
            100.0 * self.fraction_beyond_30m,
            100.0 * self.fraction_beyond_50m,
            self.max_range_m
        )?;
        let total: usize = self.range_histogram.iter().sum::<usize>().max(1);
        write!(f, "range histogram:")?;
        let mut lo = 0.0;
        for (i, &c) in self.range_histogram.iter().enumerate() {
            let label = match RANGE_BIN_EDGES_M.get(i) {
                Some(hi) => format!("{lo:.0}–{hi:.0}"),
                None => format!(">{lo:.0}"),
            };
            write!(f, " {label}: {:.1} %", 100.0 * c as f64 / total as f64)?;
            lo = RANGE_BIN_EDGES_M.get(i).copied().unwrap_or(lo);
        }
        writeln!(f)?;
        writeln!(
            f,
            "moving {:.1} % (VoD ≈ 9 %), ghost/clutter {:.1} %, mean ego speed {:.2} m/s",
            100.0 * self.fraction_moving,
            100.0 * self.fraction_ghost,
            self.mean_ego_speed_mps
        )?;
        write!(
            f,
            "labels + recorded poses vs truth: moving-mask agreement {:.2} % (missed {:.2} % annotated / {:.2} % unannotated, false {:.2} %), in-box flow error {:.4} m",
            100.0 * self.box_mask_agreement,
            100.0 * self.mask_missed_annotated,
            100.0 * self.mask_missed_unannotated,
            100.0 * self.mask_false_moving,
            self.box_flow_mean_error_m
        )
    }
}
