//! Oriented rectangle fitting in bird's-eye view by L-shape search (Zhang et al., 2017,
//! "Efficient L-shape fitting for vehicle detection using laser scanners", closeness
//! criterion). A LiDAR sees one or two sides of an object; the rectangle whose nearest
//! edges hug the points best is the one aligned with those sides, which a minimum-area
//! rectangle of a partial view often is not.

use std::f64::consts::{FRAC_PI_2, PI};

/// An oriented rectangle in the LiDAR's x–y plane.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Rectangle {
    pub centre: [f64; 2],
    /// Direction of the `length` side, in (−π/2, π/2].
    pub yaw: f64,
    /// The longer side.
    pub length: f64,
    pub width: f64,
}

/// Points closer to an edge than this all count as "on it" (keeps 1/d finite).
const MIN_EDGE_DISTANCE: f64 = 0.01;

/// Closeness score of the rectangle aligned with angle `theta` (higher is better).
fn closeness(points: &[[f64; 2]], theta: f64, scratch: &mut Vec<[f64; 2]>) -> f64 {
    let (s, c) = theta.sin_cos();
    scratch.clear();
    scratch.extend(points.iter().map(|p| [p[0] * c + p[1] * s, -p[0] * s + p[1] * c]));
    let mut lo = [f64::INFINITY; 2];
    let mut hi = [f64::NEG_INFINITY; 2];
    for q in scratch.iter() {
        for k in 0..2 {
            lo[k] = lo[k].min(q[k]);
            hi[k] = hi[k].max(q[k]);
        }
    }
    // Per axis, measure distances to whichever edge (min or max) the points hug overall:
    // that is the visible side.
    let mut use_low = [true; 2];
    for k in 0..2 {
        let (mut to_lo, mut to_hi) = (0.0, 0.0);
        for q in scratch.iter() {
            to_lo += (q[k] - lo[k]).powi(2);
            to_hi += (hi[k] - q[k]).powi(2);
        }
        use_low[k] = to_lo <= to_hi;
    }
    scratch
        .iter()
        .map(|q| {
            let d = |k: usize| {
                if use_low[k] { q[k] - lo[k] } else { hi[k] - q[k] }
            };
            1.0 / d(0).min(d(1)).max(MIN_EDGE_DISTANCE)
        })
        .sum()
}

/// Fits a rectangle to BEV points, searching orientations in `[0, π/2)` with the given step
/// (radians). Returns `None` for fewer than three points.
pub fn fit_rectangle(points: &[[f64; 2]], angle_step: f64) -> Option<Rectangle> {
    if points.len() < 3 {
        return None;
    }
    // Centre the points first: the criterion is translation invariant and this keeps the
    // projections small (better rounding far from the sensor).
    let n = points.len() as f64;
    let mean = points
        .iter()
        .fold([0.0, 0.0], |a, p| [a[0] + p[0] / n, a[1] + p[1] / n]);
    let local: Vec<[f64; 2]> = points.iter().map(|p| [p[0] - mean[0], p[1] - mean[1]]).collect();
    let steps = ((FRAC_PI_2 / angle_step.max(1e-3)).ceil() as usize).max(1);
    let mut scratch = Vec::with_capacity(local.len());
    let mut best = (f64::NEG_INFINITY, 0.0);
    for i in 0..steps {
        let theta = i as f64 * FRAC_PI_2 / steps as f64;
        let score = closeness(&local, theta, &mut scratch);
        if score > best.0 {
            best = (score, theta);
        }
    }
    let theta = best.1;
    let (s, c) = theta.sin_cos();
    let mut lo = [f64::INFINITY; 2];
    let mut hi = [f64::NEG_INFINITY; 2];
    for p in &local {
        let q = [p[0] * c + p[1] * s, -p[0] * s + p[1] * c];
        for k in 0..2 {
            lo[k] = lo[k].min(q[k]);
            hi[k] = hi[k].max(q[k]);
        }
    }
    let mid = [(lo[0] + hi[0]) / 2.0, (lo[1] + hi[1]) / 2.0];
    let centre = [mean[0] + mid[0] * c - mid[1] * s, mean[1] + mid[0] * s + mid[1] * c];
    let (e0, e1) = (hi[0] - lo[0], hi[1] - lo[1]);
    let (length, width, mut yaw) = if e0 >= e1 {
        (e0, e1, theta)
    } else {
        (e1, e0, theta + FRAC_PI_2)
    };
    // A rectangle has no front: report the heading in (−π/2, π/2].
    if yaw > FRAC_PI_2 {
        yaw -= PI;
    }
    Some(Rectangle {
        centre,
        yaw,
        length,
        width,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Points on the outline of a rectangle, optionally only the two sides facing the origin.
    pub(crate) fn outline(centre: [f64; 2], yaw: f64, length: f64, width: f64, visible_only: bool) -> Vec<[f64; 2]> {
        let (s, c) = yaw.sin_cos();
        let mut out = Vec::new();
        let steps = 40;
        for side in 0..4 {
            for i in 0..steps {
                let t = i as f64 / steps as f64 - 0.5;
                let (a, b) = match side {
                    0 => (t * length, -width / 2.0),
                    1 => (t * length, width / 2.0),
                    2 => (-length / 2.0, t * width),
                    _ => (length / 2.0, t * width),
                };
                let p = [centre[0] + a * c - b * s, centre[1] + a * s + b * c];
                out.push(p);
            }
        }
        if visible_only {
            // Keep the points nearer the origin than the centre along each box axis.
            let to_origin = [-centre[0], -centre[1]];
            let (u, v) = (
                to_origin[0] * c + to_origin[1] * s,
                -to_origin[0] * s + to_origin[1] * c,
            );
            out.retain(|p| {
                let d = [p[0] - centre[0], p[1] - centre[1]];
                let (a, b) = (d[0] * c + d[1] * s, -d[0] * s + d[1] * c);
                (a * u.signum() >= length / 2.0 - 1e-9) || (b * v.signum() >= width / 2.0 - 1e-9)
            });
        }
        out
    }

    fn angle_error(a: f64, b: f64) -> f64 {
        let d = (a - b).rem_euclid(PI);
        d.min(PI - d)
    }

    #[test]
    fn fits_full_and_l_shaped_outlines() {
        for (yaw, visible_only) in [(0.4, false), (-1.2, false), (0.4, true), (1.0, true)] {
            let pts = outline([15.0, 3.0], yaw, 4.2, 1.8, visible_only);
            let r = fit_rectangle(&pts, 1f64.to_radians() / 2.0).unwrap();
            assert!(angle_error(r.yaw, yaw) < 1.0f64.to_radians(), "{yaw}: {r:?}");
            assert!((r.length - 4.2).abs() < 0.15, "{r:?}");
            assert!((r.width - 1.8).abs() < 0.15, "{r:?}");
            assert!(r.yaw > -FRAC_PI_2 && r.yaw <= FRAC_PI_2);
            if !visible_only {
                assert!((r.centre[0] - 15.0).abs() < 0.05 && (r.centre[1] - 3.0).abs() < 0.05);
            }
        }
    }
}
