//! TJ4DRadSet's KITTI-like layout (Zheng et al., ITSC 2022; facts in
//! `../shared/notes/tj4d.md`), read into the same frame types as View-of-Delft's:
//!
//! ```text
//! ImageSets/{train,val,test}.txt   frame ids, one per line
//! training/velodyne/NNNNNN.bin     4D radar (the folder name is KITTI's): N × 8 float32
//!                                  x y z V_r Range Power Alpha Beta
//! training/calib/NNNNNN.txt        KITTI calibration; Tr_velo_to_cam is radar → camera
//! training/image_2/NNNNNN.png      camera
//! training/label_2/NNNNNN.txt      KITTI object labels (15 columns, no track ids)
//! ```
//!
//! What differs from VoD, as cmflow reads it:
//! - **Power is not an RCS.** It is a signal-to-noise ratio in dB; [`Tj4dPoint::radar_point`]
//!   puts it in the RCS feature's place, which a model trained on VoD's RCS has not seen.
//! - **No ego-compensated velocity.** `v_r_compensated` is NaN, so nothing can take it for a
//!   measurement; the network reads `x y z RCS v_r` only.
//! - **No poses, timestamps or LiDAR** in the public sample: `infer` runs on it; training and
//!   evaluation need what it lacks.
//! - Frame ids have six digits (`070070`); a clip is a run of consecutive ids with scans
//!   (or what a `splits.toml` at the root says, as the simulator writes).

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use crate::fsutil::read_text;
use crate::pointcloud::{read_records, write_records};
use crate::{ClipRange, ClipSet, FrameId, RadarPoint, Result, ScanRead, Split, VodError};

/// The largest frame id of the layout (six digits).
pub const TJ4D_MAX_FRAME_ID: FrameId = 999_999;

/// A frame's file stem in TJ4DRadSet (six digits: `000123`).
pub fn frame_name(frame: FrameId) -> String {
    format!("{frame:06}")
}

/// Paths of a TJ4DRadSet root.
#[derive(Clone, Debug)]
pub struct Tj4dLayout {
    root: PathBuf,
}

impl Tj4dLayout {
    pub fn new(root: impl Into<PathBuf>) -> Self {
        Self { root: root.into() }
    }

    pub fn root(&self) -> &Path {
        &self.root
    }

    fn training(&self, folder: &str, frame: FrameId, ext: &str) -> PathBuf {
        self.root
            .join("training")
            .join(folder)
            .join(format!("{}.{ext}", frame_name(frame)))
    }

    pub fn radar_scan(&self, frame: FrameId) -> PathBuf {
        self.training("velodyne", frame, "bin")
    }

    pub fn calib(&self, frame: FrameId) -> PathBuf {
        self.training("calib", frame, "txt")
    }

    pub fn image(&self, frame: FrameId) -> PathBuf {
        self.training("image_2", frame, "png")
    }

    pub fn labels(&self, frame: FrameId) -> PathBuf {
        self.training("label_2", frame, "txt")
    }

    pub fn image_set(&self, split: Split) -> PathBuf {
        self.root.join("ImageSets").join(format!("{}.txt", split.name()))
    }

    /// The frames that have a radar scan, ascending. Files in `velodyne/` that are not
    /// six-digit `.bin` names are ignored.
    pub fn scan_frames(&self) -> Result<Vec<FrameId>> {
        let dir = self.root.join("training").join("velodyne");
        let entries = std::fs::read_dir(&dir).map_err(|e| VodError::io(&dir, e))?;
        let mut frames: Vec<FrameId> = entries
            .flatten()
            .filter_map(|e| {
                let name = e.file_name().into_string().ok()?;
                let stem = name.strip_suffix(".bin")?;
                (stem.len() == 6 && stem.bytes().all(|b| b.is_ascii_digit())).then(|| stem.parse().ok())?
            })
            .collect();
        frames.sort_unstable();
        if frames.is_empty() {
            return Err(VodError::format(&dir, "no radar scans (NNNNNN.bin)"));
        }
        Ok(frames)
    }

    /// The log's clips: `splits.toml` at the root when the log has one (cmflow's own clip
    /// list, as for VoD; the simulator writes it), else runs of consecutive frame ids with
    /// scans, broken where the `ImageSets/` split changes, named `tj4d_<first id>`, each in
    /// the split that lists its frames (a log without `ImageSets/` has no splits).
    pub fn clips(&self) -> Result<ClipSet> {
        let split_file = self.root.join(crate::LOG_SPLIT_FILE);
        if split_file.is_file() {
            return ClipSet::read(&split_file);
        }
        let frames = self.scan_frames()?;
        let mut lists = Vec::new();
        for split in Split::ALL {
            let path = self.image_set(split);
            lists.push(if path.is_file() {
                read_image_set(&path)?
            } else {
                Vec::new()
            });
        }
        let split_of = |frame: FrameId| lists.iter().position(|l| l.binary_search(&frame).is_ok());
        let mut clips = BTreeMap::new();
        let mut names: [Vec<String>; 3] = Default::default();
        let mut start = 0;
        for i in 1..=frames.len() {
            let run_ends =
                i == frames.len() || frames[i] != frames[i - 1] + 1 || split_of(frames[i]) != split_of(frames[start]);
            if run_ends {
                let range = ClipRange {
                    first: frames[start],
                    last: frames[i - 1],
                };
                let name = format!("tj4d_{:06}", range.first);
                if let Some(split) = split_of(range.first) {
                    names[split].push(name.clone());
                }
                clips.insert(name, range);
                start = i;
            }
        }
        let [train, val, test] = names;
        ClipSet::new(clips, train, val, test).map_err(|m| VodError::format(&self.root.join("ImageSets"), m))
    }
}

/// One TJ4DRadSet radar return, in the radar frame (x forward, y left, z up).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Tj4dPoint {
    pub x: f32,
    pub y: f32,
    pub z: f32,
    /// Radial velocity relative to the sensor, m/s (not ego-compensated).
    pub v_r: f32,
    /// Distance to the radar centre, m.
    pub range: f32,
    /// Signal-to-noise ratio, dB (not an RCS).
    pub power: f32,
    /// Horizontal angle of the detection.
    pub alpha: f32,
    /// Vertical angle of the detection.
    pub beta: f32,
}

impl Tj4dPoint {
    /// The return as cmflow's radar point: Power in RCS's place, no compensated velocity (NaN).
    pub fn radar_point(&self) -> RadarPoint {
        RadarPoint {
            x: self.x,
            y: self.y,
            z: self.z,
            rcs: self.power,
            v_r: self.v_r,
            v_r_compensated: f32::NAN,
            time: 0.0,
        }
    }
}

impl Tj4dPoint {
    /// A VoD-style return in TJ4DRadSet's columns: RCS in Power's place, the range and the
    /// horizontal (atan2(y, x)) and vertical (atan2(z, √(x² + y²))) angles from the position.
    pub fn from_radar_point(p: &RadarPoint) -> Self {
        let horizontal = (p.x * p.x + p.y * p.y).sqrt();
        Self {
            x: p.x,
            y: p.y,
            z: p.z,
            v_r: p.v_r,
            range: (horizontal * horizontal + p.z * p.z).sqrt(),
            power: p.rcs,
            alpha: p.y.atan2(p.x),
            beta: p.z.atan2(horizontal),
        }
    }
}

/// Writes an `ImageSets/*.txt` list, six digits a line.
pub fn write_image_set(path: &Path, frames: &[FrameId]) -> Result<()> {
    let text: String = frames.iter().map(|f| format!("{f:06}\n")).collect();
    crate::write_atomic(path, text.as_bytes())
}

/// Reads a TJ4DRadSet radar scan (N × 8 float32); points with a non-finite value are dropped
/// and counted (one warning per file), as in VoD's reader.
pub fn read_tj4d_radar(path: &Path) -> Result<ScanRead<Tj4dPoint>> {
    let (raw, dropped) = read_records::<8>(path)?;
    let points = raw
        .into_iter()
        .map(|[x, y, z, v_r, range, power, alpha, beta]| Tj4dPoint {
            x,
            y,
            z,
            v_r,
            range,
            power,
            alpha,
            beta,
        })
        .collect();
    Ok(ScanRead {
        points,
        dropped_non_finite: dropped,
    })
}

/// Writes a TJ4DRadSet radar scan.
pub fn write_tj4d_radar(path: &Path, points: &[Tj4dPoint]) -> Result<()> {
    write_records(
        path,
        points
            .iter()
            .map(|p| [p.x, p.y, p.z, p.v_r, p.range, p.power, p.alpha, p.beta]),
    )
}

/// Reads an `ImageSets/*.txt` list: one frame id per line (blank lines skipped), returned
/// sorted. A line that is not an id of at most six digits is an error naming it.
pub fn read_image_set(path: &Path) -> Result<Vec<FrameId>> {
    let text = read_text(path)?;
    let mut frames = Vec::new();
    for (i, line) in text.lines().enumerate() {
        let line = line.trim();
        if line.is_empty() {
            continue;
        }
        let frame = line
            .parse::<FrameId>()
            .ok()
            .filter(|&f| f <= TJ4D_MAX_FRAME_ID && line.len() <= 6)
            .ok_or_else(|| VodError::line(path, i + 1, format!("{line:?} is not a frame id of at most six digits")))?;
        frames.push(frame);
    }
    frames.sort_unstable();
    Ok(frames)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn point(x: f32) -> Tj4dPoint {
        Tj4dPoint {
            x,
            y: -1.0,
            z: 0.5,
            v_r: -3.25,
            range: 10.0,
            power: 14.0,
            alpha: 0.1,
            beta: -0.02,
        }
    }

    #[test]
    fn scans_read_back_each_field_and_map_power_into_rcs() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("070070.bin");
        write_tj4d_radar(&path, &[point(10.0), point(20.0)]).unwrap();
        let scan = read_tj4d_radar(&path).unwrap();
        assert_eq!(scan.points, [point(10.0), point(20.0)]);
        let p = scan.points[0].radar_point();
        assert_eq!(
            (p.x, p.y, p.z, p.rcs, p.v_r, p.time),
            (10.0, -1.0, 0.5, 14.0, -3.25, 0.0)
        );
        assert!(p.v_r_compensated.is_nan());
        // Seven floats are one VoD record, not a TJ4D one.
        std::fs::write(&path, [0u8; 28]).unwrap();
        let err = read_tj4d_radar(&path).unwrap_err().to_string();
        assert!(err.contains("070070.bin") && err.contains("32-byte"), "{err}");
    }

    #[test]
    fn clips_are_runs_of_consecutive_scans_in_the_split_of_their_first_frame() {
        let dir = tempfile::tempdir().unwrap();
        let layout = Tj4dLayout::new(dir.path());
        let velodyne = dir.path().join("training/velodyne");
        std::fs::create_dir_all(&velodyne).unwrap();
        for frame in [70070, 70071, 70072, 70073, 70110, 70111, 80000] {
            write_tj4d_radar(&layout.radar_scan(frame), &[point(5.0)]).unwrap();
        }
        std::fs::write(velodyne.join("notes.txt"), "ignored").unwrap();
        std::fs::create_dir_all(dir.path().join("ImageSets")).unwrap();
        std::fs::write(layout.image_set(Split::Train), "070070\n070071\n\n070072\n").unwrap();
        std::fs::write(layout.image_set(Split::Val), "070073\n").unwrap();
        std::fs::write(layout.image_set(Split::Test), "070110\n070111\n").unwrap();
        let clips = layout.clips().unwrap();
        let range = |name: &str| clips.clip(name);
        let names = |split| -> Vec<String> { clips.clips_of(split).into_iter().map(|(n, _)| n).collect() };
        assert_eq!(
            range("tj4d_070070"),
            Some(ClipRange {
                first: 70070,
                last: 70072
            })
        );
        assert_eq!(
            range("tj4d_070110"),
            Some(ClipRange {
                first: 70110,
                last: 70111
            })
        );
        assert_eq!(
            range("tj4d_080000"),
            Some(ClipRange {
                first: 80000,
                last: 80000
            })
        );
        assert_eq!(names(Split::Train), ["tj4d_070070"]);
        assert_eq!(names(Split::Test), ["tj4d_070110"]);
        assert_eq!(names(Split::Val), ["tj4d_070073"]);
        // cmflow's own clip list, when the log has one, names the clips instead.
        let own = ClipSet::new(
            BTreeMap::from([(
                "drive".to_string(),
                ClipRange {
                    first: 70070,
                    last: 70073,
                },
            )]),
            vec![],
            vec![],
            vec!["drive".into()],
        )
        .unwrap();
        own.write(&dir.path().join(crate::LOG_SPLIT_FILE)).unwrap();
        assert_eq!(layout.clips().unwrap(), own);
        assert!(layout.radar_scan(70070).ends_with("training/velodyne/070070.bin"));
    }

    #[test]
    fn bad_image_sets_and_empty_logs_are_named() {
        let dir = tempfile::tempdir().unwrap();
        let list = dir.path().join("train.txt");
        for bad in ["07007x\n", "1234567\n", "-5\n"] {
            std::fs::write(&list, format!("070070\n{bad}")).unwrap();
            let err = read_image_set(&list).unwrap_err().to_string();
            assert!(err.contains("train.txt:2"), "{bad}: {err}");
        }
        std::fs::create_dir_all(dir.path().join("training/velodyne")).unwrap();
        let err = Tj4dLayout::new(dir.path()).clips().unwrap_err().to_string();
        assert!(err.contains("no radar scans"), "{err}");
        assert!(
            Tj4dLayout::new(dir.path().join("none"))
                .clips()
                .unwrap_err()
                .is_missing()
        );
    }
}
