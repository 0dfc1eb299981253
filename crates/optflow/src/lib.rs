//! Dense optical flow in pure Rust, for the camera cue of CMFlow's cross-modal supervision
//! (SPEC §1.7, §3.5), and the flow file formats around it.
//!
//! - [`estimate_flow`]: coarse-to-fine Dense Inverse Search with variational refinement
//!   (see the crate README for the method, parameters and measured speed and accuracy).
//! - [`read_flow_any`] / [`write_flow_any`]: Middlebury `.flo` and KITTI 16-bit `.png`.
//! - [`FlowSampling`]: reading the flow at a radar point's pixel, correctly or as the
//!   official code did (`compat = "official"`, SPEC §9 item 1).
//! - [`flow_metrics`]: AEPE, > 3 px outliers and KITTI's Fl.
//!
//! Flow is a [`cmflow_vod::FlowField`]: `data[(y·width + x)·2 + c]`, `c = 0` horizontal
//! (`du`), `c = 1` vertical (`dv`), such that `to(x + du, y + dv) ≈ from(x, y)`.

mod dis;
mod error;
mod estimate;
mod flow_files;
mod image;
mod kitti_png;
mod masked;
mod metrics;
mod params;
mod planes;
mod sampling;
pub mod test_patterns;
mod variational;

pub use cmflow_vod::FlowField;
pub use error::{FlowError, Result};
pub use estimate::{estimate_flow, estimate_flow_from_files};
pub use flow_files::{FlowFileFormat, read_flow_any, write_flow_any};
pub use image::{GrayF32, Pyramid, load_gray};
pub use kitti_png::{read_kitti_png, write_kitti_png};
pub use masked::MaskedFlow;
pub use metrics::{ImageFlowMetrics, border_mask, flow_metrics};
pub use params::{FlowParams, VariationalParams};
pub use sampling::{FlowSampling, sample_bilinear, sample_official};
