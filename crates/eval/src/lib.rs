//! Evaluation of 4D-radar scene flow (SPEC §5): per-frame scene-flow, motion-segmentation and
//! ego-motion metrics, their frame averages, long-term odometry, the non-learned baselines
//! (ICP, Graph Prior, the Doppler ego motion and the ego-motion oracle) and Markdown/CSV/JSON reports.
//!
//! Conventions: a transform is the frame-1 → frame-2 radar transform, row-major 4×4 (as
//! `Sample::radar2_from_radar1`); masks use 1 / `true` = static; metrics are computed in
//! `f64`. Undefined metrics are `None`, never NaN. This crate has no dependency on the network
//! code, so any method's output can be scored with it.

pub mod baseline;
pub mod bucketed;
pub mod demo_report;
pub mod doppler;
pub mod doppler_agreement;
pub mod ego;
mod error;
pub mod flow;
pub mod frame;
pub mod graph_prior;
pub mod odometry;
pub mod prediction;
pub mod report;
pub mod resolution;
pub mod segmentation;
pub mod stats;
pub mod summary;
pub mod trajectory;

pub use baseline::{IcpConfig, IcpResult, ego_oracle, icp, icp_baseline};
pub use bucketed::{BucketSums, BucketedEpe, ClassBucketedEpe, FlowClass, bucketed_table};
pub use demo_report::{DemoReport, DemoResults, MethodResult, render_demo_report};
pub use doppler::{
    DopplerEgoConfig, DopplerRotation, YawCalibration, calibrate_yaw_rate, calibrate_yaw_rate_on_store,
    doppler_baseline, doppler_ego_sequence, doppler_prediction, sample_doppler_ego, with_doppler_ego,
};
pub use doppler_agreement::{DopplerAgreement, agreement_threshold_mps, doppler_agreement};
pub use ego::{EgoErrors, ego_errors, ego_errors_f32};
pub use error::EvalError;
pub use flow::{FlowMetrics, PointErrors, ThreeWayEpe, flow_metrics, three_way_epe};
pub use frame::{FrameInput, FrameMetrics, Prediction, evaluate_frame, evaluate_sample, sample_points};
pub use graph_prior::{GraphPriorConfig, GraphPriorResult, graph_prior, graph_prior_baseline};
pub use odometry::{DriftMethod, TrajectoryMetrics, chain, compare_trajectories, write_trajectory_csv};
pub use prediction::rigid_flow_f32;
pub use report::{markdown_table, parse_markdown_table, write_json, write_per_frame_csv};
pub use resolution::{LIDAR_RES, RADAR_RES, Resolution, cartesian_resolution, resolution_ratio};
pub use segmentation::{Confusion, SegMetrics, seg_metrics};
pub use stats::{
    SeedStats, Verdict, paired_difference, seeds_for_half_width, t_quantile_975, verdict, verdict_with_margin,
};
pub use summary::{Summary, SummaryCounts};
pub use trajectory::{ClipTrajectory, clip_trajectories, trajectory_table};
