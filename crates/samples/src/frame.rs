//! Loading one radar frame with everything a sample needs from it.

use cmflow_geometry::{Calibration, Mat3, Transform3, Vec3};
use cmflow_vod::{
    FrameId, ObjectLabel, RadarPoint, VodError, VodLayout, image_size, read_calib, read_labels,
    read_radar_bin,
};

use crate::PrepareConfig;

/// One radar frame, filtered, with its pose and (for labelled splits) boxes.
#[derive(Clone, Debug)]
pub struct RadarFrame {
    pub frame: FrameId,
    /// `x y z RCS v_r` after the FoV and height filter.
    pub points: Vec<[f32; 5]>,
    /// Points in the file before filtering (non-finite ones excluded).
    pub raw_points: usize,
    pub dropped_non_finite: usize,
    /// Pose of this frame's radar in the odom frame.
    pub odom_from_radar: Transform3,
    /// True when the pose file was missing or short and a neighbour's pose was used.
    pub pose_filled: bool,
    /// Boxes (val/test ground truth, or train tracks) with their conversion into radar coordinates.
    pub boxes: Option<LabelledBoxes>,
    /// Capture time (s) when the log has timestamps.
    pub time: Option<f64>,
}

/// A frame's labels and the transforms that place them in radar coordinates.
#[derive(Clone, Debug)]
pub struct LabelledBoxes {
    pub labels: Vec<ObjectLabel>,
    pub radar_from_camera: Transform3,
    pub radar_from_lidar_rotation: Mat3,
}

/// Keeps the points that project inside the image (rounded pixel, SPEC §1.2) and lie within
/// the height band; returns `x y z RCS v_r`.
pub fn filter_radar_points(
    points: &[RadarPoint],
    calib: &Calibration,
    (width, height): (u32, u32),
    z_range: (f64, f64),
) -> Vec<[f32; 5]> {
    points
        .iter()
        .filter(|p| {
            let z = f64::from(p.z);
            let pos = Vec3::new(f64::from(p.x), f64::from(p.y), z);
            z >= z_range.0
                && z <= z_range.1
                && calib
                    .project(&pos)
                    .is_some_and(|px| px.in_image_rounded(width, height))
        })
        .map(|p| [p.x, p.y, p.z, p.rcs, p.v_r])
        .collect()
}

/// What `load_frame` needs besides the layout.
pub struct FrameRequest<'a> {
    pub frame: FrameId,
    pub odom_from_camera: Transform3,
    pub pose_filled: bool,
    /// Where this frame's label file is, when boxes are wanted.
    pub label_path: Option<std::path::PathBuf>,
    /// A missing label file is an error (val/test) or means "no objects" (train tracks).
    pub labels_required: bool,
    pub time: Option<f64>,
    pub config: &'a PrepareConfig,
}

/// Reads and filters one frame.
pub fn load_frame(layout: &VodLayout, req: &FrameRequest) -> Result<RadarFrame, VodError> {
    let radar_calib = read_calib(&layout.radar_calib(req.frame))?;
    let scan = read_radar_bin(&layout.radar_scan(req.frame))?;
    let size = read_image_size(layout, req.frame, req.config)?;
    let points = filter_radar_points(
        &scan.points,
        &radar_calib,
        size,
        (req.config.z_min, req.config.z_max),
    );
    let odom_from_radar = req.odom_from_camera * radar_calib.camera_from_sensor;
    let boxes = match &req.label_path {
        None => None,
        Some(path) => Some(load_boxes(layout, req, path, &radar_calib)?),
    };
    Ok(RadarFrame {
        frame: req.frame,
        points,
        raw_points: scan.points.len(),
        dropped_non_finite: scan.dropped_non_finite,
        odom_from_radar,
        pose_filled: req.pose_filled,
        boxes,
        time: req.time,
    })
}

fn read_image_size(
    layout: &VodLayout,
    frame: FrameId,
    config: &PrepareConfig,
) -> Result<(u32, u32), VodError> {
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

fn load_boxes(
    layout: &VodLayout,
    req: &FrameRequest,
    path: &std::path::Path,
    radar_calib: &Calibration,
) -> Result<LabelledBoxes, VodError> {
    let labels = match read_labels(path) {
        Ok(labels) => labels,
        Err(e) if e.is_missing() && !req.labels_required => Vec::new(),
        Err(e) if e.is_missing() => {
            return Err(VodError::Format {
                path: path.to_owned(),
                message: "label file is missing for a labelled (val/test) split; \
                          set label_dir in the prepare config if the labels with track ids live elsewhere"
                    .into(),
            });
        }
        Err(e) => return Err(e),
    };
    let lidar_calib = read_calib(&layout.lidar_calib(req.frame))?;
    let radar_from_camera = radar_calib.sensor_from_rect();
    let radar_from_lidar =
        radar_calib.camera_from_sensor.inverse() * lidar_calib.camera_from_sensor;
    Ok(LabelledBoxes {
        labels,
        radar_from_camera,
        radar_from_lidar_rotation: radar_from_lidar.rotation(),
    })
}
