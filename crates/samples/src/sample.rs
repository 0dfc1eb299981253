//! One frame-pair sample and its safetensors encoding (keys documented in docs/sample-format.md).

use std::collections::HashMap;
use std::path::Path;

use safetensors::{Dtype, SafeTensors, tensor::TensorView};
use serde::{Deserialize, Serialize};

use cmflow_vod::FrameId;

/// Why a sample file cannot be read or written.
#[derive(Debug, thiserror::Error)]
pub enum SampleError {
    #[error("{path}: {message}")]
    Invalid { path: String, message: String },
    #[error(transparent)]
    Vod(#[from] cmflow_vod::VodError),
}

/// The position of a radar point stored as `x y z RCS v_r`.
pub fn point_xyz(p: &[f32; 5]) -> [f32; 3] {
    [p[0], p[1], p[2]]
}

/// The positions of a cloud of `x y z RCS v_r` points.
pub fn cloud_xyz(cloud: &[[f32; 5]]) -> Vec<[f32; 3]> {
    cloud.iter().map(point_xyz).collect()
}

/// Where one frame pair sits in its recording.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct PairPlace {
    pub clip: String,
    pub frame1: FrameId,
    pub frame2: FrameId,
}

impl PairPlace {
    pub fn new(clip: impl Into<String>, frame1: FrameId, frame2: FrameId) -> Self {
        Self {
            clip: clip.into(),
            frame1,
            frame2,
        }
    }

    /// True when `self` directly follows `previous`: the same clip, and its first frame is the
    /// previous pair's second (no frame skipped). The one definition of "continues the clip"
    /// that CMFlow(T)'s state, chained odometry and the pictures all use.
    pub fn continues(&self, previous: &PairPlace) -> bool {
        self.clip == previous.clip && self.frame1 == previous.frame2
    }
}

impl SampleInfo {
    /// The info of the pair `frame1 → frame2` of `clip`, id `<clip>/<frame1>_<frame2>`, poses
    /// as recorded (not filled).
    pub fn new(clip: &str, frame1: FrameId, frame2: FrameId, dt: f64) -> Self {
        Self {
            id: format!(
                "{clip}/{}_{}",
                cmflow_vod::frame_name(frame1),
                cmflow_vod::frame_name(frame2)
            ),
            clip: clip.to_owned(),
            frame1,
            frame2,
            dt,
            pose_filled: false,
        }
    }

    /// The sample's place in its recording.
    pub fn place(&self) -> PairPlace {
        PairPlace::new(&self.clip, self.frame1, self.frame2)
    }

    /// [`PairPlace::continues`] for two samples.
    pub fn continues(&self, previous: &SampleInfo) -> bool {
        self.place().continues(&previous.place())
    }
}

/// Identity and provenance of a sample; stored in the file's safetensors metadata under
/// the key `cmflow` (as JSON) and in the split manifest.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct SampleInfo {
    /// `<clip>/<frame1>_<frame2>`.
    pub id: String,
    pub clip: String,
    pub frame1: FrameId,
    pub frame2: FrameId,
    /// Frame interval, seconds (timestamps when the log has them, else the configured 0.1 s).
    pub dt: f64,
    /// True when either frame's pose was filled from a neighbour: its ego motion is not to be
    /// trusted for evaluation (SPEC §11, item 21).
    pub pose_filled: bool,
}

/// A frame-pair sample. Point features are `x y z RCS v_r` in each frame's own radar frame.
#[derive(Clone, Debug, PartialEq)]
pub struct Sample {
    pub info: SampleInfo,
    /// `[N, 5]`
    pub pc1: Vec<[f32; 5]>,
    /// `[M, 5]`
    pub pc2: Vec<[f32; 5]>,
    /// Row-major 4×4: maps frame-1 radar coordinates into frame 2 (the paper's T).
    pub radar2_from_radar1: [f32; 16],
    /// `[N, 3]` ground-truth flow (val/test): `pc1 + gt_flow` = position at frame 2, frame-2 coordinates.
    pub gt_flow: Option<Vec<[f32; 3]>>,
    /// `[N]` 1 = static, 0 = moving (val/test).
    pub gt_static: Option<Vec<u8>>,
    /// `[N]` 1 = inside an accepted LiDAR-track box (train, with tracks): the paper's S^fg.
    pub fg_mask: Option<Vec<u8>>,
    /// `[N, 3]` box flow of foreground points, 0 elsewhere (train, with tracks): F^fg.
    pub fg_flow: Option<Vec<[f32; 3]>>,
    /// `[N]` the track's confidence score for foreground points, 0 elsewhere.
    pub fg_score: Option<Vec<f32>>,
    /// `[N]` 1 = inside an annotated box (val/test, and train when annotations exist).
    pub gt_fg: Option<Vec<u8>>,
    /// `[N]` the class of the annotated box each point lies in, as
    /// `cmflow_supervision::FlowClass` values (0 background), for the bucketed EPE; with `gt_fg`.
    pub gt_class: Option<Vec<u8>>,
    /// `[N, 2]` pixel of each pc1 point in the frame-1 image (train, camera cue).
    pub radar_uv: Option<Vec<[f32; 2]>>,
    /// `[N, 2]` optical flow at that pixel, frame-1 image → frame-2 image (train, camera cue).
    pub opt_flow: Option<Vec<[f32; 2]>>,
    /// `[N]` 1 = the point projects into the image and its flow is finite.
    pub opt_valid: Option<Vec<u8>>,
}

fn f32_bytes(values: impl IntoIterator<Item = f32>) -> Vec<u8> {
    values.into_iter().flat_map(f32::to_le_bytes).collect()
}

impl Sample {
    /// A sample with the always-present fields; every optional key absent.
    pub fn new(info: SampleInfo, pc1: Vec<[f32; 5]>, pc2: Vec<[f32; 5]>, radar2_from_radar1: [f32; 16]) -> Self {
        Self {
            info,
            pc1,
            pc2,
            radar2_from_radar1,
            gt_flow: None,
            gt_static: None,
            fg_mask: None,
            fg_flow: None,
            fg_score: None,
            gt_fg: None,
            gt_class: None,
            radar_uv: None,
            opt_flow: None,
            opt_valid: None,
        }
    }

    /// Tensor names present in this sample, in file order.
    pub fn keys(&self) -> Vec<&'static str> {
        let mut keys = vec!["pc1", "pc2", "radar2_from_radar1"];
        let optional = [
            ("gt_flow", self.gt_flow.is_some()),
            ("gt_static", self.gt_static.is_some()),
            ("fg_mask", self.fg_mask.is_some()),
            ("fg_flow", self.fg_flow.is_some()),
            ("fg_score", self.fg_score.is_some()),
            ("gt_fg", self.gt_fg.is_some()),
            ("gt_class", self.gt_class.is_some()),
            ("radar_uv", self.radar_uv.is_some()),
            ("opt_flow", self.opt_flow.is_some()),
            ("opt_valid", self.opt_valid.is_some()),
        ];
        keys.extend(optional.iter().filter(|(_, present)| *present).map(|(k, _)| *k));
        keys
    }

    /// Number of moving points, when the sample has ground truth.
    pub fn moving_points(&self) -> Option<usize> {
        self.gt_static.as_ref().map(|s| s.iter().filter(|v| **v == 0).count())
    }

    /// Encodes as safetensors bytes.
    pub fn to_bytes(&self) -> Result<Vec<u8>, String> {
        let n = self.pc1.len();
        let mut tensors: Vec<(&str, Dtype, Vec<usize>, Vec<u8>)> = vec![
            (
                "pc1",
                Dtype::F32,
                vec![n, 5],
                f32_bytes(self.pc1.iter().flatten().copied()),
            ),
            (
                "pc2",
                Dtype::F32,
                vec![self.pc2.len(), 5],
                f32_bytes(self.pc2.iter().flatten().copied()),
            ),
            (
                "radar2_from_radar1",
                Dtype::F32,
                vec![4, 4],
                f32_bytes(self.radar2_from_radar1),
            ),
        ];
        if let Some(f) = &self.gt_flow {
            tensors.push((
                "gt_flow",
                Dtype::F32,
                vec![f.len(), 3],
                f32_bytes(f.iter().flatten().copied()),
            ));
        }
        if let Some(s) = &self.gt_static {
            tensors.push(("gt_static", Dtype::U8, vec![s.len()], s.clone()));
        }
        if let Some(m) = &self.fg_mask {
            tensors.push(("fg_mask", Dtype::U8, vec![m.len()], m.clone()));
        }
        if let Some(f) = &self.fg_flow {
            tensors.push((
                "fg_flow",
                Dtype::F32,
                vec![f.len(), 3],
                f32_bytes(f.iter().flatten().copied()),
            ));
        }
        if let Some(s) = &self.fg_score {
            tensors.push(("fg_score", Dtype::F32, vec![s.len()], f32_bytes(s.iter().copied())));
        }
        if let Some(m) = &self.gt_fg {
            tensors.push(("gt_fg", Dtype::U8, vec![m.len()], m.clone()));
        }
        if let Some(c) = &self.gt_class {
            tensors.push(("gt_class", Dtype::U8, vec![c.len()], c.clone()));
        }
        for (name, pairs) in [("radar_uv", &self.radar_uv), ("opt_flow", &self.opt_flow)] {
            if let Some(p) = pairs {
                tensors.push((
                    name,
                    Dtype::F32,
                    vec![p.len(), 2],
                    f32_bytes(p.iter().flatten().copied()),
                ));
            }
        }
        if let Some(m) = &self.opt_valid {
            tensors.push(("opt_valid", Dtype::U8, vec![m.len()], m.clone()));
        }
        for (name, _, shape, _) in &tensors {
            if !["pc2", "radar2_from_radar1"].contains(name) && shape[0] != n {
                return Err(format!("{name} has {} rows but pc1 has {n}", shape[0]));
            }
        }
        let views = tensors
            .iter()
            .map(|(name, dtype, shape, data)| TensorView::new(*dtype, shape.clone(), data).map(|v| (*name, v)))
            .collect::<Result<Vec<_>, _>>()
            .map_err(|e| e.to_string())?;
        let info = serde_json::to_string(&self.info).map_err(|e| e.to_string())?;
        let metadata = HashMap::from([("cmflow".to_owned(), info)]);
        safetensors::serialize(views, Some(metadata)).map_err(|e| e.to_string())
    }

    /// Writes the sample atomically.
    pub fn write(&self, path: &Path) -> Result<(), SampleError> {
        let bytes = self.to_bytes().map_err(|message| SampleError::Invalid {
            path: path.display().to_string(),
            message,
        })?;
        cmflow_vod::write_atomic(path, &bytes)?;
        Ok(())
    }

    /// Reads a sample file, checking every key's dtype and shape.
    pub fn read(path: &Path) -> Result<Self, SampleError> {
        let bytes = std::fs::read(path).map_err(|e| SampleError::Invalid {
            path: path.display().to_string(),
            message: e.to_string(),
        })?;
        Self::from_bytes(&bytes).map_err(|message| SampleError::Invalid {
            path: path.display().to_string(),
            message,
        })
    }

    /// Decodes safetensors bytes.
    pub fn from_bytes(bytes: &[u8]) -> Result<Self, String> {
        let (_, metadata) = SafeTensors::read_metadata(bytes).map_err(|e| format!("not a safetensors file: {e}"))?;
        let info_json = metadata
            .metadata()
            .as_ref()
            .and_then(|m| m.get("cmflow"))
            .ok_or("no `cmflow` metadata: not a cmflow sample")?;
        let info: SampleInfo = serde_json::from_str(info_json).map_err(|e| format!("bad sample metadata: {e}"))?;
        let st = SafeTensors::deserialize(bytes).map_err(|e| format!("not a safetensors file: {e}"))?;
        let pc1 = rows::<5>(&st, "pc1")?.ok_or("missing pc1")?;
        let n = pc1.len();
        let pc2 = rows::<5>(&st, "pc2")?.ok_or("missing pc2")?;
        let t = rows::<4>(&st, "radar2_from_radar1")?.ok_or("missing radar2_from_radar1")?;
        if t.len() != 4 {
            return Err("radar2_from_radar1 must be [4, 4]".into());
        }
        let mut radar2_from_radar1 = [0f32; 16];
        for (i, v) in t.iter().flatten().enumerate() {
            radar2_from_radar1[i] = *v;
        }
        let sample = Sample {
            info,
            pc1,
            pc2,
            radar2_from_radar1,
            gt_flow: rows::<3>(&st, "gt_flow")?,
            gt_static: bytes_1d(&st, "gt_static")?,
            fg_mask: bytes_1d(&st, "fg_mask")?,
            fg_flow: rows::<3>(&st, "fg_flow")?,
            fg_score: rows::<1>(&st, "fg_score")?.map(|v| v.into_iter().map(|[x]| x).collect()),
            gt_fg: bytes_1d(&st, "gt_fg")?,
            gt_class: bytes_1d(&st, "gt_class")?,
            radar_uv: rows::<2>(&st, "radar_uv")?,
            opt_flow: rows::<2>(&st, "opt_flow")?,
            opt_valid: bytes_1d(&st, "opt_valid")?,
        };
        let per_point = [
            ("gt_flow", sample.gt_flow.as_ref().map(Vec::len)),
            ("gt_static", sample.gt_static.as_ref().map(Vec::len)),
            ("fg_mask", sample.fg_mask.as_ref().map(Vec::len)),
            ("fg_flow", sample.fg_flow.as_ref().map(Vec::len)),
            ("fg_score", sample.fg_score.as_ref().map(Vec::len)),
            ("gt_fg", sample.gt_fg.as_ref().map(Vec::len)),
            ("gt_class", sample.gt_class.as_ref().map(Vec::len)),
            ("radar_uv", sample.radar_uv.as_ref().map(Vec::len)),
            ("opt_flow", sample.opt_flow.as_ref().map(Vec::len)),
            ("opt_valid", sample.opt_valid.as_ref().map(Vec::len)),
        ];
        for (name, len) in per_point {
            if let Some(len) = len.filter(|len| *len != n) {
                return Err(format!("{name} has {len} rows but pc1 has {n}"));
            }
        }
        Ok(sample)
    }
}

/// Reads an f32 tensor of shape `[rows, W]` (or `[rows]` for `W = 1`).
fn rows<const W: usize>(st: &SafeTensors, name: &str) -> Result<Option<Vec<[f32; W]>>, String> {
    let view = match st.tensor(name) {
        Ok(v) => v,
        Err(_) => return Ok(None),
    };
    let shape = view.shape();
    let shape_ok = match shape {
        [_, w] => *w == W,
        [_] => W == 1,
        _ => false,
    };
    if view.dtype() != Dtype::F32 || !shape_ok {
        return Err(format!(
            "{name} must be f32 [N, {W}], found {:?} {shape:?}",
            view.dtype()
        ));
    }
    let values: Vec<f32> = view
        .data()
        .chunks_exact(4)
        .map(|b| f32::from_le_bytes([b[0], b[1], b[2], b[3]]))
        .collect();
    Ok(Some(
        values
            .chunks_exact(W)
            .map(|c| {
                let mut row = [0f32; W];
                row.copy_from_slice(c);
                row
            })
            .collect(),
    ))
}

fn bytes_1d(st: &SafeTensors, name: &str) -> Result<Option<Vec<u8>>, String> {
    let view = match st.tensor(name) {
        Ok(v) => v,
        Err(_) => return Ok(None),
    };
    if view.dtype() != Dtype::U8 || view.shape().len() != 1 {
        return Err(format!(
            "{name} must be u8 [N], found {:?} {:?}",
            view.dtype(),
            view.shape()
        ));
    }
    Ok(Some(view.data().to_vec()))
}

#[cfg(test)]
mod tests {
    use super::*;

    pub(crate) fn sample(n: usize) -> Sample {
        Sample {
            info: SampleInfo {
                id: "c/00001_00002".into(),
                clip: "c".into(),
                frame1: 1,
                frame2: 2,
                dt: 0.1,
                pose_filled: false,
            },
            pc1: (0..n).map(|i| [i as f32, 1.0, 2.0, 3.0, -4.5]).collect(),
            pc2: vec![[9.0, 8.0, 7.0, 6.0, 5.0]; 3],
            radar2_from_radar1: [
                1.0, 0.0, 0.0, 0.5, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 1.0,
            ],
            gt_flow: Some(vec![[0.1, 0.2, 0.3]; n]),
            gt_static: Some((0..n).map(|i| (i % 2) as u8).collect()),
            fg_mask: None,
            fg_flow: None,
            fg_score: None,
            gt_fg: Some(vec![0; n]),
            gt_class: None,
            radar_uv: Some(vec![[3.5, 4.0]; n]),
            opt_flow: Some(vec![[-1.0, 0.25]; n]),
            opt_valid: Some(vec![1; n]),
        }
    }

    /// The store's file format, byte for byte: a change to the encoding (key order, metadata,
    /// dtypes) fails here before it silently invalidates users' stores. After an intended
    /// change, regenerate with `CMFLOW_BLESS=1 cargo test --workspace golden` and bump the store
    /// format version.
    #[test]
    fn golden_sample_file_bytes() {
        let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/golden/sample.safetensors");
        let bytes = sample(5).to_bytes().unwrap();
        if std::env::var_os("CMFLOW_BLESS").is_some() {
            std::fs::write(&path, &bytes).unwrap();
        }
        let golden = std::fs::read(&path).unwrap();
        assert!(
            bytes == golden,
            "{} differs from the encoding ({} vs {} bytes)",
            path.display(),
            bytes.len(),
            golden.len()
        );
        assert_eq!(Sample::from_bytes(&golden).unwrap(), sample(5));
    }

    #[test]
    fn round_trip_is_exact_and_deterministic() {
        let s = sample(7);
        let bytes = s.to_bytes().unwrap();
        assert_eq!(Sample::from_bytes(&bytes).unwrap(), s);
        assert_eq!(s.to_bytes().unwrap(), bytes);
        assert_eq!(s.moving_points(), Some(4));
        assert_eq!(
            s.keys(),
            [
                "pc1",
                "pc2",
                "radar2_from_radar1",
                "gt_flow",
                "gt_static",
                "gt_fg",
                "radar_uv",
                "opt_flow",
                "opt_valid"
            ]
        );
    }

    #[test]
    fn inconsistent_shapes_are_rejected() {
        let mut s = sample(4);
        s.gt_static = Some(vec![1; 3]);
        assert!(s.to_bytes().unwrap_err().contains("gt_static"));
        assert!(Sample::from_bytes(b"garbage").is_err());
    }
}
