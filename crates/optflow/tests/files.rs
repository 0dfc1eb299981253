//! Flow file formats: round trips, dispatch by extension, and errors on bad files.

use std::path::Path;

use cmflow_optflow::{
    FlowError, FlowField, MaskedFlow, read_flow_any, read_kitti_png, write_flow_any, write_kitti_png,
};

fn crafted_field() -> FlowField {
    let (w, h) = (7u32, 5u32);
    let data = (0..w * h)
        .flat_map(|i| {
            let (x, y) = ((i % w) as f32, (i / w) as f32);
            [x * 1.25 - 3.0 + 0.015625, -y * 40.5 + 7.0]
        })
        .collect();
    FlowField {
        width: w,
        height: h,
        data,
    }
}

#[test]
fn kitti_png_round_trip_with_mask() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("flow.png");
    let mut flow = crafted_field();
    flow.data[2 * 3] = f32::NAN; // pixel 3 becomes invalid by its value
    let mut valid = vec![true; 35];
    valid[10] = false; // pixel 10 by the mask
    write_kitti_png(&path, &flow, Some(&valid)).unwrap();
    let back = read_kitti_png(&path).unwrap();
    assert_eq!((back.flow.width, back.flow.height), (7, 5));
    for i in 0..35 {
        let expect_valid = i != 3 && i != 10;
        assert_eq!(back.valid[i], expect_valid, "pixel {i}");
        for c in 0..2 {
            let got = back.flow.data[2 * i + c];
            if expect_valid {
                // Values on the 1/64 px grid survive exactly.
                assert_eq!(got, flow.data[2 * i + c], "pixel {i} channel {c}");
            } else {
                assert!(got.is_nan());
            }
        }
    }
    // Through the extension dispatch too (bitwise, as NaN ≠ NaN).
    let again = read_flow_any(&path).unwrap();
    assert_eq!(again.valid, back.valid);
    let bits = |f: &FlowField| f.data.iter().map(|v| v.to_bits()).collect::<Vec<_>>();
    assert_eq!(bits(&again.flow), bits(&back.flow));
}

#[test]
fn kitti_png_quantises_to_a_64th_and_rejects_out_of_range() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("q.png");
    let flow = FlowField {
        width: 2,
        height: 1,
        data: vec![0.3, -0.01, 511.9, -512.0],
    };
    write_flow_any(&path, &flow).unwrap();
    let back = read_flow_any(&path).unwrap();
    for (a, b) in back.flow.data.iter().zip(&flow.data) {
        assert!((a - b).abs() <= 0.5 / 64.0 + 1e-6, "{a} vs {b}");
    }
    let too_big = FlowField {
        width: 1,
        height: 1,
        data: vec![600.0, 0.0],
    };
    let err = write_kitti_png(&path, &too_big, None).unwrap_err();
    assert!(err.to_string().contains("q.png"), "{err}");
}

#[test]
fn flo_round_trip_through_the_dispatcher() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("nested/flow.FLO");
    let mut flow = crafted_field();
    flow.data[0] = 1e10; // Middlebury's "unknown"
    write_flow_any(&path, &flow).unwrap();
    let back = read_flow_any(&path).unwrap();
    assert_eq!(back.flow, flow);
    assert!(!back.valid[0]);
    assert!(back.valid[1..].iter().all(|&v| v));
    assert_eq!(back, MaskedFlow::from_flow(flow));
}

fn assert_names_file(err: FlowError, path: &Path) {
    let name = path.file_name().unwrap().to_string_lossy().into_owned();
    assert!(err.to_string().contains(&name), "error {err} does not name {name}");
}

#[test]
fn bad_files_are_errors_naming_the_file() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();

    // Missing files, both formats.
    for name in ["none.flo", "none.png"] {
        let path = d.join(name);
        assert_names_file(read_flow_any(&path).unwrap_err(), &path);
    }
    // Unknown extension.
    let path = d.join("flow.txt");
    std::fs::write(&path, b"1 2 3").unwrap();
    assert_names_file(read_flow_any(&path).unwrap_err(), &path);

    // Truncated .flo.
    let path = d.join("cut.flo");
    write_flow_any(&path, &crafted_field()).unwrap();
    let bytes = std::fs::read(&path).unwrap();
    std::fs::write(&path, &bytes[..bytes.len() - 9]).unwrap();
    assert_names_file(read_flow_any(&path).unwrap_err(), &path);

    // Garbage .flo.
    let path = d.join("garbage.flo");
    std::fs::write(&path, b"this is not a flow file at all").unwrap();
    assert_names_file(read_flow_any(&path).unwrap_err(), &path);

    // Truncated PNG.
    let path = d.join("cut.png");
    write_flow_any(&path, &crafted_field()).unwrap();
    let bytes = std::fs::read(&path).unwrap();
    std::fs::write(&path, &bytes[..bytes.len() / 2]).unwrap();
    assert_names_file(read_flow_any(&path).unwrap_err(), &path);

    // Garbage PNG.
    let path = d.join("garbage.png");
    std::fs::write(&path, [0u8, 1, 2, 3, 4, 5, 6, 7, 8, 9]).unwrap();
    assert_names_file(read_flow_any(&path).unwrap_err(), &path);

    // A valid PNG that is not a KITTI flow file (8-bit RGB).
    let path = d.join("photo.png");
    image::RgbImage::new(4, 3).save(&path).unwrap();
    let err = read_flow_any(&path).unwrap_err();
    assert!(err.to_string().contains("16-bit"), "{err}");
    assert_names_file(err, &path);

    // Garbage image for the estimator's loader.
    let path = d.join("garbage.jpg");
    std::fs::write(&path, b"\xFF\xD8\xFF garbage").unwrap();
    assert_names_file(cmflow_optflow::load_gray(&path).unwrap_err(), &path);
}
