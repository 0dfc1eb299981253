//! Grayscale `f32` images: loading from JPEG/PNG, clamped bilinear lookup, derivatives, and
//! the image pyramid used by the coarse-to-fine estimator.
//!
//! Intensities are on the 0–255 scale whatever the file's bit depth, so that the absolute
//! thresholds of the method (the densification weight `1 / max(1, |residual|)`, the robust
//! penalties' ε) mean the same for every input.

use std::path::Path;

use rayon::prelude::*;

use crate::error::{FlowError, Result};

/// A single-channel `f32` image, row-major: `data[y * width + x]`.
#[derive(Clone, Debug, PartialEq)]
pub struct GrayF32 {
    width: usize,
    height: usize,
    data: Vec<f32>,
}

impl GrayF32 {
    /// Wraps a buffer; fails when its length is not `width × height` or a side is zero.
    pub fn new(width: usize, height: usize, data: Vec<f32>) -> Result<Self> {
        if width == 0 || height == 0 {
            return Err(FlowError::InvalidInput(format!(
                "image of size {width}×{height} is empty"
            )));
        }
        if data.len() != width * height {
            return Err(FlowError::InvalidInput(format!(
                "image buffer holds {} values, expected {width}×{height}",
                data.len()
            )));
        }
        Ok(Self { width, height, data })
    }

    /// Builds an image by evaluating `f(x, y)` at every pixel (in parallel over rows).
    pub fn from_fn(width: usize, height: usize, f: impl Fn(usize, usize) -> f32 + Sync) -> Result<Self> {
        let mut data = vec![0.0; width * height];
        data.par_chunks_mut(width.max(1)).enumerate().for_each(|(y, row)| {
            for (x, out) in row.iter_mut().enumerate() {
                *out = f(x, y);
            }
        });
        Self::new(width, height, data)
    }

    /// An all-zero image; only for internal buffers of known non-zero size.
    pub(crate) fn zeros(width: usize, height: usize) -> Self {
        Self {
            width,
            height,
            data: vec![0.0; width * height],
        }
    }

    pub fn width(&self) -> usize {
        self.width
    }

    pub fn height(&self) -> usize {
        self.height
    }

    pub fn data(&self) -> &[f32] {
        &self.data
    }

    pub(crate) fn data_mut(&mut self) -> &mut [f32] {
        &mut self.data
    }

    pub fn into_data(self) -> Vec<f32> {
        self.data
    }

    /// The value at an integer pixel. Panics outside the image, like slice indexing.
    #[inline]
    pub fn get(&self, x: usize, y: usize) -> f32 {
        self.data[y * self.width + x]
    }

    /// Bilinear lookup with coordinates clamped to the image (border pixels replicated), so
    /// a lookup never fails; callers that must know about leaving the image check bounds.
    #[inline]
    pub fn sample_clamped(&self, x: f32, y: f32) -> f32 {
        let max_x = (self.width - 1) as f32;
        let max_y = (self.height - 1) as f32;
        let x = x.clamp(0.0, max_x);
        let y = y.clamp(0.0, max_y);
        let x0 = x.floor();
        let y0 = y.floor();
        let fx = x - x0;
        let fy = y - y0;
        let x0 = x0 as usize;
        let y0 = y0 as usize;
        let x1 = (x0 + 1).min(self.width - 1);
        let y1 = (y0 + 1).min(self.height - 1);
        let row0 = &self.data[y0 * self.width..(y0 + 1) * self.width];
        let row1 = &self.data[y1 * self.width..(y1 + 1) * self.width];
        let top = row0[x0] + fx * (row0[x1] - row0[x0]);
        let bottom = row1[x0] + fx * (row1[x1] - row1[x0]);
        top + fy * (bottom - top)
    }

    /// The four pixels and weights of a clamped bilinear lookup at `(x, y)`, to read several
    /// images of this size at the same point for the price of one address computation.
    #[inline]
    pub(crate) fn bilinear_tap(&self, x: f32, y: f32) -> BilinearTap {
        let x = x.clamp(0.0, (self.width - 1) as f32);
        let y = y.clamp(0.0, (self.height - 1) as f32);
        let (x0, y0) = (x.floor(), y.floor());
        let (fx, fy) = (x - x0, y - y0);
        let (x0, y0) = (x0 as usize, y0 as usize);
        let dx = usize::from(x0 + 1 < self.width);
        let dy = if y0 + 1 < self.height { self.width } else { 0 };
        BilinearTap {
            index: y0 * self.width + x0,
            dx,
            dy,
            fx,
            fy,
        }
    }

    /// Half-size image by 2×2 box averaging (area resampling). Pixel `(x, y)` of the result
    /// covers pixels `2x..2x+2` of the source, so its centre lies at `2x + 0.5`: the
    /// coordinate convention the flow upsampling between levels relies on.
    pub fn downsample_2x(&self) -> Self {
        let w = (self.width / 2).max(1);
        let h = (self.height / 2).max(1);
        let src_w = self.width;
        let last_x = self.width - 1;
        let last_y = self.height - 1;
        let mut data = vec![0.0; w * h];
        data.par_chunks_mut(w).enumerate().for_each(|(y, row)| {
            let r0 = &self.data[(2 * y).min(last_y) * src_w..][..src_w];
            let r1 = &self.data[(2 * y + 1).min(last_y) * src_w..][..src_w];
            for (x, out) in row.iter_mut().enumerate() {
                let (a, b) = ((2 * x).min(last_x), (2 * x + 1).min(last_x));
                *out = 0.25 * (r0[a] + r0[b] + r1[a] + r1[b]);
            }
        });
        Self {
            width: w,
            height: h,
            data,
        }
    }
}

/// A precomputed bilinear lookup (see [`GrayF32::bilinear_tap`]).
#[derive(Clone, Copy, Debug)]
pub(crate) struct BilinearTap {
    index: usize,
    dx: usize,
    dy: usize,
    fx: f32,
    fy: f32,
}

impl BilinearTap {
    /// The interpolated value of `img`, which must have the size the tap was made for.
    #[inline]
    pub fn read(&self, img: &GrayF32) -> f32 {
        let d = &img.data;
        let (a, b) = (d[self.index], d[self.index + self.dx]);
        let (c, e) = (d[self.index + self.dy], d[self.index + self.dy + self.dx]);
        let top = a + self.fx * (b - a);
        let bottom = c + self.fx * (e - c);
        top + self.fy * (bottom - top)
    }
}

/// Decodes an image file of any format the `image` crate reads here, errors naming the file.
pub(crate) fn decode_image(path: &Path) -> Result<image::DynamicImage> {
    let image_error = |source| FlowError::Image {
        path: path.to_owned(),
        source,
    };
    image::ImageReader::open(path)
        .map_err(|e| image_error(image::ImageError::IoError(e)))?
        .with_guessed_format()
        .map_err(|e| image_error(image::ImageError::IoError(e)))?
        .decode()
        .map_err(image_error)
}

/// Loads an image file (any format the `image` crate decodes here: PNG, JPEG) as grayscale
/// on the 0–255 scale (16-bit files keep their precision).
pub fn load_gray(path: &Path) -> Result<GrayF32> {
    let decoded = decode_image(path)?;
    let luma = decoded.to_luma32f();
    let (w, h) = (luma.width() as usize, luma.height() as usize);
    let data: Vec<f32> = luma.into_raw().into_iter().map(|v| v * 255.0).collect();
    tracing::debug!(path = %path.display(), w, h, "loaded grayscale image");
    GrayF32::new(w, h, data).map_err(|e| FlowError::format(path, e.to_string()))
}

/// Horizontal and vertical derivatives by the Sobel operator divided by 8, i.e. a central
/// difference smoothed across the other axis: the unit is intensity per pixel, so the
/// gradients can be used directly in a first-order Taylor expansion.
pub fn sobel_gradients(img: &GrayF32) -> (GrayF32, GrayF32) {
    let (w, h) = (img.width, img.height);
    let mut gx = GrayF32::zeros(w, h);
    let mut gy = GrayF32::zeros(w, h);
    gx.data
        .par_chunks_mut(w)
        .zip(gy.data.par_chunks_mut(w))
        .enumerate()
        .for_each(|(y, (row_x, row_y))| {
            let up = &img.data[y.saturating_sub(1) * w..][..w];
            let mid = &img.data[y * w..][..w];
            let down = &img.data[(y + 1).min(h - 1) * w..][..w];
            for x in 0..w {
                let l = x.saturating_sub(1);
                let r = (x + 1).min(w - 1);
                let dx_up = up[r] - up[l];
                let dx_mid = mid[r] - mid[l];
                let dx_down = down[r] - down[l];
                row_x[x] = (dx_up + 2.0 * dx_mid + dx_down) * 0.125;
                let dy_l = down[l] - up[l];
                let dy_c = down[x] - up[x];
                let dy_r = down[r] - up[r];
                row_y[x] = (dy_l + 2.0 * dy_c + dy_r) * 0.125;
            }
        });
    (gx, gy)
}

/// Central differences `(I(x+1) − I(x−1)) / 2` along x and y, border replicated. Used for
/// second derivatives, where the extra smoothing of Sobel would blur the gradient term.
pub fn central_gradients(img: &GrayF32) -> (GrayF32, GrayF32) {
    let (w, h) = (img.width, img.height);
    let mut gx = GrayF32::zeros(w, h);
    let mut gy = GrayF32::zeros(w, h);
    gx.data
        .par_chunks_mut(w)
        .zip(gy.data.par_chunks_mut(w))
        .enumerate()
        .for_each(|(y, (row_x, row_y))| {
            let up = &img.data[y.saturating_sub(1) * w..][..w];
            let mid = &img.data[y * w..][..w];
            let down = &img.data[(y + 1).min(h - 1) * w..][..w];
            for x in 0..w {
                let l = x.saturating_sub(1);
                let r = (x + 1).min(w - 1);
                row_x[x] = 0.5 * (mid[r] - mid[l]);
                row_y[x] = 0.5 * (down[x] - up[x]);
            }
        });
    (gx, gy)
}

/// Images from full resolution (level 0) down, each half the size of the one before.
#[derive(Clone, Debug)]
pub struct Pyramid {
    levels: Vec<GrayF32>,
}

impl Pyramid {
    /// Builds `levels` levels (at least one: the image itself).
    pub fn build(image: &GrayF32, levels: usize) -> Self {
        let mut out = Vec::with_capacity(levels.max(1));
        out.push(image.clone());
        for _ in 1..levels {
            let next = out[out.len() - 1].downsample_2x();
            out.push(next);
        }
        Self { levels: out }
    }

    pub fn level(&self, i: usize) -> &GrayF32 {
        &self.levels[i]
    }

    pub fn len(&self) -> usize {
        self.levels.len()
    }

    pub fn is_empty(&self) -> bool {
        self.levels.is_empty()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn gradients_of_a_ramp_are_its_slope() {
        let img = GrayF32::from_fn(9, 7, |x, y| 2.0 * x as f32 - 3.0 * y as f32).unwrap();
        let (gx, gy) = sobel_gradients(&img);
        assert!((gx.get(4, 3) - 2.0).abs() < 1e-6);
        assert!((gy.get(4, 3) + 3.0).abs() < 1e-6);
        let (cx, cy) = central_gradients(&img);
        assert!((cx.get(4, 3) - 2.0).abs() < 1e-6);
        assert!((cy.get(4, 3) + 3.0).abs() < 1e-6);
    }

    #[test]
    fn bilinear_lookup_interpolates_and_clamps() {
        let img = GrayF32::from_fn(4, 3, |x, y| x as f32 + 10.0 * y as f32).unwrap();
        assert!((img.sample_clamped(1.25, 0.5) - 6.25).abs() < 1e-6);
        assert_eq!(img.sample_clamped(-5.0, -5.0), 0.0);
        assert_eq!(img.sample_clamped(99.0, 99.0), 23.0);
        for (x, y) in [(1.25, 0.5), (3.0, 2.0), (-1.0, 0.7), (2.9, 1.99)] {
            let tap = img.bilinear_tap(x, y);
            assert!((tap.read(&img) - img.sample_clamped(x, y)).abs() < 1e-5);
        }
    }

    #[test]
    fn downsampling_keeps_the_area_average_and_odd_sizes() {
        let img = GrayF32::from_fn(5, 3, |x, _| x as f32).unwrap();
        let half = img.downsample_2x();
        assert_eq!((half.width(), half.height()), (2, 1));
        assert_eq!(half.data(), &[0.5, 2.5]);
        assert!(GrayF32::new(2, 2, vec![0.0; 3]).is_err());
        assert!(GrayF32::new(0, 2, vec![]).is_err());
    }
}
