//! KITTI-style calib files (SPEC §7.4): lines `P0 P1 P2 P3 R0_rect Tr_velo_to_cam Tr_imu_to_velo`.

use std::collections::HashMap;
use std::path::Path;

use cmflow_geometry::{Calibration, Mat3, Transform3};
use nalgebra::Matrix3x4;

use crate::fsutil::{read_text, write_atomic};
use crate::{Result, VodError};

/// Reads `P2`, `R0_rect` (identity when absent) and `Tr_velo_to_cam` from a calib file.
pub fn read_calib(path: &Path) -> Result<Calibration> {
    let text = read_text(path)?;
    let mut entries: HashMap<&str, (usize, Vec<f64>)> = HashMap::new();
    for (i, line) in text.lines().enumerate() {
        let line = line.trim();
        if line.is_empty() {
            continue;
        }
        let Some((key, rest)) = line.split_once(':') else {
            return Err(VodError::line(path, i + 1, "expected `KEY: numbers`"));
        };
        let values = rest
            .split_whitespace()
            .map(|t| t.parse::<f64>())
            .collect::<std::result::Result<Vec<_>, _>>()
            .map_err(|e| VodError::line(path, i + 1, format!("{key}: {e}")))?;
        entries.insert(key.trim(), (i + 1, values));
    }
    let get = |key: &str, len: usize| -> Result<Option<(usize, Vec<f64>)>> {
        match entries.get(key) {
            None => Ok(None),
            Some((line, v)) if v.len() == len => Ok(Some((*line, v.clone()))),
            Some((line, v)) => Err(VodError::line(
                path,
                *line,
                format!("{key} has {} numbers, expected {len}", v.len()),
            )),
        }
    };
    let (_, p2) = get("P2", 12)?.ok_or_else(|| VodError::format(path, "no P2 line"))?;
    let r0 = get("R0_rect", 9)?
        .map(|(_, v)| Mat3::from_row_slice(&v))
        .unwrap_or_else(Mat3::identity);
    let (tr_line, tr) = get("Tr_velo_to_cam", 12)?.ok_or_else(|| VodError::format(path, "no Tr_velo_to_cam line"))?;
    let camera_from_sensor = Transform3::from_row_major_3x4(&tr)
        .map_err(|e| VodError::line(path, tr_line, format!("Tr_velo_to_cam: {e}")))?;
    if p2.iter().chain(r0.iter()).any(|v| !v.is_finite()) {
        return Err(VodError::format(path, "non-finite value in P2 or R0_rect"));
    }
    Ok(Calibration {
        p2: Matrix3x4::from_row_slice(&p2),
        r0_rect: r0,
        camera_from_sensor,
    })
}

fn join(values: impl IntoIterator<Item = f64>) -> String {
    values
        .into_iter()
        .map(|v| format!("{v:?}"))
        .collect::<Vec<_>>()
        .join(" ")
}

/// Writes a calib file in the VoD form (P0–P3 all equal to P2, an empty `Tr_imu_to_velo`).
/// Numbers are written with Rust's shortest round-trip formatting, so reading back is exact.
pub fn write_calib(path: &Path, calib: &Calibration) -> Result<()> {
    let p2 = join(
        (0..3)
            .flat_map(|r| (0..4).map(move |c| (r, c)))
            .map(|(r, c)| calib.p2[(r, c)]),
    );
    let r0 = join(
        (0..3)
            .flat_map(|r| (0..3).map(move |c| (r, c)))
            .map(|(r, c)| calib.r0_rect[(r, c)]),
    );
    let tr = join(calib.camera_from_sensor.to_row_major()[..12].iter().copied());
    let text =
        format!("P0: {p2}\nP1: {p2}\nP2: {p2}\nP3: {p2}\nR0_rect: {r0}\nTr_velo_to_cam: {tr}\nTr_imu_to_velo: \n");
    write_atomic(path, text.as_bytes())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn missing_and_malformed_calib_are_errors() {
        let dir = tempfile::tempdir().unwrap();
        assert!(read_calib(&dir.path().join("none.txt")).unwrap_err().is_missing());
        let path = dir.path().join("bad.txt");
        std::fs::write(&path, "P2: 1 2 3\nTr_velo_to_cam: 1 0 0 0 0 1 0 0 0 0 1 0\n").unwrap();
        let err = read_calib(&path).unwrap_err().to_string();
        assert!(err.contains("bad.txt:1") && err.contains("P2"), "{err}");
        std::fs::write(
            &path,
            "P2: 1 0 0 0 0 1 0 0 0 0 1 0\nTr_velo_to_cam: 1 0 0 x 0 1 0 0 0 0 1 0\n",
        )
        .unwrap();
        let err = read_calib(&path).unwrap_err().to_string();
        assert!(err.contains("bad.txt:2"), "{err}");
        std::fs::write(&path, "P2: 1 0 0 0 0 1 0 0 0 0 1 0\n").unwrap();
        assert!(read_calib(&path).unwrap_err().to_string().contains("Tr_velo_to_cam"));
    }
}
