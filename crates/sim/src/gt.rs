//! The exact ground truth written beside the VoD layout, in `<out>/sim_gt/` (the VoD
//! readers never look there):
//!
//! - `sim_gt/radar/<id>.bin`: one 20-byte little-endian record per point of
//!   `radar/training/velodyne/<id>.bin`, same order: `flow_x, flow_y, flow_z` (f32, metres),
//!   `object_id` (i32, the track id of the labels, −1 for the static world, ghosts and
//!   clutter), `flags` (u32: bit 0 moving, bit 1 ghost (multipath or clutter), bit 2 clutter,
//!   bit 3 Doppler outlier (a real surface, but its radial velocity is corrupted), bit 4
//!   micro-Doppler (a wheel, pedal or limb return whose radial velocity is not the body's)).
//!   The flow of a bit-3 or bit-4 point is still the exact motion of its surface point with
//!   the body (what scene flow means for it); only its measured Doppler is off.
//!   The flow is such that `p + flow` is where the point is at the next frame, in the next
//!   frame's radar coordinates (a static point's flow is `T·p − p`, `T = radar2_from_radar1`).
//!   numpy: `np.fromfile(f, dtype=[("flow", "<f4", 3), ("object_id", "<i4"), ("flags", "<u4")])`.
//! - `sim_gt/frames/<id>.json`: the frame's clip, time, next frame, true `odom_from_camera`,
//!   true `radar2_from_radar1`, and the true objects (see [`FrameMeta`]).
//! - `sim_gt/flow/<id>.flo`: dense optical flow from image `<id>` to the next image of the
//!   clip (Middlebury `.flo`, `(du, dv)` in pixels of the written image; 1e10 = unknown).
//!
//! For the last frame of a clip the "next frame" is the simulated instant one period later,
//! which is not written as a frame (`next_frame` is null there).

use std::path::{Path, PathBuf};

use cmflow_geometry::Transform3;
use cmflow_vod::{FrameId, frame_name, write_atomic};
use serde::{Deserialize, Serialize};

use crate::SimError;

/// Ground truth of one radar point.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PointGt {
    pub flow: [f32; 3],
    pub object_id: i32,
    /// True object motion beyond 0.05 m per frame: `‖f − f_rigid‖ > 0.05`.
    pub moving: bool,
    /// Not a return of a real surface at its position (multipath ghost or clutter).
    pub ghost: bool,
    /// The ghost is clutter (a false alarm) rather than a multipath image.
    pub clutter: bool,
    /// A real return whose radial velocity is corrupted (heavy-tailed Doppler error).
    pub doppler_outlier: bool,
    /// A return of a wheel, pedal or limb: its Doppler carries the part's own motion.
    pub micro_doppler: bool,
}

const RECORD: usize = 20;

/// A true object at a frame.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ObjectGt {
    pub track_id: i64,
    pub class: String,
    /// Box size `[l, w, h]` of the annotation (the body plus the label margin), metres.
    pub size: [f64; 3],
    /// Box centre in the radar frame.
    pub centre_radar: [f64; 3],
    /// Heading about the LiDAR's z axis (`yaw_lidar`; `rotation_y = −yaw_lidar − π/2`).
    pub yaw_lidar: f64,
    /// World (odom) velocity of the box centre, m/s.
    pub velocity_odom: [f64; 3],
    /// Whether the object is annotated in this frame's label file.
    pub labelled: bool,
}

/// Per-frame metadata of the ground truth.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct FrameMeta {
    pub frame: FrameId,
    pub clip: String,
    /// Seconds, as in `timestamps.txt`.
    pub time_s: f64,
    /// The next frame of the clip, `None` for the clip's last frame.
    pub next_frame: Option<FrameId>,
    /// Time of the next instant (next frame or the virtual one after the clip), seconds.
    pub next_time_s: f64,
    pub num_points: usize,
    /// True `odom_from_camera`, 16 numbers row-major (the pose file holds the noisy one).
    pub odom_from_camera_true: Vec<f64>,
    /// True `radar2_from_radar1` to the next instant, 16 numbers row-major.
    pub radar2_from_radar1: Vec<f64>,
    /// True ego speed, m/s.
    pub ego_speed_mps: f64,
    pub objects: Vec<ObjectGt>,
}

/// The ground truth of one frame, as read back.
#[derive(Clone, Debug, PartialEq)]
pub struct FrameGt {
    pub meta: FrameMeta,
    pub points: Vec<PointGt>,
}

/// Paths of the ground-truth files under an output root.
#[derive(Clone, Debug)]
pub struct GtLayout {
    root: PathBuf,
}

impl GtLayout {
    pub fn new(out: &Path) -> Self {
        Self {
            root: out.join("sim_gt"),
        }
    }
    pub fn radar(&self, frame: FrameId) -> PathBuf {
        self.root.join("radar").join(format!("{}.bin", frame_name(frame)))
    }
    pub fn meta(&self, frame: FrameId) -> PathBuf {
        self.root.join("frames").join(format!("{}.json", frame_name(frame)))
    }
    pub fn optical_flow(&self, frame: FrameId) -> PathBuf {
        self.root.join("flow").join(format!("{}.flo", frame_name(frame)))
    }
    pub fn root(&self) -> &Path {
        &self.root
    }
}

/// Encodes the per-point records.
pub fn encode_points(points: &[PointGt]) -> Vec<u8> {
    let mut bytes = Vec::with_capacity(points.len() * RECORD);
    for p in points {
        for v in p.flow {
            bytes.extend_from_slice(&v.to_le_bytes());
        }
        bytes.extend_from_slice(&p.object_id.to_le_bytes());
        let flags = u32::from(p.moving)
            | (u32::from(p.ghost) << 1)
            | (u32::from(p.clutter) << 2)
            | (u32::from(p.doppler_outlier) << 3)
            | (u32::from(p.micro_doppler) << 4);
        bytes.extend_from_slice(&flags.to_le_bytes());
    }
    bytes
}

fn decode_points(path: &Path, bytes: &[u8]) -> Result<Vec<PointGt>, SimError> {
    if !bytes.len().is_multiple_of(RECORD) {
        return Err(SimError::GtFormat {
            path: path.to_owned(),
            message: format!("{} bytes is not a multiple of the {RECORD}-byte record", bytes.len()),
        });
    }
    let word = |c: &[u8], i: usize| [c[i], c[i + 1], c[i + 2], c[i + 3]];
    Ok(bytes
        .chunks_exact(RECORD)
        .map(|c| {
            let flags = u32::from_le_bytes(word(c, 16));
            PointGt {
                flow: [0, 4, 8].map(|i| f32::from_le_bytes(word(c, i))),
                object_id: i32::from_le_bytes(word(c, 12)),
                moving: flags & 1 != 0,
                ghost: flags & 2 != 0,
                clutter: flags & 4 != 0,
                doppler_outlier: flags & 8 != 0,
                micro_doppler: flags & 16 != 0,
            }
        })
        .collect())
}

/// Writes one frame's ground truth (points and metadata), atomically.
pub fn write_frame_gt(out: &Path, meta: &FrameMeta, points: &[PointGt]) -> Result<(), SimError> {
    let layout = GtLayout::new(out);
    write_atomic(&layout.radar(meta.frame), &encode_points(points))?;
    let json = serde_json::to_string_pretty(meta).map_err(|e| SimError::GtFormat {
        path: layout.meta(meta.frame),
        message: e.to_string(),
    })?;
    write_atomic(&layout.meta(meta.frame), json.as_bytes())?;
    Ok(())
}

/// Reads the ground truth of a frame from a simulator output root.
pub fn read_frame_gt(out: &Path, frame: FrameId) -> Result<FrameGt, SimError> {
    let layout = GtLayout::new(out);
    let meta_path = layout.meta(frame);
    let text = std::fs::read_to_string(&meta_path).map_err(|e| SimError::GtFormat {
        path: meta_path.clone(),
        message: e.to_string(),
    })?;
    let meta: FrameMeta = serde_json::from_str(&text).map_err(|e| SimError::GtFormat {
        path: meta_path.clone(),
        message: e.to_string(),
    })?;
    let radar_path = layout.radar(frame);
    let bytes = std::fs::read(&radar_path).map_err(|e| SimError::GtFormat {
        path: radar_path.clone(),
        message: e.to_string(),
    })?;
    let points = decode_points(&radar_path, &bytes)?;
    if points.len() != meta.num_points {
        return Err(SimError::GtFormat {
            path: radar_path,
            message: format!("{} points but the frame file says {}", points.len(), meta.num_points),
        });
    }
    Ok(FrameGt { meta, points })
}

/// The true ego transform `radar2_from_radar1` from `frame` to the next frame of its clip;
/// `None` for a clip's last frame.
pub fn read_ego_gt(out: &Path, frame: FrameId) -> Result<Option<Transform3>, SimError> {
    let gt = read_frame_gt(out, frame)?;
    if gt.meta.next_frame.is_none() {
        return Ok(None);
    }
    Transform3::from_row_major(&gt.meta.radar2_from_radar1)
        .map(Some)
        .map_err(|e| SimError::GtFormat {
            path: GtLayout::new(out).meta(frame),
            message: format!("radar2_from_radar1: {e}"),
        })
}

/// The true `odom_from_camera` of a frame.
pub fn read_true_pose(out: &Path, frame: FrameId) -> Result<Transform3, SimError> {
    let gt = read_frame_gt(out, frame)?;
    Transform3::from_row_major(&gt.meta.odom_from_camera_true).map_err(|e| SimError::GtFormat {
        path: GtLayout::new(out).meta(frame),
        message: format!("odom_from_camera_true: {e}"),
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn records_round_trip() {
        let pts = vec![
            PointGt {
                flow: [0.1, -0.2, 0.003],
                object_id: 17,
                moving: true,
                ghost: false,
                clutter: false,
                doppler_outlier: true,
                micro_doppler: false,
            },
            PointGt {
                flow: [1.0, 2.0, 3.0],
                object_id: -1,
                moving: false,
                ghost: true,
                clutter: true,
                doppler_outlier: false,
                micro_doppler: true,
            },
        ];
        let bytes = encode_points(&pts);
        assert_eq!(bytes.len(), 40);
        assert_eq!(decode_points(Path::new("x"), &bytes).unwrap(), pts);
        assert!(decode_points(Path::new("x"), &bytes[..39]).is_err());
    }
}
