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
    /// Straight across the street between two kerbs: like `Line`, but the distance covered
    /// is clamped to `±half_span` (waiting on the kerb before, standing on the far side after).
    Crossing {
        x0: f64,
        y0: f64,
        heading: f64,
        speed: f64,
        t0: f64,
        half_span: f64,
    },
    /// A car that turns across the street: straight along `heading` until `t0` (at the turn's
    /// start point), then an arc of `radius` turning by a quarter circle (`left`: anticlockwise),
    /// then straight on.
    Turn {
        x0: f64,
        y0: f64,
        heading: f64,
        speed: f64,
        t0: f64,
        radius: f64,
        left: bool,
    },
    /// Standing still (parked car, waiting pedestrian).
    Static { x: f64, y: f64, yaw: f64 },
}

/// Pose on a straight-arc-straight path (see [`Motion::Turn`]) after travelling `d` metres
/// from the turn's start (negative: before it).
fn turn_pose(start: (f64, f64), heading: f64, radius: f64, left: bool, d: f64) -> GroundPose {
    let sign = if left { 1.0 } else { -1.0 };
    let dir = |h: f64| (h.cos(), h.sin());
    if d <= 0.0 {
        let (c, s) = dir(heading);
        return GroundPose {
            x: start.0 + d * c,
            y: start.1 + d * s,
            yaw: heading,
        };
    }
    let normal = dir(heading + sign * std::f64::consts::FRAC_PI_2);
    let centre = (start.0 + radius * normal.0, start.1 + radius * normal.1);
    let arc = radius * std::f64::consts::FRAC_PI_2;
    let phi = d.min(arc) / radius;
    let n = dir(heading + sign * (phi + std::f64::consts::FRAC_PI_2));
    let on_arc = (centre.0 - radius * n.0, centre.1 - radius * n.1);
    let yaw = heading + sign * phi;
    let rest = (d - arc).max(0.0);
    let (c, s) = dir(yaw);
    GroundPose {
        x: on_arc.0 + rest * c,
        y: on_arc.1 + rest * s,
        yaw,
    }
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
            Motion::Crossing {
                x0,
                y0,
                heading,
                speed,
                t0,
                half_span,
            } => {
                let d = (speed * (t - t0)).clamp(-half_span, *half_span);
                GroundPose {
                    x: x0 + d * heading.cos(),
                    y: y0 + d * heading.sin(),
                    yaw: *heading,
                }
            }
            Motion::Turn {
                x0,
                y0,
                heading,
                speed,
                t0,
                radius,
                left,
            } => turn_pose((*x0, *y0), *heading, *radius, *left, speed * (t - t0)),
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
    agents.extend(midblock_crossings(ctx, rng));
    agents.extend(turning_cars(ctx, rng));
    for (i, a) in agents.iter_mut().enumerate() {
        a.track_id = ctx.first_track_id + i as i64;
    }
    agents
}

/// Pedestrians and cyclists crossing the street between intersections, 12–45 m ahead of the
/// ego on straight stretches: the city-centre movers whose motion is across the radar's
/// line of sight, so that their radial velocity barely shows it.
fn midblock_crossings(ctx: &SpawnContext, rng: &mut impl Rng) -> Vec<Agent> {
    let t = ctx.traffic;
    let rw = ctx.street_cfg.road_half_width_m;
    let n = rng.poisson(t.midblock_crossings_per_minute * ctx.duration / 60.0);
    let mut out = Vec::new();
    for _ in 0..n {
        let t_mid = rng.uniform(0.0, ctx.duration);
        let s_x = ctx.ego.s(t_mid) + rng.uniform(12.0, 45.0);
        if ctx.route.max_curvature(s_x - 8.0, s_x + 8.0) > 0.0 || ctx.street.near_intersection(s_x, 8.0) {
            continue;
        }
        let cyclist = rng.chance(t.midblock_cyclist_fraction);
        let (class, size, speed) = if cyclist {
            (
                AgentClass::Cyclist,
                cyclist_size(rng),
                rng.uniform_in(t.cyclist_speed_range).min(5.0),
            )
        } else {
            let v = rng.uniform_in(t.pedestrian_speed_range).max(0.8);
            (AgentClass::Pedestrian, person_size(rng), v)
        };
        let half_span = rw + 1.0;
        let half_cross = (rw + size.x / 2.0) / speed.max(0.1);
        if ctx.ego.s(t_mid + half_cross) > s_x - INTERSECTION_CLEARANCE_M {
            continue;
        }
        let centre = ctx.route.centre(s_x);
        let normal = centre.heading + std::f64::consts::FRAC_PI_2;
        let heading = if rng.chance(0.5) {
            normal
        } else {
            normal + std::f64::consts::PI
        };
        out.push(Agent {
            track_id: 0,
            class,
            size,
            tint: rng.next_u32(),
            motion: Motion::Crossing {
                x0: centre.x,
                y0: centre.y,
                heading,
                speed,
                t0: t_mid,
                half_span,
            },
        });
    }
    out
}

/// Oncoming cars that turn left across the ego's lane into a cross street ahead (the ego
/// waits short of the intersection while they do).
fn turning_cars(ctx: &SpawnContext, rng: &mut impl Rng) -> Vec<Agent> {
    let t = ctx.traffic;
    let n = rng.poisson(t.turning_cars_per_minute * ctx.duration / 60.0);
    let mut out = Vec::new();
    for _ in 0..n {
        let t_turn = rng.uniform(0.0, ctx.duration);
        let s_ego = ctx.ego.s(t_turn);
        let ahead: Vec<f64> = ctx
            .street
            .intersections
            .iter()
            .copied()
            .filter(|&c| c > s_ego + 15.0 && c < s_ego + 60.0)
            .collect();
        if ahead.is_empty() {
            continue;
        }
        let s_c = ahead[rng.random_range(0..ahead.len())];
        let speed = rng.uniform(3.0, 6.0);
        let radius = rng.uniform(6.0, 9.0);
        let lane = -ctx.ego.lane;
        // Start the arc beyond the cross street's centre so that the car leaves it in the
        // cross street's right-hand lane, `lane` metres short of its centreline.
        let x0 = radius - lane.abs();
        let arc = radius * std::f64::consts::FRAC_PI_2;
        if ctx.ego.s(t_turn + (arc + 6.0) / speed) > s_c - INTERSECTION_CLEARANCE_M {
            continue;
        }
        let start = ctx.route.offset(s_c + x0, lane);
        out.push(Agent {
            track_id: 0,
            class: AgentClass::Car,
            size: car_size(rng),
            tint: rng.next_u32(),
            motion: Motion::Turn {
                x0: start.x,
                y0: start.y,
                heading: start.heading + std::f64::consts::PI,
                speed,
                t0: t_turn,
                radius,
                left: true,
            },
        });
    }
    out
}

/// How far short of a crossing the ego must be while an agent crosses, metres.
const INTERSECTION_CLEARANCE_M: f64 = 10.0;

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_turn_is_continuous_and_ends_a_quarter_circle_on() {
        let (r, h) = (7.0, 0.3);
        let mut last = turn_pose((1.0, 2.0), h, r, true, -5.0);
        for i in -49..400 {
            let p = turn_pose((1.0, 2.0), h, r, true, f64::from(i) * 0.1);
            let step = ((p.x - last.x).powi(2) + (p.y - last.y).powi(2)).sqrt();
            assert!((step - 0.1).abs() < 1e-3, "step {step} at {i}");
            last = p;
        }
        let end = turn_pose((1.0, 2.0), h, r, true, r * std::f64::consts::FRAC_PI_2);
        assert!((end.yaw - h - std::f64::consts::FRAC_PI_2).abs() < 1e-12);
        // A left turn ends `r` to the left of and `r` ahead of the start.
        let (c, s) = h.sin_cos();
        let (dx, dy) = (end.x - 1.0, end.y - 2.0);
        assert!((dx * s + dy * c - r).abs() < 1e-9 && (-dx * c + dy * s - r).abs() < 1e-9);
    }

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
