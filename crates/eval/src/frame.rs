//! One frame's evaluation: checks the inputs (lengths, finiteness, binary masks) and gathers
//! every per-frame metric into a serialisable [`FrameMetrics`] row.

use serde::{Deserialize, Serialize};

use cmflow_samples::Sample;

use crate::EvalError;
use crate::bucketed::BucketSums;
use crate::ego::{ego_errors, transform_from_f32};
use crate::flow::{PointErrors, flow_metrics, three_way_epe};
pub use crate::prediction::{Prediction, sample_points};
use crate::segmentation::{Confusion, seg_metrics};

/// Everything needed to score one frame pair. All per-point slices are indexed like `points`.
#[derive(Clone, Copy, Debug)]
pub struct FrameInput<'a> {
    /// pc1 positions (x y z, radar-1 coordinates).
    pub points: &'a [[f32; 3]],
    pub pred_flow: &'a [[f32; 3]],
    pub gt_flow: &'a [[f32; 3]],
    /// Predicted motion mask, `true` = static; `None` for a method without segmentation.
    pub pred_static: Option<&'a [bool]>,
    /// 1 = static, 0 = moving.
    pub gt_static: &'a [u8],
    /// 1 = inside an annotated box; `None` gives no three-way EPE.
    pub gt_fg: Option<&'a [u8]>,
    /// Each point's [`crate::FlowClass`] value; `None` gives no bucketed EPE.
    pub gt_class: Option<&'a [u8]>,
    /// Predicted frame-1 → frame-2 transform (row-major 4×4); `None` for a method without one.
    pub pred_transform: Option<[f32; 16]>,
    /// Recorded frame-1 → frame-2 transform (`radar2_from_radar1`).
    pub gt_transform: [f32; 16],
    /// Frame interval (s), for the three-way EPE's speed threshold.
    pub dt: f64,
    /// False when a pose of the pair was filled from a neighbour: its ego motion is not ground
    /// truth, so RTE/RAE are not computed (SPEC §11 item 21; pass `true` to reproduce the
    /// official code, which does not exclude them).
    pub ego_trusted: bool,
}

impl<'a> FrameInput<'a> {
    /// Pairs a sample's ground truth with a prediction. `points` is [`sample_points`] of the
    /// sample (passed in so that the borrow outlives this call). `ego_trusted` is
    /// `!sample.info.pose_filled`.
    pub fn from_sample(
        sample: &'a Sample,
        points: &'a [[f32; 3]],
        prediction: &'a Prediction,
    ) -> Result<Self, EvalError> {
        let missing = |field| EvalError::MissingTruth {
            frame: sample.info.id.clone(),
            field,
        };
        Ok(Self {
            points,
            pred_flow: &prediction.flow,
            gt_flow: sample.gt_flow.as_deref().ok_or_else(|| missing("gt_flow"))?,
            pred_static: prediction.pred_static.as_deref(),
            gt_static: sample.gt_static.as_deref().ok_or_else(|| missing("gt_static"))?,
            gt_fg: sample.gt_fg.as_deref(),
            gt_class: sample.gt_class.as_deref(),
            pred_transform: prediction.transform,
            gt_transform: sample.radar2_from_radar1,
            dt: sample.info.dt,
            ego_trusted: !sample.info.pose_filled,
        })
    }
}

/// Every per-frame metric; `None` where a metric is undefined for this frame (its class is
/// empty, the method does not predict it, or the ego motion is excluded).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct FrameMetrics {
    pub id: String,
    pub n_points: usize,
    pub n_moving: usize,
    pub n_static: usize,
    pub epe: f64,
    pub acc_s: f64,
    pub acc_r: f64,
    pub rne: f64,
    pub mrne: Option<f64>,
    pub srne: Option<f64>,
    pub rne_50_50: Option<f64>,
    pub sas: f64,
    pub ras: f64,
    /// Segmentation metrics; `None` without a predicted mask (`sen` also without static truth).
    pub seg_acc: Option<f64>,
    /// The official mIoU (an absent class scores 0; the paper's Table 3).
    pub miou: Option<f64>,
    /// mIoU with an absent class scoring 1 (a perfect prediction scores 1).
    pub miou_present: Option<f64>,
    pub sen: Option<f64>,
    /// Ego-motion errors; `None` without a predicted transform or when `ego_trusted` is false.
    pub rte_m: Option<f64>,
    pub rae_deg: Option<f64>,
    /// False when the ego motion was excluded (filled pose), whatever the method predicted.
    pub ego_trusted: bool,
    /// Three-way EPE classes (Argoverse 2): background-static, foreground-static and
    /// foreground-dynamic; `None` without `gt_fg` or when the class is empty.
    pub epe_bs: Option<f64>,
    pub epe_fs: Option<f64>,
    pub epe_fd: Option<f64>,
    /// Mean of the non-empty three-way classes; `None` without `gt_fg`.
    pub epe_3way: Option<f64>,
    /// Points in each three-way class; `None` without `gt_fg`.
    pub n_bs: Option<usize>,
    pub n_fs: Option<usize>,
    pub n_fd: Option<usize>,
    /// The frame's sums for the bucketed EPE (with `gt_class`); summed over a split by
    /// [`crate::Summary`], not written per frame.
    #[serde(skip)]
    pub buckets: Option<BucketSums>,
}

fn check_len(frame: &str, field: &'static str, got: usize, expected: usize) -> Result<(), EvalError> {
    if got == expected {
        Ok(())
    } else {
        Err(EvalError::LengthMismatch {
            frame: frame.to_owned(),
            field,
            expected,
            got,
        })
    }
}

fn check_finite<'v>(
    frame: &str,
    field: &'static str,
    values: impl IntoIterator<Item = &'v [f32; 3]>,
) -> Result<(), EvalError> {
    match values.into_iter().position(|v| !v.iter().all(|x| x.is_finite())) {
        None => Ok(()),
        Some(index) => Err(EvalError::NonFinite {
            frame: frame.to_owned(),
            field,
            index,
        }),
    }
}

fn check_binary(frame: &str, field: &'static str, values: &[u8]) -> Result<(), EvalError> {
    match values.iter().position(|v| *v > 1) {
        None => Ok(()),
        Some(index) => Err(EvalError::NotBinary {
            frame: frame.to_owned(),
            field,
            index,
            value: values[index],
        }),
    }
}

fn check_transform(frame: &str, field: &'static str, t: &[f32; 16]) -> Result<cmflow_geometry::Transform3, EvalError> {
    transform_from_f32(t).map_err(|source| EvalError::BadTransform {
        frame: frame.to_owned(),
        field,
        source,
    })
}

/// Rejects anything that would make a metric silently wrong.
fn validate(id: &str, input: &FrameInput) -> Result<(), EvalError> {
    let n = input.points.len();
    if n == 0 {
        return Err(EvalError::Empty { frame: id.to_owned() });
    }
    check_len(id, "pred_flow", input.pred_flow.len(), n)?;
    check_len(id, "gt_flow", input.gt_flow.len(), n)?;
    check_len(id, "gt_static", input.gt_static.len(), n)?;
    if let Some(mask) = input.pred_static {
        check_len(id, "pred_static", mask.len(), n)?;
    }
    if let Some(fg) = input.gt_fg {
        check_len(id, "gt_fg", fg.len(), n)?;
        check_binary(id, "gt_fg", fg)?;
    }
    if let Some(classes) = input.gt_class {
        check_len(id, "gt_class", classes.len(), n)?;
        if let Some(index) = classes.iter().position(|c| crate::FlowClass::from_u8(*c).is_none()) {
            return Err(EvalError::NotAClass {
                frame: id.to_owned(),
                index,
                value: classes[index],
            });
        }
    }
    check_binary(id, "gt_static", input.gt_static)?;
    check_finite(id, "points", input.points)?;
    check_finite(id, "pred_flow", input.pred_flow)?;
    check_finite(id, "gt_flow", input.gt_flow)?;
    if !(input.dt.is_finite() && input.dt > 0.0) {
        return Err(EvalError::BadDt {
            frame: id.to_owned(),
            dt: input.dt,
        });
    }
    Ok(())
}

/// Computes every per-frame metric of SPEC §5 plus the three-way EPE.
pub fn evaluate_frame(id: &str, input: &FrameInput) -> Result<FrameMetrics, EvalError> {
    validate(id, input)?;
    let gt_t = check_transform(id, "gt_transform", &input.gt_transform)?;
    let pred_t = input
        .pred_transform
        .map(|t| check_transform(id, "pred_transform", &t))
        .transpose()?;
    let errors = PointErrors::new(input.points, input.pred_flow, input.gt_flow);
    let flow = flow_metrics(&errors, input.gt_static);
    let seg = input
        .pred_static
        .and_then(|mask| seg_metrics(&Confusion::new(mask, input.gt_static)));
    let ego = pred_t.filter(|_| input.ego_trusted).map(|t| ego_errors(&t, &gt_t));
    if pred_t.is_some() && !input.ego_trusted {
        tracing::debug!("frame {id}: pose was filled; ego motion excluded from RTE/RAE");
    }
    let object_flow = (input.gt_fg.is_some() || input.gt_class.is_some()).then(|| {
        let rigid = crate::prediction::rigid_flow_f32(input.points, &input.gt_transform);
        input
            .gt_flow
            .iter()
            .zip(&rigid)
            .map(|(g, r)| [g[0] - r[0], g[1] - r[1], g[2] - r[2]])
            .collect::<Vec<[f32; 3]>>()
    });
    let three = input
        .gt_fg
        .zip(object_flow.as_ref())
        .map(|(fg, object_flow)| three_way_epe(&errors.epe, object_flow, fg, input.dt));
    let buckets = input
        .gt_class
        .zip(object_flow.as_ref())
        .map(|(classes, object_flow)| BucketSums::of_frame(&errors.epe, object_flow, classes, input.dt));
    Ok(FrameMetrics {
        id: id.to_owned(),
        n_points: errors.len(),
        n_moving: flow.n_moving,
        n_static: flow.n_static,
        epe: flow.epe,
        acc_s: flow.acc_s,
        acc_r: flow.acc_r,
        rne: flow.rne,
        mrne: flow.mrne,
        srne: flow.srne,
        rne_50_50: flow.rne_50_50,
        sas: flow.sas,
        ras: flow.ras,
        seg_acc: seg.map(|s| s.acc),
        miou: seg.map(|s| s.miou),
        miou_present: seg.map(|s| s.miou_present),
        sen: seg.and_then(|s| s.sen),
        rte_m: ego.map(|e| e.rte_m),
        rae_deg: ego.map(|e| e.rae_deg),
        ego_trusted: input.ego_trusted,
        epe_bs: three.and_then(|t| t.background_static),
        epe_fs: three.and_then(|t| t.foreground_static),
        epe_fd: three.and_then(|t| t.foreground_dynamic),
        epe_3way: three.map(|t| t.mean),
        n_bs: three.map(|t| t.n_background_static),
        n_fs: three.map(|t| t.n_foreground_static),
        n_fd: three.map(|t| t.n_foreground_dynamic),
        buckets,
    })
}

/// [`evaluate_frame`] for a sample and a prediction, with the sample's id.
pub fn evaluate_sample(sample: &Sample, prediction: &Prediction) -> Result<FrameMetrics, EvalError> {
    let points = sample_points(sample);
    let input = FrameInput::from_sample(sample, &points, prediction)?;
    evaluate_frame(&sample.info.id, &input)
}

#[cfg(test)]
mod tests {
    use super::*;

    const IDENTITY: [f32; 16] = [
        1.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 1.0,
    ];

    fn input<'a>(points: &'a [[f32; 3]], flow: &'a [[f32; 3]], gt_static: &'a [u8]) -> FrameInput<'a> {
        FrameInput {
            points,
            pred_flow: flow,
            gt_flow: flow,
            pred_static: None,
            gt_static,
            gt_fg: None,
            gt_class: None,
            pred_transform: None,
            gt_transform: IDENTITY,
            dt: 0.1,
            ego_trusted: true,
        }
    }

    #[test]
    fn length_mismatch_names_frame_and_field() {
        let pts = [[1.0, 0.0, 0.0]; 3];
        let flow = [[0.0; 3]; 3];
        let mut inp = input(&pts, &flow, &[1, 1, 1]);
        let short = [[0.0; 3]; 2];
        inp.pred_flow = &short;
        let err = evaluate_frame("delft_4/00100_00101", &inp).unwrap_err();
        let msg = err.to_string();
        assert!(
            msg.contains("delft_4/00100_00101") && msg.contains("pred_flow"),
            "{msg}"
        );
        assert!(matches!(
            err,
            EvalError::LengthMismatch {
                expected: 3,
                got: 2,
                ..
            }
        ));
        let mask = [true; 4];
        let mut inp = input(&pts, &flow, &[1, 1, 1]);
        inp.pred_static = Some(&mask);
        let msg = evaluate_frame("f7", &inp).unwrap_err().to_string();
        assert!(msg.contains("f7") && msg.contains("pred_static"), "{msg}");
    }

    #[test]
    fn nan_names_frame_field_and_index() {
        let pts = [[1.0, 0.0, 0.0], [2.0, f32::NAN, 0.0]];
        let flow = [[0.0; 3]; 2];
        let err = evaluate_frame("frame-nan", &input(&pts, &flow, &[1, 1])).unwrap_err();
        let msg = err.to_string();
        assert!(
            msg.contains("frame-nan") && msg.contains("points") && msg.contains("index 1"),
            "{msg}"
        );
        let pts = [[1.0, 0.0, 0.0]; 2];
        let bad = [[0.0; 3], [f32::INFINITY, 0.0, 0.0]];
        let mut inp = input(&pts, &flow, &[1, 1]);
        inp.pred_flow = &bad;
        let msg = evaluate_frame("frame-inf", &inp).unwrap_err().to_string();
        assert!(msg.contains("frame-inf") && msg.contains("pred_flow"), "{msg}");
        let mut inp = input(&pts, &flow, &[1, 1]);
        inp.pred_transform = Some([f32::NAN; 16]);
        let msg = evaluate_frame("frame-t", &inp).unwrap_err().to_string();
        assert!(msg.contains("frame-t") && msg.contains("pred_transform"), "{msg}");
    }

    #[test]
    fn empty_frame_bad_mask_and_dt_are_errors() {
        let err = evaluate_frame("empty", &input(&[], &[], &[])).unwrap_err();
        assert!(matches!(err, EvalError::Empty { .. }) && err.to_string().contains("empty"));
        let pts = [[1.0, 0.0, 0.0]; 2];
        let flow = [[0.0; 3]; 2];
        let err = evaluate_frame("m", &input(&pts, &flow, &[1, 2])).unwrap_err();
        assert!(matches!(err, EvalError::NotBinary { index: 1, value: 2, .. }), "{err}");
        let mut inp = input(&pts, &flow, &[1, 0]);
        inp.dt = 0.0;
        assert!(matches!(evaluate_frame("d", &inp), Err(EvalError::BadDt { .. })));
    }

    #[test]
    fn filled_pose_excludes_ego_only() {
        let pts = [[10.0, 0.0, 0.0]; 2];
        let flow = [[0.5, 0.0, 0.0]; 2];
        let mask = [true, false];
        let mut t = IDENTITY;
        t[3] = 0.3;
        let mut inp = input(&pts, &flow, &[1, 0]);
        inp.pred_static = Some(&mask);
        inp.pred_transform = Some(t);
        let m = evaluate_frame("ok", &inp).unwrap();
        assert!((m.rte_m.unwrap() - 0.3).abs() < 1e-6);
        assert_eq!(m.seg_acc, Some(1.0));
        inp.ego_trusted = false;
        let m = evaluate_frame("filled", &inp).unwrap();
        assert_eq!((m.rte_m, m.rae_deg, m.ego_trusted), (None, None, false));
        assert!(m.epe < 1e-9 && m.seg_acc == Some(1.0));
        assert_eq!((m.epe_3way, m.n_bs), (None, None));
    }
}
