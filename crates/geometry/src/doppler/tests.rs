use super::*;

/// A deterministic generator for the test scenes (not the fit's own).
fn scene_rng(seed: u64) -> ChaCha8Rng {
    ChaCha8Rng::seed_from_u64(seed)
}

/// Radar-like returns: azimuth ±60°, elevation ±8°, range 3–60 m.
fn radar_points(n: usize, seed: u64) -> Vec<Vec3> {
    let mut rng = scene_rng(seed);
    (0..n)
        .map(|_| {
            let az: f64 = rng.random_range(-1.05..1.05);
            let el: f64 = rng.random_range(-0.14..0.14);
            let range: f64 = rng.random_range(3.0..60.0);
            range * Vec3::new(el.cos() * az.cos(), el.cos() * az.sin(), el.sin())
        })
        .collect()
}

fn static_v_r(points: &[Vec3], velocity: &Vec3) -> Vec<f64> {
    points
        .iter()
        .map(|p| static_radial_velocity(p, velocity).unwrap())
        .collect()
}

fn gauss(rng: &mut ChaCha8Rng) -> f64 {
    // Box–Muller; the scenes need no more than this.
    let u: f64 = rng.random_range(1e-12..1.0);
    let v: f64 = rng.random_range(0.0..std::f64::consts::TAU);
    (-2.0 * u.ln()).sqrt() * v.cos()
}

#[test]
fn exact_velocity_without_noise() {
    let points = radar_points(200, 1);
    let truth = Vec3::new(9.7, 0.42, -0.05);
    let fit = fit_ego_velocity(&points, &static_v_r(&points, &truth), &DopplerFitConfig::default()).unwrap();
    assert!((fit.velocity - truth).norm() < 1e-9, "{}", fit.velocity);
    assert_eq!(fit.inlier_count, 200);
    assert_eq!(fit.usable, 200);
    assert!(fit.residual_sigma_mps < 1e-9);
}

#[test]
fn recovers_the_velocity_within_the_noise_with_30_percent_outliers() {
    let points = radar_points(220, 2);
    let truth = Vec3::new(11.3, -0.8, 0.1);
    let noise = 0.01;
    let mut rng = scene_rng(3);
    let mut outlier = vec![false; points.len()];
    let v_r: Vec<f64> = static_v_r(&points, &truth)
        .into_iter()
        .enumerate()
        .map(|(i, v)| {
            if i % 10 < 3 {
                // Moving objects, ghosts and corrupted Doppler: 0.5–6 m/s off either way.
                outlier[i] = true;
                let off: f64 = rng.random_range(0.5..6.0);
                v + if rng.random_bool(0.5) { off } else { -off }
            } else {
                v + noise * gauss(&mut rng)
            }
        })
        .collect();
    let fit = fit_ego_velocity(&points, &v_r, &DopplerFitConfig::default()).unwrap();
    for axis in 0..3 {
        let sd = fit.covariance[(axis, axis)].sqrt();
        let error = (fit.velocity[axis] - truth[axis]).abs();
        assert!(error < 4.0 * sd, "axis {axis}: error {error:.4} m/s, sd {sd:.4}");
    }
    // The x error is what the translation sees: well under a centimetre per second.
    assert!((fit.velocity.x - truth.x).abs() < 0.01, "{}", fit.velocity);
    assert!(
        (fit.residual_sigma_mps - noise).abs() < 0.3 * noise,
        "σ {}",
        fit.residual_sigma_mps
    );
    for (i, (&is_outlier, &inlier)) in outlier.iter().zip(&fit.inliers).enumerate() {
        assert_eq!(inlier, !is_outlier, "point {i}");
    }
}

#[test]
fn the_same_seed_gives_the_same_fit() {
    let points = radar_points(150, 4);
    let mut v_r = static_v_r(&points, &Vec3::new(5.0, 0.0, 0.0));
    for v in v_r.iter_mut().step_by(4) {
        *v += 2.0;
    }
    let config = DopplerFitConfig {
        seed: 17,
        ..Default::default()
    };
    assert_eq!(
        fit_ego_velocity(&points, &v_r, &config).unwrap(),
        fit_ego_velocity(&points, &v_r, &config).unwrap()
    );
}

#[test]
fn unusable_returns_are_skipped_and_flagged_not_inliers() {
    let mut points = radar_points(50, 5);
    let truth = Vec3::new(3.0, 0.1, 0.0);
    let mut v_r = static_v_r(&points, &truth);
    points[0] = Vec3::new(f64::NAN, 0.0, 0.0);
    points[1] = Vec3::new(0.1, 0.0, 0.0);
    v_r[2] = f64::INFINITY;
    let fit = fit_ego_velocity(&points, &v_r, &DopplerFitConfig::default()).unwrap();
    assert_eq!(fit.usable, 47);
    assert!(!fit.inliers[0] && !fit.inliers[1] && !fit.inliers[2]);
    assert!((fit.velocity - truth).norm() < 1e-9);
}

#[test]
fn degenerate_inputs_are_errors() {
    let config = DopplerFitConfig::default();
    let two = [Vec3::new(10.0, 0.0, 0.0), Vec3::new(0.0, 10.0, 1.0)];
    assert!(matches!(
        fit_ego_velocity(&two, &[1.0, 2.0], &config),
        Err(DopplerError::TooFewPoints { usable: 2, .. })
    ));
    assert!(matches!(
        fit_ego_velocity(&two, &[1.0], &config),
        Err(DopplerError::LengthMismatch { .. })
    ));
    // Every return at zero elevation: v_z is unobservable.
    let flat: Vec<Vec3> = radar_points(80, 6).iter().map(|p| Vec3::new(p.x, p.y, 0.0)).collect();
    let v_r = static_v_r(&flat, &Vec3::new(8.0, 0.0, 0.0));
    let err = fit_ego_velocity(&flat, &v_r, &config).unwrap_err();
    assert!(matches!(err, DopplerError::Degenerate { .. }), "{err}");
    // Radial velocities that no single velocity explains.
    let points = radar_points(120, 7);
    let mut rng = scene_rng(8);
    let noise: Vec<f64> = (0..points.len()).map(|_| rng.random_range(-20.0..20.0)).collect();
    let err = fit_ego_velocity(&points, &noise, &config).unwrap_err();
    assert!(matches!(err, DopplerError::NoConsensus { .. }), "{err}");
    let bad = DopplerFitConfig {
        inlier_threshold_mps: 0.0,
        ..config
    };
    assert!(matches!(
        fit_ego_velocity(&points, &noise, &bad),
        Err(DopplerError::Config(_))
    ));
}

/// A car whose no-slip point drives a circle at `speed` and `yaw_rate`, with the radar
/// `mount` ahead of it (vehicle axes = radar axes): the radar's pose at time `t` in the
/// vehicle frame at time 0, and its velocity in its own frame.
fn radar_on_a_turning_car(speed: f64, yaw_rate: f64, mount: Vec3, t: f64) -> (Transform3, Vec3) {
    let heading = yaw_rate * t;
    let origin = if yaw_rate.abs() < 1e-12 {
        Vec3::new(speed * t, 0.0, 0.0)
    } else {
        let r = speed / yaw_rate;
        Vec3::new(r * heading.sin(), r * (1.0 - heading.cos()), 0.0)
    };
    let rotation = rot_z(heading);
    let pose = Transform3::from_parts(rotation, origin + rotation * mount).unwrap();
    let velocity = Vec3::new(speed - yaw_rate * mount.y, yaw_rate * mount.x, 0.0);
    (pose, velocity)
}

#[test]
fn yaw_rate_model_is_recovered_from_turning_pairs() {
    let mount = Vec3::new(3.4, 0.25, 0.6);
    let observations: Vec<YawObservation> = (0..40)
        .map(|i| {
            let speed = 4.0 + 0.3 * i as f64;
            let yaw_rate = 0.25 * ((i as f64) * 0.7).sin();
            let (_, velocity) = radar_on_a_turning_car(speed, yaw_rate, mount, 0.0);
            YawObservation { velocity, yaw_rate }
        })
        .collect();
    let model = fit_yaw_rate_model(&observations).unwrap();
    assert!((model.forward_offset_m - mount.x).abs() < 1e-9, "{model:?}");
    assert!(model.lateral_per_forward.abs() < 1e-9, "{model:?}");
    // Driving straight only: the yaw rate cannot be separated.
    let straight: Vec<YawObservation> = observations
        .iter()
        .map(|o| YawObservation {
            velocity: Vec3::new(o.velocity.x, 0.0, 0.0),
            yaw_rate: 0.0,
        })
        .collect();
    assert!(matches!(
        fit_yaw_rate_model(&straight),
        Err(DopplerError::YawRateModel(_))
    ));
    assert!(matches!(fit_yaw_rate_model(&[]), Err(DopplerError::YawRateModel(_))));
}

#[test]
fn two_velocities_give_the_motion_of_a_turning_car() {
    let mount = Vec3::new(3.4, 0.25, 0.6);
    let model = YawRateModel {
        forward_offset_m: mount.x,
        lateral_per_forward: 0.0,
    };
    let (speed, yaw_rate, dt) = (12.0, 0.3, 0.1);
    let (pose1, v1) = radar_on_a_turning_car(speed, yaw_rate, mount, 0.0);
    let (pose2, v2) = radar_on_a_turning_car(speed, yaw_rate, mount, dt);
    let truth = pose2.inverse().compose(&pose1);
    let estimate = ego_motion_from_velocities(&v1, &v2, dt, Some(&model));
    let dr = truth.rotation().transpose() * estimate.rotation();
    assert!(dr[(1, 0)].atan2(dr[(0, 0)]).abs() < 1e-12);
    // Trapezoid along an arc of 1.2 m turning 1.7°: sub-millimetre.
    let dt_err = (truth.translation() - estimate.translation()).norm();
    assert!(dt_err < 1e-3, "translation off by {dt_err} m");
    assert!((recorded_yaw_rate(&truth, dt) - yaw_rate).abs() < 1e-12);
    // Without a yaw model the rotation is the identity; the translation is still the trapezoid.
    let straight = ego_motion_from_velocities(&v1, &v2, dt, None);
    assert!((straight.rotation() - Mat3::identity()).norm() < 1e-15);
}

#[test]
fn doppler_ego_motion_of_a_simulated_pair() {
    let mount = Vec3::new(3.4, 0.0, 0.6);
    let model = YawRateModel {
        forward_offset_m: mount.x,
        lateral_per_forward: 0.0,
    };
    let (speed, yaw_rate, dt) = (8.0, -0.2, 0.1);
    let (pose1, v1) = radar_on_a_turning_car(speed, yaw_rate, mount, 0.0);
    let (pose2, v2) = radar_on_a_turning_car(speed, yaw_rate, mount, dt);
    let (p1, p2) = (radar_points(180, 9), radar_points(190, 10));
    let estimate = doppler_ego_motion(
        (&p1, &static_v_r(&p1, &v1)),
        (&p2, &static_v_r(&p2, &v2)),
        dt,
        Some(&model),
        &DopplerFitConfig::default(),
        None,
    )
    .unwrap();
    let truth = pose2.inverse().compose(&pose1);
    assert!((truth.translation() - estimate.radar2_from_radar1.translation()).norm() < 1e-3);
    assert!(matches!(
        doppler_ego_motion((&p1, &[]), (&p2, &[]), dt, None, &DopplerFitConfig::default(), None),
        Err(DopplerError::LengthMismatch { .. })
    ));
    assert!(matches!(
        doppler_ego_motion((&p1, &[]), (&p2, &[]), 0.0, None, &DopplerFitConfig::default(), None),
        Err(DopplerError::Config(_))
    ));
}

/// A bus passing a slow car fills most of the frame: the unconstrained fit takes the bus for
/// the world; the previous frame's velocity as a prior keeps the fit on the static world.
#[test]
fn a_prior_keeps_the_fit_off_a_dominant_mover() {
    let points = radar_points(200, 11);
    let ego = Vec3::new(2.4, 0.0, 0.0);
    let bus = Vec3::new(-3.0, 0.0, 0.0); // the ego as the bus's returns make it appear
    let v_r: Vec<f64> = points
        .iter()
        .enumerate()
        .map(|(i, p)| static_radial_velocity(p, if i % 5 < 3 { &bus } else { &ego }).unwrap())
        .collect();
    let config = DopplerFitConfig::default();
    let free = fit_ego_velocity(&points, &v_r, &config).unwrap();
    assert!((free.velocity - bus).norm() < 1e-6, "{}", free.velocity);
    let prior = VelocityPrior {
        velocity: Vec3::new(2.5, 0.05, 0.0),
        radius_mps: 1.0,
    };
    let near = fit_ego_velocity_near(&points, &v_r, &config, Some(&prior)).unwrap();
    assert!((near.velocity - ego).norm() < 1e-6, "{}", near.velocity);
    assert_eq!(near.inlier_count, 80);
    // A prior far from every consensus falls back to the unconstrained search.
    let wrong = VelocityPrior {
        velocity: Vec3::new(20.0, 5.0, 0.0),
        radius_mps: 1.0,
    };
    let fallback = fit_ego_velocity_near(&points, &v_r, &config, Some(&wrong)).unwrap();
    assert_eq!(fallback, free);
}
