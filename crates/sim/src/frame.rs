//! Simulating one frame: the scene at its instant, the three sensors, the labels, the
//! recorded pose, the ground truth, and the statistics that `--stats` reports.

use cmflow_geometry::{BoxCentre, Transform3, Vec3};
use cmflow_supervision::{FrameBoxes, MAX_BOX_FLOW_M, MOVING_THRESHOLD_M, box_flow, moves_beyond_rigid};
use cmflow_vod::{FramePoses, LidarPoint, ObjectLabel, RadarPoint};

use crate::agents::Agent;
use crate::camera::{CameraImage, render};
use crate::config::SimConfig;
use crate::gt::{FrameMeta, ObjectGt, PointGt};
use crate::labels::AnnotatedBox;
use crate::poses::map_and_utm_from_odom;
use crate::radar::{RadarFrame, scan as radar_scan};
use crate::rig::Rig;
use crate::rng::{Stream, stream};
use crate::world::ClipWorld;

/// Everything one frame writes.
pub struct FrameData {
    pub frame: cmflow_vod::FrameId,
    pub radar: Vec<RadarPoint>,
    pub radar_gt: Vec<PointGt>,
    pub lidar: Option<Vec<LidarPoint>>,
    pub image: Option<CameraImage>,
    pub labels: Vec<ObjectLabel>,
    pub poses: FramePoses,
    pub meta: FrameMeta,
    pub stats: FrameStats,
}

/// Statistics of one frame's radar after cmflow's FoV and height filter.
#[derive(Clone, Debug, Default)]
pub struct FrameStats {
    pub raw_points: usize,
    /// `(range, moving, ghost)` of each kept point.
    pub kept: Vec<(f32, bool, bool)>,
    /// Kept points where the moving mask that `prepare` derives from the written boxes and
    /// recorded poses agrees with the truth, and how many were compared (frames with a next
    /// frame only).
    pub box_mask_agree: usize,
    pub box_mask_total: usize,
    /// Disagreements: truly moving points that the boxes call static, split by whether the
    /// point's object is annotated in both frames; and truly static points called moving.
    pub missed_annotated: usize,
    pub missed_unannotated: usize,
    pub false_moving: usize,
    /// Sum and count of the flow error of the box-derived flow on non-ghost in-box points.
    pub box_flow_error_sum: f64,
    pub box_flow_error_count: usize,
    pub ego_speed: f64,
}

/// The FoV and height filter of cmflow's preprocessing (SPEC §1.2).
pub fn in_prepare_filter(rig: &Rig, p: &Vec3) -> bool {
    (-3.0..=3.0).contains(&p.z)
        && rig
            .radar_calib
            .project(p)
            .is_some_and(|px| px.in_image_rounded(rig.image_width, rig.image_height))
}

fn ego_yaw(world_from_lidar: &Transform3) -> f64 {
    let r = world_from_lidar.rotation();
    r[(1, 0)].atan2(r[(0, 0)])
}

pub fn simulate_frame(world: &ClipWorld, k: usize, cfg: &SimConfig, rig: &Rig) -> FrameData {
    let frame = world.frame_id(k);
    let has_next = k + 1 < world.n_frames;
    let snap = world.snapshot(k);
    let lidar_pose = world.true_poses[k];
    let lidar_pose_next = world.true_poses[k + 1];
    let world_from_radar = rig.world_from_radar(&lidar_pose);
    let radar_next_from_world = rig.world_from_radar(&lidar_pose_next).inverse();
    let radar2_from_radar1 = radar_next_from_world.compose(&world_from_radar);
    let world_from_camera = rig.world_from_camera(&lidar_pose);
    let t = world.times[k];
    let heading = ego_yaw(&lidar_pose);
    let radar_in_lidar = rig.lidar_from_radar.translation();
    let sensor_velocity = world.ego.point_velocity(&world.route, t, &radar_in_lidar);
    let track_ids: Vec<i64> = snap.agents.iter().map(|a| world.agents[a.agent].track_id).collect();
    let agents: Vec<&Agent> = snap.agents.iter().map(|a| &world.agents[a.agent]).collect();

    let mut rng = stream(cfg.seed, world.index, u64::from(frame), Stream::Radar);
    let radar = radar_scan(
        &RadarFrame {
            snap: &snap,
            cfg: &cfg.radar,
            world_from_radar: &world_from_radar,
            radar2_from_radar1: &radar2_from_radar1,
            radar_next_from_world: &radar_next_from_world,
            sensor_velocity,
            heading,
            track_ids: &track_ids,
            agents: &agents,
        },
        &mut rng,
    );
    let lidar = cfg.lidar.enabled.then(|| {
        let mut rng = stream(cfg.seed, world.index, u64::from(frame), Stream::Lidar);
        crate::lidar::scan(&snap, &cfg.lidar, &lidar_pose, heading, &mut rng)
    });
    let image = cfg.camera.enabled.then(|| {
        let next_camera_from_world =
            (cfg.gt.optical_flow && has_next).then(|| rig.world_from_camera(&lidar_pose_next).inverse());
        render(&snap, rig, &world_from_camera, next_camera_from_world.as_ref())
    });

    // Labels now and (for the statistics) at the next frame.
    let margin = cfg.labels.box_margin_m;
    let max_d = cfg.labels.max_distance_m;
    let boxes: Vec<AnnotatedBox> = snap
        .agents
        .iter()
        .map(|a| AnnotatedBox::new(&world.agents[a.agent], a.world_from_object, margin))
        .collect();
    let labels_with_box: Vec<(ObjectLabel, usize)> = boxes
        .iter()
        .enumerate()
        .filter_map(|(i, b)| b.to_label(rig, &lidar_pose, max_d).map(|l| (l, i)))
        .collect();
    let next_labels: Vec<ObjectLabel> = if has_next {
        snap.agents
            .iter()
            .filter_map(|a| {
                AnnotatedBox::new(&world.agents[a.agent], a.world_from_object_next, margin).to_label(
                    rig,
                    &lidar_pose_next,
                    max_d,
                )
            })
            .collect()
    } else {
        Vec::new()
    };

    // Poses: the recorded one goes to the pose file, the true one to sim_gt.
    let (map_from_odom, utm_from_odom) = map_and_utm_from_odom();
    let recorded_camera = rig.world_from_camera(&world.recorded_poses[k]);
    let poses = FramePoses {
        odom_from_camera: recorded_camera,
        map_from_camera: Some(map_from_odom.compose(&recorded_camera)),
        utm_from_camera: Some(utm_from_odom.compose(&recorded_camera)),
    };

    let radar_from_world = world_from_radar.inverse();
    let labelled: Vec<usize> = labels_with_box.iter().map(|(_, i)| *i).collect();
    let objects = snap
        .agents
        .iter()
        .enumerate()
        .map(|(i, a)| {
            let b = &boxes[i];
            let centre_world = a.world_from_object.apply(&Vec3::new(0.0, 0.0, b.size.z / 2.0));
            let v = snap.point_velocity(crate::shapes::Owner::Agent(i as u32), &centre_world);
            let radar_box = b.in_sensor(&radar_from_world);
            ObjectGt {
                track_id: b.track_id,
                class: b.class.name().to_owned(),
                size: [b.size.x, b.size.y, b.size.z],
                centre_radar: [radar_box.centre.x, radar_box.centre.y, radar_box.centre.z],
                yaw_lidar: b.yaw_lidar(&lidar_pose),
                velocity_odom: [v.x, v.y, v.z],
                labelled: labelled.contains(&i),
            }
        })
        .collect();
    let ego_speed = sensor_velocity.norm();
    let meta = FrameMeta {
        frame,
        clip: world.name.clone(),
        time_s: world.time_offset + t,
        next_frame: has_next.then_some(frame + 1),
        next_time_s: world.time_offset + world.times[k + 1],
        num_points: radar.points.len(),
        odom_from_camera_true: world_from_camera.to_row_major().to_vec(),
        radar2_from_radar1: radar2_from_radar1.to_row_major().to_vec(),
        ego_speed_mps: ego_speed,
        objects,
    };

    let labels: Vec<ObjectLabel> = labels_with_box.into_iter().map(|(l, _)| l).collect();
    let mut stats = FrameStats {
        raw_points: radar.points.len(),
        ego_speed,
        ..FrameStats::default()
    };
    let recorded_t = has_next.then(|| {
        let r1 = rig.world_from_radar(&world.recorded_poses[k]);
        let r2 = rig.world_from_radar(&world.recorded_poses[k + 1]);
        r2.inverse().compose(&r1)
    });
    let box_labels = recorded_t.map(|t_rec| box_derived_mask(&radar.points, &labels, &next_labels, rig, &t_rec));
    for (i, (p, g)) in radar.points.iter().zip(&radar.gt).enumerate() {
        let v = Vec3::new(f64::from(p.x), f64::from(p.y), f64::from(p.z));
        if !in_prepare_filter(rig, &v) {
            continue;
        }
        stats.kept.push((v.norm() as f32, g.moving, g.ghost));
        if let Some(derived) = &box_labels {
            stats.box_mask_total += 1;
            let (moving, flow) = derived[i];
            if moving == g.moving {
                stats.box_mask_agree += 1;
            } else if g.moving {
                let annotated = |ls: &[ObjectLabel]| ls.iter().any(|l| l.track_id == i64::from(g.object_id));
                if annotated(&labels) && annotated(&next_labels) {
                    stats.missed_annotated += 1;
                } else {
                    stats.missed_unannotated += 1;
                }
            } else {
                stats.false_moving += 1;
            }
            if let Some(f) = flow.filter(|_| !g.ghost) {
                let truth = Vec3::new(f64::from(g.flow[0]), f64::from(g.flow[1]), f64::from(g.flow[2]));
                stats.box_flow_error_sum += (f - truth).norm();
                stats.box_flow_error_count += 1;
            }
        }
    }
    FrameData {
        frame,
        radar: radar.points,
        radar_gt: radar.gt,
        lidar,
        image,
        labels,
        poses,
        meta,
        stats,
    }
}

/// The moving mask and in-box flow that `prepare` derives from the labels of two frames and
/// the recorded poses (SPEC §1.4–1.5, `compat = "fixed"`), per point: the same box flow and
/// moving rule, called on the simulator's own placement of the boxes.
fn box_derived_mask(
    points: &[RadarPoint],
    labels1: &[ObjectLabel],
    labels2: &[ObjectLabel],
    rig: &Rig,
    recorded_t: &Transform3,
) -> Vec<(bool, Option<Vec3>)> {
    let pts: Vec<Vec3> = points
        .iter()
        .map(|p| Vec3::new(f64::from(p.x), f64::from(p.y), f64::from(p.z)))
        .collect();
    let frame_boxes = |labels| FrameBoxes {
        labels,
        radar_from_camera: rig.radar_calib.sensor_from_rect(),
        radar_from_lidar_rotation: rig.radar_from_lidar_rotation,
    };
    let (boxes, _) = box_flow(
        &pts,
        &frame_boxes(labels1),
        &frame_boxes(labels2),
        BoxCentre::BottomCentre,
        MAX_BOX_FLOW_M,
    );
    pts.iter()
        .zip(boxes.foreground.iter().zip(&boxes.flow))
        .map(|(p, (&fg, f))| {
            let rigid = recorded_t.apply(p) - p;
            (
                fg && moves_beyond_rigid(f, &rigid, MOVING_THRESHOLD_M),
                fg.then_some(*f),
            )
        })
        .collect()
}
