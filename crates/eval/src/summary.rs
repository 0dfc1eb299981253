//! Frame averages. Every metric is computed per frame and then averaged over frames, as the
//! official `eval_one_epoch` does (SPEC §5); a metric undefined for a frame is averaged over
//! the frames where it is defined, and the number of those frames is reported.
//!
//! MRNE is given in both forms of SPEC §11 item 10: `mrne` (headline) skips frames without
//! moving points; `mrne_official` counts them as 0, as the official code does.

use serde::{Deserialize, Serialize};

use crate::{EvalError, FrameMetrics};

/// How many frames each mean is taken over.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct SummaryCounts {
    pub frames: usize,
    pub points: usize,
    /// Frames with at least one moving point (support of `mrne`).
    pub frames_with_moving: usize,
    /// Frames with at least one static point (support of `srne` and `rne_50_50_official`).
    pub frames_with_static: usize,
    /// Frames with both classes (support of `rne_50_50`).
    pub frames_with_both: usize,
    /// Frames with a predicted mask (support of `seg_acc` and `miou`).
    pub seg_frames: usize,
    /// Frames with a predicted mask and static ground truth (support of `sen`).
    pub sen_frames: usize,
    /// Frames with RTE/RAE.
    pub ego_frames: usize,
    /// Frames whose ego motion was excluded because a pose was filled (SPEC §11 item 21).
    pub ego_excluded_frames: usize,
    pub bs_frames: usize,
    pub fs_frames: usize,
    pub fd_frames: usize,
    /// Frames with `gt_fg` (three-way EPE defined).
    pub three_way_frames: usize,
}

/// Dataset-level metrics; `None` where no frame defines the metric.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Summary {
    pub epe: f64,
    pub acc_s: f64,
    pub acc_r: f64,
    pub rne: f64,
    /// Mean MRNE over frames that have moving points (the headline form).
    pub mrne: Option<f64>,
    /// The official average: frames with no moving points contribute 0.
    pub mrne_official: f64,
    /// Mean SRNE over frames that have static points.
    pub srne: Option<f64>,
    /// Mean of (MRNE + SRNE)/2 over frames having both classes.
    pub rne_50_50: Option<f64>,
    /// Mean of (MRNE_or_0 + SRNE)/2 over frames having static points (the official value,
    /// which would be NaN if a frame had none).
    pub rne_50_50_official: Option<f64>,
    pub sas: f64,
    pub ras: f64,
    pub seg_acc: Option<f64>,
    /// The official mIoU (SPEC §5: an absent class scores 0).
    pub miou: Option<f64>,
    /// mIoU over present classes (an absent class scores 1).
    pub miou_present: Option<f64>,
    pub sen: Option<f64>,
    pub rte_m: Option<f64>,
    pub rae_deg: Option<f64>,
    /// Background-static EPE, averaged over frames having such points.
    pub epe_bs: Option<f64>,
    pub epe_fs: Option<f64>,
    pub epe_fd: Option<f64>,
    /// Argoverse 2's three-way EPE: the mean of the non-empty class means above.
    pub epe_3way: Option<f64>,
    /// The bucketed, speed-normalised EPE over every point of the frames that have `gt_class`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub bucketed: Option<crate::BucketedEpe>,
    pub counts: SummaryCounts,
}

/// Mean of the defined values and how many there were.
fn mean_of(values: impl Iterator<Item = Option<f64>>) -> (Option<f64>, usize) {
    let (sum, n) = values.flatten().fold((0.0, 0usize), |(s, n), v| (s + v, n + 1));
    ((n > 0).then(|| sum / n as f64), n)
}

fn mean_all(frames: &[FrameMetrics], f: impl Fn(&FrameMetrics) -> f64) -> f64 {
    frames.iter().map(f).sum::<f64>() / frames.len() as f64
}

impl Summary {
    /// Averages per-frame metrics; an empty slice is an error (there is nothing to report).
    pub fn from_frames(frames: &[FrameMetrics]) -> Result<Self, EvalError> {
        if frames.is_empty() {
            return Err(EvalError::NoFrames);
        }
        let (mrne, frames_with_moving) = mean_of(frames.iter().map(|f| f.mrne));
        let (srne, frames_with_static) = mean_of(frames.iter().map(|f| f.srne));
        let (rne_50_50, frames_with_both) = mean_of(frames.iter().map(|f| f.rne_50_50));
        let official_50_50 = |f: &FrameMetrics| f.srne.map(|s| 0.5 * (f.mrne.unwrap_or(0.0) + s));
        let (rne_50_50_official, _) = mean_of(frames.iter().map(official_50_50));
        let (seg_acc, seg_frames) = mean_of(frames.iter().map(|f| f.seg_acc));
        let (miou, _) = mean_of(frames.iter().map(|f| f.miou));
        let (miou_present, _) = mean_of(frames.iter().map(|f| f.miou_present));
        let (sen, sen_frames) = mean_of(frames.iter().map(|f| f.sen));
        let (rte_m, ego_frames) = mean_of(frames.iter().map(|f| f.rte_m));
        let (rae_deg, _) = mean_of(frames.iter().map(|f| f.rae_deg));
        let (epe_bs, bs_frames) = mean_of(frames.iter().map(|f| f.epe_bs));
        let (epe_fs, fs_frames) = mean_of(frames.iter().map(|f| f.epe_fs));
        let (epe_fd, fd_frames) = mean_of(frames.iter().map(|f| f.epe_fd));
        let (epe_3way, _) = mean_of([epe_bs, epe_fs, epe_fd].into_iter());
        let counts = SummaryCounts {
            frames: frames.len(),
            points: frames.iter().map(|f| f.n_points).sum(),
            frames_with_moving,
            frames_with_static,
            frames_with_both,
            seg_frames,
            sen_frames,
            ego_frames,
            ego_excluded_frames: frames.iter().filter(|f| !f.ego_trusted).count(),
            bs_frames,
            fs_frames,
            fd_frames,
            three_way_frames: frames.iter().filter(|f| f.epe_3way.is_some()).count(),
        };
        if counts.ego_excluded_frames > 0 {
            tracing::info!(
                "{} of {} frames had a filled pose and are excluded from RTE/RAE",
                counts.ego_excluded_frames,
                counts.frames
            );
        }
        Ok(Self {
            epe: mean_all(frames, |f| f.epe),
            acc_s: mean_all(frames, |f| f.acc_s),
            acc_r: mean_all(frames, |f| f.acc_r),
            rne: mean_all(frames, |f| f.rne),
            mrne,
            mrne_official: mean_all(frames, |f| f.mrne.unwrap_or(0.0)),
            srne,
            rne_50_50,
            rne_50_50_official,
            sas: mean_all(frames, |f| f.sas),
            ras: mean_all(frames, |f| f.ras),
            seg_acc,
            miou,
            miou_present,
            sen,
            rte_m,
            rae_deg,
            epe_bs,
            epe_fs,
            epe_fd,
            epe_3way,
            bucketed: bucketed_over(frames),
            counts,
        })
    }
}

/// The bucketed EPE of the frames that carry bucket sums, `None` when none does.
fn bucketed_over(frames: &[FrameMetrics]) -> Option<crate::BucketedEpe> {
    let mut with = frames.iter().filter_map(|f| f.buckets.as_ref()).peekable();
    with.peek()?;
    let mut total = crate::BucketSums::default();
    for sums in with {
        total.add(sums);
    }
    Some(total.summary())
}
