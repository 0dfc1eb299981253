//! The radar's Doppler ego-velocity fit on simulated returns recovers the simulated radar's
//! velocity, lever arm included, and the ego motion between frames.

use cmflow_geometry::{
    DopplerFitConfig, Vec3, YawRateModel, ego_motion_from_velocities, fit_ego_velocity, recorded_yaw_rate,
};
use cmflow_sim::rig::Rig;
use cmflow_sim::{Preset, SimConfig, read_ego_gt, read_frame_gt, simulate};
use cmflow_vod::{VodLayout, read_radar_bin};

struct FrameFit {
    fitted: Vec3,
    truth: Vec3,
    sd: Vec3,
}

#[test]
fn fit_recovers_the_simulated_radar_velocity_and_the_ego_motion() {
    let dir = tempfile::tempdir().unwrap();
    let mut config = SimConfig::preset(Preset::Demo, 5);
    config.clips.lengths = vec![60];
    config.clips.splits = vec![cmflow_vod::Split::Train];
    config.camera.enabled = false;
    config.lidar.enabled = false;
    // A bend soon after the start, as in the `study` preset, so that the clip turns.
    config.street.straight_length_range_m = [20.0, 40.0];
    config.street.straight_ahead_at_start_m = 10.0;
    simulate(&config, dir.path(), &|_, _| {}).unwrap();
    let layout = VodLayout::new(dir.path());
    let rig = Rig::vod(config.camera.scale).unwrap();
    // The simulator's vehicle frame is its LiDAR frame, whose origin does not slide sideways.
    let mount = rig.lidar_from_radar.translation();
    let yaw = YawRateModel {
        forward_offset_m: mount.x,
        lateral_per_forward: 0.0,
    };

    let fit_config = DopplerFitConfig::default();
    let mut fits = Vec::new();
    for frame in 0..60 {
        let points = read_radar_bin(&layout.radar_scan(frame)).unwrap().points;
        let xyz: Vec<Vec3> = points
            .iter()
            .map(|p| Vec3::new(p.x.into(), p.y.into(), p.z.into()))
            .collect();
        let v_r: Vec<f64> = points.iter().map(|p| f64::from(p.v_r)).collect();
        // The simulator compensates with the true sensor velocity: v_r − v_r_comp = −d·v_s.
        let ego: Vec<f64> = points
            .iter()
            .map(|p| f64::from(p.v_r) - f64::from(p.v_r_compensated))
            .collect();
        let fit = fit_ego_velocity(&xyz, &v_r, &fit_config).unwrap();
        let truth = fit_ego_velocity(&xyz, &ego, &fit_config).unwrap().velocity;
        let sd = Vec3::new(
            fit.covariance[(0, 0)].sqrt(),
            fit.covariance[(1, 1)].sqrt(),
            fit.covariance[(2, 2)].sqrt(),
        );
        fits.push(FrameFit {
            fitted: fit.velocity,
            truth,
            sd,
        });
    }
    // Within the fit's own noise: the forward and lateral errors stay within 4 σ in most
    // frames and are centimetres per second at most.
    let within = fits
        .iter()
        .filter(|f| (0..2).all(|a| (f.fitted[a] - f.truth[a]).abs() < 4.0 * f.sd[a]))
        .count();
    assert!(within >= 54, "{within} of 60 frames within 4 σ");
    for (frame, f) in fits.iter().enumerate() {
        let e = f.fitted - f.truth;
        assert!(e.x.abs() < 0.05 && e.y.abs() < 0.05, "frame {frame}: error {e}");
    }

    let (mut translation_errors, mut yaw_errors_deg, mut lateral_checked) = (Vec::new(), Vec::new(), 0);
    for frame in 0..59u32 {
        let truth = read_ego_gt(dir.path(), frame).unwrap().unwrap();
        let meta = read_frame_gt(dir.path(), frame).unwrap().meta;
        let dt = meta.next_time_s - meta.time_s;
        let (v1, v2) = (fits[frame as usize].truth, fits[frame as usize + 1].truth);
        // The lever arm: turning at ω, the radar `mount.x` ahead of the no-slip point moves
        // sideways at ω · mount.x.
        let omega = recorded_yaw_rate(&truth, dt);
        if omega.abs() > 0.05 {
            let lateral = 0.5 * (v1.y + v2.y);
            assert!(
                (lateral - omega * mount.x).abs() < 0.05 * (omega * mount.x).abs() + 0.02,
                "frame {frame}: lateral {lateral:.3} m/s, ω·r {:.3}",
                omega * mount.x
            );
            lateral_checked += 1;
        }
        let (f1, f2) = (fits[frame as usize].fitted, fits[frame as usize + 1].fitted);
        let estimate = ego_motion_from_velocities(&f1, &f2, dt, Some(&yaw));
        translation_errors.push((estimate.translation() - truth.translation()).norm());
        yaw_errors_deg.push(((recorded_yaw_rate(&estimate, dt) - omega) * dt).abs().to_degrees());
    }
    yaw_errors_deg.sort_by(f64::total_cmp);
    let median_yaw = yaw_errors_deg[yaw_errors_deg.len() / 2];
    assert!(median_yaw < 0.05, "median yaw error {median_yaw}°");
    translation_errors.sort_by(f64::total_cmp);
    let median = translation_errors[translation_errors.len() / 2];
    assert!(lateral_checked >= 5, "only {lateral_checked} turning pairs");
    eprintln!(
        "Doppler ego motion: median translation error {median:.4} m, max {:.4} m; yaw error median {median_yaw:.4}°, max {:.4}°; {lateral_checked} turning pairs checked",
        translation_errors.last().unwrap(),
        yaw_errors_deg.last().unwrap()
    );
    assert!(median < 0.01, "median translation error {median} m");
}
