//! Points drawn over a camera image (e.g. radar points projected with the calibration).

use crate::{Canvas, Color, VizError};

/// A point in pixel coordinates (u right, v down) with its colour.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ImagePoint {
    pub u: f64,
    pub v: f64,
    pub color: Color,
}

/// Draws `points` as discs of `radius` pixels over an RGB image.
pub fn overlay_points(
    width: u32,
    height: u32,
    rgb: &[u8],
    points: &[ImagePoint],
    radius: f64,
) -> Result<Canvas, VizError> {
    let mut canvas = Canvas::from_rgb(width, height, rgb.to_vec())?;
    for p in points {
        canvas.fill_circle(p.u, p.v, radius, p.color);
    }
    Ok(canvas)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn draws_over_the_image() {
        let rgb = vec![10u8; 8 * 6 * 3];
        let c = overlay_points(
            8,
            6,
            &rgb,
            &[ImagePoint {
                u: 3.0,
                v: 2.0,
                color: [0, 255, 0],
            }],
            1.0,
        )
        .unwrap();
        assert_eq!(c.get(3, 2), Some([0, 255, 0]));
        assert_eq!(c.get(7, 5), Some([10, 10, 10]));
        assert!(overlay_points(8, 6, &rgb[..10], &[], 1.0).is_err());
    }
}
