//! Scene primitives (upright boxes, vertical cylinders, spheres, the ground plane), their
//! ray intersections, and the materials that the three sensors respond to.

use cmflow_geometry::Vec3;

/// What a surface is made of; each sensor model reads its own properties from it.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum Material {
    Asphalt,
    Paving,
    Brick,
    Plaster,
    Vegetation,
    Bark,
    Metal,
    Fence,
    CarPaint,
    Clothing,
    BikeFrame,
}

/// Radar properties of a material.
#[derive(Clone, Copy, Debug)]
pub struct RadarResponse {
    /// Mean RCS of one probed patch at normal incidence, dBsm.
    pub rcs_dbsm: f64,
    /// How fast the return falls off away from normal incidence: 0 (isotropic) … 1 (mirror).
    pub specularity: f64,
    /// Probability that the probing ray continues behind the surface.
    pub penetration: f64,
}

impl Material {
    pub fn radar(self) -> RadarResponse {
        let (rcs_dbsm, specularity, penetration) = match self {
            Material::Asphalt => (-22.0, 0.2, 0.0),
            Material::Paving => (-14.0, 0.2, 0.0),
            // Façades are rough at radar wavelengths (window frames, sills, balconies act as
            // small corner reflectors), so they return well even when seen obliquely.
            Material::Brick => (-1.0, 0.25, 0.0),
            Material::Plaster => (-2.0, 0.3, 0.0),
            Material::Vegetation => (-6.0, 0.0, 0.6),
            Material::Bark => (-3.0, 0.3, 0.0),
            Material::Metal => (6.0, 0.5, 0.0),
            Material::Fence => (-2.0, 0.3, 0.5),
            Material::CarPaint => (0.0, 0.5, 0.15),
            Material::Clothing => (-8.0, 0.1, 0.1),
            Material::BikeFrame => (0.0, 0.3, 0.5),
        };
        RadarResponse {
            rcs_dbsm,
            specularity,
            penetration,
        }
    }

    /// LiDAR reflectance at normal incidence, 0–1.
    pub fn lidar_reflectance(self) -> f64 {
        match self {
            Material::Asphalt => 0.12,
            Material::Paving => 0.25,
            Material::Brick => 0.35,
            Material::Plaster => 0.55,
            Material::Vegetation => 0.45,
            Material::Bark => 0.2,
            Material::Metal => 0.6,
            Material::Fence => 0.3,
            Material::CarPaint => 0.5,
            Material::Clothing => 0.3,
            Material::BikeFrame => 0.4,
        }
    }
}

/// A primitive's geometry, in world coordinates.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Shape {
    /// A box standing upright, rotated by `yaw` about the vertical.
    Box {
        centre: Vec3,
        yaw: f64,
        half: Vec3,
    },
    /// A vertical cylinder from `z0` to `z1`.
    Cylinder {
        x: f64,
        y: f64,
        radius: f64,
        z0: f64,
        z1: f64,
    },
    Sphere {
        centre: Vec3,
        radius: f64,
    },
}

/// Who a primitive belongs to: the static world, or a frame's agent (index into the
/// frame's agent list), which matters for motion, labels and ground truth.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Owner {
    Static,
    Agent(u32),
}

/// One primitive of the scene.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Prim {
    pub shape: Shape,
    pub material: Material,
    pub owner: Owner,
    /// A per-primitive number for colour variation.
    pub tint: u32,
}

/// A ray hit: parameter along the (unnormalised) direction, world normal facing the ray,
/// and texture coordinates in the primitive's own frame (so textures move with objects).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ShapeHit {
    pub t: f64,
    pub normal: Vec3,
    pub local: Vec3,
}

impl Shape {
    /// The eight corners of a convex region containing the shape (its own corners for a
    /// box, the bounding box otherwise): used to build the view indices.
    pub fn hull_corners(&self) -> [Vec3; 8] {
        let (centre, hx, hy, hz, yaw) = match *self {
            Shape::Box { centre, yaw, half } => (centre, half.x, half.y, half.z, yaw),
            Shape::Cylinder { x, y, radius, z0, z1 } => {
                (Vec3::new(x, y, (z0 + z1) / 2.0), radius, radius, (z1 - z0) / 2.0, 0.0)
            }
            Shape::Sphere { centre, radius } => (centre, radius, radius, radius, 0.0),
        };
        let (s, c) = yaw.sin_cos();
        let mut out = [Vec3::zeros(); 8];
        for (i, p) in out.iter_mut().enumerate() {
            let lx = if i & 1 == 0 { -hx } else { hx };
            let ly = if i & 2 == 0 { -hy } else { hy };
            let lz = if i & 4 == 0 { -hz } else { hz };
            *p = centre + Vec3::new(c * lx - s * ly, s * lx + c * ly, lz);
        }
        out
    }

    /// Centre and radius of a circle containing the footprint, and the z range.
    pub fn footprint(&self) -> (f64, f64, f64, f64, f64) {
        match *self {
            Shape::Box { centre, half, .. } => (
                centre.x,
                centre.y,
                (half.x * half.x + half.y * half.y).sqrt(),
                centre.z - half.z,
                centre.z + half.z,
            ),
            Shape::Cylinder { x, y, radius, z0, z1 } => (x, y, radius, z0, z1),
            Shape::Sphere { centre, radius } => (centre.x, centre.y, radius, centre.z - radius, centre.z + radius),
        }
    }

    /// Nearest intersection with `t` in `(t_min, t_max)`.
    pub fn intersect(&self, o: &Vec3, d: &Vec3, t_min: f64, t_max: f64) -> Option<ShapeHit> {
        match *self {
            Shape::Box { centre, yaw, half } => {
                let (s, c) = yaw.sin_cos();
                let rel = o - centre;
                let lo = Vec3::new(c * rel.x + s * rel.y, -s * rel.x + c * rel.y, rel.z);
                let ld = Vec3::new(c * d.x + s * d.y, -s * d.x + c * d.y, d.z);
                let mut t0 = t_min;
                let mut t1 = t_max;
                let mut axis = usize::MAX;
                let mut sign = 0.0;
                for k in 0..3 {
                    if ld[k].abs() < 1e-15 {
                        if lo[k].abs() > half[k] {
                            return None;
                        }
                        continue;
                    }
                    let inv = 1.0 / ld[k];
                    let mut ta = (-half[k] - lo[k]) * inv;
                    let mut tb = (half[k] - lo[k]) * inv;
                    let mut entry_sign = -1.0;
                    if ta > tb {
                        std::mem::swap(&mut ta, &mut tb);
                        entry_sign = 1.0;
                    }
                    if ta > t0 {
                        t0 = ta;
                        axis = k;
                        sign = entry_sign;
                    }
                    t1 = t1.min(tb);
                    if t0 > t1 {
                        return None;
                    }
                }
                if axis == usize::MAX {
                    // The ray starts inside the box: no visible outer surface.
                    return None;
                }
                let mut ln = Vec3::zeros();
                ln[axis] = sign;
                let normal = Vec3::new(c * ln.x - s * ln.y, s * ln.x + c * ln.y, ln.z);
                Some(ShapeHit {
                    t: t0,
                    normal,
                    local: lo + ld * t0,
                })
            }
            Shape::Cylinder { x, y, radius, z0, z1 } => {
                let (ox, oy) = (o.x - x, o.y - y);
                let a = d.x * d.x + d.y * d.y;
                let mut best: Option<ShapeHit> = None;
                if a > 1e-18 {
                    let b = ox * d.x + oy * d.y;
                    let cc = ox * ox + oy * oy - radius * radius;
                    let disc = b * b - a * cc;
                    if disc >= 0.0 {
                        let t = (-b - disc.sqrt()) / a;
                        if t > t_min && t < t_max {
                            let z = o.z + d.z * t;
                            if z >= z0 && z <= z1 {
                                let (px, py) = (ox + d.x * t, oy + d.y * t);
                                best = Some(ShapeHit {
                                    t,
                                    normal: Vec3::new(px / radius, py / radius, 0.0),
                                    local: Vec3::new(py.atan2(px) * radius, 0.0, z - z0),
                                });
                            }
                        }
                    }
                }
                // Top cap (seen from above, e.g. by the LiDAR).
                if d.z < 0.0 && o.z > z1 {
                    let t = (z1 - o.z) / d.z;
                    if t > t_min && t < t_max && best.is_none_or(|h| t < h.t) {
                        let (px, py) = (ox + d.x * t, oy + d.y * t);
                        if px * px + py * py <= radius * radius {
                            best = Some(ShapeHit {
                                t,
                                normal: Vec3::new(0.0, 0.0, 1.0),
                                local: Vec3::new(px, py, z1 - z0),
                            });
                        }
                    }
                }
                best
            }
            Shape::Sphere { centre, radius } => {
                let rel = o - centre;
                let a = d.norm_squared();
                let b = rel.dot(d);
                let cc = rel.norm_squared() - radius * radius;
                let disc = b * b - a * cc;
                if disc < 0.0 {
                    return None;
                }
                let t = (-b - disc.sqrt()) / a;
                if t <= t_min || t >= t_max {
                    return None;
                }
                let local = rel + d * t;
                Some(ShapeHit {
                    t,
                    normal: local / radius,
                    local,
                })
            }
        }
    }
}

/// The ground plane `z = 0`, hit from above.
pub fn intersect_ground(o: &Vec3, d: &Vec3, t_min: f64, t_max: f64) -> Option<ShapeHit> {
    if d.z >= 0.0 || o.z <= 0.0 {
        return None;
    }
    let t = -o.z / d.z;
    (t > t_min && t < t_max).then(|| ShapeHit {
        t,
        normal: Vec3::new(0.0, 0.0, 1.0),
        local: o + d * t,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn box_hit_faces_and_normals() {
        let b = Shape::Box {
            centre: Vec3::new(10.0, 0.0, 1.0),
            yaw: std::f64::consts::FRAC_PI_2,
            half: Vec3::new(2.0, 1.0, 1.0),
        };
        // Rotated by 90°: its 1 m half-width now runs along world x.
        let h = b
            .intersect(&Vec3::new(0.0, 0.0, 1.0), &Vec3::new(1.0, 0.0, 0.0), 0.0, 100.0)
            .unwrap();
        assert!((h.t - 9.0).abs() < 1e-12);
        assert!((h.normal - Vec3::new(-1.0, 0.0, 0.0)).norm() < 1e-12);
        assert!(
            b.intersect(&Vec3::new(0.0, 5.0, 1.0), &Vec3::new(1.0, 0.0, 0.0), 0.0, 100.0)
                .is_none()
        );
        for c in b.hull_corners() {
            assert!(((c - Vec3::new(10.0, 0.0, 1.0)).xy().norm() - 5f64.sqrt()).abs() < 1e-12);
        }
    }

    #[test]
    fn cylinder_sphere_and_ground() {
        let c = Shape::Cylinder {
            x: 5.0,
            y: 0.0,
            radius: 0.5,
            z0: 0.0,
            z1: 3.0,
        };
        let h = c
            .intersect(&Vec3::new(0.0, 0.0, 1.0), &Vec3::new(1.0, 0.0, 0.0), 0.0, 100.0)
            .unwrap();
        assert!((h.t - 4.5).abs() < 1e-12);
        assert!(
            c.intersect(&Vec3::new(0.0, 0.0, 3.5), &Vec3::new(1.0, 0.0, 0.0), 0.0, 100.0)
                .is_none()
        );
        let s = Shape::Sphere {
            centre: Vec3::new(0.0, 0.0, 10.0),
            radius: 2.0,
        };
        let h = s
            .intersect(&Vec3::zeros(), &Vec3::new(0.0, 0.0, 2.0), 0.0, 100.0)
            .unwrap();
        assert!((h.t - 4.0).abs() < 1e-12);
        let g = intersect_ground(&Vec3::new(0.0, 0.0, 2.0), &Vec3::new(1.0, 0.0, -1.0), 0.0, 1e9).unwrap();
        assert!((g.t - 2.0).abs() < 1e-12);
    }
}
