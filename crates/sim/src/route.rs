//! The street's centreline: straight segments and circular arcs, evaluated analytically by
//! arc length `s`. Everything in the street is placed at `(s, d)`: `d` metres to the left
//! of the centreline at arc length `s`.

use rand::Rng;

use crate::config::StreetConfig;
use crate::rng::RngExt;

#[derive(Clone, Copy, Debug, PartialEq)]
struct Segment {
    s0: f64,
    length: f64,
    x0: f64,
    y0: f64,
    heading0: f64,
    /// 1/radius, positive turning left; 0 for a straight.
    curvature: f64,
}

impl Segment {
    fn at(&self, ds: f64) -> (f64, f64, f64) {
        let h = self.heading0 + self.curvature * ds;
        if self.curvature.abs() < 1e-12 {
            (
                self.x0 + ds * self.heading0.cos(),
                self.y0 + ds * self.heading0.sin(),
                h,
            )
        } else {
            let k = self.curvature;
            (
                self.x0 + (h.sin() - self.heading0.sin()) / k,
                self.y0 - (h.cos() - self.heading0.cos()) / k,
                h,
            )
        }
    }
}

/// A planar centreline.
#[derive(Clone, Debug, PartialEq)]
pub struct Route {
    segments: Vec<Segment>,
    length: f64,
}

/// A point of the street: position and the heading of the centreline there.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct StreetPoint {
    pub x: f64,
    pub y: f64,
    pub heading: f64,
}

impl Route {
    /// A route at least `min_length` long, starting at the origin heading along +x:
    /// straights alternating with curves whose direction keeps the overall heading within
    /// about ±90° of the start, so the street never folds back onto itself.
    /// A route of at least `min_length` metres whose first straight is at least
    /// `first_straight` metres long (the ego starts on it).
    pub fn generate(cfg: &StreetConfig, min_length: f64, first_straight: f64, rng: &mut impl Rng) -> Self {
        let mut segments = Vec::new();
        let (mut s, mut x, mut y, mut heading) = (0.0, 0.0, 0.0, 0.0);
        let mut straight = true;
        // The first straight is long enough that the clip starts on a straight.
        let mut first = true;
        while s < min_length {
            let (length, curvature) = if straight {
                let mut l = rng.uniform_in(cfg.straight_length_range_m);
                if first {
                    l = l.max(first_straight.min(min_length));
                    first = false;
                }
                (l, 0.0)
            } else {
                let radius = rng.uniform_in(cfg.curve_radius_range_m);
                let angle = rng.uniform_in(cfg.curve_angle_range_deg).to_radians();
                let sign = if heading > 0.6 {
                    -1.0
                } else if heading < -0.6 || rng.chance(0.5) {
                    1.0
                } else {
                    -1.0
                };
                (radius * angle, sign / radius)
            };
            let seg = Segment {
                s0: s,
                length,
                x0: x,
                y0: y,
                heading0: heading,
                curvature,
            };
            (x, y, heading) = seg.at(length);
            s += length;
            segments.push(seg);
            straight = !straight;
        }
        Self { segments, length: s }
    }

    /// A straight route along +x (for tests).
    #[cfg(test)]
    pub fn straight(length: f64) -> Self {
        Self {
            segments: vec![Segment {
                s0: 0.0,
                length,
                x0: 0.0,
                y0: 0.0,
                heading0: 0.0,
                curvature: 0.0,
            }],
            length,
        }
    }

    pub fn length(&self) -> f64 {
        self.length
    }

    /// The centreline at arc length `s`; beyond either end the route continues straight.
    pub fn centre(&self, s: f64) -> StreetPoint {
        let i = self.segments.partition_point(|seg| seg.s0 <= s).saturating_sub(1);
        let seg = &self.segments[i];
        let (x, y, heading) = if s < 0.0 {
            let (x, y, h) = seg.at(0.0);
            (x + s * h.cos(), y + s * h.sin(), h)
        } else if s > self.length {
            let last = &self.segments[self.segments.len() - 1];
            let (x, y, h) = last.at(last.length);
            let extra = s - self.length;
            (x + extra * h.cos(), y + extra * h.sin(), h)
        } else {
            seg.at(s - seg.s0)
        };
        StreetPoint { x, y, heading }
    }

    /// The point `d` metres left of the centreline at `s` (the heading is the centreline's).
    pub fn offset(&self, s: f64, d: f64) -> StreetPoint {
        let c = self.centre(s);
        StreetPoint {
            x: c.x - d * c.heading.sin(),
            y: c.y + d * c.heading.cos(),
            heading: c.heading,
        }
    }

    /// Largest |curvature| over `[s0, s1]`.
    pub fn max_curvature(&self, s0: f64, s1: f64) -> f64 {
        self.segments
            .iter()
            .filter(|seg| seg.s0 <= s1 && seg.s0 + seg.length >= s0)
            .map(|seg| seg.curvature.abs())
            .fold(0.0, f64::max)
    }

    /// True when a point at lateral offset `d` near `s` would lie past the centre of a curve
    /// (inner side, `|d|` close to the radius), where the offset street folds.
    pub fn folds_at(&self, s0: f64, s1: f64, d: f64) -> bool {
        self.segments
            .iter()
            .filter(|seg| seg.s0 <= s1 && seg.s0 + seg.length >= s0)
            .any(|seg| seg.curvature * d > 0.0 && d.abs() * seg.curvature.abs() > 0.7)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::rng::{Stream, clip_stream};

    #[test]
    fn centreline_is_continuous_and_unit_speed() {
        let cfg = StreetConfig::default();
        let route = Route::generate(&cfg, 800.0, 220.0, &mut clip_stream(5, 0, Stream::Route));
        assert!(route.length() >= 800.0);
        let mut prev = route.centre(-10.0);
        let ds = 0.05;
        let mut s = -10.0 + ds;
        while s < route.length() + 10.0 {
            let p = route.centre(s);
            let step = ((p.x - prev.x).powi(2) + (p.y - prev.y).powi(2)).sqrt();
            assert!((step - ds).abs() < 1e-3, "s = {s}: step {step}");
            let dh = (p.heading - prev.heading).abs();
            assert!(dh < 0.01, "heading jumps at s = {s}");
            prev = p;
            s += ds;
        }
    }

    #[test]
    fn the_study_presets_routes_bend_soon_after_the_start() {
        // The ego starts 150 m along the route and drives about 50 m in a `study` clip.
        let street = crate::SimConfig::preset(crate::Preset::Study, 1).street;
        for seed in 0..20 {
            let first = 150.0 + street.straight_ahead_at_start_m;
            let route = Route::generate(&street, 400.0, first, &mut clip_stream(seed, 0, Stream::Route));
            assert!(route.max_curvature(150.0, 220.0) > 0.0, "seed {seed}: no bend");
            assert_eq!(
                route.max_curvature(0.0, first - 0.1),
                0.0,
                "seed {seed}: the start is straight"
            );
        }
    }

    #[test]
    fn offset_is_to_the_left() {
        let r = Route::straight(100.0);
        let p = r.offset(10.0, 2.0);
        assert!((p.x - 10.0).abs() < 1e-12 && (p.y - 2.0).abs() < 1e-12);
    }
}
