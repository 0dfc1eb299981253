//! A plain RGB raster with the few drawing primitives the pictures need.

use std::path::Path;

use crate::{Color, VizError, write_png};

/// An RGB image, row-major, 3 bytes per pixel.
#[derive(Clone, Debug, PartialEq)]
pub struct Canvas {
    width: u32,
    height: u32,
    rgb: Vec<u8>,
}

impl Canvas {
    /// A canvas filled with one colour.
    pub fn new(width: u32, height: u32, background: Color) -> Self {
        let mut rgb = Vec::with_capacity(width as usize * height as usize * 3);
        for _ in 0..width as usize * height as usize {
            rgb.extend_from_slice(&background);
        }
        Self { width, height, rgb }
    }

    /// Wraps an existing RGB buffer.
    pub fn from_rgb(width: u32, height: u32, rgb: Vec<u8>) -> Result<Self, VizError> {
        crate::check_rgb_len(width, height, &rgb)?;
        Ok(Self { width, height, rgb })
    }

    pub fn width(&self) -> u32 {
        self.width
    }

    pub fn height(&self) -> u32 {
        self.height
    }

    /// The pixels, `width × height × 3` bytes.
    pub fn rgb(&self) -> &[u8] {
        &self.rgb
    }

    pub fn into_rgb(self) -> Vec<u8> {
        self.rgb
    }

    /// The colour at a pixel, `None` outside.
    pub fn get(&self, x: i64, y: i64) -> Option<Color> {
        self.index(x, y)
            .map(|i| [self.rgb[i], self.rgb[i + 1], self.rgb[i + 2]])
    }

    fn index(&self, x: i64, y: i64) -> Option<usize> {
        (x >= 0 && y >= 0 && x < i64::from(self.width) && y < i64::from(self.height))
            .then(|| (y as usize * self.width as usize + x as usize) * 3)
    }

    /// Sets one pixel; pixels outside the canvas are ignored (shapes may be clipped).
    pub fn set(&mut self, x: i64, y: i64, color: Color) {
        if let Some(i) = self.index(x, y) {
            self.rgb[i..i + 3].copy_from_slice(&color);
        }
    }

    /// A filled disc centred at `(cx, cy)` (pixel coordinates, may be fractional).
    pub fn fill_circle(&mut self, cx: f64, cy: f64, radius: f64, color: Color) {
        if !(cx.is_finite() && cy.is_finite() && radius.is_finite()) {
            return;
        }
        let r = radius.max(0.5);
        let (x0, x1) = ((cx - r).floor() as i64, (cx + r).ceil() as i64);
        let (y0, y1) = ((cy - r).floor() as i64, (cy + r).ceil() as i64);
        for y in y0..=y1 {
            for x in x0..=x1 {
                let (dx, dy) = (x as f64 - cx, y as f64 - cy);
                if dx * dx + dy * dy <= r * r {
                    self.set(x, y, color);
                }
            }
        }
    }

    /// A one-pixel line from `a` to `b` (DDA; clipped to the canvas).
    pub fn draw_line(&mut self, a: (f64, f64), b: (f64, f64), color: Color) {
        if ![a.0, a.1, b.0, b.1].iter().all(|v| v.is_finite()) {
            return;
        }
        let steps = (b.0 - a.0).abs().max((b.1 - a.1).abs()).ceil().min(1e5) as usize;
        for i in 0..=steps {
            let t = if steps == 0 { 0.0 } else { i as f64 / steps as f64 };
            let x = a.0 + (b.0 - a.0) * t;
            let y = a.1 + (b.1 - a.1) * t;
            self.set(x.round() as i64, y.round() as i64, color);
        }
    }

    /// A line with a small arrow head at `b`.
    pub fn draw_arrow(&mut self, a: (f64, f64), b: (f64, f64), color: Color) {
        self.draw_line(a, b, color);
        let (dx, dy) = (b.0 - a.0, b.1 - a.1);
        let len = (dx * dx + dy * dy).sqrt();
        if len < 2.0 || !len.is_finite() {
            return;
        }
        let head = (len * 0.3).clamp(2.0, 6.0);
        let (ux, uy) = (dx / len, dy / len);
        for side in [-1.0, 1.0] {
            // Head strokes at ±30° from the reversed shaft.
            let (c, s) = (0.866, 0.5 * side);
            let hx = -(ux * c - uy * s) * head;
            let hy = -(ux * s + uy * c) * head;
            self.draw_line(b, (b.0 + hx, b.1 + hy), color);
        }
    }

    /// Writes the canvas as a PNG, atomically.
    pub fn write_png(&self, path: &Path) -> Result<(), VizError> {
        write_png(path, self.width, self.height, &self.rgb)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn primitives_draw_and_clip() {
        let mut c = Canvas::new(10, 8, [0, 0, 0]);
        c.fill_circle(2.0, 2.0, 1.0, [255, 0, 0]);
        assert_eq!(c.get(2, 2), Some([255, 0, 0]));
        assert_eq!(c.get(3, 2), Some([255, 0, 0]));
        assert_eq!(c.get(4, 4), Some([0, 0, 0]));
        c.draw_line((0.0, 7.0), (9.0, 7.0), [0, 255, 0]);
        assert!((0..10).all(|x| c.get(x, 7) == Some([0, 255, 0])));
        // Off-canvas shapes and NaN are ignored, not panics.
        c.fill_circle(-50.0, 3.0, 4.0, [1, 1, 1]);
        c.draw_line((f64::NAN, 0.0), (3.0, 3.0), [1, 1, 1]);
        c.draw_arrow((0.0, 0.0), (100.0, 100.0), [0, 0, 255]);
        assert_eq!(c.get(5, 5), Some([0, 0, 255]));
        assert_eq!(c.get(10, 0), None);
        assert!(Canvas::from_rgb(2, 2, vec![0; 11]).is_err());
    }
}

/// Places pictures side by side, each scaled to `height` pixels (aspect kept), separated by a
/// 4-pixel gap of `background`.
pub fn hstack(panels: &[Canvas], height: u32, background: Color) -> Canvas {
    let height = height.max(1);
    let scaled: Vec<image::RgbImage> = panels
        .iter()
        .filter_map(|c| image::RgbImage::from_raw(c.width(), c.height(), c.rgb().to_vec()))
        .map(|img| {
            let w = (f64::from(img.width()) * f64::from(height) / f64::from(img.height().max(1)))
                .round()
                .max(1.0) as u32;
            image::imageops::resize(&img, w, height, image::imageops::FilterType::Triangle)
        })
        .collect();
    const GAP: u32 = 4;
    let width = scaled
        .iter()
        .map(|i| i.width() + GAP)
        .sum::<u32>()
        .saturating_sub(GAP)
        .max(1);
    let mut out = Canvas::new(width, height, background);
    let mut x0 = 0i64;
    for img in &scaled {
        for (x, y, p) in img.enumerate_pixels() {
            out.set(x0 + i64::from(x), i64::from(y), p.0);
        }
        x0 += i64::from(img.width() + GAP);
    }
    out
}

#[cfg(test)]
mod hstack_tests {
    use super::*;

    #[test]
    fn panels_are_scaled_to_one_height_and_placed_left_to_right() {
        let a = Canvas::new(10, 10, [255, 0, 0]);
        let b = Canvas::new(20, 5, [0, 0, 255]);
        let s = hstack(&[a, b], 20, [0, 0, 0]);
        assert_eq!((s.width(), s.height()), (20 + 4 + 80, 20));
        assert_eq!(s.get(5, 10), Some([255, 0, 0]));
        assert_eq!(s.get(22, 10), Some([0, 0, 0]));
        assert_eq!(s.get(60, 10), Some([0, 0, 255]));
    }
}
