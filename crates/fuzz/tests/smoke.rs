//! The CI fuzz check: a few thousand seeded inputs per reader (a few hundred for the two burn
//! readers, which take ~10 ms an input), 0 panics and 0 oversized allocations. The readers are
//! split over several tests so that the harness runs them in parallel.
//!
//! The big run is `cargo run --release -p cmflow-fuzz -- --inputs N` (see crates/fuzz/README.md).

use std::time::Duration;

use cmflow_fuzz::alloc::TrackingAlloc;
use cmflow_fuzz::{RunOptions, SeedBank, build, check_seeds, run};

#[global_allocator]
static ALLOC: TrackingAlloc = TrackingAlloc;

fn fuzz(readers: &[&str], inputs: u64) {
    let mut bank = SeedBank::new().unwrap();
    let scratch = cmflow_fuzz::targets::scratch_dir().unwrap();
    let opts = RunOptions {
        seed: 20_240_601,
        inputs,
        crash_dir: None,
        // Generous: the test binaries share two busy cores; a real hang still ends the test.
        timeout: Duration::from_secs(20),
        progress_every: 0,
    };
    let mut report = Vec::new();
    for name in readers {
        let mut target = build(name, &mut bank).unwrap();
        check_seeds(&mut target, scratch.path()).unwrap();
        let stats = run(&mut target, scratch.path(), &opts);
        assert_eq!(stats.inputs, inputs, "{name}");
        assert!(
            stats.ok > 0 && stats.err > 0,
            "{name}: {} Ok, {} Err",
            stats.ok,
            stats.err
        );
        report.push(stats);
    }
    let failures: Vec<_> = report.iter().flat_map(|s| &s.failures).collect();
    assert!(
        failures.is_empty(),
        "{} failing input(s); reproduce with `cargo run --release -p cmflow-fuzz -- --seed 20240601 --inputs {inputs} --reader NAME`:\n{failures:#?}",
        failures.len()
    );
}

#[test]
fn other_radar_readers_survive_hostile_input() {
    fuzz(&["tj4d_bin", "tj4d_image_set", "point_file_npy"], 1500);
}

#[test]
fn vod_readers_survive_hostile_input() {
    fuzz(
        &[
            "radar_bin",
            "lidar_bin",
            "calib",
            "pose_json",
            "labels",
            "timestamps",
            "split_toml",
        ],
        1500,
    );
}

#[test]
fn tracker_readers_survive_hostile_input() {
    fuzz(&["kitti_tracking", "kitti_detection", "ab3dmot_csv"], 1500);
}

#[test]
fn flow_and_image_readers_survive_hostile_input() {
    fuzz(&["flo", "kitti_png", "image_jpeg", "image_png"], 1500);
}

#[test]
fn sample_and_prediction_readers_survive_hostile_input() {
    fuzz(&["sample", "manifest", "prediction"], 1500);
}

#[test]
fn run_folder_readers_survive_hostile_input() {
    fuzz(&["train_config_json", "metrics_jsonl"], 1500);
    fuzz(&["checkpoint", "optimizer"], 150);
}

#[test]
fn config_readers_survive_hostile_input() {
    fuzz(
        &[
            "sim_toml",
            "prepare_toml",
            "tracker_toml",
            "flow_params_toml",
            "train_toml",
            "study_plan_toml",
            "findings_toml",
        ],
        1500,
    );
}

#[test]
fn every_reader_has_a_test_above() {
    let tested = [
        "radar_bin",
        "lidar_bin",
        "calib",
        "pose_json",
        "labels",
        "timestamps",
        "split_toml",
        "kitti_tracking",
        "kitti_detection",
        "ab3dmot_csv",
        "flo",
        "kitti_png",
        "image_jpeg",
        "image_png",
        "sample",
        "manifest",
        "prediction",
        "train_config_json",
        "metrics_jsonl",
        "checkpoint",
        "optimizer",
        "sim_toml",
        "prepare_toml",
        "tracker_toml",
        "flow_params_toml",
        "train_toml",
        "study_plan_toml",
        "findings_toml",
        "tj4d_bin",
        "tj4d_image_set",
        "point_file_npy",
    ];
    let mut a: Vec<&str> = tested.to_vec();
    let mut b: Vec<&str> = cmflow_fuzz::NAMES.to_vec();
    a.sort_unstable();
    b.sort_unstable();
    assert_eq!(a, b);
}

/// The harness itself: a panic and an allocation far beyond the input are both caught and
/// counted, with the reader's errors and successes told apart.
#[test]
fn harness_counts_panics_and_oversized_allocations() {
    let mut target = cmflow_fuzz::Target {
        name: "self_test",
        calls: "a deliberately broken reader",
        file: "x.txt",
        format: cmflow_fuzz::mutate::Format::Text,
        seeds: vec![(b"a 1\nb 2\n".to_vec(), 1)],
        names_file: false,
        alloc_ratio: 64,
        read: Box::new(|_, bytes| match bytes.len() % 4 {
            0 => panic!("broken"),
            1 => {
                drop(std::hint::black_box(vec![1u8; 100 << 20]));
                Ok(())
            }
            2 => Err("bad".into()),
            _ => Ok(()),
        }),
    };
    let scratch = cmflow_fuzz::targets::scratch_dir().unwrap();
    let opts = RunOptions {
        seed: 1,
        inputs: 200,
        crash_dir: None,
        timeout: Duration::from_secs(20),
        progress_every: 0,
    };
    let stats = run(&mut target, scratch.path(), &opts);
    assert!(cmflow_fuzz::alloc::installed());
    assert!(
        stats.panics > 0 && stats.big_allocations > 0 && stats.ok > 0 && stats.err > 0,
        "{stats:?}"
    );
    assert_eq!(stats.failures.len() as u64, stats.panics + stats.big_allocations);
}
