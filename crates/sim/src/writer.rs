//! Writing one simulated frame into the VoD layout (or TJ4DRadSet's) and `sim_gt/`, every
//! file atomically.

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

/// The layout `simulate` writes.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum OutputLayout {
    /// View-of-Delft: radar, LiDAR, camera, poses, labels with track ids, timestamps.
    #[default]
    Vod,
    /// TJ4DRadSet (`cmflow_vod::tj4d`): the radar in its 8 columns (RCS in Power's place),
    /// radar calibration, PNG images, KITTI object labels without track ids and `ImageSets/`;
    /// no LiDAR, poses or timestamps, as in its public sample. `sim_gt/` as for VoD.
    Tj4d,
}

pub fn write_tj4d_frame(out: &Path, data: &FrameData, rig: &Rig) -> Result<(), SimError> {
    let layout = cmflow_vod::tj4d::Tj4dLayout::new(out);
    let f = data.frame;
    let points: Vec<_> = data
        .radar
        .iter()
        .map(cmflow_vod::tj4d::Tj4dPoint::from_radar_point)
        .collect();
    cmflow_vod::tj4d::write_tj4d_radar(&layout.radar_scan(f), &points)?;
    write_calib(&layout.calib(f), &rig.radar_calib)?;
    if let Some(image) = &data.image {
        cmflow_vod::write_png(&layout.image(f), image.width, image.height, &image.rgb)?;
    }
    write_labels(&layout.labels(f), &data.labels, LabelColumns::KittiObject)?;
    write_frame_gt(out, &data.meta, &data.radar_gt)?;
    Ok(())
}
