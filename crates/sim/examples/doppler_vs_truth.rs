//! How far the radar's Doppler ego motion and the recorded (noisy) odometry each lie from the
//! simulator's true ego motion, per frame pair of one split of a store prepared from a
//! simulated log. The recorded odometry is what `eval` scores RTE and RAE against, so this
//! separates the Doppler's own error from the odometer's noise.
//!
//! `cargo run --release -p cmflow-sim --example doppler_vs_truth -- STORE SIM_DIR [SPLIT]`

use std::path::PathBuf;

use cmflow_eval::{DopplerEgoConfig, calibrate_yaw_rate, doppler_ego_sequence};
use cmflow_geometry::{DopplerFitConfig, Transform3};
use cmflow_samples::SampleStore;
use cmflow_vod::Split;

fn transform(values: &[f32; 16]) -> Transform3 {
    let m: Vec<f64> = values.iter().map(|&v| f64::from(v)).collect();
    Transform3::from_row_major(&m).expect("a valid recorded transform")
}

/// Translation error (m) and rotation error (degrees) of `a` against `b`.
fn errors(a: &Transform3, b: &Transform3) -> (f64, f64) {
    let r = a.rotation().transpose() * b.rotation();
    let angle = ((r.trace() - 1.0) / 2.0).clamp(-1.0, 1.0).acos().to_degrees();
    ((a.translation() - b.translation()).norm(), angle)
}

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

fn mean(v: &[f64]) -> f64 {
    v.iter().sum::<f64>() / v.len() as f64
}

fn main() {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let (Some(store), Some(sim)) = (args.first(), args.get(1)) else {
        eprintln!("usage: doppler_vs_truth STORE SIM_DIR [SPLIT (default val)]");
        std::process::exit(2);
    };
    let split: Split = args.get(2).map_or(Ok(Split::Val), |s| s.parse()).expect("a split name");
    let store = SampleStore::new(PathBuf::from(store));
    // The mounting, calibrated on the train split's recorded ego motion as `eval` does.
    let train = store.load_split(Split::Train, None).expect("the train split");
    let calibration = calibrate_yaw_rate(&train, &DopplerFitConfig::default()).expect("a yaw-rate model");
    println!(
        "mounting from {} train pairs: {:?}",
        calibration.pairs, calibration.model
    );

    let samples = store.load_split(split, None).expect("the split");
    let egos = doppler_ego_sequence(&samples, &DopplerEgoConfig::yaw_rate(calibration.model));
    let (mut doppler_t, mut doppler_r, mut odometry_t, mut odometry_r, mut vs_recorded) =
        (Vec::new(), Vec::new(), Vec::new(), Vec::new(), Vec::new());
    for (s, ego) in samples.iter().zip(egos) {
        let truth = cmflow_sim::read_ego_gt(std::path::Path::new(sim), s.info.frame1)
            .expect("the simulator's truth")
            .expect("a next frame");
        let recorded = transform(&s.radar2_from_radar1);
        let m = match ego {
            Ok(m) => m,
            Err(e) => {
                println!("{e}");
                continue;
            }
        };
        let (t, r) = errors(&m.radar2_from_radar1, &truth);
        if t > 0.03 {
            let e = m.radar2_from_radar1.translation() - truth.translation();
            println!(
                "{}: truth {:.3} m, Doppler off by {t:.3} m ({:.3}, {:.3}, {:.3}); inliers {}/{} and {}/{}",
                s.info.id,
                truth.translation().norm(),
                e.x,
                e.y,
                e.z,
                m.frame1.inlier_count,
                m.frame1.usable,
                m.frame2.inlier_count,
                m.frame2.usable,
            );
        }
        doppler_t.push(t);
        doppler_r.push(r);
        let (t, r) = errors(&recorded, &truth);
        odometry_t.push(t);
        odometry_r.push(r);
        vs_recorded.push(errors(&m.radar2_from_radar1, &recorded).0);
    }
    println!(
        "{} {split} pairs; errors against the simulator's true ego motion:",
        doppler_t.len()
    );
    let summary = |label: &str, t: &[f64], r: &[f64]| {
        println!(
            "  {label:<19} translation mean {:.4} / median {:.4} m, rotation mean {:.4} / median {:.4}°",
            mean(t),
            median(t.to_vec()),
            mean(r),
            median(r.to_vec())
        );
    };
    summary("Doppler ego motion:", &doppler_t, &doppler_r);
    summary("recorded odometry:", &odometry_t, &odometry_r);
    println!(
        "  Doppler against the recorded odometry (what eval's RTE sees): translation mean {:.4} m",
        mean(&vs_recorded)
    );
}
