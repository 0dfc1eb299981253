//! One clip's world: the route, the ego's drive, the static street, the agents, the frame
//! times and the recorded poses. Built once per clip (sequentially: it is cheap), then read
//! by every frame in parallel.

use cmflow_geometry::{Transform3, Vec3};
use cmflow_vod::{FrameId, Split};

use crate::agents::{Agent, SpawnContext, place, spawn_agents};
use crate::config::SimConfig;
use crate::ego::Ego;
use crate::poses::recorded_poses;
use crate::rng::{RngExt, Stream, clip_stream};
use crate::route::Route;
use crate::scene::{FrameAgent, Snapshot};
use crate::shapes::{Material, Owner, Prim, Shape};
use crate::street::{StaticGrid, Street, build_street};

/// Arc length at which the ego starts: leaves street behind it for the LiDAR.
const EGO_START_S: f64 = 150.0;
/// Radius around the ego within which primitives and agents are put into a snapshot.
pub const SCENE_RADIUS_M: f64 = 150.0;

/// A clip's world.
pub struct ClipWorld {
    pub index: usize,
    pub name: String,
    pub split: Split,
    pub first_frame: FrameId,
    pub n_frames: usize,
    /// Clip-local times of the frames plus one more instant after the last frame.
    pub times: Vec<f64>,
    /// Absolute time of the clip's time 0 (timestamps are `offset + times[k]`).
    pub time_offset: f64,
    pub route: Route,
    pub ego: Ego,
    pub street: Street,
    grid: StaticGrid,
    pub agents: Vec<Agent>,
    parts: Vec<Vec<(Shape, Material)>>,
    /// True `world_from_lidar` per frame (and the extra instant).
    pub true_poses: Vec<Transform3>,
    /// Recorded (noisy) `world_from_lidar` per frame.
    pub recorded_poses: Vec<Transform3>,
}

impl ClipWorld {
    pub fn build(cfg: &SimConfig, index: usize, first_frame: FrameId, time_offset: f64, first_track_id: i64) -> Self {
        let n_frames = cfg.clips.lengths[index];
        let split = cfg.clips.splits[index];
        let period = cfg.clips.frame_period_s;
        let mut rng = clip_stream(cfg.seed, index, Stream::Timestamps);
        let times: Vec<f64> = (0..=n_frames)
            .map(|k| {
                if k == 0 {
                    0.0
                } else {
                    k as f64 * period + rng.gauss(cfg.clips.timestamp_jitter_s)
                }
            })
            .collect();
        let duration = times[n_frames] + 1.0;
        let ego = Ego::generate(
            &cfg.ego,
            EGO_START_S,
            duration,
            &mut clip_stream(cfg.seed, index, Stream::Ego),
        );
        let route_length = ego.s(duration) + 250.0;
        let route = Route::generate(
            &cfg.street,
            route_length,
            EGO_START_S + cfg.street.straight_ahead_at_start_m,
            &mut clip_stream(cfg.seed, index, Stream::Route),
        );
        let street = build_street(
            &cfg.street,
            &route,
            0.0,
            route.length() + 100.0,
            &mut clip_stream(cfg.seed, index, Stream::Street),
        );
        let grid = StaticGrid::new(&street.prims, 20.0);
        let agents = spawn_agents(
            &SpawnContext {
                street_cfg: &cfg.street,
                traffic: &cfg.traffic,
                route: &route,
                street: &street,
                ego: &ego,
                duration,
                s_range: (ego.s(0.0) - 60.0, ego.s(duration) + 130.0),
                first_track_id,
            },
            &mut clip_stream(cfg.seed, index, Stream::Traffic),
        );
        let parts = agents.iter().map(Agent::parts).collect();
        let true_poses: Vec<Transform3> = times.iter().map(|&t| ego.world_from_lidar(&route, t)).collect();
        let recorded = recorded_poses(
            &cfg.poses,
            &true_poses[..n_frames],
            &mut clip_stream(cfg.seed, index, Stream::Poses),
        );
        Self {
            index,
            name: format!("{}{}", cfg.clips.name_prefix, index + 1),
            split,
            first_frame,
            n_frames,
            times,
            time_offset,
            route,
            ego,
            street,
            grid,
            agents,
            parts,
            true_poses,
            recorded_poses: recorded,
        }
    }

    /// Frame id of the clip's `k`-th frame.
    pub fn frame_id(&self, k: usize) -> FrameId {
        self.first_frame + k as FrameId
    }

    /// The scene at frame `k` (`k = n_frames` is the instant after the clip).
    pub fn snapshot(&self, k: usize) -> Snapshot {
        let t = self.times[k];
        let t_next = self.times[(k + 1).min(self.times.len() - 1)];
        let t_next = if k + 1 < self.times.len() {
            t_next
        } else {
            t + (self.times[1] - self.times[0])
        };
        let ego = self.true_poses[k].translation();
        let mut prims: Vec<Prim> = self
            .grid
            .query(ego.x, ego.y, SCENE_RADIUS_M)
            .into_iter()
            .map(|i| self.street.prims[i as usize])
            .collect();
        let mut agents = Vec::new();
        const H: f64 = 1e-3;
        for (i, agent) in self.agents.iter().enumerate() {
            let pose = agent.pose(&self.route, &self.ego, t);
            if Vec3::new(pose.x - ego.x, pose.y - ego.y, 0.0).norm() > SCENE_RADIUS_M {
                continue;
            }
            let owner = Owner::Agent(agents.len() as u32);
            for (shape, material) in &self.parts[i] {
                prims.push(Prim {
                    shape: place(shape, &pose),
                    material: *material,
                    owner,
                    tint: agent.tint,
                });
            }
            agents.push(FrameAgent {
                agent: i,
                world_from_object: pose.transform(),
                world_from_object_next: agent.world_from_object(&self.route, &self.ego, t_next),
                world_from_object_minus: agent.world_from_object(&self.route, &self.ego, t - H),
                world_from_object_plus: agent.world_from_object(&self.route, &self.ego, t + H),
                velocity_half_step: H,
            });
        }
        Snapshot { prims, agents }
    }
}
