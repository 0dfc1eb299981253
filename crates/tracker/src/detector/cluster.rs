//! Euclidean clustering: connected components of the "closer than `tolerance`" graph,
//! found by breadth-first search over a kd-tree.

use cmflow_geometry::{PointIndex, Vec3};

/// Groups `points` into clusters whose members are chained by gaps ≤ `tolerance`. Clusters
/// with fewer than `min_points` or more than `max_points` members are discarded (noise, and
/// walls or vegetation that are no object). Each cluster lists point indices.
pub fn euclidean_clusters(points: &[Vec3], tolerance: f64, min_points: usize, max_points: usize) -> Vec<Vec<usize>> {
    let index = match PointIndex::new(points) {
        Ok(index) => index,
        Err(e) => {
            tracing::warn!("clustering skipped: {e}");
            return Vec::new();
        }
    };
    let mut visited = vec![false; points.len()];
    let mut clusters = Vec::new();
    let mut queue = Vec::new();
    for seed in 0..points.len() {
        if visited[seed] {
            continue;
        }
        visited[seed] = true;
        queue.clear();
        queue.push(seed);
        let mut head = 0;
        // Grow past `max_points` anyway so the oversized component is consumed whole
        // rather than split into "object-sized" pieces.
        while head < queue.len() {
            let p = queue[head];
            head += 1;
            for n in index.within(&points[p], tolerance) {
                if !visited[n.index] {
                    visited[n.index] = true;
                    queue.push(n.index);
                }
            }
        }
        if queue.len() >= min_points && queue.len() <= max_points {
            clusters.push(queue.clone());
        }
    }
    clusters
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn separates_blobs_and_drops_noise() {
        let mut points = Vec::new();
        for i in 0..10 {
            points.push(Vec3::new(i as f64 * 0.3, 0.0, 0.0));
            points.push(Vec3::new(10.0 + i as f64 * 0.3, 0.0, 0.0));
        }
        points.push(Vec3::new(50.0, 0.0, 0.0));
        let mut clusters = euclidean_clusters(&points, 0.4, 3, 100);
        clusters.iter_mut().for_each(|c| c.sort_unstable());
        assert_eq!(clusters.len(), 2);
        assert!(clusters.iter().all(|c| c.len() == 10));
        assert!(euclidean_clusters(&points, 0.4, 3, 5).is_empty());
    }
}
