//! 3D IoU and GIoU of upright KITTI camera-frame boxes.
//!
//! A box is upright about the camera's y axis (down), so its volume is a bird's-eye-view
//! (x–z) rectangle extruded over `[y − h, y]`. The 3D intersection is the BEV polygon
//! intersection (convex clipping) times the vertical overlap; GIoU's enclosing volume is the
//! BEV convex hull of both rectangles times the enclosing vertical span, as in AB3DMOT.

use cmflow_geometry::CameraBox;

type Point2 = [f64; 2];

/// Volumes below this are treated as empty (avoids 0/0 on degenerate boxes).
const TINY: f64 = 1e-12;

/// The BEV footprint `(x, z)` of a box, counter-clockwise in the (x, z) plane.
pub fn bev_corners(b: &CameraBox) -> [Point2; 4] {
    let (s, c) = b.rotation_y.sin_cos();
    // Length axis (cos, −sin) and width axis (sin, cos), see `detection::heading_of`.
    let (hl, hw) = (b.l / 2.0, b.w / 2.0);
    let (cx, cz) = (b.location.x, b.location.z);
    let corner = |a: f64, w: f64| [cx + a * hl * c + w * hw * s, cz - a * hl * s + w * hw * c];
    let corners = [
        corner(1.0, 1.0),
        corner(-1.0, 1.0),
        corner(-1.0, -1.0),
        corner(1.0, -1.0),
    ];
    if signed_area(&corners) < 0.0 {
        [corners[3], corners[2], corners[1], corners[0]]
    } else {
        corners
    }
}

fn cross(o: Point2, a: Point2, b: Point2) -> f64 {
    (a[0] - o[0]) * (b[1] - o[1]) - (a[1] - o[1]) * (b[0] - o[0])
}

fn signed_area(polygon: &[Point2]) -> f64 {
    let n = polygon.len();
    (0..n)
        .map(|i| {
            let (p, q) = (polygon[i], polygon[(i + 1) % n]);
            p[0] * q[1] - q[0] * p[1]
        })
        .sum::<f64>()
        / 2.0
}

/// Area of the intersection of two convex counter-clockwise polygons (Sutherland–Hodgman:
/// clip `subject` by every edge of `clip`).
pub fn convex_intersection_area(subject: &[Point2], clip: &[Point2]) -> f64 {
    // Rectangles clipped by rectangles have at most 8 vertices; small vectors are enough.
    let mut output: Vec<Point2> = subject.to_vec();
    let mut input: Vec<Point2> = Vec::with_capacity(8);
    for i in 0..clip.len() {
        if output.is_empty() {
            return 0.0;
        }
        let (a, b) = (clip[i], clip[(i + 1) % clip.len()]);
        std::mem::swap(&mut input, &mut output);
        output.clear();
        for j in 0..input.len() {
            let (p, q) = (input[j], input[(j + 1) % input.len()]);
            let (dp, dq) = (cross(a, b, p), cross(a, b, q));
            if dp >= 0.0 {
                output.push(p);
            }
            // The edge p→q crosses the clip line: add the crossing point.
            if (dp >= 0.0) != (dq >= 0.0) {
                let t = dp / (dp - dq);
                output.push([p[0] + t * (q[0] - p[0]), p[1] + t * (q[1] - p[1])]);
            }
        }
    }
    if output.len() < 3 {
        0.0
    } else {
        signed_area(&output).abs()
    }
}

/// Area of the convex hull of a point set (Andrew's monotone chain).
pub fn convex_hull_area(points: &[Point2]) -> f64 {
    let mut pts = points.to_vec();
    if pts.len() < 3 {
        return 0.0;
    }
    pts.sort_by(|a, b| a[0].total_cmp(&b[0]).then(a[1].total_cmp(&b[1])));
    let mut hull: Vec<Point2> = Vec::with_capacity(2 * pts.len());
    // Lower chain left to right, then upper chain right to left.
    for &p in &pts {
        while hull.len() >= 2 && cross(hull[hull.len() - 2], hull[hull.len() - 1], p) <= 0.0 {
            hull.pop();
        }
        hull.push(p);
    }
    let lower_len = hull.len() + 1;
    for &p in pts.iter().rev().skip(1) {
        while hull.len() >= lower_len && cross(hull[hull.len() - 2], hull[hull.len() - 1], p) <= 0.0 {
            hull.pop();
        }
        hull.push(p);
    }
    hull.pop(); // the first point closes the upper chain
    if hull.len() < 3 { 0.0 } else { signed_area(&hull).abs() }
}

/// Overlap and enclosing span of the vertical extents `[y − h, y]` (y points down).
fn vertical_overlap_and_span(a: &CameraBox, b: &CameraBox) -> (f64, f64) {
    let (a_top, b_top) = (a.location.y - a.h, b.location.y - b.h);
    let overlap = (a.location.y.min(b.location.y) - a_top.max(b_top)).max(0.0);
    let span = a.location.y.max(b.location.y) - a_top.min(b_top);
    (overlap, span)
}

/// The BEV footprints can only intersect when the centres are closer than the sum of the
/// half-diagonals; checking that first skips most clipping in a crowded scene.
fn footprints_may_touch(a: &CameraBox, b: &CameraBox) -> bool {
    let reach = (a.l.hypot(a.w) + b.l.hypot(b.w)) / 2.0;
    let (dx, dz) = (a.location.x - b.location.x, a.location.z - b.location.z);
    dx * dx + dz * dz <= reach * reach
}

struct Overlap {
    intersection: f64,
    union: f64,
}

fn overlap(a: &CameraBox, b: &CameraBox, ca: &[Point2; 4], cb: &[Point2; 4]) -> (Overlap, f64) {
    let (dy, span) = vertical_overlap_and_span(a, b);
    let inter_area = if dy > 0.0 && footprints_may_touch(a, b) {
        convex_intersection_area(ca, cb)
    } else {
        0.0
    };
    let intersection = inter_area * dy;
    let union = a.l * a.w * a.h + b.l * b.w * b.h - intersection;
    (Overlap { intersection, union }, span)
}

/// 3D intersection over union, in [0, 1].
pub fn iou_3d(a: &CameraBox, b: &CameraBox) -> f64 {
    let (o, _) = overlap(a, b, &bev_corners(a), &bev_corners(b));
    if o.union <= TINY {
        0.0
    } else {
        (o.intersection / o.union).clamp(0.0, 1.0)
    }
}

/// 3D generalised IoU, in [−1, 1]: `IoU − (C − U) / C` with `C` the enclosing volume (BEV
/// convex hull × enclosing vertical span). Unlike IoU it still ranks disjoint boxes by how
/// far apart they are, which helps small or fast objects whose prediction misses.
pub fn giou_3d(a: &CameraBox, b: &CameraBox) -> f64 {
    let (ca, cb) = (bev_corners(a), bev_corners(b));
    let (o, span) = overlap(a, b, &ca, &cb);
    let mut all = [[0.0; 2]; 8];
    all[..4].copy_from_slice(&ca);
    all[4..].copy_from_slice(&cb);
    let enclosing = convex_hull_area(&all) * span;
    if enclosing <= TINY || o.union <= TINY {
        return 0.0;
    }
    let iou = o.intersection / o.union;
    (iou - (enclosing - o.union) / enclosing).clamp(-1.0, 1.0)
}

#[cfg(test)]
mod tests {
    use super::*;
    use cmflow_geometry::Vec3;
    use std::f64::consts::FRAC_PI_2;

    fn boxed(x: f64, z: f64, ry: f64, l: f64, w: f64, h: f64) -> CameraBox {
        CameraBox {
            h,
            w,
            l,
            location: Vec3::new(x, 1.5, z),
            rotation_y: ry,
        }
    }

    #[test]
    fn identical_boxes() {
        let a = boxed(1.0, 10.0, 0.4, 4.0, 2.0, 1.5);
        assert!((iou_3d(&a, &a) - 1.0).abs() < 1e-12);
        assert!((giou_3d(&a, &a) - 1.0).abs() < 1e-12);
    }

    #[test]
    fn disjoint_boxes() {
        let a = boxed(0.0, 10.0, 0.0, 2.0, 2.0, 2.0);
        let b = boxed(4.0, 10.0, 0.0, 2.0, 2.0, 2.0);
        assert_eq!(iou_3d(&a, &b), 0.0);
        // Hull 6 × 2 × 2 = 24, union 16: GIoU = 0 − 8/24.
        assert!((giou_3d(&a, &b) + 1.0 / 3.0).abs() < 1e-12);
        // Stacked vertically without touching: no overlap either.
        let mut c = a;
        c.location.y -= 3.0;
        assert_eq!(iou_3d(&a, &c), 0.0);
    }

    #[test]
    fn rotated_by_ninety_degrees() {
        // A 4 × 2 box and the same box turned by 90°: a 2 × 2 cross section in common.
        let a = boxed(0.0, 10.0, 0.0, 4.0, 2.0, 1.0);
        let b = boxed(0.0, 10.0, FRAC_PI_2, 4.0, 2.0, 1.0);
        assert!((iou_3d(&a, &b) - 4.0 / 12.0).abs() < 1e-9);
        // A square turned by 90° is itself.
        let s = boxed(0.0, 10.0, 0.0, 2.0, 2.0, 1.0);
        let t = boxed(0.0, 10.0, FRAC_PI_2, 2.0, 2.0, 1.0);
        assert!((iou_3d(&s, &t) - 1.0).abs() < 1e-9);
        // Enclosing hull of the cross is its 4 × 4 bounding square minus four corner
        // triangles (1 × 1 / 2 each): 14; GIoU = 1/3 − (14 − 12)/14.
        assert!((giou_3d(&a, &b) - (1.0 / 3.0 - 2.0 / 14.0)).abs() < 1e-9);
    }

    #[test]
    fn half_overlapping_boxes() {
        // Shifted by half the length along the heading: intersection 2 × 2 × 1 = 4,
        // union 8 + 8 − 4 = 12.
        let a = boxed(0.0, 10.0, 0.0, 4.0, 2.0, 1.0);
        let b = boxed(2.0, 10.0, 0.0, 4.0, 2.0, 1.0);
        assert!((iou_3d(&a, &b) - 1.0 / 3.0).abs() < 1e-9);
        // Hull 6 × 2 × 1 = 12 = union: GIoU = IoU.
        assert!((giou_3d(&a, &b) - 1.0 / 3.0).abs() < 1e-9);
        // Half the height in common: intersection 8 · 0.5 = 4, union 12.
        let mut c = a;
        c.location.y -= 0.5;
        assert!((iou_3d(&a, &c) - 1.0 / 3.0).abs() < 1e-9);
    }

    #[test]
    fn degenerate_boxes_do_not_divide_by_zero() {
        let a = boxed(0.0, 10.0, 0.0, 0.0, 0.0, 0.0);
        assert_eq!(iou_3d(&a, &a), 0.0);
        assert_eq!(giou_3d(&a, &a), 0.0);
    }
}
