//! KITTI 2012/2015 optical-flow PNG files: 16-bit RGB, `R = u·64 + 2^15`,
//! `G = v·64 + 2^15`, `B = 1` where the flow is valid and `0` where it is not.

use std::io::Cursor;
use std::path::Path;

use cmflow_vod::{FlowField, write_atomic};
use image::{DynamicImage, ImageBuffer, ImageFormat, Rgb};

use crate::error::{FlowError, Result};
use crate::masked::MaskedFlow;

const OFFSET: f32 = 32768.0;
const SCALE: f32 = 64.0;

/// Reads a KITTI flow PNG. Invalid pixels (`B = 0`) get NaN flow and `valid = false`.
pub fn read_kitti_png(path: &Path) -> Result<MaskedFlow> {
    let decoded = crate::image::decode_image(path)?;
    let DynamicImage::ImageRgb16(rgb) = decoded else {
        return Err(FlowError::format(
            path,
            format!(
                "not a KITTI flow PNG: pixels are {:?}, expected 16-bit RGB",
                decoded.color()
            ),
        ));
    };
    let (width, height) = rgb.dimensions();
    let pixels = rgb.into_raw();
    let mut data = Vec::with_capacity(pixels.len() / 3 * 2);
    let mut valid = Vec::with_capacity(pixels.len() / 3);
    for px in pixels.chunks_exact(3) {
        let ok = px[2] > 0;
        valid.push(ok);
        if ok {
            data.push((px[0] as f32 - OFFSET) / SCALE);
            data.push((px[1] as f32 - OFFSET) / SCALE);
        } else {
            data.extend([f32::NAN, f32::NAN]);
        }
    }
    tracing::debug!(path = %path.display(), width, height, "read KITTI flow PNG");
    Ok(MaskedFlow {
        flow: FlowField { width, height, data },
        valid,
    })
}

/// Writes a KITTI flow PNG atomically. A pixel is written valid when `valid` (if given)
/// says so and its flow is finite. Flow is quantised to 1/64 px; a valid component outside
/// the format's range [−512, 512) is an error.
pub fn write_kitti_png(path: &Path, flow: &FlowField, valid: Option<&[bool]>) -> Result<()> {
    let n = flow.width as usize * flow.height as usize;
    if flow.data.len() != n * 2 {
        return Err(FlowError::format(
            path,
            "flow buffer size does not match width × height × 2",
        ));
    }
    if let Some(mask) = valid
        && mask.len() != n
    {
        return Err(FlowError::format(
            path,
            format!("validity mask has {} entries, expected {n}", mask.len()),
        ));
    }
    let mut raw = Vec::with_capacity(n * 3);
    for (i, uv) in flow.data.chunks_exact(2).enumerate() {
        let ok = valid.is_none_or(|m| m[i]) && uv[0].is_finite() && uv[1].is_finite();
        if !ok {
            raw.extend([OFFSET as u16, OFFSET as u16, 0]);
            continue;
        }
        let encode = |c: f32| -> Result<u16> {
            let q = (c * SCALE + OFFSET).round();
            if !(0.0..=65535.0).contains(&q) {
                return Err(FlowError::format(
                    path,
                    format!(
                        "flow {c} at pixel ({}, {}) is outside the KITTI PNG range",
                        i % flow.width as usize,
                        i / flow.width as usize
                    ),
                ));
            }
            Ok(q as u16)
        };
        let (r, g) = (encode(uv[0])?, encode(uv[1])?);
        raw.extend([r, g, 1]);
    }
    let buffer: ImageBuffer<Rgb<u16>, Vec<u16>> = ImageBuffer::from_raw(flow.width, flow.height, raw)
        .ok_or_else(|| FlowError::format(path, "flow size does not fit an image"))?;
    let mut bytes = Cursor::new(Vec::new());
    DynamicImage::ImageRgb16(buffer)
        .write_to(&mut bytes, ImageFormat::Png)
        .map_err(|source| FlowError::Image {
            path: path.to_owned(),
            source,
        })?;
    write_atomic(path, bytes.get_ref())?;
    Ok(())
}
