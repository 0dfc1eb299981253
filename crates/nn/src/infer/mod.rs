//! Inference on one full-resolution frame pair (any N, M ≥ 1, batch 1), eval-mode batch norm.

mod pair_file;
mod radar_only;
mod sequence;

use std::path::Path;

use burn::prelude::*;

use crate::batch::pair_input;
use crate::error::NnError;
pub use crate::model::PairPlace;
use crate::model::{ForwardOptions, ModelConfig, Network};
use crate::train::{TrainConfig, checkpoint};
pub use pair_file::{decode_prediction, encode_prediction, read_prediction, write_prediction};
pub use radar_only::{
    InferProgress, InferReport, LogLayout, RadarOnlyOptions, RadarRuntime, clip_frames, infer_clip, infer_frames,
    infer_two_clouds, radar_frame, tj4d_radar_frame,
};
pub use sequence::SequenceRunner;

/// One frame pair's prediction.
#[derive(Clone, Debug)]
pub struct Prediction {
    /// `[N, 3]` final flow
    pub flow: Vec<[f32; 3]>,
    /// `[N]` static probability (CMFlow, CMFlow(T))
    pub static_prob: Option<Vec<f32>>,
    /// `[N]` true = static (took the rigid flow)
    pub static_mask: Vec<bool>,
    /// Row-major 4×4 T̂ (frame-1 radar → frame-2 radar)
    pub radar2_from_radar1: [f32; 16],
    /// The next GRU state (CMFlow(T)); feed it to the next frame of the clip.
    pub hidden: Option<Tensor<2>>,
}

fn to_vec<const D: usize>(t: Tensor<D>) -> Result<Vec<f32>, NnError> {
    t.into_data()
        .try_to_vec::<f32>()
        .map_err(|e| NnError::Batch(format!("{e:?}")))
}

/// Runs `net` on one pair. `net` should be in validation mode (`net.valid()` or loaded with
/// [`load_run`]).
pub fn infer(
    net: &Network,
    cfg: &ModelConfig,
    pc1: &[[f32; 5]],
    pc2: &[[f32; 5]],
    dt: f32,
    hidden: Option<Tensor<2>>,
    device: &Device,
) -> Result<Prediction, NnError> {
    let x = pair_input(&[pc1], &[pc2], &[dt], &cfg.neighbor_spec(), device)?;
    let out = net.forward(
        cfg,
        &x,
        &ForwardOptions {
            hidden,
            ..Default::default()
        },
    );
    let flow = to_vec(out.flow)?;
    // Read as floats: backends store booleans differently (flex natively, wgpu as u32).
    let mask: Vec<bool> = to_vec(out.static_mask.float())?.into_iter().map(|v| v > 0.5).collect();
    let r = to_vec(out.rotation)?;
    let t = to_vec(out.translation)?;
    let mut m = [0.0f32; 16];
    for i in 0..3 {
        m[i * 4..i * 4 + 3].copy_from_slice(&r[i * 3..i * 3 + 3]);
        m[i * 4 + 3] = t[i];
    }
    m[15] = 1.0;
    Ok(Prediction {
        flow: flow.chunks_exact(3).map(|c| [c[0], c[1], c[2]]).collect(),
        static_prob: out.static_prob.map(to_vec).transpose()?,
        static_mask: mask,
        radar2_from_radar1: m,
        hidden: out.hidden,
    })
}

/// A trained run loaded for inference.
pub struct TrainedRun {
    /// In validation mode.
    pub net: Network,
    pub model: ModelConfig,
    /// The run's resolved training config (`config.json`).
    pub train: TrainConfig,
}

impl TrainedRun {
    /// A runner over frame pairs in recording order, with CMFlow(T)'s state restarted as in
    /// training (the run's `clip_len` and `compat`).
    pub fn sequence_runner(&self, device: &Device) -> SequenceRunner<'_> {
        SequenceRunner::new(&self.net, &self.model, self.train.clip_len, self.train.compat, device)
    }
}

/// Loads a training run's resolved config and checkpoint (`best.safetensors` by default) onto
/// `device`, in validation mode.
pub fn load_trained(run: &Path, checkpoint_file: Option<&Path>, device: &Device) -> Result<TrainedRun, NnError> {
    let cfg_path = run.join("config.json");
    let text = std::fs::read_to_string(&cfg_path).map_err(|source| NnError::Io {
        path: cfg_path.clone(),
        source,
    })?;
    let cfg = run_config(&cfg_path, &text)?;
    let mcfg = cfg.model_config();
    let mut net = mcfg.init(cfg.seed, device);
    let ck = checkpoint_file.map_or_else(|| run.join("best.safetensors"), Path::to_owned);
    checkpoint::load(&mut net, &ck).map_err(|e| match e {
        // Name the other side of a mismatch: what the run's config asks for.
        NnError::Checkpoint { path, message } => NnError::Checkpoint {
            path,
            message: format!(
                "{message} ({} asks for model {:?}, size {:?})",
                cfg_path.display(),
                cfg.model,
                cfg.size
            ),
        },
        other => other,
    })?;
    Ok(TrainedRun {
        net: net.valid(),
        model: mcfg,
        train: cfg,
    })
}

/// A run folder's `config.json`. Every field of [`TrainConfig`] has a default (so that config
/// files may name only what they change), so a JSON object without `model` and `size` is taken
/// for what it is: not a training run's config.
fn run_config(path: &Path, text: &str) -> Result<TrainConfig, NnError> {
    let bad = |message: String| NnError::Checkpoint {
        path: path.to_owned(),
        message,
    };
    let value: serde_json::Value = serde_json::from_str(text).map_err(|e| bad(format!("not JSON: {e}")))?;
    if let Some(key) = ["model", "size"].into_iter().find(|k| value.get(k).is_none()) {
        return Err(bad(format!(
            "not the config.json of a cmflow training run (no `{key}`)"
        )));
    }
    serde_json::from_value(value).map_err(|e| bad(format!("bad training config: {e}")))
}

/// [`load_trained`] without the training config.
pub fn load_run(
    run: &Path,
    checkpoint_file: Option<&Path>,
    device: &Device,
) -> Result<(Network, ModelConfig), NnError> {
    let r = load_trained(run, checkpoint_file, device)?;
    Ok((r.net, r.model))
}
