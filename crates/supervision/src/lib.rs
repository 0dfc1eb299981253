//! Per-point labels for radar frame pairs.
//!
//! Now: the box flow of SPEC §1.4 (points inside a tracked box follow the box's rigid motion)
//! and the ground-truth flow and motion mask of §1.5 built on it. The same box flow turns
//! LiDAR tracks into the train split's foreground pseudo labels; the odometer, the LiDAR
//! detector/tracker and the camera optical flow come with the cross-modal supervision work.

mod box_flow;
mod compat;
mod ground_truth;

pub use box_flow::{BoxFlow, BoxFlowStats, FrameBoxes, box_flow};
pub use compat::Compat;
pub use ground_truth::{GroundTruth, ground_truth, rigid_flow};
