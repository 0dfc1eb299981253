//! Frame averages (both MRNE forms) and the report round trip, through the public API.

use cmflow_eval::report::{detail_table, per_frame_csv};
use cmflow_eval::{
    FrameInput, FrameMetrics, Summary, evaluate_frame, markdown_table, parse_markdown_table, resolution_ratio,
    write_json, write_per_frame_csv,
};

const IDENTITY: [f32; 16] = [
    1.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 1.0,
];

/// A frame of points at (10, 0, 0) with zero ground-truth flow and prediction errors `e`
/// along y, so that e/ρ is known by hand.
fn frame(id: &str, e: &[f32], gt_static: &[u8]) -> FrameMetrics {
    let points = vec![[10.0, 0.0, 0.0]; e.len()];
    let gt = vec![[0.0; 3]; e.len()];
    let pred: Vec<[f32; 3]> = e.iter().map(|e| [0.0, *e, 0.0]).collect();
    let input = FrameInput {
        points: &points,
        pred_flow: &pred,
        gt_flow: &gt,
        pred_static: None,
        gt_static,
        gt_fg: None,
        gt_class: None,
        pred_transform: None,
        gt_transform: IDENTITY,
        dt: 0.1,
        ego_trusted: true,
    };
    evaluate_frame(id, &input).expect("valid frame")
}

#[test]
fn frame_without_moving_points_splits_the_two_mrne_forms() {
    let rho = resolution_ratio([10.0, 0.0, 0.0]);
    // Frame A: a moving point with e = 0.3 and a static one with e = 0.1.
    // Frame B: two static points with e = 0.2; no moving points.
    let a = frame("A", &[0.3, 0.1], &[0, 1]);
    let b = frame("B", &[0.2, 0.2], &[1, 1]);
    assert_eq!(b.mrne, None);
    let s = Summary::from_frames(&[a, b]).unwrap();
    let (ma, sa, sb) = (0.3 / rho, 0.1 / rho, 0.2 / rho);
    let tol = 1e-7;
    // Headline: frame B is skipped.
    assert!((s.mrne.unwrap() - ma).abs() < tol);
    assert_eq!(s.counts.frames_with_moving, 1);
    // Official: frame B contributes 0, so the official value is exactly half the headline here.
    assert!((s.mrne_official - ma / 2.0).abs() < tol);
    assert!((s.mrne.unwrap() - s.mrne_official - ma / 2.0).abs() < tol);
    // SRNE over both frames; 50-50 over A only (headline) or zero-filled over both (official).
    assert!((s.srne.unwrap() - (sa + sb) / 2.0).abs() < tol);
    assert!((s.rne_50_50.unwrap() - (ma + sa) / 2.0).abs() < tol);
    let official = ((ma + sa) / 2.0 + (0.0 + sb) / 2.0) / 2.0;
    assert!((s.rne_50_50_official.unwrap() - official).abs() < tol);
    // Plain means are over all frames.
    assert!((s.epe - (0.2 + 0.2) / 2.0).abs() < tol);
    assert!((s.rne - (0.2 / rho + 0.2 / rho) / 2.0).abs() < tol);
    // No prediction of masks or transforms, no boxes: those stay undefined.
    assert_eq!((s.seg_acc, s.rte_m, s.epe_3way), (None, None, None));
    assert_eq!((s.counts.frames, s.counts.points, s.counts.frames_with_both), (2, 4, 1));
}

#[test]
fn empty_frame_list_is_an_error() {
    assert!(Summary::from_frames(&[]).is_err());
}

fn two_summaries() -> (Summary, Summary) {
    let a = Summary::from_frames(&[frame("A", &[0.3, 0.1], &[0, 1]), frame("B", &[0.2, 0.2], &[1, 1])]).unwrap();
    let b = Summary::from_frames(&[frame("C", &[0.01234, 0.05], &[0, 0])]).unwrap();
    (a, b)
}

#[test]
fn markdown_table_round_trips() {
    let (a, b) = two_summaries();
    let text = markdown_table(&[("ICP", &a), ("Oracle | rigid", &b)]);
    let rows = parse_markdown_table(&text);
    assert_eq!(rows.len(), 3, "header + 2 rows:\n{text}");
    assert!(rows.iter().all(|r| r.len() == 10), "{rows:?}");
    assert_eq!(rows[0][0], "Method");
    assert_eq!(rows[0][1], "EPE [m] ↓");
    assert_eq!(rows[2][0], "Oracle | rigid", "escaped bar survives");
    let epe: f64 = rows[1][1].parse().unwrap();
    assert!((epe - a.epe).abs() <= 5e-5, "{epe} vs {}", a.epe);
    let mrne: f64 = rows[1][5].parse().unwrap();
    assert!((mrne - a.mrne.unwrap()).abs() <= 5e-5);
    // Frame C has no static points: SRNE and 50-50 RNE are undefined.
    assert_eq!((rows[2][6].as_str(), rows[2][7].as_str()), ("–", "–"));
    // The second table follows; read it back by starting after the first.
    let second = parse_markdown_table(&text[text.find("\n\n").unwrap()..]);
    assert_eq!(
        second,
        parse_markdown_table(&detail_table(&[("ICP", &a), ("Oracle | rigid", &b)]))
    );
    assert_eq!(second[0].len(), 14);
    assert_eq!(
        (second[0][2].as_str(), second[0][3].as_str()),
        ("mIoU ↑", "mIoU (present classes) ↑")
    );
    let official: f64 = second[1][7].parse().unwrap();
    assert!((official - a.mrne_official).abs() <= 5e-5);
    assert_eq!(second[1][13], "2");
    assert_eq!(second[1][1], "–", "no segmentation predicted");
}

#[test]
fn per_frame_csv_and_json_are_written() {
    let frames = vec![
        frame("delft_4/1,2", &[0.3, 0.1], &[0, 1]),
        frame("B", &[0.2, 0.2], &[1, 1]),
    ];
    let csv = per_frame_csv(&frames);
    let lines: Vec<&str> = csv.lines().collect();
    assert_eq!(lines.len(), 3);
    assert!(lines[0].starts_with("id,n_points,n_moving,n_static,epe,"));
    assert!(lines[1].starts_with("\"delft_4/1,2\",2,1,1,"));
    // Frame B's MRNE (column 9) is an empty cell.
    assert_eq!(lines[2].split(',').nth(8), Some(""));
    let dir = tempfile::tempdir().unwrap();
    write_per_frame_csv(&dir.path().join("frames.csv"), &frames).unwrap();
    assert_eq!(std::fs::read_to_string(dir.path().join("frames.csv")).unwrap(), csv);
    let summary = Summary::from_frames(&frames).unwrap();
    let path = dir.path().join("out/summary.json");
    write_json(&path, &summary).unwrap();
    let back: Summary = serde_json::from_str(&std::fs::read_to_string(&path).unwrap()).unwrap();
    assert_eq!(back, summary);
    write_json(&dir.path().join("frames.json"), &frames).unwrap();
    let back: Vec<FrameMetrics> =
        serde_json::from_str(&std::fs::read_to_string(dir.path().join("frames.json")).unwrap()).unwrap();
    assert_eq!(back, frames);
}
