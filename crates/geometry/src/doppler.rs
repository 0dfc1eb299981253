//! The radar's own velocity from one frame's Doppler, and the ego motion between two frames
//! from the two frames' velocities.
//!
//! Conventions (SPEC §7): a point `p` (radar frame, metres) has unit direction `d = p / ‖p‖`
//! and measured radial velocity `v_r` (m/s), **positive when the point moves away** from the
//! sensor. A static point seen from a sensor moving with velocity `v_s` (relative to the world,
//! expressed in the radar frame) measures `v_r = −d · v_s`. The sensor's rotation adds nothing
//! to `v_r`: `ω × p` is perpendicular to `p`. So one frame's static returns determine `v_s`
//! linearly, and returns of moving objects, ghosts and corrupted Doppler are outliers of that
//! fit: the fit's inlier mask is a static/moving segmentation that needs no training.
//!
//! The rotation between frames is not seen by a single radar's Doppler. A car does not slide
//! sideways at its rear axle, so a radar mounted `r` metres ahead of that axle moves sideways at
//! `ω · r` when the car turns at yaw rate `ω` (Kellner et al., ITSC 2013): [`YawRateModel`] turns
//! the lateral velocity into a yaw rate. Its two numbers are a property of the mounting, which
//! the calibration files do not give; [`fit_yaw_rate_model`] estimates them once from frames
//! with a recorded odometry.

use rand::Rng;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

use crate::{Mat3, Transform3, Vec3, rot_z};

/// Why no velocity (or yaw-rate model) can be estimated. Never a guess instead.
#[derive(Debug, thiserror::Error, PartialEq)]
pub enum DopplerError {
    #[error("{points} points but {velocities} radial velocities")]
    LengthMismatch { points: usize, velocities: usize },
    #[error("only {usable} usable returns (finite, at least {min_range_m} m away); {needed} are needed")]
    TooFewPoints {
        usable: usize,
        needed: usize,
        min_range_m: f64,
    },
    #[error(
        "the returns' directions lie (nearly) in a plane (spread {spread:.2e} < {min:.1e}): the velocity across it is unobservable"
    )]
    Degenerate { spread: f64, min: f64 },
    #[error("no consensus: the best velocity explains {inliers} of {usable} returns (at least {needed} required)")]
    NoConsensus {
        inliers: usize,
        usable: usize,
        needed: usize,
    },
    #[error("invalid Doppler fit settings: {0}")]
    Config(String),
    #[error("yaw-rate model: {0}")]
    YawRateModel(String),
}

/// Settings of [`fit_ego_velocity`].
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct DopplerFitConfig {
    /// The search's inlier threshold (m/s): a return is an inlier of a candidate velocity when
    /// its measured `v_r` is within this of the prediction. The radar's own Doppler noise is
    /// about 0.01 m/s, but the direction noise (0.3–0.6°) adds up to ~0.05 m/s at 10 m/s;
    /// 0.15 m/s keeps those and rejects a pedestrian walking at 0.5 m/s radially. It is also
    /// the largest threshold of the refinement.
    pub inlier_threshold_mps: f64,
    /// The refinement's threshold is this many robust σ of the inliers' residuals
    /// (1.4826 · their median absolute value) ...
    pub refine_sigmas: f64,
    /// ... but at least this (m/s): a threshold adapted to the sensor's noise, so a slow
    /// mover is not taken for static on a quiet radar.
    pub min_inlier_threshold_mps: f64,
    /// Most minimal 3-point sets tried; the search stops earlier once a set of only inliers has
    /// been drawn with probability `confidence` (the standard RANSAC bound).
    pub max_iterations: usize,
    pub confidence: f64,
    /// The consensus must hold at least this share of the usable returns.
    pub min_inlier_share: f64,
    /// Returns nearer than this (m) have no reliable direction and are not used.
    pub min_range_m: f64,
    /// Smallest eigenvalue of the mean `d dᵀ` over the inliers: below it the directions are
    /// (nearly) coplanar and the velocity across that plane is a guess. 1e-4 is an rms
    /// out-of-plane angle of about 0.6°.
    pub min_direction_spread: f64,
    /// Seed of the minimal-set draws: the same input and seed give the same fit.
    pub seed: u64,
    /// The most a car's velocity changes per second (m/s²): between two frames `dt` apart a
    /// frame's velocity lies within `max_acceleration_mps2 · dt` of its neighbour's
    /// ([`VelocityPrior`]). 10 m/s² is a full emergency stop.
    pub max_acceleration_mps2: f64,
}

impl Default for DopplerFitConfig {
    fn default() -> Self {
        Self {
            inlier_threshold_mps: 0.15,
            refine_sigmas: 3.0,
            min_inlier_threshold_mps: 0.03,
            max_iterations: 300,
            confidence: 0.9999,
            min_inlier_share: 0.3,
            min_range_m: 0.5,
            min_direction_spread: 1e-4,
            seed: 0,
            max_acceleration_mps2: 10.0,
        }
    }
}

impl DopplerFitConfig {
    fn check(&self) -> Result<(), DopplerError> {
        let ok = self.inlier_threshold_mps.is_finite()
            && self.inlier_threshold_mps > 0.0
            && self.refine_sigmas.is_finite()
            && self.refine_sigmas > 0.0
            && self.min_inlier_threshold_mps > 0.0
            && self.min_inlier_threshold_mps <= self.inlier_threshold_mps
            && self.max_iterations > 0
            && (0.0..1.0).contains(&self.confidence)
            && (0.0..=1.0).contains(&self.min_inlier_share)
            && self.min_range_m.is_finite()
            && self.min_range_m >= 0.0
            && self.min_direction_spread.is_finite()
            && self.min_direction_spread >= 0.0
            && self.max_acceleration_mps2 > 0.0;
        if ok {
            Ok(())
        } else {
            Err(DopplerError::Config(format!("{self:?}")))
        }
    }
}

/// What is known of a frame's velocity before its fit: from a neighbouring frame of the same
/// drive, within how much the car can accelerate in between. The fit then takes the best
/// consensus near it, so a large object moving through the scene (a bus passing a slow car)
/// cannot take the static world's place; without any consensus near it, the fit falls back to
/// the unconstrained search.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct VelocityPrior {
    pub velocity: Vec3,
    /// Largest plausible distance of the frame's velocity from `velocity` (m/s).
    pub radius_mps: f64,
}

/// The sensor's velocity fitted to one frame's returns.
#[derive(Clone, Debug, PartialEq)]
pub struct EgoVelocity {
    /// The sensor's velocity relative to the static world, in the radar frame (m/s).
    pub velocity: Vec3,
    /// Its covariance, `σ² (AᵀA)⁻¹` over the inliers ((m/s)²).
    pub covariance: Mat3,
    /// Per input point: `true` = consistent with a static world (the static estimate).
    /// Unusable points (non-finite, too near) are `false`.
    pub inliers: Vec<bool>,
    pub inlier_count: usize,
    /// Returns that entered the fit (finite, far enough).
    pub usable: usize,
    /// Standard deviation of the inliers' residuals `v_r + d·v_s` (m/s).
    pub residual_sigma_mps: f64,
}

impl EgoVelocity {
    /// Share of the usable returns that are inliers.
    pub fn inlier_share(&self) -> f64 {
        self.inlier_count as f64 / self.usable.max(1) as f64
    }
}

/// The radial velocity a static point at `p` shows to a sensor moving at `velocity`:
/// `−d · v_s`. `None` at the origin.
pub fn static_radial_velocity(p: &Vec3, velocity: &Vec3) -> Option<f64> {
    let range = p.norm();
    (range > 0.0 && range.is_finite()).then(|| -p.dot(velocity) / range)
}

/// One usable return: its direction and measured radial velocity.
struct Return {
    index: usize,
    direction: Vec3,
    v_r: f64,
}

fn usable_returns(points: &[Vec3], v_r: &[f64], min_range: f64) -> Vec<Return> {
    points
        .iter()
        .zip(v_r)
        .enumerate()
        .filter_map(|(index, (p, &v))| {
            let range = p.norm();
            (range.is_finite() && range >= min_range && range > 0.0 && v.is_finite()).then(|| Return {
                index,
                direction: p / range,
                v_r: v,
            })
        })
        .collect()
}

/// The residual of a return under `velocity`: measured minus predicted radial velocity.
fn residual(r: &Return, velocity: &Vec3) -> f64 {
    r.v_r + r.direction.dot(velocity)
}

/// `Σ d dᵀ` over the returns.
fn normal_matrix<'a>(returns: impl Iterator<Item = &'a Return>) -> Mat3 {
    returns.fold(Mat3::zeros(), |m, r| m + r.direction * r.direction.transpose())
}

fn smallest_eigenvalue(m: &Mat3) -> f64 {
    m.symmetric_eigenvalues().min()
}

/// The least-squares velocity of `returns` (`−Σ d v_r` against `Σ d dᵀ`), or `None` when the
/// normal matrix is singular.
fn least_squares<'a>(returns: impl Iterator<Item = &'a Return> + Clone) -> Option<(Vec3, Mat3)> {
    let normal = normal_matrix(returns.clone());
    let rhs = returns.fold(Vec3::zeros(), |s, r| s - r.direction * r.v_r);
    let inverse = normal.try_inverse()?;
    Some((inverse * rhs, inverse))
}

/// The velocity through three returns, unless their directions are nearly coplanar.
fn minimal_solution(a: &Return, b: &Return, c: &Return) -> Option<Vec3> {
    let m = Mat3::from_rows(&[
        a.direction.transpose(),
        b.direction.transpose(),
        c.direction.transpose(),
    ]);
    // |det| of three unit vectors is the volume they span: below 1e-3 the solution is noise.
    if m.determinant().abs() < 1e-3 {
        return None;
    }
    m.try_inverse().map(|inv| inv * Vec3::new(-a.v_r, -b.v_r, -c.v_r))
}

/// MSAC cost of a velocity (truncated squared residuals) and its inlier count.
fn consensus(returns: &[Return], velocity: &Vec3, threshold: f64) -> (f64, usize) {
    returns.iter().fold((0.0, 0), |(cost, n), r| {
        let e = residual(r, velocity).abs();
        if e < threshold {
            (cost + e * e, n + 1)
        } else {
            (cost + threshold * threshold, n)
        }
    })
}

/// Draws needed for a set of only inliers with probability `confidence`, at inlier share `w`.
fn draws_needed(confidence: f64, w: f64) -> f64 {
    let all_inliers = w.powi(3);
    if all_inliers >= 1.0 {
        return 1.0;
    }
    if all_inliers <= 0.0 {
        return f64::INFINITY;
    }
    (1.0 - confidence).ln() / (1.0 - all_inliers).ln()
}

/// The RANSAC (MSAC-scored) search over minimal sets: the best velocity found (within the
/// prior's radius, when one is given).
fn ransac(returns: &[Return], config: &DopplerFitConfig, prior: Option<&VelocityPrior>) -> Option<Vec3> {
    let mut rng = ChaCha8Rng::seed_from_u64(config.seed);
    let n = returns.len();
    let mut best: Option<(f64, Vec3)> = None;
    let mut needed = config.max_iterations as f64;
    let mut draw = 0;
    while draw < config.max_iterations && (draw as f64) < needed {
        draw += 1;
        let i = rng.random_range(0..n);
        let j = rng.random_range(0..n - 1);
        let k = rng.random_range(0..n - 2);
        // Three distinct indices from three uniform draws over shrinking ranges.
        let j = if j >= i { j + 1 } else { j };
        let (lo, hi) = (i.min(j), i.max(j));
        let k = if k >= lo { k + 1 } else { k };
        let k = if k >= hi { k + 1 } else { k };
        let Some(v) = minimal_solution(&returns[i], &returns[j], &returns[k]) else {
            continue;
        };
        if prior.is_some_and(|p| (v - p.velocity).norm() > p.radius_mps) {
            continue;
        }
        let (cost, inliers) = consensus(returns, &v, config.inlier_threshold_mps);
        if best.is_none_or(|(c, _)| cost < c) {
            best = Some((cost, v));
            needed = draws_needed(config.confidence, inliers as f64 / n as f64);
        }
    }
    best.map(|(_, v)| v)
}

/// The refinement's threshold: `refine_sigmas` robust σ of the current inliers' residuals,
/// within `[min_inlier_threshold_mps, inlier_threshold_mps]`.
fn refined_threshold(returns: &[Return], flags: &[bool], velocity: &Vec3, config: &DopplerFitConfig) -> f64 {
    let mut abs: Vec<f64> = returns
        .iter()
        .zip(flags)
        .filter(|(_, f)| **f)
        .map(|(r, _)| residual(r, velocity).abs())
        .collect();
    if abs.is_empty() {
        return config.inlier_threshold_mps;
    }
    let mid = abs.len() / 2;
    let (_, median, _) = abs.select_nth_unstable_by(mid, f64::total_cmp);
    (config.refine_sigmas * 1.4826 * *median).clamp(config.min_inlier_threshold_mps, config.inlier_threshold_mps)
}

/// The inlier flags of `returns` under `velocity`.
fn inlier_flags(returns: &[Return], velocity: &Vec3, threshold: f64) -> Vec<bool> {
    returns
        .iter()
        .map(|r| residual(r, velocity).abs() < threshold)
        .collect()
}

/// The sensor's velocity from one frame: `points` in the radar frame, `v_r` their measured
/// radial velocities (see the module docs for the sign). Minimal 3-point sets drawn with
/// `config.seed` (RANSAC, MSAC scoring), then least squares on the inliers with a threshold
/// adapted to their residuals, repeated until the inlier set is stable. Fewer than 3 usable returns, coplanar directions or a consensus below
/// `min_inlier_share` are errors.
pub fn fit_ego_velocity(points: &[Vec3], v_r: &[f64], config: &DopplerFitConfig) -> Result<EgoVelocity, DopplerError> {
    fit_ego_velocity_near(points, v_r, config, None)
}

/// [`fit_ego_velocity`] with a [`VelocityPrior`]: the consensus is searched near it first, and
/// without one there (too few inliers), everywhere.
pub fn fit_ego_velocity_near(
    points: &[Vec3],
    v_r: &[f64],
    config: &DopplerFitConfig,
    prior: Option<&VelocityPrior>,
) -> Result<EgoVelocity, DopplerError> {
    match (prior, fit_with_prior(points, v_r, config, prior)) {
        (Some(_), Err(DopplerError::NoConsensus { .. })) => fit_with_prior(points, v_r, config, None),
        (_, result) => result,
    }
}

fn fit_with_prior(
    points: &[Vec3],
    v_r: &[f64],
    config: &DopplerFitConfig,
    prior: Option<&VelocityPrior>,
) -> Result<EgoVelocity, DopplerError> {
    config.check()?;
    if points.len() != v_r.len() {
        return Err(DopplerError::LengthMismatch {
            points: points.len(),
            velocities: v_r.len(),
        });
    }
    let returns = usable_returns(points, v_r, config.min_range_m);
    let usable = returns.len();
    if usable < 3 {
        return Err(DopplerError::TooFewPoints {
            usable,
            needed: 3,
            min_range_m: config.min_range_m,
        });
    }
    let spread = smallest_eigenvalue(&normal_matrix(returns.iter())) / usable as f64;
    if spread < config.min_direction_spread {
        return Err(DopplerError::Degenerate {
            spread,
            min: config.min_direction_spread,
        });
    }
    let needed = ((config.min_inlier_share * usable as f64).ceil() as usize).max(3);
    let no_consensus = |inliers| DopplerError::NoConsensus {
        inliers,
        usable,
        needed,
    };
    let mut velocity = ransac(&returns, config, prior).ok_or_else(|| no_consensus(0))?;
    let mut flags = inlier_flags(&returns, &velocity, config.inlier_threshold_mps);
    let mut inverse = Mat3::zeros();
    for _ in 0..10 {
        let count = flags.iter().filter(|&&f| f).count();
        if count < needed {
            return Err(no_consensus(count));
        }
        let inliers = returns.iter().zip(&flags).filter(|(_, f)| **f).map(|(r, _)| r);
        let inlier_spread = smallest_eigenvalue(&normal_matrix(inliers.clone())) / count as f64;
        if inlier_spread < config.min_direction_spread {
            return Err(DopplerError::Degenerate {
                spread: inlier_spread,
                min: config.min_direction_spread,
            });
        }
        let (v, inv) = least_squares(inliers).ok_or(DopplerError::Degenerate {
            spread: inlier_spread,
            min: config.min_direction_spread,
        })?;
        velocity = v;
        inverse = inv;
        let threshold = refined_threshold(&returns, &flags, &velocity, config);
        let next = inlier_flags(&returns, &velocity, threshold);
        if next == flags {
            break;
        }
        flags = next;
    }
    let (mut sum_sq, mut count) = (0.0, 0);
    let mut inliers = vec![false; points.len()];
    for (r, _) in returns.iter().zip(&flags).filter(|(_, f)| **f) {
        sum_sq += residual(r, &velocity).powi(2);
        count += 1;
        inliers[r.index] = true;
    }
    if count < needed {
        return Err(no_consensus(count));
    }
    let variance = sum_sq / (count.saturating_sub(3).max(1)) as f64;
    Ok(EgoVelocity {
        velocity,
        covariance: inverse * variance,
        inliers,
        inlier_count: count,
        usable,
        residual_sigma_mps: variance.sqrt(),
    })
}

/// How a single radar's lateral velocity gives the car's yaw rate: in the radar frame,
/// `v_y = ω · forward_offset_m + lateral_per_forward · v_x`. `forward_offset_m` is the radar's
/// distance ahead of the point that does not slide sideways (the rear axle; the vehicle frame's
/// origin in the simulator); `lateral_per_forward` absorbs a small yaw misalignment of the
/// radar (≈ −its yaw angle in radians).
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct YawRateModel {
    pub forward_offset_m: f64,
    pub lateral_per_forward: f64,
}

/// A model nearer than this to the no-slip point cannot turn lateral velocity into yaw rate.
const MIN_FORWARD_OFFSET_M: f64 = 0.1;

impl YawRateModel {
    /// The yaw rate (rad/s, positive = turning left, about the radar's z axis) of a sensor
    /// velocity.
    pub fn yaw_rate(&self, velocity: &Vec3) -> f64 {
        (velocity.y - self.lateral_per_forward * velocity.x) / self.forward_offset_m
    }
}

/// One frame pair for [`fit_yaw_rate_model`]: the sensor's mean velocity over the pair and the
/// yaw rate the odometry recorded.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct YawObservation {
    pub velocity: Vec3,
    pub yaw_rate: f64,
}

/// Least squares of `v_y = ω r + β v_x` over frame pairs with recorded yaw rates: the mounting
/// of [`YawRateModel`]. Needs pairs with turns (the yaw rates must vary) and a radar at least
/// 0.1 m from the no-slip point; else an error.
pub fn fit_yaw_rate_model(observations: &[YawObservation]) -> Result<YawRateModel, DopplerError> {
    let finite: Vec<&YawObservation> = observations
        .iter()
        .filter(|o| o.velocity.iter().all(|v| v.is_finite()) && o.yaw_rate.is_finite())
        .collect();
    if finite.len() < 2 {
        return Err(DopplerError::YawRateModel(format!(
            "{} usable frame pairs; at least 2 are needed",
            finite.len()
        )));
    }
    let (mut a, mut b) = (nalgebra::Matrix2::<f64>::zeros(), nalgebra::Vector2::<f64>::zeros());
    for o in &finite {
        let row = nalgebra::Vector2::new(o.yaw_rate, o.velocity.x);
        a += row * row.transpose();
        b += row * o.velocity.y;
    }
    // Scale-free conditioning: the yaw rates must not be (nearly) proportional to the speeds.
    let scale = a[(0, 0)] * a[(1, 1)];
    let independent = scale > 0.0 && a.determinant() / scale > 1e-6;
    let solution = independent.then(|| a.try_inverse()).flatten().map(|inv| inv * b);
    let Some(x) = solution else {
        return Err(DopplerError::YawRateModel(format!(
            "the {} frame pairs do not separate turning from driving straight (no turns?)",
            finite.len()
        )));
    };
    if x[0].is_nan() || x[0].abs() < MIN_FORWARD_OFFSET_M {
        return Err(DopplerError::YawRateModel(format!(
            "fitted forward offset {:.3} m: the radar is too near the no-slip point to see the yaw rate",
            x[0]
        )));
    }
    Ok(YawRateModel {
        forward_offset_m: x[0],
        lateral_per_forward: x[1],
    })
}

/// The ego motion between two frames from their fitted velocities: `dt` the frames' own
/// interval (s), `v1`, `v2` each frame's velocity in its own radar frame. The rotation is about
/// the radar's z axis by the mean yaw rate of [`YawRateModel`] (none without a model); the
/// translation integrates the velocity by the trapezoid rule, the second frame's velocity
/// rotated into the first frame. Returns `radar2_from_radar1`.
pub fn ego_motion_from_velocities(v1: &Vec3, v2: &Vec3, dt: f64, yaw: Option<&YawRateModel>) -> Transform3 {
    let angle = yaw.map_or(0.0, |m| 0.5 * dt * (m.yaw_rate(v1) + m.yaw_rate(v2)));
    ego_motion_for_yaw(v1, v2, dt, angle)
}

/// The ego motion of [`ego_motion_from_velocities`] for a given yaw `angle` of the second frame
/// in the first (rad, about the radar's z axis), however the angle was found.
pub fn ego_motion_for_yaw(v1: &Vec3, v2: &Vec3, dt: f64, angle: f64) -> Transform3 {
    let first_from_second = rot_z(angle);
    let translation = 0.5 * dt * (v1 + first_from_second * v2);
    let r = first_from_second.transpose();
    Transform3::from_parts(r, -(r * translation)).unwrap_or_else(|_| Transform3::identity())
}

/// The yaw rate (rad/s) of a recorded `radar2_from_radar1` over `dt`: what
/// [`fit_yaw_rate_model`] regresses on.
pub fn recorded_yaw_rate(radar2_from_radar1: &Transform3, dt: f64) -> f64 {
    // The rotation of frame 2 in frame 1 is the inverse of radar2_from_radar1's.
    let r = radar2_from_radar1.rotation().transpose();
    r[(1, 0)].atan2(r[(0, 0)]) / dt
}

/// Both frames' fits and the motion between them.
#[derive(Clone, Debug, PartialEq)]
pub struct DopplerEgoMotion {
    pub frame1: EgoVelocity,
    pub frame2: EgoVelocity,
    pub radar2_from_radar1: Transform3,
}

/// [`fit_ego_velocity`] on both frames of a pair, then [`ego_motion_from_velocities`]. The
/// first frame's fit is searched near `prior1` when given (the previous pair's second frame,
/// in a drive), the second frame's near the first's (within `max_acceleration_mps2 · dt`); the
/// second uses `config.seed + 1`.
pub fn doppler_ego_motion(
    frame1: (&[Vec3], &[f64]),
    frame2: (&[Vec3], &[f64]),
    dt: f64,
    yaw: Option<&YawRateModel>,
    config: &DopplerFitConfig,
    prior1: Option<&VelocityPrior>,
) -> Result<DopplerEgoMotion, DopplerError> {
    if !(dt.is_finite() && dt > 0.0) {
        return Err(DopplerError::Config(format!("frame interval {dt} s")));
    }
    let fit1 = fit_ego_velocity_near(frame1.0, frame1.1, config, prior1)?;
    let second = DopplerFitConfig {
        seed: config.seed.wrapping_add(1),
        ..*config
    };
    let prior2 = VelocityPrior {
        velocity: fit1.velocity,
        radius_mps: config.max_acceleration_mps2 * dt,
    };
    let fit2 = fit_ego_velocity_near(frame2.0, frame2.1, &second, Some(&prior2))?;
    let radar2_from_radar1 = ego_motion_from_velocities(&fit1.velocity, &fit2.velocity, dt, yaw);
    Ok(DopplerEgoMotion {
        frame1: fit1,
        frame2: fit2,
        radar2_from_radar1,
    })
}

#[cfg(test)]
mod tests;
