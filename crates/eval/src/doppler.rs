//! The Doppler baseline: learning-free and radar-only. Each frame's ego velocity is fitted to
//! its returns' radial velocities ([`cmflow_geometry::fit_ego_velocity`]); the two velocities
//! and the pair's own interval give the ego motion; every point of pc1 gets that motion's rigid
//! flow and the frame-1 fit's inliers are the static mask. The same ego motion can replace a
//! network's (test-time Doppler ego, [`with_doppler_ego`]).
//!
//! The rotation needs the radar's mounting ([`YawRateModel`]): [`calibrate_yaw_rate`] fits it
//! once on frame pairs with recorded odometry (a store's train split: the drive a user
//! recorded with the odometer); at test time only the radar is read.

use cmflow_geometry::{
    DopplerEgoMotion, DopplerFitConfig, Transform3, Vec3, VelocityPrior, YawObservation, YawRateModel,
    doppler_ego_motion, fit_yaw_rate_model, recorded_yaw_rate,
};
use cmflow_samples::Sample;

use crate::EvalError;
use crate::prediction::{Prediction, rigid_flow_f32, sample_points};

/// Where the Doppler ego motion's rotation comes from.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum DopplerRotation {
    /// The yaw rate from the lateral velocity ([`YawRateModel`]); needs the mounting.
    #[default]
    YawRate,
    /// None: the translation alone (what the Doppler sees without knowing the mounting).
    None,
    /// The yaw that registers the two frames' static returns (the Doppler fits' inliers)
    /// onto each other, the Doppler translation held fixed: needs no mounting, but assumes
    /// consecutive scans hit the same surfaces (within [`REGISTRATION_MAX_DISTANCE_M`]) and a
    /// level road (yaw only).
    Registration,
}

/// Static returns farther apart than this after the current estimate are not paired by the
/// [`DopplerRotation::Registration`] (m).
pub const REGISTRATION_MAX_DISTANCE_M: f64 = 1.0;
/// Alternations of the registration: pairs → yaw → translation.
const REGISTRATION_ITERATIONS: usize = 20;

/// Settings of the Doppler ego motion.
#[derive(Clone, Copy, Debug, PartialEq, Default)]
pub struct DopplerEgoConfig {
    /// The per-frame velocity fit.
    pub fit: DopplerFitConfig,
    pub rotation: DopplerRotation,
    /// The mounting for [`DopplerRotation::YawRate`], from [`calibrate_yaw_rate`]; `None`
    /// until calibrated (the Doppler ego motion is then an error, never a guess).
    pub yaw: Option<YawRateModel>,
}

impl DopplerEgoConfig {
    /// Translation and yaw rate, the mounting `yaw` calibrated.
    pub fn yaw_rate(yaw: YawRateModel) -> Self {
        Self {
            fit: DopplerFitConfig::default(),
            rotation: DopplerRotation::YawRate,
            yaw: Some(yaw),
        }
    }

    /// The translation alone.
    pub fn translation_only() -> Self {
        Self {
            rotation: DopplerRotation::None,
            ..Self::default()
        }
    }

    /// True when the rotation needs a mounting that is not yet calibrated.
    pub fn needs_calibration(&self) -> bool {
        self.rotation == DopplerRotation::YawRate && self.yaw.is_none()
    }

    /// The yaw-rate model to use, `Ok(None)` for no rotation from the yaw rate.
    fn yaw_model(&self, frame: &str) -> Result<Option<&YawRateModel>, EvalError> {
        match self.rotation {
            DopplerRotation::None | DopplerRotation::Registration => Ok(None),
            DopplerRotation::YawRate => self
                .yaw
                .as_ref()
                .map(Some)
                .ok_or_else(|| EvalError::DopplerUncalibrated {
                    frame: frame.to_owned(),
                }),
        }
    }
}

/// A sample's two clouds as positions and radial velocities (`x y z RCS v_r`, column 4).
fn positions_and_doppler(cloud: &[[f32; 5]]) -> (Vec<Vec3>, Vec<f64>) {
    cloud
        .iter()
        .map(|p| (Vec3::new(p[0].into(), p[1].into(), p[2].into()), f64::from(p[4])))
        .unzip()
}

/// The Doppler ego motion of a sample (both frames' fits and the transform); the first frame's
/// fit searched near `prior1` when given.
pub fn sample_doppler_ego(
    sample: &Sample,
    config: &DopplerEgoConfig,
    prior1: Option<&VelocityPrior>,
) -> Result<DopplerEgoMotion, EvalError> {
    let (p1, v1) = positions_and_doppler(&sample.pc1);
    let (p2, v2) = positions_and_doppler(&sample.pc2);
    let yaw = config.yaw_model(&sample.info.id)?;
    let mut motion =
        doppler_ego_motion((&p1, &v1), (&p2, &v2), sample.info.dt, yaw, &config.fit, prior1).map_err(|source| {
            EvalError::Doppler {
                frame: sample.info.id.clone(),
                source,
            }
        })?;
    if config.rotation == DopplerRotation::Registration {
        motion.radar2_from_radar1 = registered_motion(&p1, &p2, &motion, sample.info.dt);
    }
    Ok(motion)
}

/// The points of `cloud` flagged in `keep`.
fn flagged(cloud: &[Vec3], keep: &[bool]) -> Vec<Vec3> {
    cloud.iter().zip(keep).filter(|(_, k)| **k).map(|(p, _)| *p).collect()
}

/// [`DopplerRotation::Registration`]: alternately pairs each static frame-1 return with its
/// nearest static frame-2 return under the current motion, fits the yaw φ that best maps the
/// pairs with the translation fixed (`atan2(Σ p × d, Σ p · d)` in the ground plane, `d = q − t`),
/// and recomputes the Doppler translation with that rotation. Too few pairs keep the motion
/// without rotation.
fn registered_motion(p1: &[Vec3], p2: &[Vec3], motion: &DopplerEgoMotion, dt: f64) -> Transform3 {
    let (source, target) = (flagged(p1, &motion.frame1.inliers), flagged(p2, &motion.frame2.inliers));
    let Ok(index) = cmflow_geometry::PointIndex::new(&target) else {
        return motion.radar2_from_radar1;
    };
    let (v1, v2) = (motion.frame1.velocity, motion.frame2.velocity);
    // The motion for the yaw θ of frame 2 in frame 1.
    let motion_at = |theta: f64| cmflow_geometry::ego_motion_for_yaw(&v1, &v2, dt, theta);
    let mut theta = 0.0;
    for _ in 0..REGISTRATION_ITERATIONS {
        let t = motion_at(theta);
        let (mut cross, mut dot, mut pairs) = (0.0, 0.0, 0);
        for p in &source {
            let Some(nn) = index
                .nearest(&t.apply(p))
                .filter(|nn| nn.distance <= REGISTRATION_MAX_DISTANCE_M)
            else {
                continue;
            };
            let d = target[nn.index] - t.translation();
            cross += p.x * d.y - p.y * d.x;
            dot += p.x * d.x + p.y * d.y;
            pairs += 1;
        }
        if pairs < 3 {
            return motion_at(0.0);
        }
        // φ rotates frame-1 points into frame 2: the frame's own yaw is −φ.
        let next = -cross.atan2(dot);
        let converged = (next - theta).abs() < 1e-7;
        theta = next;
        if converged {
            break;
        }
    }
    motion_at(theta)
}

/// The Doppler ego motion of every sample, in order. Where a sample continues the previous one
/// (same clip, next frame: its first frame is the previous pair's second), its first frame's
/// fit is searched near the previous second-frame velocity, so the drive's continuity keeps a
/// large moving object from taking the static world's place.
pub fn doppler_ego_sequence(samples: &[Sample], config: &DopplerEgoConfig) -> Vec<Result<DopplerEgoMotion, EvalError>> {
    let mut previous: Option<(&Sample, Vec3)> = None;
    samples
        .iter()
        .map(|sample| {
            let prior = previous
                .filter(|(p, _)| sample.info.continues(&p.info))
                .map(|(_, velocity)| VelocityPrior {
                    velocity,
                    radius_mps: config.fit.max_acceleration_mps2 * sample.info.dt,
                });
            let motion = sample_doppler_ego(sample, config, prior.as_ref());
            previous = motion.as_ref().ok().map(|m| (sample, m.frame2.velocity));
            motion
        })
        .collect()
}

fn row_major_f32(t: &Transform3) -> [f32; 16] {
    t.to_row_major().map(|v| v as f32)
}

/// The Doppler baseline's prediction for a sample from its Doppler ego motion: every point
/// moves rigidly with it; the frame-1 fit's inliers are static, every other point (outliers,
/// and returns the fit could not use) moving.
pub fn doppler_prediction(sample: &Sample, ego: &DopplerEgoMotion) -> Prediction {
    let transform = row_major_f32(&ego.radar2_from_radar1);
    Prediction {
        flow: rigid_flow_f32(&sample_points(sample), &transform),
        pred_static: Some(ego.frame1.inliers.clone()),
        transform: Some(transform),
    }
}

/// The Doppler baseline over a split, in order ([`doppler_ego_sequence`]); the first pair
/// whose fit fails is the error.
pub fn doppler_baseline(samples: &[Sample], config: &DopplerEgoConfig) -> Result<Vec<Prediction>, EvalError> {
    samples
        .iter()
        .zip(doppler_ego_sequence(samples, config))
        .map(|(sample, ego)| ego.map(|ego| doppler_prediction(sample, &ego)))
        .collect()
}

/// A network's prediction with its ego motion replaced by the Doppler one: the points the
/// network calls static get the rigid flow of the Doppler transform, its moving points keep
/// their flow, and its mask is kept. Without a mask every point is treated as static.
pub fn with_doppler_ego(sample: &Sample, network: &Prediction, ego: &DopplerEgoMotion) -> Prediction {
    let transform = row_major_f32(&ego.radar2_from_radar1);
    let rigid = rigid_flow_f32(&sample_points(sample), &transform);
    let flow = match &network.pred_static {
        Some(mask) => rigid
            .iter()
            .zip(&network.flow)
            .zip(mask)
            .map(|((r, f), &is_static)| if is_static { *r } else { *f })
            .collect(),
        None => rigid,
    };
    Prediction {
        flow,
        pred_static: network.pred_static.clone(),
        transform: Some(transform),
    }
}

/// What [`calibrate_yaw_rate`] found.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct YawCalibration {
    pub model: YawRateModel,
    /// Frame pairs used (both fits succeeded, poses not filled).
    pub pairs: usize,
    /// Of the samples offered.
    pub offered: usize,
    /// RMS of the model's yaw rate against the recorded one over those pairs (rad/s).
    pub rms_yaw_rate_error: f64,
}

/// Fits the radar's [`YawRateModel`] on frame pairs with recorded ego motion (a store's train
/// split): the mean of both frames' Doppler velocities against the recorded yaw rate. Pairs
/// whose fit fails or whose pose was filled from a neighbour are skipped (logged at debug).
pub fn calibrate_yaw_rate(samples: &[Sample], fit: &DopplerFitConfig) -> Result<YawCalibration, EvalError> {
    let no_yaw = DopplerEgoConfig {
        fit: *fit,
        ..DopplerEgoConfig::translation_only()
    };
    let mut observations = Vec::new();
    for (sample, ego) in samples.iter().zip(doppler_ego_sequence(samples, &no_yaw)) {
        if sample.info.pose_filled {
            continue;
        }
        let recorded = sample_transform(sample)?;
        match ego {
            Ok(ego) => observations.push(YawObservation {
                velocity: 0.5 * (ego.frame1.velocity + ego.frame2.velocity),
                yaw_rate: recorded_yaw_rate(&recorded, sample.info.dt),
            }),
            Err(e) => tracing::debug!("yaw-rate calibration skips {e}"),
        }
    }
    let model = fit_yaw_rate_model(&observations).map_err(|source| EvalError::Doppler {
        frame: format!("the {} calibration pairs", observations.len()),
        source,
    })?;
    let sum_sq: f64 = observations
        .iter()
        .map(|o| (model.yaw_rate(&o.velocity) - o.yaw_rate).powi(2))
        .sum();
    Ok(YawCalibration {
        model,
        pairs: observations.len(),
        offered: samples.len(),
        rms_yaw_rate_error: (sum_sq / observations.len().max(1) as f64).sqrt(),
    })
}

/// [`calibrate_yaw_rate`] on the train split of the store at `store`, whose recorded ego motion
/// plays the drive with the odometer (at test time only the radar is read); logs the fitted
/// mounting.
pub fn calibrate_yaw_rate_on_store(store: &std::path::Path) -> Result<YawCalibration, EvalError> {
    let train = cmflow_samples::SampleStore::new(store).load_split(cmflow_vod::Split::Train, None)?;
    let calibration = calibrate_yaw_rate(&train, &DopplerFitConfig::default())?;
    tracing::info!(
        "Doppler yaw-rate model from {} of {} train pairs: radar {:.3} m ahead of the no-slip point, lateral/forward {:.4}, rms yaw-rate error {:.3}°/s",
        calibration.pairs,
        calibration.offered,
        calibration.model.forward_offset_m,
        calibration.model.lateral_per_forward,
        calibration.rms_yaw_rate_error.to_degrees()
    );
    Ok(calibration)
}

fn sample_transform(sample: &Sample) -> Result<Transform3, EvalError> {
    Transform3::from_row_major_f32(&sample.radar2_from_radar1).map_err(|source| EvalError::BadTransform {
        frame: sample.info.id.clone(),
        field: "radar2_from_radar1",
        source,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use cmflow_geometry::{ego_motion_from_velocities, static_radial_velocity};
    use cmflow_samples::SampleInfo;

    /// The tests' radar, 2.5 m ahead of the no-slip point and aligned with the car.
    const MOUNTING: YawRateModel = YawRateModel {
        forward_offset_m: 2.5,
        lateral_per_forward: 0.0,
    };

    /// A sample of a static scene seen by a radar moving at `v` (both frames), with recorded
    /// ego motion from the same model, and one moving point at index 0.
    fn static_scene(v: Vec3, yaw: &YawRateModel, id: u32) -> Sample {
        let t = ego_motion_from_velocities(&v, &v, 0.1, Some(yaw));
        let cloud = |offset: f64| -> Vec<[f32; 5]> {
            (0..60)
                .map(|i| {
                    let az = -1.0 + 2.0 * (i as f64 + offset) / 60.0;
                    let el = 0.12 * ((i as f64) * 1.3).sin();
                    let range = 5.0 + (i * 7 % 40) as f64;
                    let p = range * Vec3::new(el.cos() * az.cos(), el.cos() * az.sin(), el.sin());
                    let mut v_r = static_radial_velocity(&p, &v).unwrap();
                    if i == 0 {
                        v_r += 3.0;
                    }
                    [p.x as f32, p.y as f32, p.z as f32, 1.0, v_r as f32]
                })
                .collect()
        };
        Sample::new(
            SampleInfo::new("clip", id, id + 1, 0.1),
            cloud(0.0),
            cloud(0.5),
            t.to_row_major().map(|x| x as f32),
        )
    }

    #[test]
    fn baseline_gives_the_rigid_motion_and_flags_the_mover() {
        let yaw = MOUNTING;
        let sample = static_scene(Vec3::new(10.0, 0.3, 0.0), &yaw, 1);
        let config = DopplerEgoConfig::yaw_rate(yaw);
        let ego = sample_doppler_ego(&sample, &config, None).unwrap();
        let prediction = doppler_prediction(&sample, &ego);
        assert_eq!(
            doppler_baseline(std::slice::from_ref(&sample), &config).unwrap(),
            std::slice::from_ref(&prediction)
        );
        let mask = prediction.pred_static.unwrap();
        assert!(!mask[0] && mask[1..].iter().all(|&s| s));
        let t = prediction.transform.unwrap();
        for (a, b) in t.iter().zip(&sample.radar2_from_radar1) {
            assert!((a - b).abs() < 1e-5, "{t:?}");
        }
        assert!(ego.frame1.residual_sigma_mps < 1e-4);
    }

    #[test]
    fn network_ego_is_replaced_on_static_points_only() {
        let yaw = MOUNTING;
        let sample = static_scene(Vec3::new(6.0, 0.0, 0.0), &yaw, 1);
        let n = sample.pc1.len();
        let mut mask = vec![true; n];
        mask[3] = false;
        let network = Prediction {
            flow: vec![[9.0, 9.0, 9.0]; n],
            pred_static: Some(mask),
            transform: None,
        };
        let config = DopplerEgoConfig::yaw_rate(yaw);
        let ego = sample_doppler_ego(&sample, &config, None).unwrap();
        let fused = with_doppler_ego(&sample, &network, &ego);
        assert_eq!(fused.flow[3], [9.0, 9.0, 9.0]);
        assert!((fused.flow[1][0] + 0.6).abs() < 1e-3, "{:?}", fused.flow[1]);
        assert_eq!(fused.pred_static, network.pred_static);
    }

    #[test]
    fn calibration_recovers_the_mounting_from_turning_pairs() {
        let yaw = YawRateModel {
            forward_offset_m: 2.5,
            lateral_per_forward: 0.02,
        };
        let samples: Vec<Sample> = (0..12)
            .map(|i| {
                let lateral = 0.6 * ((i as f64) * 0.9).sin();
                static_scene(Vec3::new(5.0 + i as f64, lateral, 0.0), &yaw, i)
            })
            .collect();
        let found = calibrate_yaw_rate(&samples, &DopplerFitConfig::default()).unwrap();
        assert_eq!(found.pairs, 12);
        assert!((found.model.forward_offset_m - 2.5).abs() < 1e-3, "{found:?}");
        assert!((found.model.lateral_per_forward - 0.02).abs() < 1e-4, "{found:?}");
        // A drive without turns cannot calibrate it.
        let straight: Vec<Sample> = (0..5)
            .map(|i| static_scene(Vec3::new(5.0 + i as f64, 0.0, 0.0), &yaw, i))
            .collect();
        assert!(matches!(
            calibrate_yaw_rate(&straight, &DopplerFitConfig::default()),
            Err(EvalError::Doppler { .. })
        ));
    }

    /// The same scatterers seen from both frames of a turning car: the registration recovers
    /// the yaw from the geometry alone (no mounting), the translation from the Doppler.
    #[test]
    fn registration_recovers_the_yaw_of_a_turning_pair() {
        let mounting = MOUNTING;
        let (v1, v2) = (Vec3::new(8.0, 0.75, 0.0), Vec3::new(8.0, 0.75, 0.0));
        let truth = cmflow_geometry::ego_motion_from_velocities(&v1, &v2, 0.1, Some(&mounting));
        let world: Vec<Vec3> = (0..80)
            .map(|i| {
                let az = -1.0 + 2.0 * i as f64 / 80.0;
                let range = 6.0 + (i * 13 % 45) as f64;
                let el = 0.1 * ((i as f64) * 0.7).sin();
                range * Vec3::new(el.cos() * az.cos(), el.cos() * az.sin(), el.sin())
            })
            .collect();
        let cloud = |points: &[Vec3], v: &Vec3| -> Vec<[f32; 5]> {
            points
                .iter()
                .map(|p| {
                    let v_r = static_radial_velocity(p, v).unwrap();
                    [p.x as f32, p.y as f32, p.z as f32, 1.0, v_r as f32]
                })
                .collect()
        };
        let seen2: Vec<Vec3> = world.iter().map(|p| truth.apply(p)).collect();
        let sample = Sample::new(
            SampleInfo::new("clip", 1, 2, 0.1),
            cloud(&world, &v1),
            cloud(&seen2, &v2),
            truth.to_row_major().map(|x| x as f32),
        );
        let config = DopplerEgoConfig {
            rotation: DopplerRotation::Registration,
            ..DopplerEgoConfig::default()
        };
        let ego = sample_doppler_ego(&sample, &config, None).unwrap();
        let yaw = |t: &Transform3| recorded_yaw_rate(t, 0.1) * 0.1;
        assert!(yaw(&truth).abs() > 0.02, "the pair turns");
        let off = (yaw(&ego.radar2_from_radar1) - yaw(&truth)).abs().to_degrees();
        assert!(off < 0.01, "yaw off by {off}°");
        let moved = (ego.radar2_from_radar1.translation() - truth.translation()).norm();
        assert!(moved < 2e-3, "translation off by {moved} m");
    }

    #[test]
    fn too_few_returns_name_the_frame() {
        let yaw = MOUNTING;
        let mut sample = static_scene(Vec3::new(6.0, 0.0, 0.0), &yaw, 4);
        sample.pc2.truncate(2);
        let err = doppler_baseline(&[sample], &DopplerEgoConfig::translation_only()).unwrap_err();
        assert!(err.to_string().contains("clip/00004_00005"), "{err}");
        // The yaw-rate rotation without a calibrated mounting is an error, not a guess.
        let err = doppler_baseline(
            &[static_scene(Vec3::new(6.0, 0.0, 0.0), &yaw, 4)],
            &DopplerEgoConfig::default(),
        )
        .unwrap_err();
        assert!(matches!(err, EvalError::DopplerUncalibrated { .. }), "{err}");
    }
}
