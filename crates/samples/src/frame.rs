//! Loading one radar frame with everything a sample needs from it.

use std::path::PathBuf;

use cmflow_geometry::{Calibration, Mat3, Transform3, Vec3};
use cmflow_vod::{
    FrameId, ObjectLabel, RadarPoint, VodError, VodLayout, image_size, read_calib, read_labels, read_radar_bin,
};

use crate::PrepareConfig;

/// One radar frame, filtered, with its pose and boxes.
#[derive(Clone, Debug)]
pub struct RadarFrame {
    pub frame: FrameId,
    /// `x y z RCS v_r` after the FoV and height filter.
    pub points: Vec<[f32; 5]>,
    /// Points in the file before filtering (non-finite ones excluded).
    pub raw_points: usize,
    pub dropped_non_finite: usize,
    /// The radar calibration of this frame (projection into the camera image).
    pub calib: Calibration,
    /// Pose of this frame's radar in the odom frame.
    pub odom_from_radar: Transform3,
    /// True when the pose file was missing or short and a neighbour's pose was used.
    pub pose_filled: bool,
    /// Annotated boxes (ground truth), when the frame has them.
    pub annotations: Option<LabelledBoxes>,
    /// LiDAR object tracks (train split's pseudo labels), when the frame has them.
    pub tracks: Option<LabelledBoxes>,
    /// Capture time (s) when the log has timestamps.
    pub time: Option<f64>,
}

/// A frame's boxes and the transforms that place them in radar coordinates.
#[derive(Clone, Debug)]
pub struct LabelledBoxes {
    pub labels: Vec<ObjectLabel>,
    pub radar_from_camera: Transform3,
    pub radar_from_lidar_rotation: Mat3,
}

impl LabelledBoxes {
    /// The view that [`cmflow_supervision::box_flow`] takes.
    pub fn frame_boxes(&self) -> cmflow_supervision::FrameBoxes<'_> {
        cmflow_supervision::FrameBoxes {
            labels: &self.labels,
            radar_from_camera: self.radar_from_camera,
            radar_from_lidar_rotation: self.radar_from_lidar_rotation,
        }
    }
}

/// Keeps the points that project inside the image (rounded pixel, SPEC §1.2) and lie within
/// the height band; returns `x y z RCS v_r`.
pub fn filter_radar_points(
    points: &[RadarPoint],
    calib: &Calibration,
    size: (u32, u32),
    z_range: (f64, f64),
) -> Vec<[f32; 5]> {
    points
        .iter()
        .filter(|p| keeps_radar_point(p, calib, size, z_range))
        .map(|p| [p.x, p.y, p.z, p.rcs, p.v_r])
        .collect()
}

/// SPEC §1.2's filter for one point: inside the image (rounded pixel) and the height band.
pub fn keeps_radar_point(
    p: &RadarPoint,
    calib: &Calibration,
    (width, height): (u32, u32),
    z_range: (f64, f64),
) -> bool {
    let z = f64::from(p.z);
    let pos = Vec3::new(f64::from(p.x), f64::from(p.y), z);
    z >= z_range.0 && z <= z_range.1 && calib.project(&pos).is_some_and(|px| px.in_image_rounded(width, height))
}

/// Where a frame's annotated boxes are.
#[derive(Clone, Debug)]
pub struct AnnotationFile {
    pub path: PathBuf,
    /// A missing file is an error (val/test) or means "no annotations" (train).
    pub required: bool,
}

/// What `load_frame` needs besides the layout.
pub struct FrameRequest<'a> {
    pub frame: FrameId,
    pub odom_from_camera: Transform3,
    pub pose_filled: bool,
    pub annotations: Option<AnnotationFile>,
    /// Tracks already made for this frame (camera-frame labels).
    pub tracks: Option<Vec<ObjectLabel>>,
    pub time: Option<f64>,
    pub config: &'a PrepareConfig,
}

/// Reads and filters one frame.
pub fn load_frame(layout: &VodLayout, req: &FrameRequest) -> Result<RadarFrame, VodError> {
    let calib = read_calib(&layout.radar_calib(req.frame))?;
    let scan = read_radar_bin(&layout.radar_scan(req.frame))?;
    let size = frame_image_size(layout, req.frame, req.config)?;
    let points = filter_radar_points(&scan.points, &calib, size, (req.config.z_min, req.config.z_max));
    let odom_from_radar = req.odom_from_camera * calib.camera_from_sensor;
    let annotations = match &req.annotations {
        None => None,
        Some(file) => read_annotations(file)?
            .map(|labels| place_boxes(layout, req.frame, &calib, labels))
            .transpose()?,
    };
    let tracks = req
        .tracks
        .clone()
        .map(|labels| place_boxes(layout, req.frame, &calib, labels))
        .transpose()?;
    Ok(RadarFrame {
        frame: req.frame,
        points,
        raw_points: scan.points.len(),
        dropped_non_finite: scan.dropped_non_finite,
        calib,
        odom_from_radar,
        pose_filled: req.pose_filled,
        annotations,
        tracks,
        time: req.time,
    })
}

/// The frame's image size: from its JPEG header, else `image_size` in the config.
pub fn frame_image_size(layout: &VodLayout, frame: FrameId, config: &PrepareConfig) -> Result<(u32, u32), VodError> {
    match (image_size(&layout.image(frame)), config.image_size) {
        (Ok(size), _) => Ok(size),
        (Err(e), Some([w, h])) if e.is_missing() => Ok((w, h)),
        (Err(e), _) if e.is_missing() => Err(VodError::Format {
            path: layout.image(frame),
            message: "camera image is missing; the FoV filter needs the image size (set image_size = [W, H] in the prepare config)".into(),
        }),
        (Err(e), _) => Err(e),
    }
}

fn read_annotations(file: &AnnotationFile) -> Result<Option<Vec<ObjectLabel>>, VodError> {
    match read_labels(&file.path) {
        Ok(labels) => Ok(Some(labels)),
        Err(e) if e.is_missing() && !file.required => Ok(None),
        Err(e) if e.is_missing() => Err(VodError::Format {
            path: file.path.clone(),
            message: "label file is missing for a labelled (val/test) split; \
                      set label_dir in the prepare config if the labels with track ids live elsewhere"
                .into(),
        }),
        Err(e) => Err(e),
    }
}

/// A frame's labels with the transforms that place them in its radar coordinates.
pub(crate) fn place_boxes(
    layout: &VodLayout,
    frame: FrameId,
    radar: &Calibration,
    labels: Vec<ObjectLabel>,
) -> Result<LabelledBoxes, VodError> {
    let lidar = read_calib(&layout.lidar_calib(frame))?;
    let radar_from_lidar = radar.camera_from_sensor.inverse() * lidar.camera_from_sensor;
    Ok(LabelledBoxes {
        labels,
        radar_from_camera: radar.sensor_from_rect(),
        radar_from_lidar_rotation: radar_from_lidar.rotation(),
    })
}
