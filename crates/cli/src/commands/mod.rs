pub mod baseline;
pub mod bench;
pub mod demo;
pub mod eval;
pub mod export;
pub mod infer;
pub mod inspect;
pub mod optflow;
pub mod prepare;
pub mod radar_stats;
pub mod scoring;
pub mod simulate;
pub mod study;
pub mod track;
pub mod train;
pub mod viz;

use std::path::Path;

use anyhow::Context;
use serde::de::DeserializeOwned;

/// Reads a TOML config file into `T` (unknown keys are errors, missing keys take defaults).
pub fn read_config<T: DeserializeOwned>(path: &Path) -> anyhow::Result<T> {
    let text = std::fs::read_to_string(path).with_context(|| format!("cannot read config {}", path.display()))?;
    toml::from_str(&text).with_context(|| format!("invalid config {}", path.display()))
}

/// `--device` of `train` and `bench`: the CPU (burn-flex), or the GPU (burn's wgpu backend; needs
/// a build with `--features gpu`).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, clap::ValueEnum)]
pub enum DeviceArg {
    #[default]
    Cpu,
    Gpu,
}

impl From<DeviceArg> for cmflow_nn::train::DeviceChoice {
    fn from(arg: DeviceArg) -> Self {
        match arg {
            DeviceArg::Cpu => Self::Cpu,
            DeviceArg::Gpu => Self::Gpu,
        }
    }
}
