//! Flow files by extension: Middlebury `.flo` (via `cmflow-vod`) and KITTI 16-bit `.png`.

use std::path::Path;

use cmflow_vod::{FlowField, read_flo, write_flo};

use crate::error::{FlowError, Result};
use crate::kitti_png::{read_kitti_png, write_kitti_png};
use crate::masked::MaskedFlow;

/// The flow file formats this crate reads and writes.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum FlowFileFormat {
    /// Middlebury `.flo`: `f32` flow, no mask.
    Flo,
    /// KITTI 16-bit PNG: flow quantised to 1/64 px, with a validity channel.
    KittiPng,
}

impl FlowFileFormat {
    /// The format named by a path's extension (case-insensitive), or an error naming it.
    pub fn from_path(path: &Path) -> Result<Self> {
        let ext = path.extension().map(|e| e.to_string_lossy().to_ascii_lowercase());
        match ext.as_deref() {
            Some("flo") => Ok(Self::Flo),
            Some("png") => Ok(Self::KittiPng),
            _ => Err(FlowError::format(
                path,
                "unknown flow file type (expected .flo or .png)",
            )),
        }
    }
}

/// Reads a `.flo` or KITTI `.png` flow file, chosen by extension.
pub fn read_flow_any(path: &Path) -> Result<MaskedFlow> {
    match FlowFileFormat::from_path(path)? {
        FlowFileFormat::Flo => Ok(MaskedFlow::from_flow(read_flo(path)?)),
        FlowFileFormat::KittiPng => read_kitti_png(path),
    }
}

/// Writes a `.flo` or KITTI `.png` flow file (chosen by extension), atomically.
pub fn write_flow_any(path: &Path, flow: &FlowField) -> Result<()> {
    match FlowFileFormat::from_path(path)? {
        FlowFileFormat::Flo => Ok(write_flo(path, flow)?),
        FlowFileFormat::KittiPng => write_kitti_png(path, flow, None),
    }
}
