//! The camera cue (SPEC §1.7, §3.5): for each frame-1 radar point, its pixel `m_i` (projection
//! with the radar calibration), the optical flow `w_i` there, and whether both are valid.

use std::path::{Path, PathBuf};

use cmflow_geometry::{Calibration, Vec3};
use cmflow_optflow::{FlowParams, FlowSampling, estimate_flow, load_gray, read_flow_any};
use cmflow_vod::{FlowField, FrameId, VodLayout, frame_name};

use crate::Compat;

/// Where a pair's optical flow comes from.
#[derive(Clone, Debug)]
pub enum FlowSource {
    /// Estimate it from the two camera images with cmflow's built-in estimator.
    Estimate(FlowParams),
    /// Read precomputed flow (e.g. RAFT output made elsewhere): `DIR/<frame1>.flo` or
    /// `DIR/<frame1>.png` (KITTI 16-bit), frame 1 → frame 2.
    Precomputed(PathBuf),
}

/// The camera cue of one pair, per frame-1 point.
#[derive(Clone, Debug, PartialEq)]
pub struct CameraCue {
    /// `[N, 2]` pixel of each point: the exact projection (0-based, pixel centres at integers)
    /// with `compat = fixed`; the official code's rounded 1-based pixel with `official`.
    pub pixel: Vec<[f32; 2]>,
    /// `[N, 2]` flow at the pixel, `(du, dv)` (`official`: the swapped `(dv, du)` the official
    /// code stores); 0 where invalid.
    pub flow: Vec<[f32; 2]>,
    /// `[N]` true where the point projects into the image and the flow there is finite.
    pub valid: Vec<bool>,
}

/// Why a pair's optical flow is unavailable or unusable.
#[derive(Debug, thiserror::Error)]
pub enum CameraError {
    /// The cue is absent for this pair (a missing image or flow file): logged, not fatal.
    #[error("{path}: missing; the camera cue is absent for this pair")]
    Absent { path: PathBuf },
    /// A file that exists but cannot be used: fatal.
    #[error(transparent)]
    Flow(#[from] cmflow_optflow::FlowError),
}

/// The optical flow from `frame1`'s image to `frame2`'s.
pub fn pair_flow(
    layout: &VodLayout,
    frame1: FrameId,
    frame2: FrameId,
    source: &FlowSource,
) -> Result<FlowField, CameraError> {
    match source {
        FlowSource::Precomputed(dir) => {
            let stem = frame_name(frame1);
            let path = [dir.join(format!("{stem}.flo")), dir.join(format!("{stem}.png"))]
                .into_iter()
                .find(|p| p.is_file())
                .ok_or_else(|| CameraError::Absent {
                    path: dir.join(format!("{stem}.flo")),
                })?;
            Ok(read_flow_any(&path)?.flow)
        }
        FlowSource::Estimate(params) => {
            let (a, b) = (layout.image(frame1), layout.image(frame2));
            for p in [&a, &b] {
                if !p.is_file() {
                    return Err(CameraError::Absent { path: p.clone() });
                }
            }
            Ok(estimate_flow(&load_gray(&a)?, &load_gray(&b)?, params)?)
        }
    }
}

/// Projects every point and reads the flow at its pixel, as `compat` says (SPEC §9 item 1).
pub fn camera_cue(points: &[Vec3], calib: &Calibration, flow: &FlowField, compat: Compat) -> CameraCue {
    let sampling = match compat {
        Compat::Fixed => FlowSampling::Bilinear,
        Compat::Official => FlowSampling::Official,
    };
    let mut cue = CameraCue {
        pixel: Vec::with_capacity(points.len()),
        flow: Vec::with_capacity(points.len()),
        valid: Vec::with_capacity(points.len()),
    };
    for p in points {
        let (pixel, sampled) = match calib.project(p) {
            Some(px) => {
                let stored = match compat {
                    Compat::Fixed => [px.u as f32, px.v as f32],
                    Compat::Official => {
                        let (u, v) = px.rounded();
                        [u as f32, v as f32]
                    }
                };
                (stored, sampling.sample(flow, px.u, px.v))
            }
            None => ([0.0, 0.0], None),
        };
        cue.pixel.push(pixel);
        cue.flow.push(sampled.map_or([0.0, 0.0], |(a, b)| [a, b]));
        cue.valid.push(sampled.is_some());
    }
    cue
}

/// Where a flow file for a pair would be read from (for messages).
pub fn flow_file_hint(dir: &Path, frame1: FrameId) -> PathBuf {
    dir.join(format!("{}.flo", frame_name(frame1)))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn calib() -> Calibration {
        // Camera looking along the sensor's x axis; 100 px focal length, 64 × 48 image.
        Calibration::forward_pinhole(100.0, 32.0, 24.0)
    }

    /// A flow field whose value encodes the pixel: du = x, dv = 100 + y.
    fn coded_flow() -> FlowField {
        let (w, h) = (64u32, 48u32);
        let mut data = Vec::new();
        for y in 0..h {
            for x in 0..w {
                data.push(x as f32);
                data.push(100.0 + y as f32);
            }
        }
        FlowField {
            width: w,
            height: h,
            data,
        }
    }

    #[test]
    fn fixed_and_official_sampling() {
        // Sensor point (10, −0.5, 0.25) → pixel (32 + 5, 24 − 2.5) = (37, 21.5).
        let points = [
            Vec3::new(10.0, -0.5, 0.25),
            Vec3::new(-10.0, 0.0, 0.0),
            Vec3::new(1.0, -5.0, 0.0),
        ];
        let fixed = camera_cue(&points, &calib(), &coded_flow(), Compat::Fixed);
        assert_eq!(fixed.pixel[0], [37.0, 21.5]);
        assert_eq!(fixed.flow[0], [37.0, 121.5]);
        assert_eq!(
            fixed.valid,
            [true, false, false],
            "behind the camera; outside the image"
        );
        let official = camera_cue(&points, &calib(), &coded_flow(), Compat::Official);
        // Rounded (half to even) to (37, 22), read at [22 − 1, 37 − 1], channels swapped.
        assert_eq!(official.pixel[0], [37.0, 22.0]);
        assert_eq!(official.flow[0], [121.0, 36.0]);
    }
}
