//! Writing one simulated frame into the VoD layout and `sim_gt/`, every file atomically.

use std::path::Path;

use cmflow_vod::{
    FlowField, LabelColumns, VodLayout, write_calib, write_flo, write_jpeg, write_labels, write_lidar_bin, write_pose,
    write_radar_bin,
};

use crate::SimError;
use crate::config::SimConfig;
use crate::frame::FrameData;
use crate::gt::{GtLayout, write_frame_gt};
use crate::rig::Rig;

pub fn write_frame(out: &Path, data: &FrameData, rig: &Rig, cfg: &SimConfig) -> Result<(), SimError> {
    let layout = VodLayout::new(out);
    let f = data.frame;
    write_radar_bin(&layout.radar_scan(f), &data.radar)?;
    write_calib(&layout.radar_calib(f), &rig.radar_calib)?;
    write_calib(&layout.lidar_calib(f), &rig.lidar_calib)?;
    if let Some(lidar) = &data.lidar {
        write_lidar_bin(&layout.lidar_scan(f), lidar)?;
    }
    if let Some(image) = &data.image {
        write_jpeg(
            &layout.image(f),
            image.width,
            image.height,
            &image.rgb,
            cfg.camera.jpeg_quality,
        )?;
        if let Some(flow) = &image.flow {
            write_flo(
                &GtLayout::new(out).optical_flow(f),
                &FlowField {
                    width: image.width,
                    height: image.height,
                    data: flow.clone(),
                },
            )?;
        }
    }
    write_pose(&layout.pose(f), &data.poses)?;
    write_labels(&layout.label(f), &data.labels, LabelColumns::TrackingGt)?;
    write_frame_gt(out, &data.meta, &data.radar_gt)?;
    Ok(())
}
