//! Image pairs with exactly known flow, for tests, benchmarks and quality reports.
//!
//! A pair is built backwards: the second image is given (a procedural texture or a real
//! photo), and the first is the second sampled at `x + w(x)`. Then `to(x + w(x)) = from(x)`
//! holds by construction and `w` is the ground-truth flow from `from` to `to`.

use cmflow_vod::FlowField;

use crate::error::Result;
use crate::image::GrayF32;

/// Deterministic hash of a lattice point to [0, 1).
fn lattice_value(ix: i64, iy: i64, seed: u32) -> f64 {
    let mut h = (ix as u64).wrapping_mul(0x9E37_79B9_7F4A_7C15)
        ^ (iy as u64).wrapping_mul(0xC2B2_AE3D_27D4_EB4F)
        ^ (seed as u64).wrapping_mul(0x1656_67B1_9E37_79F9);
    h ^= h >> 33;
    h = h.wrapping_mul(0xFF51_AFD7_ED55_8CCD);
    h ^= h >> 33;
    (h >> 11) as f64 / (1u64 << 53) as f64
}

/// Smooth value noise of unit period: lattice values blended with the quintic fade, which
/// has continuous first and second derivatives (the estimator linearises the image).
fn value_noise(x: f64, y: f64, seed: u32) -> f64 {
    let (x0, y0) = (x.floor(), y.floor());
    let (fx, fy) = (x - x0, y - y0);
    let fade = |t: f64| t * t * t * (t * (t * 6.0 - 15.0) + 10.0);
    let (sx, sy) = (fade(fx), fade(fy));
    let (ix, iy) = (x0 as i64, y0 as i64);
    let a = lattice_value(ix, iy, seed);
    let b = lattice_value(ix + 1, iy, seed);
    let c = lattice_value(ix, iy + 1, seed);
    let d = lattice_value(ix + 1, iy + 1, seed);
    let top = a + sx * (b - a);
    let bottom = c + sx * (d - c);
    top + sy * (bottom - top)
}

/// A band-limited multi-scale texture on the 0–255 scale, defined at every real `(x, y)`:
/// value noise with periods of 48, 24, 12 and 6 px, so every pyramid level sees texture.
pub fn procedural_texture(x: f64, y: f64, seed: u32) -> f32 {
    const OCTAVES: [(f64, f64); 4] = [(48.0, 1.0), (24.0, 0.8), (12.0, 0.6), (6.0, 0.4)];
    let total: f64 = OCTAVES.iter().map(|o| o.1).sum();
    let mut sum = 0.0;
    for (k, (period, amplitude)) in OCTAVES.iter().enumerate() {
        sum += amplitude * value_noise(x / period, y / period, seed.wrapping_add(k as u32));
    }
    (255.0 * sum / total) as f32
}

/// Dense ground truth of a flow function, sampled at the pixel centres.
fn flow_field(width: usize, height: usize, flow: &(impl Fn(f64, f64) -> (f64, f64) + Sync)) -> FlowField {
    let mut data = Vec::with_capacity(width * height * 2);
    for y in 0..height {
        for x in 0..width {
            let (du, dv) = flow(x as f64, y as f64);
            data.extend([du as f32, dv as f32]);
        }
    }
    FlowField {
        width: width as u32,
        height: height as u32,
        data,
    }
}

/// `(from, to, truth)` of the procedural texture moved by `flow(x, y) → (du, dv)`; both
/// images are evaluated analytically, so there is no interpolation error at all.
pub fn synthetic_pair(
    width: usize,
    height: usize,
    seed: u32,
    flow: impl Fn(f64, f64) -> (f64, f64) + Sync,
) -> Result<(GrayF32, GrayF32, FlowField)> {
    let to = GrayF32::from_fn(width, height, |x, y| procedural_texture(x as f64, y as f64, seed))?;
    let from = GrayF32::from_fn(width, height, |x, y| {
        let (du, dv) = flow(x as f64, y as f64);
        procedural_texture(x as f64 + du, y as f64 + dv, seed)
    })?;
    Ok((from, to, flow_field(width, height, &flow)))
}

/// `(from, truth)` such that the given image `to` is `from` moved by `flow`: `from` is `to`
/// sampled bilinearly at `x + w(x)` (border replicated where that leaves the image, so
/// leave out a border margin when scoring).
pub fn warp_to_known_flow(to: &GrayF32, flow: impl Fn(f64, f64) -> (f64, f64) + Sync) -> Result<(GrayF32, FlowField)> {
    let from = GrayF32::from_fn(to.width(), to.height(), |x, y| {
        let (du, dv) = flow(x as f64, y as f64);
        to.sample_clamped((x as f64 + du) as f32, (y as f64 + dv) as f32)
    })?;
    Ok((from, flow_field(to.width(), to.height(), &flow)))
}
