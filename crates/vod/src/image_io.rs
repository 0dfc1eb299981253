//! Camera images: size from the header, and JPEG writing for the simulator.

use std::path::Path;

use crate::{Result, VodError, write_atomic};

/// Width and height of an image, read from its header only.
pub fn image_size(path: &Path) -> Result<(u32, u32)> {
    let reader = image::ImageReader::open(path).map_err(|e| VodError::io(path, e))?;
    let reader = reader.with_guessed_format().map_err(|e| VodError::io(path, e))?;
    reader
        .into_dimensions()
        .map_err(|e| VodError::format(path, format!("cannot read image size: {e}")))
}

/// Writes an RGB image (`width × height × 3` bytes, row-major) as a JPEG of the given quality.
/// Writes an RGB image as PNG (TJ4DRadSet's `image_2`), atomically.
pub fn write_png(path: &Path, width: u32, height: u32, rgb: &[u8]) -> Result<()> {
    if rgb.len() != width as usize * height as usize * 3 {
        return Err(VodError::format(
            path,
            format!("image buffer has {} bytes, expected {width}×{height}×3", rgb.len()),
        ));
    }
    let mut bytes = Vec::new();
    image::ImageEncoder::write_image(
        image::codecs::png::PngEncoder::new(&mut bytes),
        rgb,
        width,
        height,
        image::ExtendedColorType::Rgb8,
    )
    .map_err(|e| VodError::format(path, format!("PNG encoding failed: {e}")))?;
    write_atomic(path, &bytes)
}

pub fn write_jpeg(path: &Path, width: u32, height: u32, rgb: &[u8], quality: u8) -> Result<()> {
    if rgb.len() != width as usize * height as usize * 3 {
        return Err(VodError::format(
            path,
            format!("image buffer has {} bytes, expected {width}×{height}×3", rgb.len()),
        ));
    }
    let mut bytes = Vec::new();
    image::codecs::jpeg::JpegEncoder::new_with_quality(&mut bytes, quality)
        .encode(rgb, width, height, image::ExtendedColorType::Rgb8)
        .map_err(|e| VodError::format(path, format!("JPEG encoding failed: {e}")))?;
    write_atomic(path, &bytes)
}
