//! Pictures for cmflow, written as PNG: a bird's-eye-view (BEV) scatter of points with
//! per-point colours and optional arrows, the Middlebury optical-flow colour wheel, and
//! points drawn over a camera image, and line plots (loss curves, trajectories); with the
//! `rerun` feature, the same scenes as a rerun recording.
//!
//! Drawing is done on a plain RGB [`Canvas`] with a few primitives (pixels, lines, discs),
//! which keeps this crate free of font and plotting dependencies. Every PNG is written
//! atomically (temporary file, then rename).

mod bev;
mod canvas;
mod colors;
mod flow_wheel;
mod overlay;
mod pair_picture;
mod plot;
#[cfg(feature = "rerun")]
mod recording;

pub use bev::{Arrow, BevPoint, BevView, bev_scatter};
pub use canvas::{Canvas, hstack};
pub use colors::{Color, heat_color, palette};
pub use flow_wheel::{flow_color, flow_to_rgb};
pub use overlay::{ImagePoint, overlay_points};
pub use pair_picture::{CameraView, LEGEND, PairScene, SceneLook, pair_picture, write_pair_picture};
pub use plot::{Bar, ClipRuns, PlotSpec, Series, bar_chart, line_plot, trajectory_pictures, trajectory_plot};
#[cfg(feature = "rerun")]
pub use recording::{CameraScene, RadarScene, Recording};

use std::path::{Path, PathBuf};

/// Why a picture could not be made or written.
#[derive(Debug, thiserror::Error)]
pub enum VizError {
    #[error("{path}: PNG encoding failed: {message}")]
    Encode { path: PathBuf, message: String },
    #[error("{path}: cannot decode the image: {message}")]
    Decode { path: PathBuf, message: String },
    #[error(transparent)]
    Write(#[from] cmflow_vod::VodError),
    #[error("{path}: rerun recording: {message}")]
    Recording { path: PathBuf, message: String },
    #[error("image buffer has {got} bytes, expected {width}×{height}×3 = {expected}")]
    BufferSize {
        width: u32,
        height: u32,
        got: usize,
        expected: usize,
    },
}

/// Checks that an RGB buffer holds `width × height × 3` bytes.
pub(crate) fn check_rgb_len(width: u32, height: u32, rgb: &[u8]) -> Result<(), VizError> {
    let expected = width as usize * height as usize * 3;
    if rgb.len() != expected {
        return Err(VizError::BufferSize {
            width,
            height,
            got: rgb.len(),
            expected,
        });
    }
    Ok(())
}

/// Encodes an RGB buffer (`width × height × 3`, row-major) as PNG and writes it atomically.
pub fn write_png(path: &Path, width: u32, height: u32, rgb: &[u8]) -> Result<(), VizError> {
    check_rgb_len(width, height, rgb)?;
    let mut bytes = Vec::new();
    let encoder = image::codecs::png::PngEncoder::new(&mut bytes);
    image::ImageEncoder::write_image(encoder, rgb, width, height, image::ExtendedColorType::Rgb8).map_err(|e| {
        VizError::Encode {
            path: path.to_owned(),
            message: e.to_string(),
        }
    })?;
    cmflow_vod::write_atomic(path, &bytes)?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn png_round_trips_and_rejects_bad_buffers() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("a.png");
        let rgb: Vec<u8> = (0..4 * 3 * 3).map(|i| (i * 7) as u8).collect();
        write_png(&path, 4, 3, &rgb).unwrap();
        let back = image::open(&path).unwrap().to_rgb8();
        assert_eq!(back.dimensions(), (4, 3));
        assert_eq!(back.into_raw(), rgb);
        assert!(matches!(write_png(&path, 5, 3, &rgb), Err(VizError::BufferSize { .. })));
    }
}
