//! 3D multi-object tracking of the AB3DMOT class, and a classical LiDAR object detector,
//! for CMFlow's LiDAR supervision (SPEC §1.4, §1.6, §7.7).
//!
//! Everything works in KITTI camera coordinates (x right, y down, z forward; location =
//! bottom centre of the box; `rotation_y` about the camera's y axis), like AB3DMOT.
//!
//! - [`Tracker`]: constant-velocity Kalman filter per track; one set of tracks per class,
//!   each with its class's [`ClassTrackerConfig`] from [`TrackerConfig`] (AB3DMOT's KITTI
//!   settings by default): Hungarian or greedy matching on 3D IoU, GIoU or centre distance,
//!   birth after `min_hits`, death after `max_age`; orientation flip handling and optional
//!   ego-motion compensation.
//! - Readers for per-frame KITTI detections and AB3DMOT sequence detections
//!   ([`read_kitti_detection_file`], [`read_kitti_detection_dir`], [`read_ab3dmot_detections`]).
//! - Writers for KITTI-tracking sequence files and per-frame `label_track_pre` files.
//! - [`detect`]: ground removal, Euclidean clustering, L-shape box fitting, a size-based class
//!   guess and a score, for when no detections are given.

mod affinity;
mod association;
mod config;
mod detection;
mod detection_io;
pub mod detector;
mod error;
mod iou;
mod kalman;
mod tracker;
mod tracks_io;

pub use affinity::{AssociationMetric, box_centre, centre_distance_3d};
pub use association::{Assignment, Matching, associate, associate_greedy};
pub use config::{ClassTrackerConfig, TrackerConfig};
pub use detection::{Detection, TrackedBox, transform_camera_box, wrap_angle};
pub use detection_io::{
    DetectionSet, DropCounts, ReadOptions, ab3dmot_class, read_ab3dmot_detections, read_kitti_detection_dir,
    read_kitti_detection_file,
};
pub use detector::{DetectorConfig, LidarObject, detect, detect_lidar};
pub use error::{Result, TrackerError};
pub use iou::{bev_corners, convex_hull_area, convex_intersection_area, giou_3d, iou_3d};
pub use kalman::{ConstantVelocityKalman, KalmanConfig, Measurement, State};
pub use tracker::{Tracker, align_yaw, track_sequence};
pub use tracks_io::{
    ImageSize, VOD_IMAGE_SIZE, alpha_of, project_box_2d, read_kitti_tracking, tracked_to_label, write_kitti_tracking,
    write_label_track_pre,
};

/// Synthetic scenes for tests and benchmarks.
#[doc(hidden)]
pub mod synthetic;
