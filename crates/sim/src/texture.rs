//! Procedural surface colours. Textures are functions of the primitive's own coordinates,
//! so they move with the objects, and carry detail at 0.1–1 m scales so that optical flow
//! can be estimated from the rendered images.

use cmflow_geometry::Vec3;

use crate::scene::Hit;
use crate::shapes::Material;

fn hash(x: i64, y: i64, z: i64, seed: u32) -> f64 {
    let mut h = (x as u64).wrapping_mul(0x9E37_79B9_7F4A_7C15)
        ^ (y as u64).wrapping_mul(0xC2B2_AE3D_27D4_EB4F)
        ^ (z as u64).wrapping_mul(0x1656_67B1_9E37_79F9)
        ^ u64::from(seed).wrapping_mul(0x27D4_EB2F_1656_67C5);
    h ^= h >> 33;
    h = h.wrapping_mul(0xFF51_AFD7_ED55_8CCD);
    h ^= h >> 29;
    (h >> 11) as f64 / (1u64 << 53) as f64
}

fn smooth(t: f64) -> f64 {
    t * t * (3.0 - 2.0 * t)
}

/// Smooth 2D value noise in `[0, 1)`.
pub fn noise2(x: f64, y: f64, seed: u32) -> f64 {
    let (xf, yf) = (x.floor(), y.floor());
    let (xi, yi) = (xf as i64, yf as i64);
    let (tx, ty) = (smooth(x - xf), smooth(y - yf));
    let a = hash(xi, yi, 0, seed);
    let b = hash(xi + 1, yi, 0, seed);
    let c = hash(xi, yi + 1, 0, seed);
    let d = hash(xi + 1, yi + 1, 0, seed);
    let top = a + (b - a) * tx;
    let bottom = c + (d - c) * tx;
    top + (bottom - top) * ty
}

/// Blocky 3D noise (one hash per cell), cheap for volumes like foliage.
fn cells3(p: &Vec3, scale: f64, seed: u32) -> f64 {
    hash(
        (p.x / scale).floor() as i64,
        (p.y / scale).floor() as i64,
        (p.z / scale).floor() as i64,
        seed,
    )
}

fn tint_color(tint: u32, palette: &[[f64; 3]]) -> [f64; 3] {
    palette[(tint as usize) % palette.len()]
}

fn scale(c: [f64; 3], f: f64) -> [f64; 3] {
    [c[0] * f, c[1] * f, c[2] * f]
}

/// Façade pattern: windows on a floor grid over a wall colour. `u` runs along the wall,
/// `v` up.
fn facade(u: f64, v: f64, wall: [f64; 3], seed: u32) -> [f64; 3] {
    let floor = 3.0;
    let bay = 2.6;
    let (fu, fv) = ((u / bay).rem_euclid(1.0), (v / floor).rem_euclid(1.0));
    let ground_floor = v < floor;
    let window = v > 0.8 && fu > 0.22 && fu < 0.78 && fv > 0.28 && fv < 0.85 && !ground_floor
        || ground_floor && v > 0.4 && v < 2.4 && fu > 0.12 && fu < 0.88;
    if window {
        let lit = hash((u / bay).floor() as i64, (v / floor).floor() as i64, 7, seed);
        let g = 0.12 + 0.25 * lit + 0.05 * noise2(u * 3.0, v * 3.0, seed);
        return [g * 0.8, g * 0.9, g * 1.1];
    }
    let grain = 0.85 + 0.3 * noise2(u * 4.0, v * 4.0, seed ^ 0x55);
    scale(wall, grain)
}

/// Albedo (linear RGB, 0–1) of a hit.
pub fn albedo(hit: &Hit) -> [f64; 3] {
    let p = &hit.local;
    let seed = hit.tint;
    match hit.material {
        Material::Asphalt => {
            let n = 0.6 * noise2(p.x * 2.0, p.y * 2.0, 11) + 0.4 * noise2(p.x * 0.25, p.y * 0.25, 12);
            let g = 0.18 + 0.16 * n;
            [g, g, g * 1.03]
        }
        Material::Paving => {
            let (tu, tv) = ((p.x + p.y) / 0.3, p.z.max(p.x - p.y) / 0.3);
            let (fu, fv) = (tu.rem_euclid(1.0), tv.rem_euclid(1.0));
            if fu < 0.08 || fv < 0.08 {
                [0.25, 0.24, 0.23]
            } else {
                let h = hash(tu.floor() as i64, tv.floor() as i64, 3, 5);
                let g = 0.45 + 0.15 * h;
                [g, g * 0.97, g * 0.92]
            }
        }
        Material::Brick => {
            let (u, v) = (p.x + p.y, p.z);
            let wall = tint_color(seed, &[[0.55, 0.25, 0.18], [0.48, 0.2, 0.15], [0.6, 0.33, 0.22]]);
            let row = (v / 0.075).floor();
            let offset = if row as i64 % 2 == 0 { 0.0 } else { 0.11 };
            let (fu, fv) = (((u + offset) / 0.22).rem_euclid(1.0), (v / 0.075).rem_euclid(1.0));
            let base = if fu < 0.06 || fv < 0.12 {
                [0.6, 0.58, 0.55]
            } else {
                let h = hash(((u + offset) / 0.22).floor() as i64, row as i64, 1, seed);
                scale(wall, 0.8 + 0.4 * h)
            };
            facade(u, v, base, seed)
        }
        Material::Plaster => {
            let wall = tint_color(
                seed,
                &[
                    [0.85, 0.82, 0.72],
                    [0.75, 0.78, 0.8],
                    [0.8, 0.7, 0.55],
                    [0.7, 0.72, 0.65],
                ],
            );
            facade(p.x + p.y, p.z, wall, seed)
        }
        Material::Vegetation => {
            let n = 0.6 * cells3(p, 0.25, seed) + 0.4 * cells3(p, 0.6, seed ^ 9);
            [0.12 + 0.1 * n, 0.3 + 0.25 * n, 0.1 + 0.08 * n]
        }
        Material::Bark => {
            let n = noise2(p.x * 6.0, p.z * 1.5, seed);
            [0.3 + 0.1 * n, 0.22 + 0.08 * n, 0.15]
        }
        Material::Metal => {
            let n = noise2(p.x * 5.0, p.z * 5.0, seed);
            let g = 0.45 + 0.15 * n;
            [g, g, g * 1.05]
        }
        Material::Fence => {
            let u = p.x + p.y;
            if (u / 0.15).rem_euclid(1.0) < 0.2 {
                [0.2, 0.15, 0.1]
            } else {
                let n = noise2(u * 2.0, p.z * 8.0, seed);
                [0.5 + 0.1 * n, 0.38 + 0.08 * n, 0.25]
            }
        }
        Material::CarPaint => {
            let paint = tint_color(
                seed,
                &[
                    [0.7, 0.05, 0.05],
                    [0.1, 0.2, 0.6],
                    [0.85, 0.85, 0.85],
                    [0.1, 0.1, 0.1],
                    [0.5, 0.5, 0.52],
                    [0.15, 0.4, 0.2],
                    [0.8, 0.6, 0.1],
                ],
            );
            // Panel lines and a little grime give the optical flow something to hold on to.
            let n = noise2(p.x * 3.0 + p.z, p.y * 3.0 + p.z * 2.0, seed);
            let line = ((p.x + 10.0) / 0.9).rem_euclid(1.0) < 0.04;
            if line {
                scale(paint, 0.4)
            } else {
                scale(paint, 0.8 + 0.3 * n)
            }
        }
        Material::Clothing => {
            let cloth = tint_color(
                seed,
                &[
                    [0.1, 0.1, 0.3],
                    [0.5, 0.1, 0.1],
                    [0.2, 0.2, 0.2],
                    [0.7, 0.7, 0.6],
                    [0.1, 0.35, 0.15],
                ],
            );
            let stripe = (p.z / 0.2).rem_euclid(1.0) < 0.3;
            scale(cloth, if stripe { 0.7 } else { 1.0 })
        }
        Material::BikeFrame => [0.15, 0.15, 0.18],
    }
}

/// Sky colour for a world direction.
pub fn sky(d: &Vec3) -> [f64; 3] {
    let el = (d.z / d.norm()).clamp(-1.0, 1.0);
    let t = el.max(0.0).sqrt();
    [0.78 - 0.3 * t, 0.84 - 0.22 * t, 0.92 - 0.05 * t]
}

/// Shaded colour: Lambert with a fixed sun, ambient light, and haze towards the sky.
pub fn shade(hit: &Hit, ray: &Vec3) -> [f64; 3] {
    let sun = Vec3::new(0.45, 0.3, 0.84);
    let a = albedo(hit);
    let lambert = hit.normal.dot(&sun).max(0.0) / sun.norm();
    let light = 0.45 + 0.75 * lambert;
    let dist = hit.t * ray.norm();
    let haze = 1.0 - (-dist / 500.0).exp();
    let s = sky(ray);
    [0, 1, 2].map(|k| (a[k] * light) * (1.0 - haze) + s[k] * haze)
}

/// Linear 0–1 to an 8-bit value with a display gamma.
pub fn to_u8(v: f64) -> u8 {
    (v.clamp(0.0, 1.0).powf(1.0 / 2.2) * 255.0).round() as u8
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn noise_is_bounded_and_continuous() {
        let mut prev = noise2(0.0, 0.3, 1);
        for i in 1..1000 {
            let v = noise2(i as f64 * 0.01, 0.3, 1);
            assert!((0.0..1.0).contains(&v));
            assert!((v - prev).abs() < 0.05);
            prev = v;
        }
    }
}
