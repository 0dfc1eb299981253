//! Optional per-frame timestamps: `<root>/lidar/training/timestamps.txt`, one line per frame,
//! `FRAME SECONDS` (5-digit frame id, seconds as a decimal). VoD itself ships none; the
//! simulator writes them, and a user can add their own. When present, pairs use the real
//! frame interval instead of the fixed 0.1 s (SPEC §11, item 15).

use std::collections::BTreeMap;
use std::path::Path;

use crate::fsutil::{read_text, write_atomic};
use crate::{FrameId, Result, VodError, frame_name};

/// Reads a timestamps file into `frame → seconds`.
pub fn read_timestamps(path: &Path) -> Result<BTreeMap<FrameId, f64>> {
    let text = read_text(path)?;
    let mut out = BTreeMap::new();
    for (i, line) in text.lines().enumerate() {
        let line = line.trim();
        if line.is_empty() || line.starts_with('#') {
            continue;
        }
        let mut parts = line.split_whitespace();
        let (Some(frame), Some(time), None) = (parts.next(), parts.next(), parts.next()) else {
            return Err(VodError::line(path, i + 1, "expected `FRAME SECONDS`"));
        };
        let frame: FrameId = frame
            .parse()
            .map_err(|_| VodError::line(path, i + 1, format!("bad frame id {frame:?}")))?;
        let time: f64 = time
            .parse()
            .ok()
            .filter(|t: &f64| t.is_finite())
            .ok_or_else(|| VodError::line(path, i + 1, format!("bad time {time:?}")))?;
        if out.insert(frame, time).is_some() {
            return Err(VodError::line(
                path,
                i + 1,
                format!("frame {} listed twice", frame_name(frame)),
            ));
        }
    }
    Ok(out)
}

/// Writes a timestamps file atomically.
pub fn write_timestamps(path: &Path, times: &BTreeMap<FrameId, f64>) -> Result<()> {
    let mut text = String::new();
    for (frame, t) in times {
        text.push_str(&format!("{} {t:?}\n", frame_name(*frame)));
    }
    write_atomic(path, text.as_bytes())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn round_trip_and_errors() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("timestamps.txt");
        let times: BTreeMap<FrameId, f64> = [(0, 0.0), (1, 0.1), (2, 0.2031)].into();
        write_timestamps(&path, &times).unwrap();
        assert_eq!(read_timestamps(&path).unwrap(), times);
        std::fs::write(&path, "00001 0.1\n00001 0.2\n").unwrap();
        assert!(
            read_timestamps(&path)
                .unwrap_err()
                .to_string()
                .contains("timestamps.txt:2")
        );
        std::fs::write(&path, "00001 nan\n").unwrap();
        assert!(read_timestamps(&path).is_err());
    }
}
