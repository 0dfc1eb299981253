//! cmflow-nn: the CMFlow, CMFlow(T) and RaFlow networks (SPEC §2), their losses (§3), training
//! (§4) and inference, on burn 0.22 (flex CPU backend; `gpu` feature: wgpu).

pub mod batch;
pub mod error;
pub mod infer;
pub mod loss;
pub mod metrics;
pub mod model;
pub mod neighbors;
pub mod train;

pub use model::{ForwardOptions, ModelConfig, ModelKind, Network, Output, PairInput, SizePreset};
