//! The prediction file `cmflow infer` writes per frame pair (`pairs/<frame1>_<frame2>.safetensors`):
//!
//! | key | dtype | shape | meaning |
//! | --- | --- | --- | --- |
//! | `flow` | f32 | `[N, 3]` | scene flow of each pc1 point, metres, frame-2 radar coordinates |
//! | `static_prob` | f32 | `[N]` | static probability (CMFlow, CMFlow(T) only) |
//! | `static_mask` | u8 | `[N]` | 1 = static (took the rigid flow) |
//! | `radar2_from_radar1` | f32 | `[4, 4]` | row-major ego transform, frame-1 → frame-2 radar |

use std::collections::BTreeMap;
use std::path::Path;

use safetensors::{Dtype, SafeTensors, tensor::TensorView};

use super::Prediction;
use crate::error::NnError;

fn le_bytes(values: impl IntoIterator<Item = f32>) -> Vec<u8> {
    values.into_iter().flat_map(f32::to_le_bytes).collect()
}

fn bad(path: &Path, message: impl Into<String>) -> NnError {
    NnError::Checkpoint {
        path: path.to_owned(),
        message: message.into(),
    }
}

/// Encodes one pair's prediction (the hidden state is not stored).
pub fn encode_prediction(p: &Prediction) -> Result<Vec<u8>, String> {
    let n = p.flow.len();
    let mut tensors: BTreeMap<&str, (Vec<u8>, Vec<usize>, Dtype)> = BTreeMap::new();
    tensors.insert(
        "flow",
        (le_bytes(p.flow.iter().flatten().copied()), vec![n, 3], Dtype::F32),
    );
    if let Some(prob) = &p.static_prob {
        tensors.insert(
            "static_prob",
            (le_bytes(prob.iter().copied()), vec![prob.len()], Dtype::F32),
        );
    }
    let mask = p.static_mask.iter().map(|&s| u8::from(s)).collect();
    tensors.insert("static_mask", (mask, vec![p.static_mask.len()], Dtype::U8));
    tensors.insert(
        "radar2_from_radar1",
        (le_bytes(p.radar2_from_radar1), vec![4, 4], Dtype::F32),
    );
    let views: Vec<(&str, TensorView)> = tensors
        .iter()
        .map(|(k, (bytes, shape, dtype))| Ok((*k, TensorView::new(*dtype, shape.clone(), bytes)?)))
        .collect::<Result<_, safetensors::SafeTensorError>>()
        .map_err(|e| e.to_string())?;
    safetensors::serialize(views, None).map_err(|e| e.to_string())
}

/// Writes one pair's prediction atomically (temporary file, then rename).
pub fn write_prediction(path: &Path, p: &Prediction) -> Result<(), NnError> {
    let bytes = encode_prediction(p).map_err(|m| bad(path, m))?;
    cmflow_vod::write_atomic(path, &bytes).map_err(|e| bad(path, e.to_string()))
}

/// Reads a prediction file written by [`write_prediction`]; every tensor's dtype and shape is
/// checked against the table above (`hidden` is always `None`).
pub fn read_prediction(path: &Path) -> Result<Prediction, NnError> {
    let bytes = std::fs::read(path).map_err(|source| NnError::Io {
        path: path.to_owned(),
        source,
    })?;
    decode_prediction(&bytes).map_err(|m| bad(path, m))
}

/// A tensor's shape and raw little-endian bytes.
type ShapedBytes = (Vec<usize>, Vec<u8>);

/// Decodes [`encode_prediction`]'s bytes.
pub fn decode_prediction(bytes: &[u8]) -> Result<Prediction, String> {
    let st = SafeTensors::deserialize(bytes).map_err(|e| format!("not a safetensors file: {e}"))?;
    let tensor = |name: &str, dtype: Dtype| -> Result<Option<ShapedBytes>, String> {
        match st.tensor(name) {
            Ok(v) if v.dtype() == dtype => Ok(Some((v.shape().to_vec(), v.data().to_vec()))),
            Ok(v) => Err(format!("{name} must be {dtype:?}, found {:?}", v.dtype())),
            Err(_) => Ok(None),
        }
    };
    let floats = |data: &[u8]| -> Vec<f32> {
        data.chunks_exact(4)
            .map(|b| f32::from_le_bytes([b[0], b[1], b[2], b[3]]))
            .collect()
    };
    let (shape, data) = tensor("flow", Dtype::F32)?.ok_or("no flow tensor")?;
    let [n, 3] = shape[..] else {
        return Err(format!("flow must be [N, 3], found {shape:?}"));
    };
    let flow: Vec<[f32; 3]> = floats(&data).chunks_exact(3).map(|c| [c[0], c[1], c[2]]).collect();
    let static_prob = match tensor("static_prob", Dtype::F32)? {
        Some((shape, data)) if shape == [n] => Some(floats(&data)),
        Some((shape, _)) => return Err(format!("static_prob must be [{n}], found {shape:?}")),
        None => None,
    };
    let (shape, mask) = tensor("static_mask", Dtype::U8)?.ok_or("no static_mask tensor")?;
    if shape != [n] {
        return Err(format!("static_mask must be [{n}], found {shape:?}"));
    }
    let (shape, data) = tensor("radar2_from_radar1", Dtype::F32)?.ok_or("no radar2_from_radar1 tensor")?;
    if shape != [4, 4] {
        return Err(format!("radar2_from_radar1 must be [4, 4], found {shape:?}"));
    }
    let mut transform = [0.0f32; 16];
    transform.copy_from_slice(&floats(&data));
    Ok(Prediction {
        flow,
        static_prob,
        static_mask: mask.iter().map(|&m| m != 0).collect(),
        radar2_from_radar1: transform,
        hidden: None,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn prediction(with_prob: bool) -> Prediction {
        let mut transform = [0.0f32; 16];
        for (i, t) in transform.iter_mut().enumerate() {
            *t = i as f32 * 0.25 - 1.0;
        }
        Prediction {
            flow: vec![[0.5, -1.25, 3.0], [1e-7, 0.0, -0.0], [f32::MAX, f32::MIN_POSITIVE, 2.0]],
            static_prob: with_prob.then(|| vec![0.0, 0.5, 1.0]),
            static_mask: vec![true, false, true],
            radar2_from_radar1: transform,
            hidden: None,
        }
    }

    fn same(a: &Prediction, b: &Prediction) -> bool {
        a.flow == b.flow
            && a.static_prob == b.static_prob
            && a.static_mask == b.static_mask
            && a.radar2_from_radar1 == b.radar2_from_radar1
    }

    #[test]
    fn prediction_files_round_trip() {
        let dir = tempfile::tempdir().unwrap();
        for with_prob in [true, false] {
            let p = prediction(with_prob);
            let path = dir.path().join(format!("p{with_prob}.safetensors"));
            write_prediction(&path, &p).unwrap();
            let back = read_prediction(&path).unwrap();
            assert!(same(&p, &back), "{back:?}");
        }
    }

    #[test]
    fn malformed_prediction_files_are_refused_by_name() {
        let p = prediction(true);
        let mut short = p.clone();
        short.static_mask.pop();
        let err = decode_prediction(&encode_prediction(&short).unwrap()).unwrap_err();
        assert!(err.contains("static_mask"), "{err}");
        let err = decode_prediction(b"not safetensors").unwrap_err();
        assert!(err.contains("not a safetensors file"), "{err}");
        let err = read_prediction(Path::new("/nonexistent/x.safetensors")).unwrap_err();
        assert!(err.to_string().contains("/nonexistent/x.safetensors"), "{err}");
    }
}
