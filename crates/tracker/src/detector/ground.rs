//! Ground-plane estimation: RANSAC over the lowest point of each bird's-eye-view cell,
//! refined by least squares. The sensor height and road tilt are measured, not assumed.

use std::collections::HashMap;

use cmflow_geometry::{Mat3, Vec3};

/// A plane `normal · p + offset = 0` with a unit normal pointing up (+z).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct GroundPlane {
    pub normal: Vec3,
    pub offset: f64,
}

impl GroundPlane {
    /// Signed height of `p` above the plane.
    pub fn height_of(&self, p: &Vec3) -> f64 {
        self.normal.dot(p) + self.offset
    }

    /// The plane's z at `(x, y)` (the normal is never horizontal: its slope is bounded).
    pub fn z_at(&self, x: f64, y: f64) -> f64 {
        -(self.normal.x * x + self.normal.y * y + self.offset) / self.normal.z
    }

    /// A horizontal plane `height` below the sensor.
    pub fn horizontal(height: f64) -> Self {
        Self {
            normal: Vec3::z(),
            offset: height,
        }
    }
}

/// Ground-fit settings.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(default)]
pub struct GroundConfig {
    /// BEV cell size whose lowest point is a ground candidate, m.
    pub cell_size: f64,
    /// RANSAC hypotheses.
    pub iterations: usize,
    /// Candidate-to-plane distance that counts as an inlier, m.
    pub inlier_distance: f64,
    /// Steepest accepted ground slope, degrees.
    pub max_slope_deg: f64,
    /// Points this close to the ground (m) are ground and removed.
    pub clearance: f64,
    /// Used (with a warning) only when no plane can be fitted: sensor height above ground, m.
    pub fallback_sensor_height: f64,
}

impl Default for GroundConfig {
    fn default() -> Self {
        Self {
            cell_size: 2.0,
            iterations: 150,
            inlier_distance: 0.15,
            max_slope_deg: 12.0,
            clearance: 0.25,
            fallback_sensor_height: 1.9,
        }
    }
}

/// A small deterministic generator (SplitMix64): the same cloud always gives the same plane.
struct SplitMix(u64);

impl SplitMix {
    fn next_index(&mut self, n: usize) -> usize {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^= z >> 31;
        (z % n as u64) as usize
    }
}

/// The lowest point of every BEV cell: on open road that is a ground return, and RANSAC
/// rejects the cells where an object hides the ground.
fn lowest_per_cell(points: &[Vec3], cell: f64) -> Vec<Vec3> {
    let mut lowest: HashMap<(i32, i32), Vec3> = HashMap::new();
    for p in points {
        let key = ((p.x / cell).floor() as i32, (p.y / cell).floor() as i32);
        lowest
            .entry(key)
            .and_modify(|q| {
                if p.z < q.z {
                    *q = *p;
                }
            })
            .or_insert(*p);
    }
    let mut out: Vec<Vec3> = lowest.into_values().collect();
    // HashMap order is random per process; sort so RANSAC is reproducible.
    out.sort_by(|a, b| a.x.total_cmp(&b.x).then(a.y.total_cmp(&b.y)));
    out
}

/// Least-squares plane through points: normal = eigenvector of the smallest eigenvalue of
/// the scatter matrix.
fn least_squares_plane(points: &[Vec3]) -> Option<GroundPlane> {
    if points.len() < 3 {
        return None;
    }
    let mean = points.iter().sum::<Vec3>() / points.len() as f64;
    let scatter: Mat3 = points.iter().map(|p| (p - mean) * (p - mean).transpose()).sum();
    let eigen = scatter.symmetric_eigen();
    let (k, _) = eigen.eigenvalues.iter().enumerate().min_by(|a, b| a.1.total_cmp(b.1))?;
    let mut normal: Vec3 = eigen.eigenvectors.column(k).into_owned();
    if normal.z < 0.0 {
        normal = -normal;
    }
    Some(GroundPlane {
        normal,
        offset: -normal.dot(&mean),
    })
}

/// Fits the ground plane of a LiDAR cloud (x forward, y left, z up). Returns `None` when
/// there are too few candidates or no hypothesis is flat enough.
pub fn fit_ground(points: &[Vec3], config: &GroundConfig) -> Option<GroundPlane> {
    let candidates = lowest_per_cell(points, config.cell_size.max(0.1));
    if candidates.len() < 3 {
        return None;
    }
    let min_normal_z = config.max_slope_deg.to_radians().cos();
    let mut rng = SplitMix(0x5EED);
    let mut best: Option<(usize, GroundPlane)> = None;
    for _ in 0..config.iterations {
        let (a, b, c) = (
            candidates[rng.next_index(candidates.len())],
            candidates[rng.next_index(candidates.len())],
            candidates[rng.next_index(candidates.len())],
        );
        let n = (b - a).cross(&(c - a));
        let norm = n.norm();
        if norm < 1e-9 {
            continue;
        }
        let mut normal = n / norm;
        if normal.z < 0.0 {
            normal = -normal;
        }
        if normal.z < min_normal_z {
            continue;
        }
        let plane = GroundPlane {
            normal,
            offset: -normal.dot(&a),
        };
        let inliers = candidates
            .iter()
            .filter(|p| plane.height_of(p).abs() <= config.inlier_distance)
            .count();
        // Ties go to the lower plane: a car roof layer must not beat the road.
        let better = match &best {
            None => true,
            Some((count, b)) => inliers > *count || (inliers == *count && plane.offset > b.offset),
        };
        if better {
            best = Some((inliers, plane));
        }
    }
    let (_, plane) = best?;
    let inliers: Vec<Vec3> = candidates
        .into_iter()
        .filter(|p| plane.height_of(p).abs() <= config.inlier_distance)
        .collect();
    let refined = least_squares_plane(&inliers).unwrap_or(plane);
    Some(if refined.normal.z >= min_normal_z {
        refined
    } else {
        plane
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn recovers_a_tilted_plane_under_clutter() {
        let mut points = Vec::new();
        for i in 0..200 {
            for j in 0..100 {
                let (x, y) = (1.0 + i as f64 * 0.2, -10.0 + j as f64 * 0.2);
                points.push(Vec3::new(x, y, -1.9 + 0.02 * x - 0.01 * y));
            }
        }
        // A wall and a car body standing on it.
        for k in 0..2000 {
            let t = k as f64 / 2000.0;
            points.push(Vec3::new(15.0 + 4.0 * t, 2.0, -1.2 + t));
            points.push(Vec3::new(30.0, -5.0 + 8.0 * t, 0.5));
        }
        let plane = fit_ground(&points, &GroundConfig::default()).unwrap();
        let expected = Vec3::new(-0.02, 0.01, 1.0).normalize();
        assert!((plane.normal - expected).norm() < 1e-3, "{:?}", plane.normal);
        assert!((plane.z_at(0.0, 0.0) + 1.9).abs() < 0.01);
        assert!((plane.z_at(20.0, 5.0) - (-1.9 + 0.4 - 0.05)).abs() < 0.01);
    }

    #[test]
    fn too_few_points_give_none() {
        assert!(fit_ground(&[Vec3::zeros(), Vec3::x()], &GroundConfig::default()).is_none());
    }
}
