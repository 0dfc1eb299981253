//! Bird's-eye-view scatter: sensor-frame points (x forward, y left) drawn with x up and y to
//! the left, so the picture looks like a map seen from above with the vehicle driving up.

use crate::{Canvas, Color, palette};

/// Which part of the ground plane a BEV picture shows, and at what scale.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct BevView {
    /// Forward range `[x_min, x_max]`, metres.
    pub x_range: (f64, f64),
    /// Lateral range `[y_min, y_max]`, metres (y left).
    pub y_range: (f64, f64),
    /// Pixels per metre.
    pub pixels_per_metre: f64,
    /// Grid spacing in metres (0: no grid).
    pub grid_metres: f64,
}

impl Default for BevView {
    /// A forward-looking view suited to a 4D radar: 0–100 m ahead, ±50 m to the sides.
    fn default() -> Self {
        Self {
            x_range: (-5.0, 100.0),
            y_range: (-50.0, 50.0),
            pixels_per_metre: 8.0,
            grid_metres: 10.0,
        }
    }
}

impl BevView {
    /// Canvas size in pixels.
    pub fn size(&self) -> (u32, u32) {
        let w = ((self.y_range.1 - self.y_range.0) * self.pixels_per_metre).ceil();
        let h = ((self.x_range.1 - self.x_range.0) * self.pixels_per_metre).ceil();
        (w.clamp(1.0, 16384.0) as u32, h.clamp(1.0, 16384.0) as u32)
    }

    /// Pixel position of a ground point `(x, y)`.
    pub fn to_pixel(&self, x: f64, y: f64) -> (f64, f64) {
        (
            (self.y_range.1 - y) * self.pixels_per_metre,
            (self.x_range.1 - x) * self.pixels_per_metre,
        )
    }
}

/// One point of a BEV scatter.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct BevPoint {
    pub x: f64,
    pub y: f64,
    pub color: Color,
    /// Disc radius in pixels.
    pub radius: f64,
}

/// An arrow from `from` to `to`, in metres (e.g. a point and the point plus its flow).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Arrow {
    pub from: (f64, f64),
    pub to: (f64, f64),
    pub color: Color,
}

/// Draws points (in the order given, so later ones are on top) and arrows over a metric grid
/// with the sensor origin marked.
pub fn bev_scatter(points: &[BevPoint], arrows: &[Arrow], view: &BevView) -> Canvas {
    let (w, h) = view.size();
    let mut canvas = Canvas::new(w, h, palette::BACKGROUND);
    if view.grid_metres > 0.0 {
        let g = view.grid_metres;
        let mut x = (view.x_range.0 / g).ceil() * g;
        while x <= view.x_range.1 {
            let (_, py) = view.to_pixel(x, 0.0);
            canvas.draw_line((0.0, py), (f64::from(w), py), palette::GRID);
            x += g;
        }
        let mut y = (view.y_range.0 / g).ceil() * g;
        while y <= view.y_range.1 {
            let (px, _) = view.to_pixel(0.0, y);
            canvas.draw_line((px, 0.0), (px, f64::from(h)), palette::GRID);
            y += g;
        }
    }
    for p in points {
        let (px, py) = view.to_pixel(p.x, p.y);
        if p.radius <= 0.75 {
            canvas.set(px.round() as i64, py.round() as i64, p.color);
        } else {
            canvas.fill_circle(px, py, p.radius, p.color);
        }
    }
    for a in arrows {
        canvas.draw_arrow(
            view.to_pixel(a.from.0, a.from.1),
            view.to_pixel(a.to.0, a.to.1),
            a.color,
        );
    }
    let (ox, oy) = view.to_pixel(0.0, 0.0);
    canvas.draw_arrow((ox, oy + 6.0), (ox, oy - 10.0), palette::EGO);
    canvas
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn forward_is_up_and_left_is_left() {
        let view = BevView {
            x_range: (0.0, 10.0),
            y_range: (-5.0, 5.0),
            pixels_per_metre: 10.0,
            grid_metres: 0.0,
        };
        assert_eq!(view.size(), (100, 100));
        let (ax, ay) = view.to_pixel(9.0, 0.0);
        let (bx, _) = view.to_pixel(5.0, 4.0);
        assert!(ay < 20.0 && (ax - 50.0).abs() < 1e-9);
        assert!(bx < 20.0);
        let red = [255, 0, 0];
        let c = bev_scatter(
            &[BevPoint {
                x: 9.0,
                y: 0.0,
                color: red,
                radius: 2.0,
            }],
            &[],
            &view,
        );
        assert_eq!(c.get(50, 10), Some(red));
    }
}
