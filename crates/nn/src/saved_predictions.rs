//! Predictions another process saved, matched to a store's samples so that `cmflow eval
//! --predictions DIR` scores any method with cmflow's metrics:
//! - **cmflow**: `cmflow infer`'s `pairs/<f1>_<f2>.safetensors` ([`crate::infer::write_prediction`]),
//!   anywhere under `DIR` (one folder per clip, say), matched by the pair's frame ids;
//! - **official**: the official CMFlow/RaFlow `--save_res` JSON (SPEC §8): `<index>.json` per
//!   frame, anywhere under `DIR`, the index counting the split's pairs in store order; `pc1`
//!   (3 × N), `pred_f` (3 × N), `pred_m` (N, 1 = static), `pred_t` (4 × 4). Its `pc1` must be
//!   the sample's to [`POINT_TOLERANCE_M`], so a file cannot be scored against the wrong pair.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use cmflow_eval::Prediction;
use cmflow_samples::Sample;

/// How far an official file's `pc1` may lie from the sample's (m).
pub const POINT_TOLERANCE_M: f64 = 1e-4;

/// Which format `DIR` holds.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum SavedFormat {
    Cmflow,
    Official,
}

/// Why saved predictions could not be matched to the samples.
#[derive(Debug, thiserror::Error)]
pub enum SavedError {
    #[error("{path}: {message}")]
    File { path: PathBuf, message: String },
    #[error("sample {sample}: no saved prediction under {dir} ({expected})")]
    Missing {
        sample: String,
        dir: PathBuf,
        expected: String,
    },
    #[error("sample {sample}: {path}: {message}")]
    Mismatch {
        sample: String,
        path: PathBuf,
        message: String,
    },
}

fn file_error(path: &Path, message: impl Into<String>) -> SavedError {
    SavedError::File {
        path: path.to_owned(),
        message: message.into(),
    }
}

/// One prediction per sample, in the samples' order.
pub fn read_saved_predictions(
    dir: &Path,
    format: SavedFormat,
    samples: &[Sample],
) -> Result<Vec<Prediction>, SavedError> {
    match format {
        SavedFormat::Cmflow => cmflow_predictions(dir, samples),
        SavedFormat::Official => official_predictions(dir, samples),
    }
}

/// Every file under `dir` (recursively) whose name ends in `.ext`, keyed by its stem; a stem
/// found twice is an error naming both files.
fn files_by_stem(dir: &Path, ext: &str) -> Result<BTreeMap<String, PathBuf>, SavedError> {
    let mut out: BTreeMap<String, PathBuf> = BTreeMap::new();
    let mut folders = vec![dir.to_owned()];
    while let Some(folder) = folders.pop() {
        let entries = std::fs::read_dir(&folder).map_err(|e| file_error(&folder, e.to_string()))?;
        for entry in entries.flatten() {
            let path = entry.path();
            if path.is_dir() {
                folders.push(path);
            } else if path.extension().is_some_and(|e| e == ext)
                && let Some(stem) = path.file_stem().and_then(|s| s.to_str())
                && let Some(other) = out.insert(stem.to_owned(), path.clone())
            {
                return Err(file_error(&path, format!("the same pair as {}", other.display())));
            }
        }
    }
    Ok(out)
}

fn cmflow_predictions(dir: &Path, samples: &[Sample]) -> Result<Vec<Prediction>, SavedError> {
    let files = files_by_stem(dir, "safetensors")?;
    samples
        .iter()
        .map(|s| {
            let stem = format!(
                "{}_{}",
                cmflow_vod::frame_name(s.info.frame1),
                cmflow_vod::frame_name(s.info.frame2)
            );
            let path = files.get(&stem).ok_or_else(|| SavedError::Missing {
                sample: s.info.id.clone(),
                dir: dir.to_owned(),
                expected: format!("{stem}.safetensors"),
            })?;
            let p = crate::infer::read_prediction(path).map_err(|e| file_error(path, e.to_string()))?;
            if p.flow.len() != s.pc1.len() {
                return Err(SavedError::Mismatch {
                    sample: s.info.id.clone(),
                    path: path.clone(),
                    message: format!(
                        "{} flow vectors, the sample has {} points (was `infer` given the camera's --image-size?)",
                        p.flow.len(),
                        s.pc1.len()
                    ),
                });
            }
            Ok(Prediction {
                flow: p.flow,
                pred_static: Some(p.static_mask),
                transform: Some(p.radar2_from_radar1),
            })
        })
        .collect()
}

/// The keys of an official file cmflow reads.
#[derive(serde::Deserialize)]
struct OfficialFile {
    pc1: Vec<Vec<f64>>,
    pred_f: Vec<Vec<f64>>,
    pred_m: Vec<f64>,
    pred_t: Vec<Vec<f64>>,
}

fn official_predictions(dir: &Path, samples: &[Sample]) -> Result<Vec<Prediction>, SavedError> {
    let files = files_by_stem(dir, "json")?;
    let by_index: BTreeMap<usize, &PathBuf> = files
        .iter()
        .filter_map(|(stem, path)| Some((stem.parse().ok()?, path)))
        .collect();
    samples
        .iter()
        .enumerate()
        .map(|(index, s)| {
            let path = by_index.get(&index).ok_or_else(|| SavedError::Missing {
                sample: s.info.id.clone(),
                dir: dir.to_owned(),
                expected: format!("{index}.json (the split's pair {index} in store order)"),
            })?;
            let text = std::fs::read_to_string(path).map_err(|e| file_error(path, e.to_string()))?;
            let file: OfficialFile = serde_json::from_str(&text).map_err(|e| file_error(path, e.to_string()))?;
            official_prediction(&file, s).map_err(|message| SavedError::Mismatch {
                sample: s.info.id.clone(),
                path: (*path).clone(),
                message,
            })
        })
        .collect()
}

/// A channel-first `3 × n` array as `n` points.
fn points_3xn(rows: &[Vec<f64>], what: &str, n: usize) -> Result<Vec<[f64; 3]>, String> {
    if rows.len() != 3 || rows.iter().any(|r| r.len() != n) {
        let shape: Vec<usize> = rows.iter().map(Vec::len).collect();
        return Err(format!("{what} has rows of {shape:?} values, expected 3 rows of {n}"));
    }
    Ok((0..n).map(|i| [rows[0][i], rows[1][i], rows[2][i]]).collect())
}

fn official_prediction(file: &OfficialFile, s: &Sample) -> Result<Prediction, String> {
    let n = s.pc1.len();
    let pc1 = points_3xn(&file.pc1, "pc1", file.pc1.first().map_or(0, Vec::len))?;
    if pc1.len() != n {
        return Err(format!("pc1 has {} points, the sample {n}", pc1.len()));
    }
    for (i, (a, b)) in pc1.iter().zip(&s.pc1).enumerate() {
        let gap = (0..3).map(|k| (a[k] - f64::from(b[k])).abs()).fold(0.0, f64::max);
        if !a.iter().all(|v| v.is_finite()) || gap > POINT_TOLERANCE_M {
            return Err(format!(
                "pc1 point {i} is {a:?}, the sample's {:?} ({gap:.2e} m apart, more than {POINT_TOLERANCE_M} m): not this pair",
                &b[..3]
            ));
        }
    }
    let flow = points_3xn(&file.pred_f, "pred_f", n)?;
    if file.pred_m.len() != n {
        return Err(format!("pred_m has {} values, expected {n}", file.pred_m.len()));
    }
    if file.pred_t.len() != 4 || file.pred_t.iter().any(|r| r.len() != 4) {
        return Err("pred_t is not 4 × 4".into());
    }
    let mut transform = [0f32; 16];
    for (i, v) in file.pred_t.iter().flatten().enumerate() {
        transform[i] = *v as f32;
    }
    Ok(Prediction {
        flow: flow.iter().map(|f| [f[0] as f32, f[1] as f32, f[2] as f32]).collect(),
        pred_static: Some(file.pred_m.iter().map(|&m| m > 0.5).collect()),
        transform: Some(transform),
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use cmflow_samples::SampleInfo;

    fn sample(frame: u32) -> Sample {
        let info = SampleInfo::new("clip", frame, frame + 1, 0.1);
        let pc = vec![[1.0, 2.0, 3.0, 0.0, 0.0], [4.0, 5.0, 6.0, 0.0, 0.0]];
        Sample::new(
            info,
            pc.clone(),
            pc,
            [1., 0., 0., 0., 0., 1., 0., 0., 0., 0., 1., 0., 0., 0., 0., 1.],
        )
    }

    fn official(pc1_x: f64) -> String {
        serde_json::json!({
            "pc1": [[pc1_x, 4.0], [2.0, 5.0], [3.0, 6.0]],
            "pc2": [[1.0, 4.0], [2.0, 5.0], [3.0, 6.0]],
            "pred_f": [[0.1, 0.2], [0.0, 0.0], [0.0, -0.1]],
            "pred_m": [1.0, 0.0],
            "pred_t": [[1.0, 0.0, 0.0, -0.2], [0.0, 1.0, 0.0, 0.0], [0.0, 0.0, 1.0, 0.0], [0.0, 0.0, 0.0, 1.0]],
        })
        .to_string()
    }

    #[test]
    fn official_files_are_read_channel_first_and_matched_by_index_and_points() {
        let dir = tempfile::tempdir().unwrap();
        std::fs::create_dir_all(dir.path().join("delft_4")).unwrap();
        std::fs::write(dir.path().join("delft_4/0.json"), official(1.0)).unwrap();
        std::fs::write(dir.path().join("delft_4/1.json"), official(1.00005)).unwrap();
        let samples = [sample(0), sample(1)];
        let p = read_saved_predictions(dir.path(), SavedFormat::Official, &samples).unwrap();
        assert_eq!(p[0].flow, [[0.1, 0.0, 0.0], [0.2, 0.0, -0.1]]);
        assert_eq!(p[0].pred_static, Some(vec![true, false]));
        assert_eq!(p[0].transform.unwrap()[3], -0.2);
        // Another pair's points, a missing index, a bad shape: each names the sample.
        std::fs::write(dir.path().join("delft_4/1.json"), official(1.5)).unwrap();
        let err = read_saved_predictions(dir.path(), SavedFormat::Official, &samples)
            .unwrap_err()
            .to_string();
        assert!(err.contains("clip/00001") && err.contains("not this pair"), "{err}");
        std::fs::remove_file(dir.path().join("delft_4/1.json")).unwrap();
        let err = read_saved_predictions(dir.path(), SavedFormat::Official, &samples)
            .unwrap_err()
            .to_string();
        assert!(err.contains("1.json"), "{err}");
        std::fs::write(
            dir.path().join("1.json"),
            official(1.0).replace("\"pred_m\":[1.0,0.0]", "\"pred_m\":[1.0]"),
        )
        .unwrap();
        let err = read_saved_predictions(dir.path(), SavedFormat::Official, &samples)
            .unwrap_err()
            .to_string();
        assert!(err.contains("pred_m has 1 values"), "{err}");
    }

    #[test]
    fn cmflow_files_are_matched_by_frame_ids() {
        let dir = tempfile::tempdir().unwrap();
        let prediction = crate::infer::Prediction {
            flow: vec![[0.5, 0.0, 0.0]; 2],
            static_prob: None,
            static_mask: vec![true, true],
            radar2_from_radar1: [1., 0., 0., 0., 0., 1., 0., 0., 0., 0., 1., 0., 0., 0., 0., 1.],
            hidden: None,
        };
        crate::infer::write_prediction(&dir.path().join("00007_00008.safetensors"), &prediction).unwrap();
        let p = read_saved_predictions(dir.path(), SavedFormat::Cmflow, &[sample(7)]).unwrap();
        assert_eq!(
            (p[0].flow.clone(), p[0].pred_static.clone()),
            (prediction.flow, Some(vec![true, true]))
        );
        let err = read_saved_predictions(dir.path(), SavedFormat::Cmflow, &[sample(9)])
            .unwrap_err()
            .to_string();
        assert!(err.contains("00009_00010.safetensors"), "{err}");
    }
}
