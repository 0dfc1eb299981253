//! Pictures of a simulated frame, drawn from the written files (so they show exactly what a
//! reader of the layout gets): a bird's-eye view of the radar points coloured moving /
//! static / ghost over the LiDAR points, with true-flow arrows on moving points; the camera
//! image with the radar points projected on it; and the true optical flow in the Middlebury
//! colour coding.

use std::path::{Path, PathBuf};

use cmflow_geometry::Vec3;
use cmflow_viz::{Arrow, BevPoint, BevView, ImagePoint, bev_scatter, flow_to_rgb, overlay_points, palette, write_png};
use cmflow_vod::{FrameId, VodLayout, frame_name, read_calib, read_flo, read_lidar_bin, read_radar_bin};

use crate::SimError;
use crate::gt::{GtLayout, read_frame_gt};

/// The pictures written for one frame.
#[derive(Clone, Debug, PartialEq)]
pub struct PreviewFiles {
    pub bev: PathBuf,
    pub camera: Option<PathBuf>,
    pub optical_flow: Option<PathBuf>,
}

/// Draws the pictures of `frame` of the simulator output `out` into `dest` as
/// `bev_<id>.png`, `camera_<id>.png` and `flow_<id>.png`.
pub fn write_preview(out: &Path, frame: FrameId, dest: &Path) -> Result<PreviewFiles, SimError> {
    let layout = VodLayout::new(out);
    let name = frame_name(frame);
    let radar = read_radar_bin(&layout.radar_scan(frame))?.points;
    let gt = read_frame_gt(out, frame)?;
    let radar_calib = read_calib(&layout.radar_calib(frame))?;
    let color = |i: usize| {
        let g = &gt.points[i];
        if g.ghost {
            palette::GHOST
        } else if g.moving {
            palette::MOVING
        } else {
            palette::STATIC
        }
    };

    let mut bev_points = Vec::new();
    if let Ok(scan) = read_lidar_bin(&layout.lidar_scan(frame)) {
        let lidar_calib = read_calib(&layout.lidar_calib(frame))?;
        let radar_from_lidar = radar_calib.sensor_from_rect().compose(&lidar_calib.rect_from_sensor());
        for p in &scan.points {
            let q = radar_from_lidar.apply(&Vec3::new(f64::from(p.x), f64::from(p.y), f64::from(p.z)));
            // Ground returns would bury the picture; keep what stands above the road.
            if q.z > -0.3 {
                bev_points.push(BevPoint {
                    x: q.x,
                    y: q.y,
                    color: palette::LIDAR,
                    radius: 0.5,
                });
            }
        }
    }
    let mut arrows = Vec::new();
    for (i, p) in radar.iter().enumerate() {
        let (x, y) = (f64::from(p.x), f64::from(p.y));
        bev_points.push(BevPoint {
            x,
            y,
            color: color(i),
            radius: 3.0,
        });
        let g = &gt.points[i];
        if g.moving {
            // Flow over one frame is a few centimetres: draw it ×10 (one second of motion).
            arrows.push(Arrow {
                from: (x, y),
                to: (x + 10.0 * f64::from(g.flow[0]), y + 10.0 * f64::from(g.flow[1])),
                color: palette::EGO,
            });
        }
    }
    let bev = bev_scatter(&bev_points, &arrows, &BevView::default());
    let bev_path = dest.join(format!("bev_{name}.png"));
    bev.write_png(&bev_path)?;

    let mut camera_path = None;
    let image_path = layout.image(frame);
    if image_path.exists() {
        let img = image::open(&image_path)
            .map_err(|e| SimError::GtFormat {
                path: image_path.clone(),
                message: e.to_string(),
            })?
            .to_rgb8();
        let (w, h) = img.dimensions();
        let points: Vec<ImagePoint> = radar
            .iter()
            .enumerate()
            .filter_map(|(i, p)| {
                let px = radar_calib.project(&Vec3::new(f64::from(p.x), f64::from(p.y), f64::from(p.z)))?;
                Some(ImagePoint {
                    u: px.u,
                    v: px.v,
                    color: color(i),
                })
            })
            .collect();
        let radius = (f64::from(w) / 400.0).max(1.0);
        let canvas = overlay_points(w, h, img.as_raw(), &points, radius)?;
        let path = dest.join(format!("camera_{name}.png"));
        canvas.write_png(&path)?;
        camera_path = Some(path);
    }

    let mut flow_path = None;
    let flo = GtLayout::new(out).optical_flow(frame);
    if flo.exists() {
        let flow = read_flo(&flo)?;
        let rgb = flow_to_rgb(&flow.data, flow.width, flow.height, None);
        let path = dest.join(format!("flow_{name}.png"));
        write_png(&path, flow.width, flow.height, &rgb)?;
        flow_path = Some(path);
    }
    Ok(PreviewFiles {
        bev: bev_path,
        camera: camera_path,
        optical_flow: flow_path,
    })
}
