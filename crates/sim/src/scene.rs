//! One instant of a clip as the sensors see it: the static primitives near the ego plus the
//! agents' bodies at that time, with the agents' poses at the next frame (for ground-truth
//! motion) and view indices that give each ray the few primitives it can hit.

use cmflow_geometry::{Transform3, Vec3};

use crate::shapes::{Material, Owner, Prim, ShapeHit, intersect_ground};

/// An agent as it is at this frame.
#[derive(Clone, Debug)]
pub struct FrameAgent {
    /// Index into the clip's agent list.
    pub agent: usize,
    pub world_from_object: Transform3,
    pub world_from_object_next: Transform3,
    /// Poses a little before and after, for exact point velocities.
    pub world_from_object_minus: Transform3,
    pub world_from_object_plus: Transform3,
    /// Half the time between the minus and plus poses, seconds.
    pub velocity_half_step: f64,
}

/// What a ray hit.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Hit {
    pub t: f64,
    pub point: Vec3,
    pub normal: Vec3,
    /// Texture coordinates in the primitive's frame.
    pub local: Vec3,
    pub material: Material,
    pub owner: Owner,
    pub tint: u32,
}

/// The scene at one frame.
#[derive(Clone, Debug)]
pub struct Snapshot {
    pub prims: Vec<Prim>,
    pub agents: Vec<FrameAgent>,
}

impl Snapshot {
    /// Nearest hit of the ray `o + t·d`, `t ∈ (t_min, t_max)`, among the candidate
    /// primitives and the ground.
    pub fn cast(&self, candidates: &[u32], o: &Vec3, d: &Vec3, t_min: f64, t_max: f64) -> Option<Hit> {
        let mut best: Option<(ShapeHit, Option<&Prim>)> = intersect_ground(o, d, t_min, t_max).map(|h| (h, None));
        let mut limit = best.map_or(t_max, |(h, _)| h.t);
        for &i in candidates {
            let prim = &self.prims[i as usize];
            if let Some(h) = prim.shape.intersect(o, d, t_min, limit) {
                limit = h.t;
                best = Some((h, Some(prim)));
            }
        }
        best.map(|(h, prim)| Hit {
            t: h.t,
            point: o + d * h.t,
            normal: h.normal,
            local: h.local,
            material: prim.map_or(Material::Asphalt, |p| p.material),
            owner: prim.map_or(Owner::Static, |p| p.owner),
            tint: prim.map_or(0, |p| p.tint),
        })
    }

    /// Where a world point attached to `owner` is at the next frame.
    pub fn point_next(&self, owner: Owner, p: &Vec3) -> Vec3 {
        match owner {
            Owner::Static => *p,
            Owner::Agent(k) => {
                let a = &self.agents[k as usize];
                a.world_from_object_next.apply(&a.world_from_object.inverse().apply(p))
            }
        }
    }

    /// World velocity of a point attached to `owner`.
    pub fn point_velocity(&self, owner: Owner, p: &Vec3) -> Vec3 {
        match owner {
            Owner::Static => Vec3::zeros(),
            Owner::Agent(k) => {
                let a = &self.agents[k as usize];
                let q = a.world_from_object.inverse().apply(p);
                (a.world_from_object_plus.apply(&q) - a.world_from_object_minus.apply(&q))
                    / (2.0 * a.velocity_half_step)
            }
        }
    }
}

/// Candidate lists over a grid of directions (azimuth × elevation) seen from one origin,
/// for the LiDAR and the radar. Azimuth is measured in the world's level frame relative to
/// `heading`.
#[derive(Clone, Debug)]
pub struct SphericalIndex {
    heading: f64,
    az_min: f64,
    el_min: f64,
    step: f64,
    n_az: usize,
    n_el: usize,
    cells: Vec<Vec<u32>>,
}

impl SphericalIndex {
    /// Indexes `prims` as seen from `origin` over azimuths `[az_min, az_max]` (relative to
    /// `heading`) and elevations `[el_min, el_max]` (radians), cells of `step` radians.
    /// A primitive is entered in every cell its (conservative) angular extent touches.
    pub fn build(
        prims: &[Prim],
        origin: Vec3,
        heading: f64,
        az: (f64, f64),
        el: (f64, f64),
        step: f64,
        max_range: f64,
    ) -> Self {
        let n_az = (((az.1 - az.0) / step).ceil() as usize).max(1);
        let n_el = (((el.1 - el.0) / step).ceil() as usize).max(1);
        let mut cells = vec![Vec::new(); n_az * n_el];
        let full_circle = az.1 - az.0 >= std::f64::consts::TAU - 1e-9;
        for (i, prim) in prims.iter().enumerate() {
            let (cx, cy, r, z0, z1) = prim.shape.footprint();
            let (dx, dy) = (cx - origin.x, cy - origin.y);
            let dist = (dx * dx + dy * dy).sqrt();
            if dist - r > max_range {
                continue;
            }
            let (a0, a1, e0, e1);
            if dist <= r + 1e-6 {
                // The origin is above or below the footprint: any azimuth.
                (a0, a1) = (az.0, az.1);
                (e0, e1) = (el.0, el.1);
            } else {
                let centre_az = wrap(dy.atan2(dx) - heading);
                let half = (r / dist).asin();
                (a0, a1) = (centre_az - half, centre_az + half);
                let (near, far) = (dist - r, dist + r);
                let (zlo, zhi) = (z0 - origin.z, z1 - origin.z);
                e1 = if zhi >= 0.0 { zhi.atan2(near) } else { zhi.atan2(far) };
                e0 = if zlo < 0.0 { zlo.atan2(near) } else { zlo.atan2(far) };
            }
            if e1 < el.0 || e0 > el.1 {
                continue;
            }
            let ei0 = (((e0 - el.0) / step).floor().max(0.0) as usize).min(n_el - 1);
            let ei1 = (((e1 - el.0) / step).floor().max(0.0) as usize).min(n_el - 1);
            let mut mark = |ai: usize| {
                for ei in ei0..=ei1 {
                    cells[ei * n_az + ai].push(i as u32);
                }
            };
            if full_circle {
                // Walk the azimuth interval with wrap-around.
                let k0 = ((a0 - az.0) / step).floor() as i64;
                let k1 = ((a1 - az.0) / step).floor() as i64;
                let count = (k1 - k0 + 1).min(n_az as i64);
                for k in 0..count {
                    mark((k0 + k).rem_euclid(n_az as i64) as usize);
                }
            } else {
                if a1 < az.0 || a0 > az.1 {
                    continue;
                }
                let k0 = (((a0 - az.0) / step).floor().max(0.0) as usize).min(n_az - 1);
                let k1 = (((a1 - az.0) / step).floor().max(0.0) as usize).min(n_az - 1);
                for k in k0..=k1 {
                    mark(k);
                }
            }
        }
        Self {
            heading,
            az_min: az.0,
            el_min: el.0,
            step,
            n_az,
            n_el,
            cells,
        }
    }

    /// Candidates for a world direction.
    pub fn candidates(&self, d: &Vec3) -> &[u32] {
        let az = wrap(d.y.atan2(d.x) - self.heading);
        let el = d.z.atan2((d.x * d.x + d.y * d.y).sqrt());
        self.candidates_at(az, el)
    }

    /// Candidates for an azimuth (relative to the heading) and elevation.
    pub fn candidates_at(&self, az: f64, el: f64) -> &[u32] {
        let ai = ((az - self.az_min) / self.step).floor();
        let ei = ((el - self.el_min) / self.step).floor();
        if ai < 0.0 || ei < 0.0 || ai >= self.n_az as f64 || ei >= self.n_el as f64 {
            return &[];
        }
        &self.cells[ei as usize * self.n_az + ai as usize]
    }
}

/// Wraps an angle to `(−π, π]`.
pub fn wrap(a: f64) -> f64 {
    let w = a.rem_euclid(std::f64::consts::TAU);
    if w > std::f64::consts::PI {
        w - std::f64::consts::TAU
    } else {
        w
    }
}

/// Candidate lists per square image tile, for the camera.
#[derive(Clone, Debug)]
pub struct TileIndex {
    pub tile: u32,
    tiles_x: u32,
    tiles_y: u32,
    cells: Vec<Vec<u32>>,
}

impl TileIndex {
    /// `project` maps a world point to a pixel (`None` behind the camera, or too close to
    /// it); a primitive whose hull corners do not all project is entered everywhere unless
    /// all its corners are behind.
    pub fn build(
        prims: &[Prim],
        width: u32,
        height: u32,
        tile: u32,
        camera_from_world: &Transform3,
        project: impl Fn(&Vec3) -> Option<(f64, f64)>,
    ) -> Self {
        let tiles_x = width.div_ceil(tile);
        let tiles_y = height.div_ceil(tile);
        let mut cells = vec![Vec::new(); (tiles_x * tiles_y) as usize];
        for (i, prim) in prims.iter().enumerate() {
            let corners = prim.shape.hull_corners();
            let mut behind = 0;
            let (mut u0, mut u1, mut v0, mut v1) = (f64::INFINITY, f64::NEG_INFINITY, f64::INFINITY, f64::NEG_INFINITY);
            for c in &corners {
                let q = camera_from_world.apply(c);
                if q.z <= 0.05 {
                    behind += 1;
                    continue;
                }
                if let Some((u, v)) = project(&q) {
                    u0 = u0.min(u);
                    u1 = u1.max(u);
                    v0 = v0.min(v);
                    v1 = v1.max(v);
                }
            }
            if behind == 8 {
                continue;
            }
            let (tx0, tx1, ty0, ty1) = if behind > 0 {
                (0, tiles_x - 1, 0, tiles_y - 1)
            } else {
                // Pixel (x, y) sees the ray through (x, y): tile range of the bounding box.
                if u1 < -1.0 || v1 < -1.0 || u0 > f64::from(width) || v0 > f64::from(height) {
                    continue;
                }
                let t = f64::from(tile);
                let clamp = |v: f64, n: u32| ((v / t).floor().max(0.0) as u32).min(n - 1);
                (
                    clamp(u0 - 1.0, tiles_x),
                    clamp(u1 + 1.0, tiles_x),
                    clamp(v0 - 1.0, tiles_y),
                    clamp(v1 + 1.0, tiles_y),
                )
            };
            for ty in ty0..=ty1 {
                for tx in tx0..=tx1 {
                    cells[(ty * tiles_x + tx) as usize].push(i as u32);
                }
            }
        }
        Self {
            tile,
            tiles_x,
            tiles_y,
            cells,
        }
    }

    /// Candidates of the tile holding pixel `(x, y)`.
    pub fn candidates(&self, x: u32, y: u32) -> &[u32] {
        let tx = (x / self.tile).min(self.tiles_x - 1);
        let ty = (y / self.tile).min(self.tiles_y - 1);
        &self.cells[(ty * self.tiles_x + tx) as usize]
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::shapes::Shape;

    fn scene() -> Vec<Prim> {
        let mut prims = Vec::new();
        for k in 0..40 {
            let a = k as f64 * 0.157;
            prims.push(Prim {
                shape: Shape::Box {
                    centre: Vec3::new(15.0 * a.cos(), 15.0 * a.sin(), 2.0),
                    yaw: a,
                    half: Vec3::new(1.0, 2.0, 2.0),
                },
                material: Material::Brick,
                owner: Owner::Static,
                tint: k,
            });
        }
        prims
    }

    #[test]
    fn spherical_index_never_misses_a_hit() {
        let prims = scene();
        let snap = Snapshot {
            prims: prims.clone(),
            agents: vec![],
        };
        let all: Vec<u32> = (0..prims.len() as u32).collect();
        let origin = Vec3::new(0.5, -0.3, 1.7);
        let idx = SphericalIndex::build(
            &prims,
            origin,
            0.4,
            (-std::f64::consts::PI, std::f64::consts::PI),
            (-0.5, 0.2),
            0.02,
            100.0,
        );
        for i in 0..2000 {
            let az = i as f64 * 0.0031;
            let el = -0.45 + (i % 60) as f64 * 0.01;
            let d = Vec3::new(el.cos() * az.cos(), el.cos() * az.sin(), el.sin());
            let brute = snap.cast(&all, &origin, &d, 0.0, 1e3);
            let fast = snap.cast(idx.candidates(&d), &origin, &d, 0.0, 1e3);
            assert_eq!(brute.map(|h| h.tint), fast.map(|h| h.tint), "ray {i}");
        }
    }
}
