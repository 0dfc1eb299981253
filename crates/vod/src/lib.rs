//! Reading and writing the View-of-Delft (VoD) on-disk layout (SPEC §7): radar and LiDAR
//! `.bin` scans, KITTI-style calib files, pose JSON, KITTI labels with track ids, camera
//! images, CMFlow's clip list and split, and Middlebury `.flo` optical flow.
//!
//! Every reader names the file (and line) it failed on; every writer writes atomically.

mod calib;
mod clips;
mod error;
mod flo;
mod fsutil;
mod image_io;
mod labels;
mod layout;
mod point_file;
mod pointcloud;
mod pose;
pub mod rig;
mod timestamps;
pub mod tj4d;

pub use calib::{read_calib, write_calib};
pub use clips::{ClipRange, ClipSet, LOG_SPLIT_FILE, Split, builtin_cmflow_clips, clips_of_log};
pub use error::VodError;
pub use flo::{FlowField, read_flo, write_flo};
pub use fsutil::{remove_stale_temporaries, temp_path_beside, write_atomic};
pub use image_io::{image_size, write_jpeg, write_png};
pub use labels::{LabelColumns, ObjectClass, ObjectLabel, parse_label_line, read_labels, write_labels};
pub use layout::{FrameId, MAX_FRAME_ID, VodLayout, frame_name};
pub use point_file::{PointColumn, PointColumns, read_point_file};
pub use pointcloud::{
    LidarPoint, RadarPoint, ScanRead, read_lidar_bin, read_radar_bin, write_lidar_bin, write_radar_bin,
};
pub use pose::{ClipPoses, FramePoses, read_clip_poses, read_pose, write_pose};
pub use timestamps::{read_timestamps, write_timestamps};

/// Result type of this crate.
pub type Result<T> = std::result::Result<T, VodError>;

/// Helpers for tests across the workspace.
#[doc(hidden)]
pub mod testing {
    use std::io::Write;
    use std::path::{Path, PathBuf};

    /// A NumPy `.npy` file (format 1.0, C order) of `shape` with `descr` (`<f4`, `>f8`…) over
    /// the raw `data`, as numpy writes it: for the point-file tests and the fuzz seeds.
    pub fn npy_bytes(descr: &str, shape: (usize, usize), data: &[u8]) -> Vec<u8> {
        let mut header = format!(
            "{{'descr': '{descr}', 'fortran_order': False, 'shape': ({}, {}), }}",
            shape.0, shape.1
        );
        while !(10 + header.len() + 1).is_multiple_of(64) {
            header.push(' ');
        }
        header.push('\n');
        let mut out = b"\x93NUMPY\x01\x00".to_vec();
        out.extend_from_slice(&(header.len() as u16).to_le_bytes());
        out.extend_from_slice(header.as_bytes());
        out.extend_from_slice(data);
        out
    }

    /// Set (to anything but `0` or empty) to make a missing shared data folder fail the
    /// real-data tests instead of skipping them; `.ci/run` sets it, since CI has the folder.
    pub const REQUIRE_SHARED_VAR: &str = "CMFLOW_REQUIRE_SHARED";

    /// Where the shared data folder should be: `$CMFLOW_SHARED`, else `shared` beside the
    /// workspace root.
    pub fn shared_location() -> PathBuf {
        match std::env::var_os("CMFLOW_SHARED") {
            Some(dir) => PathBuf::from(dir),
            None => {
                let manifest = Path::new(env!("CARGO_MANIFEST_DIR"));
                // crates/vod → the workspace root → the folder that holds it.
                let beside_root = manifest.ancestors().nth(3).unwrap_or(manifest);
                beside_root.join("shared")
            }
        }
    }

    /// The shared data folder when it exists (it holds `data/`), with no side effects.
    pub fn find_shared_dir() -> Option<PathBuf> {
        let dir = shared_location();
        dir.join("data").is_dir().then_some(dir)
    }

    /// The shared data folder for a test on real data. A user's clone has none beside it: then
    /// the test is skipped with one line on the terminal (written past the test harness's
    /// output capture) saying how to run it. Under `CMFLOW_REQUIRE_SHARED=1` a missing folder
    /// fails the test instead.
    pub fn shared_dir() -> Option<PathBuf> {
        if let Some(dir) = find_shared_dir() {
            return Some(dir);
        }
        let expected = shared_location();
        let required = std::env::var(REQUIRE_SHARED_VAR).is_ok_and(|v| !v.is_empty() && v != "0");
        assert!(
            !required,
            "shared data not found at {} and {REQUIRE_SHARED_VAR} is set (set CMFLOW_SHARED to the folder holding data/)",
            expected.display()
        );
        let test = std::thread::current().name().unwrap_or("a real-data test").to_owned();
        // Straight to the stream: the harness captures `eprintln!`, and a skip must be seen.
        let _ = writeln!(
            std::io::stderr(),
            "skipped {test}: real VoD data not found at {} (set CMFLOW_SHARED=/path/to/shared to run it)",
            expected.display()
        );
        None
    }

    /// The shared data folder, or return from the calling test after the skip line of
    /// [`shared_dir`].
    #[macro_export]
    macro_rules! shared_or_skip {
        () => {
            match $crate::testing::shared_dir() {
                Some(dir) => dir,
                None => return,
            }
        };
    }
}
