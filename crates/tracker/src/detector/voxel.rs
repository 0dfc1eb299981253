//! Voxel-grid downsampling: one centroid per occupied voxel. A 64-beam scan has ~170k
//! points, most of them redundant for clustering at decimetre resolution.

use std::collections::HashMap;

use cmflow_geometry::Vec3;

/// Integer voxel coordinates.
type VoxelKey = (i32, i32, i32);

/// Centroids of the occupied voxels of edge `voxel` (m), with their point counts, in a
/// deterministic order.
pub fn voxel_downsample(points: &[Vec3], voxel: f64) -> Vec<(Vec3, u32)> {
    if voxel <= 0.0 {
        return points.iter().map(|p| (*p, 1)).collect();
    }
    let inv = 1.0 / voxel;
    let mut cells: HashMap<VoxelKey, (Vec3, u32)> = HashMap::with_capacity(points.len() / 4);
    for p in points {
        let key = (
            (p.x * inv).floor() as i32,
            (p.y * inv).floor() as i32,
            (p.z * inv).floor() as i32,
        );
        let cell = cells.entry(key).or_insert((Vec3::zeros(), 0));
        cell.0 += p;
        cell.1 += 1;
    }
    let mut out: Vec<(VoxelKey, (Vec3, u32))> = cells.into_iter().collect();
    out.sort_unstable_by_key(|(k, _)| *k);
    out.into_iter().map(|(_, (sum, n))| (sum / f64::from(n), n)).collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn merges_points_per_voxel() {
        let pts = [
            Vec3::new(0.01, 0.01, 0.01),
            Vec3::new(0.09, 0.05, 0.03),
            Vec3::new(0.5, 0.0, 0.0),
        ];
        let out = voxel_downsample(&pts, 0.1);
        assert_eq!(out.len(), 2);
        assert_eq!(out[0].1, 2);
        assert!((out[0].0 - Vec3::new(0.05, 0.03, 0.02)).norm() < 1e-12);
    }
}
