//! Colours: a fixed categorical palette and a heat ramp for scalar values.

/// An RGB colour.
pub type Color = [u8; 3];

/// Named colours used across cmflow's pictures, so that "moving" looks the same everywhere.
pub mod palette {
    use super::Color;
    pub const BACKGROUND: Color = [16, 16, 24];
    pub const LIDAR: Color = [90, 90, 100];
    pub const STATIC: Color = [60, 140, 255];
    pub const MOVING: Color = [255, 70, 50];
    pub const GHOST: Color = [255, 210, 0];
    pub const EGO: Color = [255, 255, 255];
    pub const GRID: Color = [40, 40, 52];
}

/// A blue → cyan → green → yellow → red ramp for `t` in `[0, 1]` (clamped; NaN gives grey).
pub fn heat_color(t: f64) -> Color {
    if !t.is_finite() {
        return [128, 128, 128];
    }
    let t = t.clamp(0.0, 1.0);
    const STOPS: [(f64, [f64; 3]); 5] = [
        (0.0, [0.0, 0.0, 255.0]),
        (0.25, [0.0, 255.0, 255.0]),
        (0.5, [0.0, 255.0, 0.0]),
        (0.75, [255.0, 255.0, 0.0]),
        (1.0, [255.0, 0.0, 0.0]),
    ];
    for w in STOPS.windows(2) {
        let ((t0, c0), (t1, c1)) = (w[0], w[1]);
        if t <= t1 {
            let f = (t - t0) / (t1 - t0);
            return [0, 1, 2].map(|k| (c0[k] + (c1[k] - c0[k]) * f).round() as u8);
        }
    }
    [255, 0, 0]
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn heat_ramp_ends_and_clamps() {
        assert_eq!(heat_color(0.0), [0, 0, 255]);
        assert_eq!(heat_color(1.0), [255, 0, 0]);
        assert_eq!(heat_color(0.5), [0, 255, 0]);
        assert_eq!(heat_color(7.0), [255, 0, 0]);
        assert_eq!(heat_color(f64::NAN), [128, 128, 128]);
    }
}
