//! The standard optical-flow colour coding of Baker et al. (the Middlebury flow benchmark):
//! hue encodes direction on a 55-colour wheel, saturation encodes magnitude; white is no
//! motion.

use crate::Color;

// Segment lengths of the wheel (red → yellow → green → cyan → blue → magenta → red), as
// the benchmark's reference code chooses them so that perceptually similar steps get
// similar numbers of colours.
const RY: usize = 15;
const YG: usize = 6;
const GC: usize = 4;
const CB: usize = 11;
const BM: usize = 13;
const MR: usize = 6;
const NCOLS: usize = RY + YG + GC + CB + BM + MR;

fn wheel() -> [[f64; 3]; NCOLS] {
    let mut w = [[0.0; 3]; NCOLS];
    let mut k = 0;
    let mut seg = |n: usize, f: &dyn Fn(f64) -> [f64; 3]| {
        for i in 0..n {
            w[k] = f(255.0 * i as f64 / n as f64);
            k += 1;
        }
    };
    seg(RY, &|x| [255.0, x, 0.0]);
    seg(YG, &|x| [255.0 - x, 255.0, 0.0]);
    seg(GC, &|x| [0.0, 255.0, x]);
    seg(CB, &|x| [0.0, 255.0 - x, 255.0]);
    seg(BM, &|x| [x, 0.0, 255.0]);
    seg(MR, &|x| [255.0, 0.0, 255.0 - x]);
    w
}

/// The colour of one flow vector `(du, dv)` (pixels; v down) normalised by `max_magnitude`
/// (a vector of that length gets the fully saturated wheel colour; longer ones are darkened
/// as in the reference code). Non-finite flow is black.
pub fn flow_color(du: f32, dv: f32, max_magnitude: f32) -> Color {
    if !(du.is_finite() && dv.is_finite() && max_magnitude > 0.0) {
        return [0, 0, 0];
    }
    let (u, v) = (f64::from(du / max_magnitude), f64::from(dv / max_magnitude));
    let rad = (u * u + v * v).sqrt();
    let a = (-v).atan2(-u) / std::f64::consts::PI;
    let fk = (a + 1.0) / 2.0 * (NCOLS - 1) as f64;
    let k0 = (fk.floor() as usize).min(NCOLS - 1);
    let k1 = if k0 + 1 == NCOLS { 0 } else { k0 + 1 };
    let f = fk - k0 as f64;
    let w = wheel();
    [0, 1, 2].map(|c| {
        let col = ((1.0 - f) * w[k0][c] + f * w[k1][c]) / 255.0;
        let col = if rad <= 1.0 {
            1.0 - rad * (1.0 - col)
        } else {
            col * 0.75
        };
        (255.0 * col).round().clamp(0.0, 255.0) as u8
    })
}

/// Colours a dense flow field (`data[(y·width + x)·2 + {0: du, 1: dv}]`, as in a `.flo`)
/// into an RGB buffer. `max_magnitude = None` normalises by the largest finite magnitude.
pub fn flow_to_rgb(data: &[f32], width: u32, height: u32, max_magnitude: Option<f32>) -> Vec<u8> {
    let n = (width as usize * height as usize).min(data.len() / 2);
    let max = max_magnitude.unwrap_or_else(|| {
        data.chunks_exact(2)
            .take(n)
            .map(|f| (f[0] * f[0] + f[1] * f[1]).sqrt())
            .filter(|m| m.is_finite())
            .fold(0.0f32, f32::max)
            .max(1e-6)
    });
    let mut rgb = Vec::with_capacity(width as usize * height as usize * 3);
    for i in 0..width as usize * height as usize {
        let c = if i < n {
            flow_color(data[2 * i], data[2 * i + 1], max)
        } else {
            [0, 0, 0]
        };
        rgb.extend_from_slice(&c);
    }
    rgb
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn zero_flow_is_white_and_directions_follow_the_wheel() {
        assert_eq!(flow_color(0.0, 0.0, 1.0), [255, 255, 255]);
        // Rightward motion is red in the Middlebury coding (the wheel's start).
        let right = flow_color(1.0, 0.0, 1.0);
        assert_eq!(right, [255, 0, 0]);
        // Leftward motion is cyan-ish (opposite side of the wheel).
        let left = flow_color(-1.0, 0.0, 1.0);
        assert!(left[0] < 50 && left[1] > 150 && left[2] > 150, "{left:?}");
        // Half magnitude is a lighter (less saturated) version of the same hue.
        let half = flow_color(0.5, 0.0, 1.0);
        assert_eq!(half[0], 255);
        assert!(half[1] > 100 && half[1] == half[2]);
        assert_eq!(flow_color(f32::NAN, 0.0, 1.0), [0, 0, 0]);
    }

    #[test]
    fn dense_field_is_coloured_per_pixel() {
        let data = [0.0, 0.0, 2.0, 0.0];
        let rgb = flow_to_rgb(&data, 2, 1, None);
        assert_eq!(&rgb[..3], &[255, 255, 255]);
        assert_eq!(&rgb[3..], &[255, 0, 0]);
    }
}
