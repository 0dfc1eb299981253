//! `export_opensceneflow` on a simulated store, read back with an HDF5 reader and compared array
//! by array with the store.

use cmflow_export::export_opensceneflow;
use cmflow_geometry::Transform3;
use cmflow_samples::SampleStore;
use cmflow_vod::Split;
use hdf5_pure::File;

#[test]
fn a_tiny_store_reads_back_array_for_array() {
    let dir = tempfile::tempdir().unwrap();
    let store = cmflow_testkit::tiny_store(dir.path());
    let out = dir.path().join("osf");
    let report = export_opensceneflow(&store, &out, &[Split::Test]).unwrap();
    let samples = SampleStore::new(&store).load_split(Split::Test, None).unwrap();
    assert_eq!(report.pairs, samples.len());
    assert_eq!(report.frames, samples.len() + report.files.len());

    let file = File::open(&report.files[0]).unwrap();
    let mut frames: Vec<u32> = file
        .root()
        .groups()
        .unwrap()
        .iter()
        .map(|g| g.parse().unwrap())
        .collect();
    frames.sort_unstable();
    let first = &samples[0];
    assert_eq!(frames[0], first.info.frame1);
    let mut pose = Transform3::identity();
    for sample in samples.iter().take_while(|s| s.info.clip == first.info.clip) {
        let group = file.group(&sample.info.frame1.to_string()).unwrap();
        let read = |key: &str| group.dataset(key).unwrap().read_f32().unwrap();
        let xyz: Vec<f32> = sample.pc1.iter().flat_map(|p| [p[0], p[1], p[2]]).collect();
        assert_eq!(read("lidar"), xyz);
        assert_eq!(
            group.dataset("lidar").unwrap().shape().unwrap(),
            vec![sample.pc1.len() as u64, 3]
        );
        assert_eq!(read("v_r"), sample.pc1.iter().map(|p| p[4]).collect::<Vec<_>>());
        assert_eq!(read("rcs"), sample.pc1.iter().map(|p| p[3]).collect::<Vec<_>>());
        let flow: Vec<f32> = sample.gt_flow.as_ref().unwrap().iter().flatten().copied().collect();
        assert_eq!(read("flow"), flow);
        assert_eq!(read("ego_motion"), sample.radar2_from_radar1.to_vec());
        let expected_pose: Vec<f32> = pose.to_row_major().iter().map(|v| *v as f32).collect();
        assert_eq!(read("pose"), expected_pose);
        assert_eq!(
            group.dataset("flow_category_indices").unwrap().read_u8().unwrap(),
            *sample.gt_class.as_ref().unwrap()
        );
        // Booleans as h5py writes them: int8 0/1 under an enumeration.
        let valid = group.dataset("flow_is_valid").unwrap();
        assert!(valid.read_i8().unwrap().iter().all(|v| *v == 1));
        assert!(format!("{:?}", valid.datatype().unwrap()).contains("TRUE"));
        assert!(
            group
                .dataset("ground_mask")
                .unwrap()
                .read_i8()
                .unwrap()
                .iter()
                .all(|v| *v == 0)
        );
        pose = pose
            * Transform3::from_row_major_f32(&sample.radar2_from_radar1)
                .unwrap()
                .inverse();
    }
    // The scene's last frame holds points and pose, no flow.
    let last = samples
        .iter()
        .take_while(|s| s.info.clip == first.info.clip)
        .last()
        .unwrap();
    let tail = file.group(&last.info.frame2.to_string()).unwrap();
    let mut keys = tail.datasets().unwrap();
    keys.sort();
    assert_eq!(keys, ["ground_mask", "lidar", "pose", "rcs", "v_r"]);
}

#[test]
fn an_empty_or_missing_store_is_an_error_naming_it() {
    let dir = tempfile::tempdir().unwrap();
    let err = export_opensceneflow(&dir.path().join("nothing"), &dir.path().join("out"), &[Split::Test]).unwrap_err();
    assert!(err.to_string().contains("nothing"), "{err}");
}

/// The Python that has h5py: `CMFLOW_PYTHON`, else `python3`; `None` (the test says it skipped)
/// where `python3` does not import h5py. A `CMFLOW_PYTHON` without h5py is a failure: whoever
/// set it (`.ci/run` does) asked for this check.
fn python_with_h5py() -> Option<String> {
    let named = std::env::var("CMFLOW_PYTHON").ok().filter(|p| !p.is_empty());
    let python = named.clone().unwrap_or_else(|| "python3".into());
    let ok = std::process::Command::new(&python)
        .args(["-c", "import h5py, numpy"])
        .output()
        .is_ok_and(|o| o.status.success());
    assert!(
        ok || named.is_none(),
        "CMFLOW_PYTHON={python} cannot import h5py and numpy"
    );
    ok.then_some(python)
}

#[test]
fn h5py_reads_the_export_as_opensceneflow_expects() {
    let Some(python) = python_with_h5py() else {
        eprintln!(
            "skipped h5py_reads_the_export_as_opensceneflow_expects: no python3 with h5py and numpy \
             (set CMFLOW_PYTHON=/path/to/python to run it)"
        );
        return;
    };
    let dir = tempfile::tempdir().unwrap();
    let store = cmflow_testkit::tiny_store(dir.path());
    let out = dir.path().join("osf");
    let report = export_opensceneflow(&store, &out, &[Split::Test]).unwrap();
    let samples = SampleStore::new(&store).load_split(Split::Test, None).unwrap();
    let first = &samples[0];
    let xyz_sum: f64 = first
        .pc1
        .iter()
        .map(|p| f64::from(p[0]) + f64::from(p[1]) + f64::from(p[2]))
        .sum();
    // Keys, dtypes and shapes as OpenSceneFlow's loader reads them, booleans as np.bool_, and
    // the first frame's points.
    let script = format!(
        r#"
import h5py, numpy as np, sys
f = h5py.File(sys.argv[1], "r")
keys = sorted(f.keys(), key=int)
g = f["{frame}"]
assert g["lidar"].dtype == np.float32 and g["lidar"].shape == ({n}, 3), g["lidar"]
assert g["flow"].dtype == np.float32 and g["flow"].shape == ({n}, 3)
assert g["flow_is_valid"].dtype == np.bool_ and g["flow_is_valid"][:].all()
assert g["ground_mask"].dtype == np.bool_ and not g["ground_mask"][:].any()
assert g["flow_category_indices"].dtype == np.uint8
assert g["pose"].shape == (4, 4) and g["ego_motion"].shape == (4, 4)
assert abs(float(g["lidar"][:].astype(np.float64).sum()) - {xyz_sum}) < 1e-3
assert "flow" not in f[keys[-1]]
print(len(keys))
"#,
        frame = first.info.frame1,
        n = first.pc1.len(),
    );
    let run = std::process::Command::new(&python)
        .args(["-c", &script, report.files[0].to_str().unwrap()])
        .output()
        .unwrap();
    assert!(run.status.success(), "{}", String::from_utf8_lossy(&run.stderr));
}
