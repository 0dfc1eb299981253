//! Radar (7 × f32) and LiDAR (4 × f32) `.bin` scans, little-endian (SPEC §7.2–7.3).

use std::path::Path;

use crate::fsutil::{read_bytes, write_atomic};
use crate::{Result, VodError};

/// One VoD radar return, in the radar frame.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct RadarPoint {
    pub x: f32,
    pub y: f32,
    pub z: f32,
    /// Radar cross-section, dBsm.
    pub rcs: f32,
    /// Radial velocity relative to the sensor, m/s (positive moving away).
    pub v_r: f32,
    /// Radial velocity compensated for the ego motion, m/s.
    pub v_r_compensated: f32,
    /// Time offset of the scan (0 for single scans).
    pub time: f32,
}

/// One LiDAR return, in the LiDAR frame.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct LidarPoint {
    pub x: f32,
    pub y: f32,
    pub z: f32,
    pub reflectance: f32,
}

/// Points read from one file, with the count of records dropped for non-finite values.
#[derive(Clone, Debug, PartialEq)]
pub struct ScanRead<P> {
    pub points: Vec<P>,
    pub dropped_non_finite: usize,
}

pub(crate) fn read_records<const W: usize>(path: &Path) -> Result<(Vec<[f32; W]>, usize)> {
    let bytes = read_bytes(path)?;
    let record = W * 4;
    if bytes.len() % record != 0 {
        return Err(VodError::format(
            path,
            format!(
                "truncated scan: {} bytes is not a multiple of the {record}-byte record ({W} × f32)",
                bytes.len()
            ),
        ));
    }
    let mut points = Vec::with_capacity(bytes.len() / record);
    let mut dropped = 0;
    for chunk in bytes.chunks_exact(record) {
        let mut values = [0f32; W];
        for (v, b) in values.iter_mut().zip(chunk.chunks_exact(4)) {
            *v = f32::from_le_bytes([b[0], b[1], b[2], b[3]]);
        }
        if values.iter().all(|v| v.is_finite()) {
            points.push(values);
        } else {
            dropped += 1;
        }
    }
    if dropped > 0 {
        tracing::warn!(
            "{}: dropped {dropped} point(s) with NaN or infinite values",
            path.display()
        );
    }
    Ok((points, dropped))
}

pub(crate) fn write_records<const W: usize>(path: &Path, records: impl Iterator<Item = [f32; W]>) -> Result<()> {
    let mut bytes = Vec::new();
    for r in records {
        for v in r {
            bytes.extend_from_slice(&v.to_le_bytes());
        }
    }
    write_atomic(path, &bytes)
}

/// Reads a radar scan; points with a non-finite value are dropped and counted (one warning
/// per file).
pub fn read_radar_bin(path: &Path) -> Result<ScanRead<RadarPoint>> {
    let (raw, dropped) = read_records::<7>(path)?;
    let points = raw
        .into_iter()
        .map(|[x, y, z, rcs, v_r, v_r_compensated, time]| RadarPoint {
            x,
            y,
            z,
            rcs,
            v_r,
            v_r_compensated,
            time,
        })
        .collect();
    Ok(ScanRead {
        points,
        dropped_non_finite: dropped,
    })
}

/// Writes a radar scan.
pub fn write_radar_bin(path: &Path, points: &[RadarPoint]) -> Result<()> {
    write_records(
        path,
        points
            .iter()
            .map(|p| [p.x, p.y, p.z, p.rcs, p.v_r, p.v_r_compensated, p.time]),
    )
}

/// Reads a LiDAR scan; non-finite points are dropped and counted.
pub fn read_lidar_bin(path: &Path) -> Result<ScanRead<LidarPoint>> {
    let (raw, dropped) = read_records::<4>(path)?;
    let points = raw
        .into_iter()
        .map(|[x, y, z, reflectance]| LidarPoint { x, y, z, reflectance })
        .collect();
    Ok(ScanRead {
        points,
        dropped_non_finite: dropped,
    })
}

/// Writes a LiDAR scan.
pub fn write_lidar_bin(path: &Path, points: &[LidarPoint]) -> Result<()> {
    write_records(path, points.iter().map(|p| [p.x, p.y, p.z, p.reflectance]))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn truncated_scan_is_an_error_naming_the_file() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("00001.bin");
        std::fs::write(&path, [0u8; 30]).unwrap();
        let err = read_radar_bin(&path).unwrap_err().to_string();
        assert!(err.contains("00001.bin") && err.contains("truncated"), "{err}");
    }

    #[test]
    fn non_finite_points_are_dropped_and_counted() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("a.bin");
        let good = LidarPoint {
            x: 1.0,
            y: 2.0,
            z: 3.0,
            reflectance: 0.5,
        };
        let bad = LidarPoint { x: f32::NAN, ..good };
        let inf = LidarPoint {
            z: f32::INFINITY,
            ..good
        };
        write_lidar_bin(&path, &[good, bad, inf, good]).unwrap();
        let read = read_lidar_bin(&path).unwrap();
        assert_eq!(read.points, vec![good, good]);
        assert_eq!(read.dropped_non_finite, 2);
    }

    #[test]
    fn empty_scan_reads_as_no_points() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("e.bin");
        write_radar_bin(&path, &[]).unwrap();
        assert!(read_radar_bin(&path).unwrap().points.is_empty());
        assert!(
            read_radar_bin(&dir.path().join("missing.bin"))
                .unwrap_err()
                .is_missing()
        );
    }
}
