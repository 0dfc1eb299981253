//! Speed profiles: distance travelled as a function of time, piecewise with constant
//! acceleration, so position and velocity are exact at any time (no integration drift and
//! nothing that depends on the frame rate).

use rand::Rng;

use crate::rng::RngExt;

#[derive(Clone, Copy, Debug, PartialEq)]
struct Knot {
    t: f64,
    s: f64,
    v: f64,
    a: f64,
}

/// Distance `s(t)` along a path, with `s(0) = 0`.
#[derive(Clone, Debug, PartialEq)]
pub struct SpeedProfile {
    knots: Vec<Knot>,
}

/// How to draw a drive: cruise phases at random speeds, optional stops.
#[derive(Clone, Copy, Debug)]
pub struct DriveStyle {
    pub speed_range: [f64; 2],
    pub cruise_duration_range: [f64; 2],
    pub stop_probability: f64,
    pub stop_duration_range: [f64; 2],
    pub acceleration: f64,
}

impl SpeedProfile {
    /// Constant speed for all time.
    pub fn constant(v: f64) -> Self {
        Self {
            knots: vec![Knot {
                t: 0.0,
                s: 0.0,
                v,
                a: 0.0,
            }],
        }
    }

    /// A random drive covering at least `[0, duration]`. Starts cruising (or, with the stop
    /// probability, standing) at time 0.
    pub fn random(style: &DriveStyle, duration: f64, rng: &mut impl Rng) -> Self {
        let mut knots = Vec::new();
        let (mut t, mut s) = (0.0, 0.0);
        let mut v = if rng.chance(style.stop_probability * 0.5) {
            0.0
        } else {
            rng.uniform_in(style.speed_range)
        };
        let acc = style.acceleration.max(1e-3);
        // Each loop: hold the current speed, then ramp to the next target.
        while t <= duration + 1.0 {
            let hold = if v == 0.0 {
                rng.uniform_in(style.stop_duration_range)
            } else {
                rng.uniform_in(style.cruise_duration_range)
            };
            knots.push(Knot { t, s, v, a: 0.0 });
            t += hold;
            s += v * hold;
            let target = if v > 0.0 && rng.chance(style.stop_probability) {
                0.0
            } else {
                rng.uniform_in(style.speed_range)
            };
            let a = if target > v { acc } else { -acc };
            let ramp = (target - v).abs() / acc;
            if ramp > 0.0 {
                knots.push(Knot { t, s, v, a });
                t += ramp;
                s += v * ramp + 0.5 * a * ramp * ramp;
            }
            v = target;
        }
        knots.push(Knot { t, s, v, a: 0.0 });
        Self { knots }
    }

    fn knot(&self, t: f64) -> &Knot {
        let i = self.knots.partition_point(|k| k.t <= t).saturating_sub(1);
        &self.knots[i]
    }

    /// Distance at time `t` (before time 0 the first speed is extrapolated backwards).
    pub fn distance(&self, t: f64) -> f64 {
        let k = self.knot(t);
        let dt = t - k.t;
        if dt < 0.0 {
            return k.s + k.v * dt;
        }
        k.s + k.v * dt + 0.5 * k.a * dt * dt
    }

    /// Speed at time `t`.
    #[cfg(test)]
    pub fn speed(&self, t: f64) -> f64 {
        let k = self.knot(t);
        let dt = (t - k.t).max(0.0);
        (k.v + k.a * dt).max(0.0)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::rng::{Stream, clip_stream};

    #[test]
    fn profile_is_continuous_and_never_reverses() {
        let style = DriveStyle {
            speed_range: [1.0, 8.0],
            cruise_duration_range: [1.0, 4.0],
            stop_probability: 0.4,
            stop_duration_range: [1.0, 3.0],
            acceleration: 1.5,
        };
        let p = SpeedProfile::random(&style, 60.0, &mut clip_stream(1, 0, Stream::Ego));
        let mut prev = p.distance(0.0);
        let dt = 0.01;
        for i in 1..6000 {
            let t = i as f64 * dt;
            let s = p.distance(t);
            assert!(s >= prev - 1e-12, "reverses at {t}");
            assert!(((s - prev) / dt - p.speed(t - dt / 2.0)).abs() < 0.05, "t = {t}");
            assert!(p.speed(t) <= 8.0 + 1e-9);
            prev = s;
        }
    }
}
