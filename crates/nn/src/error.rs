//! Errors of the nn crate.

use std::path::PathBuf;

#[derive(Debug, thiserror::Error)]
pub enum NnError {
    #[error("bad batch: {0}")]
    Batch(String),
    #[error("the store lacks `{field}`, which supervision `{supervision}` needs (sample {sample})")]
    MissingLabel {
        field: &'static str,
        supervision: String,
        sample: String,
    },
    #[error("bad configuration: {0}")]
    Config(String),
    #[error("sample store: {0}")]
    Samples(#[from] cmflow_samples::SampleError),
    #[error("{path}: {source}")]
    Io { path: PathBuf, source: std::io::Error },
    #[error("{path}: {message}")]
    Checkpoint { path: PathBuf, message: String },
    #[error("json: {0}")]
    Json(#[from] serde_json::Error),
    #[error("training diverged: non-finite loss at epoch {epoch}, step {step} ({loss}); try a lower learning rate")]
    Diverged { epoch: usize, step: usize, loss: String },
    #[error("cannot resume: {0}")]
    Resume(String),
    #[error("split {0} has no samples")]
    EmptySplit(String),
    #[error("no GPU device: {0}")]
    Device(String),
    #[error("{path}: {message}")]
    Input { path: PathBuf, message: String },
    #[error("inference on frames {pair}: {source}")]
    Pair { pair: String, source: Box<NnError> },
    #[error(transparent)]
    Vod(#[from] cmflow_vod::VodError),
    #[error(transparent)]
    Eval(#[from] cmflow_eval::EvalError),
}
