//! Long-term odometry per clip (SPEC §5): a method's predicted ego motions chained along each
//! unbroken run of pairs of a split, against the recorded ones, and their table.

use cmflow_samples::Sample;

use crate::EvalError;
use crate::odometry::{TrajectoryMetrics, chain, compare_trajectories};
use crate::prediction::Prediction;

/// One clip's chained odometry: predicted and recorded poses in the first radar frame.
#[derive(Clone, Debug, PartialEq)]
pub struct ClipTrajectory {
    pub clip: String,
    pub metrics: TrajectoryMetrics,
    pub predicted: Vec<[f64; 16]>,
    pub recorded: Vec<[f64; 16]>,
}

/// The chained trajectories of `samples` (in store order) under `predictions` (one per
/// sample). A clip whose pairs do not continue one another (`SampleInfo::continues`) is split
/// there; a run whose method predicts no transform is skipped.
pub fn clip_trajectories(samples: &[Sample], predictions: &[Prediction]) -> Result<Vec<ClipTrajectory>, EvalError> {
    let mut out = Vec::new();
    let mut start = 0;
    for i in 1..=samples.len().min(predictions.len()) {
        let breaks = i == samples.len() || !samples[i].info.continues(&samples[i - 1].info);
        if !breaks {
            continue;
        }
        let range = start..i;
        start = i;
        let Some(pred) = range
            .clone()
            .map(|k| predictions[k].transform)
            .collect::<Option<Vec<[f32; 16]>>>()
        else {
            continue;
        };
        let gt: Vec<[f32; 16]> = range.clone().map(|k| samples[k].radar2_from_radar1).collect();
        let (pred, gt) = (chain(&pred)?, chain(&gt)?);
        out.push(ClipTrajectory {
            clip: samples[range.start].info.clip.clone(),
            metrics: compare_trajectories(&pred, &gt)?,
            predicted: pred,
            recorded: gt,
        });
    }
    Ok(out)
}

/// A Markdown table, one line per trajectory: frames, path length, ATE, final error, drift.
pub fn trajectory_table(trajectories: &[ClipTrajectory]) -> String {
    let mut s = String::from("| clip | frames | path [m] | ATE [m] | final error [m] | drift [%/100 m] |\n");
    s.push_str("| --- | --- | --- | --- | --- | --- |\n");
    for ClipTrajectory { clip, metrics: m, .. } in trajectories {
        s.push_str(&format!(
            "| {clip} | {} | {:.1} | {:.3} | {:.3} | {} |\n",
            m.frames,
            m.path_length_m,
            m.ate_rmse_m,
            m.final_error_m,
            m.drift_percent_per_100m.map_or("–".into(), |d| format!("{d:.2}"))
        ));
    }
    s
}

#[cfg(test)]
mod tests {
    use super::*;
    use cmflow_samples::SampleInfo;

    fn forward(x: f32) -> [f32; 16] {
        let mut t = [0.0f32; 16];
        (t[0], t[5], t[10], t[15], t[3]) = (1.0, 1.0, 1.0, 1.0, x);
        t
    }

    fn sample(clip: &str, frame1: u32) -> Sample {
        let info = SampleInfo::new(clip, frame1, frame1 + 1, 0.1);
        Sample::new(info, vec![[1.0; 5]], vec![[1.0; 5]], forward(1.0))
    }

    #[test]
    fn trajectories_break_at_clips_and_gaps() {
        // Clip a: 0→1, 1→2, then a gap (4→5, 5→6); clip b: 0→1.
        let samples = [
            sample("a", 0),
            sample("a", 1),
            sample("a", 4),
            sample("a", 5),
            sample("b", 0),
        ];
        let predictions: Vec<Prediction> = (0..samples.len())
            .map(|_| Prediction {
                flow: vec![[0.0; 3]],
                pred_static: None,
                transform: Some(forward(0.9)),
            })
            .collect();
        let t = clip_trajectories(&samples, &predictions).unwrap();
        let runs: Vec<(&str, usize)> = t.iter().map(|c| (c.clip.as_str(), c.predicted.len())).collect();
        // chain() returns the poses including the start.
        assert_eq!(runs, [("a", 3), ("a", 3), ("b", 2)]);
        assert!((t[0].metrics.final_error_m - 0.2).abs() < 1e-5, "{:?}", t[0].metrics);
        let table = trajectory_table(&t);
        assert_eq!(table.lines().count(), 2 + 3, "{table}");
        // Without transforms (a flow-only method) there is no trajectory.
        let flow_only: Vec<Prediction> = predictions
            .iter()
            .map(|p| Prediction {
                transform: None,
                ..p.clone()
            })
            .collect();
        assert!(clip_trajectories(&samples, &flow_only).unwrap().is_empty());
    }
}
