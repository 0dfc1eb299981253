//! Middlebury `.flo` optical-flow files: `"PIEH"` magic (202021.25 as f32), width, height
//! (i32), then `width × height × 2` f32 `(du, dv)` row-major, little-endian.

use std::path::Path;

use crate::fsutil::{read_bytes, write_atomic};
use crate::{Result, VodError};

const MAGIC: f32 = 202021.25;

/// A dense flow field: `data[(y * width + x) * 2 + c]`, `c = 0` horizontal, `1` vertical.
#[derive(Clone, Debug, PartialEq)]
pub struct FlowField {
    pub width: u32,
    pub height: u32,
    pub data: Vec<f32>,
}

impl FlowField {
    /// Flow `(du, dv)` at an integer pixel.
    pub fn at(&self, x: u32, y: u32) -> (f32, f32) {
        let i = (y as usize * self.width as usize + x as usize) * 2;
        (self.data[i], self.data[i + 1])
    }
}

/// Reads a `.flo` file.
pub fn read_flo(path: &Path) -> Result<FlowField> {
    let bytes = read_bytes(path)?;
    if bytes.len() < 12 {
        return Err(VodError::format(path, "too short for a .flo header"));
    }
    let word = |i: usize| [bytes[i], bytes[i + 1], bytes[i + 2], bytes[i + 3]];
    if f32::from_le_bytes(word(0)) != MAGIC {
        return Err(VodError::format(path, "not a .flo file (bad magic number)"));
    }
    let (w, h) = (i32::from_le_bytes(word(4)), i32::from_le_bytes(word(8)));
    if w <= 0 || h <= 0 || w > 100_000 || h > 100_000 {
        return Err(VodError::format(path, format!("implausible .flo size {w}×{h}")));
    }
    let expected = 12 + w as usize * h as usize * 8;
    if bytes.len() != expected {
        return Err(VodError::format(
            path,
            format!("{} bytes, expected {expected} for {w}×{h}", bytes.len()),
        ));
    }
    let data = bytes[12..]
        .chunks_exact(4)
        .map(|b| f32::from_le_bytes([b[0], b[1], b[2], b[3]]))
        .collect();
    Ok(FlowField {
        width: w as u32,
        height: h as u32,
        data,
    })
}

/// Writes a `.flo` file atomically.
pub fn write_flo(path: &Path, flow: &FlowField) -> Result<()> {
    if flow.data.len() != flow.width as usize * flow.height as usize * 2 {
        return Err(VodError::format(
            path,
            "flow buffer size does not match width × height × 2",
        ));
    }
    let mut bytes = Vec::with_capacity(12 + flow.data.len() * 4);
    bytes.extend_from_slice(&MAGIC.to_le_bytes());
    bytes.extend_from_slice(&(flow.width as i32).to_le_bytes());
    bytes.extend_from_slice(&(flow.height as i32).to_le_bytes());
    for v in &flow.data {
        bytes.extend_from_slice(&v.to_le_bytes());
    }
    write_atomic(path, &bytes)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn round_trip_and_truncation() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("f.flo");
        let flow = FlowField {
            width: 3,
            height: 2,
            data: (0..12).map(|i| i as f32 * 0.5 - 2.0).collect(),
        };
        write_flo(&path, &flow).unwrap();
        let back = read_flo(&path).unwrap();
        assert_eq!(back, flow);
        assert_eq!(back.at(1, 1), (2.0, 2.5));
        let bytes = std::fs::read(&path).unwrap();
        std::fs::write(&path, &bytes[..bytes.len() - 4]).unwrap();
        assert!(read_flo(&path).unwrap_err().to_string().contains("expected"));
    }
}
