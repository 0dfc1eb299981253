//! Objects of the VoD classes: cars, cyclists and pedestrians, moving or standing. Each has
//! a body made of primitives in its own frame (origin on the ground below its centre, x
//! forward, z up) and a trajectory that gives its pose at any time.

use cmflow_geometry::{Transform3, Vec3, rot_z};
use cmflow_vod::ObjectClass;
use rand::Rng;

use crate::config::{StreetConfig, TrafficConfig};
use crate::ego::Ego;
use crate::motion::{DriveStyle, SpeedProfile};
use crate::rng::RngExt;
use crate::route::Route;
use crate::shapes::{Material, Shape};
use crate::street::Street;

/// The VoD class of an agent.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum AgentClass {
    Car,
    Cyclist,
    Pedestrian,
}

impl AgentClass {
    pub fn object_class(self) -> ObjectClass {
        match self {
            AgentClass::Car => ObjectClass::Car,
            AgentClass::Cyclist => ObjectClass::Cyclist,
            AgentClass::Pedestrian => ObjectClass::Pedestrian,
        }
    }

    pub fn name(self) -> &'static str {
        match self {
            AgentClass::Car => "Car",
            AgentClass::Cyclist => "Cyclist",
            AgentClass::Pedestrian => "Pedestrian",
        }
    }
}

/// How an agent moves.
#[derive(Clone, Debug)]
pub enum Motion {
    /// Along the route at lateral offset `offset`, from arc length `s0`; `reverse` drives
    /// towards decreasing arc length (oncoming traffic).
    Route {
        profile: SpeedProfile,
        s0: f64,
        offset: f64,
        reverse: bool,
    },
    /// In the ego's lane ahead of it: the ego's own drive shifted `tau` seconds ahead plus a
    /// `gap`, which is how a leading car looks to a follower (and never collides).
    Follow { tau: f64, gap: f64, offset: f64 },
    /// Straight line across the street: `start + v·(t − t0)·direction`.
    Line {
        x0: f64,
        y0: f64,
        heading: f64,
        speed: f64,
        t0: f64,
    },
    /// Standing still (parked car, waiting pedestrian).
    Static { x: f64, y: f64, yaw: f64 },
}

/// One object of the clip.
#[derive(Clone, Debug)]
pub struct Agent {
    /// Track id, unique over the whole simulated log.
    pub track_id: i64,
    pub class: AgentClass,
    /// Body size: length (x), width (y), height (z), metres.
    pub size: Vec3,
    pub tint: u32,
    pub motion: Motion,
}

/// Pose of an agent on the ground: position and heading.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct GroundPose {
    pub x: f64,
    pub y: f64,
    pub yaw: f64,
}

impl GroundPose {
    pub fn transform(&self) -> Transform3 {
        Transform3::from_parts(rot_z(self.yaw), Vec3::new(self.x, self.y, 0.0))
            .unwrap_or_else(|_| Transform3::identity())
    }
}

impl Agent {
    pub fn pose(&self, route: &Route, ego: &Ego, t: f64) -> GroundPose {
        match &self.motion {
            Motion::Route {
                profile,
                s0,
                offset,
                reverse,
            } => {
                let d = profile.distance(t);
                let s = if *reverse { s0 - d } else { s0 + d };
                let p = route.offset(s, *offset);
                let yaw = if *reverse {
                    p.heading + std::f64::consts::PI
                } else {
                    p.heading
                };
                GroundPose { x: p.x, y: p.y, yaw }
            }
            Motion::Follow { tau, gap, offset } => {
                let p = route.offset(ego.s(t + tau) + gap, *offset);
                GroundPose {
                    x: p.x,
                    y: p.y,
                    yaw: p.heading,
                }
            }
            Motion::Line {
                x0,
                y0,
                heading,
                speed,
                t0,
            } => {
                let d = speed * (t - t0);
                GroundPose {
                    x: x0 + d * heading.cos(),
                    y: y0 + d * heading.sin(),
                    yaw: *heading,
                }
            }
            Motion::Static { x, y, yaw } => GroundPose {
                x: *x,
                y: *y,
                yaw: *yaw,
            },
        }
    }

    /// `world_from_object` at time `t`.
    pub fn world_from_object(&self, route: &Route, ego: &Ego, t: f64) -> Transform3 {
        self.pose(route, ego, t).transform()
    }

    /// The body as primitives in the object frame.
    pub fn parts(&self) -> Vec<(Shape, Material)> {
        let (l, w, h) = (self.size.x, self.size.y, self.size.z);
        let upright = |x: f64, y: f64, z0: f64, z1: f64, hx: f64, hy: f64| Shape::Box {
            centre: Vec3::new(x, y, (z0 + z1) / 2.0),
            yaw: 0.0,
            half: Vec3::new(hx, hy, (z1 - z0) / 2.0),
        };
        match self.class {
            AgentClass::Car => vec![
                // Body on its wheels (the gap beneath lets radar and LiDAR see under it).
                (upright(0.0, 0.0, 0.18, 0.58 * h, l / 2.0, w / 2.0), Material::CarPaint),
                // Cabin, set back.
                (
                    upright(-0.08 * l, 0.0, 0.58 * h, h, 0.3 * l, 0.45 * w),
                    Material::CarPaint,
                ),
                // Four wheels as short vertical cylinders at the corners.
                (wheel(0.33 * l, 0.4 * w), Material::Asphalt),
                (wheel(0.33 * l, -0.4 * w), Material::Asphalt),
                (wheel(-0.33 * l, 0.4 * w), Material::Asphalt),
                (wheel(-0.33 * l, -0.4 * w), Material::Asphalt),
            ],
            AgentClass::Cyclist => vec![
                (upright(0.0, 0.0, 0.05, 0.95, l / 2.0, 0.05), Material::BikeFrame),
                (upright(-0.1, 0.0, 0.95, h - 0.25, 0.2, w * 0.35), Material::Clothing),
                (
                    Shape::Sphere {
                        centre: Vec3::new(-0.05, 0.0, h - 0.13),
                        radius: 0.13,
                    },
                    Material::Clothing,
                ),
            ],
            AgentClass::Pedestrian => vec![
                (
                    Shape::Cylinder {
                        x: 0.0,
                        y: 0.0,
                        radius: 0.2,
                        z0: 0.0,
                        z1: h - 0.27,
                    },
                    Material::Clothing,
                ),
                (
                    Shape::Sphere {
                        centre: Vec3::new(0.0, 0.0, h - 0.13),
                        radius: 0.13,
                    },
                    Material::Clothing,
                ),
            ],
        }
    }
}

fn wheel(x: f64, y: f64) -> Shape {
    Shape::Cylinder {
        x,
        y,
        radius: 0.3,
        z0: 0.0,
        z1: 0.18,
    }
}

/// Places a shape given in an object frame into the world.
pub fn place(shape: &Shape, pose: &GroundPose) -> Shape {
    let (s, c) = pose.yaw.sin_cos();
    let tf = |p: Vec3| Vec3::new(pose.x + c * p.x - s * p.y, pose.y + s * p.x + c * p.y, p.z);
    match *shape {
        Shape::Box { centre, yaw, half } => Shape::Box {
            centre: tf(centre),
            yaw: yaw + pose.yaw,
            half,
        },
        Shape::Cylinder { x, y, radius, z0, z1 } => {
            let p = tf(Vec3::new(x, y, 0.0));
            Shape::Cylinder {
                x: p.x,
                y: p.y,
                radius,
                z0,
                z1,
            }
        }
        Shape::Sphere { centre, radius } => Shape::Sphere {
            centre: tf(centre),
            radius,
        },
    }
}

fn car_size(rng: &mut impl Rng) -> Vec3 {
    Vec3::new(rng.uniform(3.9, 4.8), rng.uniform(1.7, 1.9), rng.uniform(1.4, 1.6))
}

fn person_size(rng: &mut impl Rng) -> Vec3 {
    Vec3::new(rng.uniform(0.45, 0.6), rng.uniform(0.5, 0.65), rng.uniform(1.6, 1.9))
}

fn cyclist_size(rng: &mut impl Rng) -> Vec3 {
    Vec3::new(rng.uniform(1.65, 1.85), rng.uniform(0.55, 0.7), rng.uniform(1.65, 1.85))
}

/// Everything a spawn needs to know about the clip.
pub struct SpawnContext<'a> {
    pub street_cfg: &'a StreetConfig,
    pub traffic: &'a TrafficConfig,
    pub route: &'a Route,
    pub street: &'a Street,
    pub ego: &'a Ego,
    /// Clip duration, seconds (including the extra step after the last frame).
    pub duration: f64,
    /// Arc-length window of interest (around everything the ego can see during the clip).
    pub s_range: (f64, f64),
    /// First track id of this clip.
    pub first_track_id: i64,
}

/// Spawns the clip's parked cars, traffic and pedestrians.
pub fn spawn_agents(ctx: &SpawnContext, rng: &mut impl Rng) -> Vec<Agent> {
    let mut agents = Vec::new();
    let rw = ctx.street_cfg.road_half_width_m;
    let sw = ctx.street_cfg.sidewalk_width_m;
    let (s_lo, s_hi) = ctx.s_range;
    let span = s_hi - s_lo;
    let t = ctx.traffic;
    let tint = |rng: &mut dyn rand::RngCore| rng.next_u32();

    // Parked cars along both kerbs (static foreground), spaced so that they never overlap.
    for side in [-1.0f64, 1.0] {
        let n = rng.poisson(ctx.street_cfg.parked_cars_per_100m * span / 100.0);
        let mut spots: Vec<f64> = (0..n).map(|_| rng.uniform(s_lo, s_hi)).collect();
        spots.sort_by(f64::total_cmp);
        let mut last = f64::NEG_INFINITY;
        for s in spots {
            if s - last < 6.0 || ctx.street.near_intersection(s, 4.0) {
                continue;
            }
            last = s;
            let size = car_size(rng);
            let p = ctx.route.offset(s, side * (rw - 1.1));
            let flip = if rng.chance(0.15) { std::f64::consts::PI } else { 0.0 };
            agents.push(Agent {
                track_id: 0,
                class: AgentClass::Car,
                size,
                tint: tint(rng),
                motion: Motion::Static {
                    x: p.x,
                    y: p.y,
                    yaw: p.heading + flip + rng.gauss(0.03),
                },
            });
        }
    }

    // Cars ahead of the ego in its lane.
    for k in 0..t.leading_cars {
        let k = k as f64;
        agents.push(Agent {
            track_id: 0,
            class: AgentClass::Car,
            size: car_size(rng),
            tint: tint(rng),
            motion: Motion::Follow {
                tau: 2.0 + 2.5 * k + rng.uniform(0.0, 1.5),
                gap: 9.0 + 9.0 * k + rng.uniform(0.0, 4.0),
                offset: ctx.ego.lane,
            },
        });
    }

    // Oncoming cars in the other lane.
    let car_style = DriveStyle {
        speed_range: t.car_speed_range,
        cruise_duration_range: [4.0, 12.0],
        stop_probability: 0.1,
        stop_duration_range: [1.0, 4.0],
        acceleration: 1.5,
    };
    let reach = t.car_speed_range[1] * ctx.duration;
    let n = rng.poisson(t.oncoming_cars_per_100m * (span + reach) / 100.0);
    for _ in 0..n {
        agents.push(Agent {
            track_id: 0,
            class: AgentClass::Car,
            size: car_size(rng),
            tint: tint(rng),
            motion: Motion::Route {
                profile: SpeedProfile::random(&car_style, ctx.duration, rng),
                s0: rng.uniform(s_lo, s_hi + reach),
                offset: -ctx.ego.lane,
                reverse: true,
            },
        });
    }

    // Cyclists in the bike lanes, each riding on the right-hand side of its direction.
    let bike_style = DriveStyle {
        speed_range: t.cyclist_speed_range,
        cruise_duration_range: [5.0, 15.0],
        stop_probability: 0.05,
        stop_duration_range: [1.0, 3.0],
        acceleration: 0.8,
    };
    let n = rng.poisson(t.cyclists_per_100m * span / 100.0);
    for _ in 0..n {
        let reverse = rng.chance(0.5);
        let lane = rw - 3.1 + rng.uniform(-0.2, 0.2);
        agents.push(Agent {
            track_id: 0,
            class: AgentClass::Cyclist,
            size: cyclist_size(rng),
            tint: tint(rng),
            motion: Motion::Route {
                profile: SpeedProfile::random(&bike_style, ctx.duration, rng),
                s0: rng.uniform(s_lo, s_hi),
                offset: if reverse { lane } else { -lane },
                reverse,
            },
        });
    }

    // Pedestrians on the sidewalks: walking along, or standing (static foreground).
    let n = rng.poisson(t.pedestrians_per_100m * span / 100.0);
    for _ in 0..n {
        let side = if rng.chance(0.5) { 1.0 } else { -1.0 };
        let d = side * (rw + rng.uniform(1.2, sw - 0.4));
        let s0 = rng.uniform(s_lo, s_hi);
        let motion = if rng.chance(t.standing_fraction) {
            let p = ctx.route.offset(s0, d);
            Motion::Static {
                x: p.x,
                y: p.y,
                yaw: rng.uniform(-std::f64::consts::PI, std::f64::consts::PI),
            }
        } else {
            Motion::Route {
                profile: SpeedProfile::constant(rng.uniform_in(t.pedestrian_speed_range)),
                s0,
                offset: d,
                reverse: rng.chance(0.5),
            }
        };
        agents.push(Agent {
            track_id: 0,
            class: AgentClass::Pedestrian,
            size: person_size(rng),
            tint: tint(rng),
            motion,
        });
    }

    // Crossing traffic at intersections ahead of the ego: moves tangentially to the radar.
    let n = rng.poisson(t.crossings_per_minute * ctx.duration / 60.0);
    for _ in 0..n {
        let t_mid = rng.uniform(0.0, ctx.duration);
        let s_ego = ctx.ego.s(t_mid);
        let ahead: Vec<f64> = ctx
            .street
            .intersections
            .iter()
            .copied()
            .filter(|&c| c > s_ego + 15.0 && c < s_ego + 75.0)
            .collect();
        if ahead.is_empty() {
            continue;
        }
        let s_c = ahead[rng.random_range(0..ahead.len())];
        let r = rng.random::<f64>();
        let (class, size, speed) = if r < 0.35 {
            (AgentClass::Car, car_size(rng), rng.uniform(5.0, 10.0))
        } else if r < 0.65 {
            (
                AgentClass::Cyclist,
                cyclist_size(rng),
                rng.uniform_in(t.cyclist_speed_range),
            )
        } else {
            (
                AgentClass::Pedestrian,
                person_size(rng),
                rng.uniform_in(t.pedestrian_speed_range).max(0.8),
            )
        };
        // Cross from one side to the other, centred on the intersection at t_mid; the lane
        // offset keeps opposite directions apart.
        let dir = if rng.chance(0.5) { 1.0 } else { -1.0 };
        let lane = match class {
            AgentClass::Car => 1.6,
            AgentClass::Cyclist => 3.0,
            AgentClass::Pedestrian => rng.uniform(-4.0, 4.0),
        };
        let centre = ctx.route.centre(s_c);
        let normal = centre.heading + std::f64::consts::FRAC_PI_2;
        let heading = if dir > 0.0 {
            normal
        } else {
            normal + std::f64::consts::PI
        };
        // Position at t_mid: on the main street's centreline, offset along the route by the
        // crossing lane (driving on the right of the side street).
        let mid = ctx.route.centre(s_c - dir * lane);
        // The ego must still be short of the crossing when the agent is on the carriageway.
        let half_cross = (rw + 1.0 + size.x / 2.0) / speed.max(0.1);
        if ctx.ego.s(t_mid + half_cross) > s_c - INTERSECTION_CLEARANCE_M {
            continue;
        }
        agents.push(Agent {
            track_id: 0,
            class,
            size,
            tint: tint(rng),
            motion: Motion::Line {
                x0: mid.x,
                y0: mid.y,
                heading,
                speed,
                t0: t_mid,
            },
        });
    }
    for (i, a) in agents.iter_mut().enumerate() {
        a.track_id = ctx.first_track_id + i as i64;
    }
    agents
}

/// How far short of a crossing the ego must be while an agent crosses, metres.
const INTERSECTION_CLEARANCE_M: f64 = 10.0;

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn placing_a_part_follows_the_pose() {
        let pose = GroundPose {
            x: 10.0,
            y: 5.0,
            yaw: std::f64::consts::FRAC_PI_2,
        };
        let b = Shape::Box {
            centre: Vec3::new(1.0, 0.0, 0.5),
            yaw: 0.0,
            half: Vec3::new(1.0, 0.5, 0.5),
        };
        let Shape::Box { centre, yaw, .. } = place(&b, &pose) else {
            unreachable!()
        };
        assert!((centre - Vec3::new(10.0, 6.0, 0.5)).norm() < 1e-12);
        assert!((yaw - std::f64::consts::FRAC_PI_2).abs() < 1e-12);
        let t = pose.transform();
        assert!((t.apply(&Vec3::new(1.0, 0.0, 0.5)) - centre).norm() < 1e-12);
    }
}
