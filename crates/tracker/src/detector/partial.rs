//! Partial views of cars. A LiDAR often sees only the rear or the front of a car ahead: one
//! face, 1.3–2.6 m across and a few centimetres deep. Fitted as it is, that face looks like a
//! cyclist seen from the side, and its centre sits half a car length in front of the car's.
//! The two are told apart by what stands above 1 m: a car's cabin spans most of its width,
//! a rider's body only a fraction of the bicycle's length. A car's box is then completed to
//! the class's typical size, growing away from the sensor (the hidden side is the far one),
//! as amodal boxes are annotated.

use std::f64::consts::{FRAC_PI_2, PI};

use crate::detector::classify::SizePrior;
use crate::detector::fit::Rectangle;

/// Deepest a face may be, metres (a cyclist seen from the side, handlebar and all, is deeper).
const MAX_FACE_DEPTH_M: f64 = 0.5;
/// Height above the ground from which points belong to a cabin or a rider, metres.
const UPPER_BODY_M: f64 = 1.0;
/// Share of the face's span that its upper points must cover for a car.
const CABIN_SPAN_SHARE: f64 = 0.6;

/// True when the rectangle is a single face whose upper points (`[along, height]` pairs:
/// coordinate along the face and height above ground) span it like a car's cabin does, for a
/// face as wide as a car (`width_range`).
pub(crate) fn is_car_face(rect: &Rectangle, points: &[[f64; 2]], width_range: [f64; 2]) -> bool {
    if rect.width > MAX_FACE_DEPTH_M || rect.length < width_range[0] || rect.length > width_range[1] {
        return false;
    }
    let upper = points.iter().filter(|p| p[1] > UPPER_BODY_M).map(|p| p[0]);
    let (lo, hi) = upper.fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), a| (lo.min(a), hi.max(a)));
    hi - lo >= CABIN_SPAN_SHARE * rect.length
}

/// The coordinate of a BEV point along the rectangle's length axis, from its centre.
pub(crate) fn along(rect: &Rectangle, p: [f64; 2]) -> f64 {
    let (s, c) = rect.yaw.sin_cos();
    (p[0] - rect.centre[0]) * c + (p[1] - rect.centre[1]) * s
}

/// A face seen as a car's rear or front: the car's length axis is the face's normal.
pub(crate) fn face_to_car(rect: &Rectangle) -> Rectangle {
    Rectangle {
        centre: rect.centre,
        yaw: wrap_half_turn(rect.yaw + FRAC_PI_2),
        length: rect.width,
        width: rect.length,
    }
}

/// Completes a car seen only in part: a side shorter than the prior's typical size by more
/// than one standard deviation grows to the typical size (a fully seen small car keeps its
/// own size).
pub(crate) fn complete_partial_view(rect: &Rectangle, prior: &SizePrior) -> Rectangle {
    let target = |k: usize, seen: f64| {
        if seen < prior.mean[k] - prior.sigma[k] {
            prior.mean[k]
        } else {
            seen
        }
    };
    complete_away_from_sensor(rect, target(0, rect.length), target(1, rect.width))
}

/// Grows the rectangle to at least `length × width`, keeping the edges nearest the sensor
/// (at the origin) where they are.
pub(crate) fn complete_away_from_sensor(rect: &Rectangle, length: f64, width: f64) -> Rectangle {
    let (s, c) = rect.yaw.sin_cos();
    let axes = [[c, s], [-s, c]];
    let mut centre = rect.centre;
    let mut extent = [rect.length, rect.width];
    for (k, target) in [length, width].into_iter().enumerate() {
        let grow = target - extent[k];
        if grow <= 0.0 {
            continue;
        }
        // Away from the sensor: the sign of the centre's own coordinate on this axis.
        let outward = (centre[0] * axes[k][0] + centre[1] * axes[k][1]).signum();
        centre[0] += outward * grow / 2.0 * axes[k][0];
        centre[1] += outward * grow / 2.0 * axes[k][1];
        extent[k] = target;
    }
    Rectangle {
        centre,
        yaw: rect.yaw,
        length: extent[0],
        width: extent[1],
    }
}

fn wrap_half_turn(yaw: f64) -> f64 {
    let mut y = yaw;
    while y > FRAC_PI_2 {
        y -= PI;
    }
    while y <= -FRAC_PI_2 {
        y += PI;
    }
    y
}

#[cfg(test)]
mod tests {
    use super::*;

    fn face() -> Rectangle {
        // A rear face 20 m ahead, 1.8 m across (along y), 0.2 m deep.
        Rectangle {
            centre: [20.0, 1.0],
            yaw: FRAC_PI_2,
            length: 1.8,
            width: 0.2,
        }
    }

    #[test]
    fn a_cabin_makes_a_car_face_and_a_rider_does_not() {
        let cabin: Vec<[f64; 2]> = (0..9).map(|i| [-0.75 + 0.19 * f64::from(i), 1.3]).collect();
        let rider: Vec<[f64; 2]> = (0..9)
            .map(|i| [-0.9 + 0.2 * f64::from(i), 0.5])
            .chain((0..3).map(|i| [0.1 * f64::from(i), 1.4]))
            .collect();
        assert!(is_car_face(&face(), &cabin, [1.3, 2.6]));
        assert!(!is_car_face(&face(), &rider, [1.3, 2.6]));
        let deep = Rectangle { width: 1.7, ..face() };
        assert!(!is_car_face(&deep, &cabin, [1.3, 2.6]));
    }

    #[test]
    fn a_face_completes_to_a_car_behind_it() {
        let car = complete_away_from_sensor(&face_to_car(&face()), 4.2, 1.8);
        assert!((car.length - 4.2).abs() < 1e-12 && (car.width - 1.8).abs() < 1e-12);
        // The near (rear) face stays at x = 19.9; the box grows away from the sensor.
        assert!((car.centre[0] - (19.9 + 2.1)).abs() < 1e-9, "{car:?}");
        assert!((car.centre[1] - 1.0).abs() < 1e-9);
        assert!(car.yaw.abs() < 1e-12);
        assert!((along(&face(), [20.0, 1.5]) - 0.5).abs() < 1e-12);
    }
}
