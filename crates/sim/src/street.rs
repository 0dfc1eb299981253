//! The static street along a route: sidewalks, façades with gaps (and fences across some
//! gaps), a second row of buildings behind, street lights and trees. Cross streets at
//! intersections are kept clear for crossing traffic.

use cmflow_geometry::Vec3;
use rand::Rng;

use crate::config::StreetConfig;
use crate::rng::RngExt;
use crate::route::Route;
use crate::shapes::{Material, Owner, Prim, Shape};

/// Half-width of the corridor kept free around an intersection, metres along the route.
pub const INTERSECTION_HALF_WIDTH_M: f64 = 7.0;

/// The static part of a clip's world.
#[derive(Clone, Debug)]
pub struct Street {
    pub prims: Vec<Prim>,
    /// Arc lengths of the intersections (cross streets).
    pub intersections: Vec<f64>,
}

impl Street {
    /// True when `s` is within `margin` of an intersection's corridor.
    pub fn near_intersection(&self, s: f64, margin: f64) -> bool {
        near(&self.intersections, s, margin)
    }
}

fn near(intersections: &[f64], s: f64, margin: f64) -> bool {
    intersections
        .iter()
        .any(|&c| (s - c).abs() < INTERSECTION_HALF_WIDTH_M + margin)
}

struct Builder<'a> {
    route: &'a Route,
    prims: Vec<Prim>,
    tint: u32,
}

impl Builder<'_> {
    /// An upright box centred at arc length `s` (length `l` along the street), lateral
    /// centre `d`, depth `depth` across, height from `z0` to `z1`.
    fn street_box(&mut self, (s, l): (f64, f64), (d, depth): (f64, f64), (z0, z1): (f64, f64), m: Material) {
        let p = self.route.offset(s, d);
        self.tint = self.tint.wrapping_mul(747_796_405).wrapping_add(2_891_336_453);
        self.prims.push(Prim {
            shape: Shape::Box {
                centre: Vec3::new(p.x, p.y, (z0 + z1) / 2.0),
                yaw: p.heading,
                half: Vec3::new(l / 2.0, depth / 2.0, (z1 - z0) / 2.0),
            },
            material: m,
            owner: Owner::Static,
            tint: self.tint >> 8,
        });
    }

    fn push(&mut self, shape: Shape, m: Material) {
        self.tint = self.tint.wrapping_mul(747_796_405).wrapping_add(2_891_336_453);
        self.prims.push(Prim {
            shape,
            material: m,
            owner: Owner::Static,
            tint: self.tint >> 8,
        });
    }
}

/// Builds the street over arc lengths `[s_min, s_max]`.
pub fn build_street(cfg: &StreetConfig, route: &Route, s_min: f64, s_max: f64, rng: &mut impl Rng) -> Street {
    let mut intersections = Vec::new();
    let mut s = s_min + rng.uniform(20.0, cfg.intersection_spacing_range_m[1]);
    while s < s_max {
        // Cross streets on curves would cut the façades at odd angles: move them on.
        if route.max_curvature(s - 15.0, s + 15.0) == 0.0 {
            intersections.push(s);
            s += rng.uniform_in(cfg.intersection_spacing_range_m);
        } else {
            s += 10.0;
        }
    }
    let mut b = Builder {
        route,
        prims: Vec::new(),
        tint: rng.random(),
    };
    let rw = cfg.road_half_width_m;
    let sw = cfg.sidewalk_width_m;
    for side in [-1.0f64, 1.0] {
        // Sidewalk slabs (short on curves so that the chords follow the arc).
        let mut s = s_min;
        while s < s_max {
            let l = if route.max_curvature(s, s + 6.0) > 0.0 {
                2.0
            } else {
                6.0
            };
            if !near(&intersections, s + l / 2.0, 0.0) {
                b.street_box(
                    (s + l / 2.0, l),
                    (side * (rw + sw / 2.0), sw),
                    (0.0, 0.12),
                    Material::Paving,
                );
            }
            s += l;
        }
        // Façades with gaps, and fences across some gaps.
        let facade = rw + sw;
        let mut s = s_min;
        while s < s_max {
            if near(&intersections, s, 0.5) {
                s += 1.0;
                continue;
            }
            let curved = route.max_curvature(s, s + 20.0) > 0.0;
            if rng.chance(cfg.facade_gap_probability) {
                let gap = rng.uniform(4.0, 14.0);
                if rng.chance(cfg.fence_probability) && !near(&intersections, s + gap / 2.0, gap / 2.0) {
                    b.street_box(
                        (s + gap / 2.0, gap),
                        (side * (facade + 0.4), 0.06),
                        (0.0, 1.3),
                        Material::Fence,
                    );
                }
                s += gap;
                continue;
            }
            let mut l = rng.uniform(6.0, 22.0);
            if curved {
                l = l.min(6.0);
            }
            // Stop the block before the next intersection corridor.
            if let Some(&c) = intersections.iter().find(|&&c| c > s) {
                l = l.min((c - INTERSECTION_HALF_WIDTH_M - 0.5 - s).max(2.0));
            }
            let depth = rng.uniform(8.0, 14.0);
            let setback = rng.uniform(0.0, 1.5);
            let d = side * (facade + setback + depth / 2.0);
            if !route.folds_at(s, s + l, side * (facade + setback + depth)) {
                let height = rng.uniform_in(cfg.building_height_range_m);
                let m = if rng.chance(0.6) {
                    Material::Brick
                } else {
                    Material::Plaster
                };
                b.street_box((s + l / 2.0, l), (d, depth), (0.0, height), m);
            }
            s += l + rng.uniform(0.0, 0.3);
        }
        // A second row of buildings behind the first: visible through gaps, far returns.
        if cfg.back_row {
            let mut s = s_min;
            while s < s_max {
                let l = rng.uniform(10.0, 30.0);
                let depth = rng.uniform(10.0, 20.0);
                let inner = facade + rng.uniform(20.0, 30.0);
                let clear = !intersections
                    .iter()
                    .any(|&c| c + INTERSECTION_HALF_WIDTH_M > s && c - INTERSECTION_HALF_WIDTH_M < s + l);
                if clear && route.max_curvature(s - 20.0, s + l + 20.0) == 0.0 && rng.chance(0.8) {
                    let height = rng.uniform(cfg.building_height_range_m[0], cfg.building_height_range_m[1] * 1.3);
                    b.street_box(
                        (s + l / 2.0, l),
                        (side * (inner + depth / 2.0), depth),
                        (0.0, height),
                        Material::Plaster,
                    );
                }
                s += l + rng.uniform(1.0, 8.0);
            }
        }
        // Street lights at the kerb.
        let mut s = s_min + rng.uniform(0.0, cfg.pole_spacing_m);
        while s < s_max {
            if !near(&intersections, s, 1.0) {
                let p = route.offset(s, side * (rw + 0.35));
                b.push(
                    Shape::Cylinder {
                        x: p.x,
                        y: p.y,
                        radius: 0.08,
                        z0: 0.0,
                        z1: 6.0,
                    },
                    Material::Metal,
                );
            }
            s += cfg.pole_spacing_m;
        }
        // Trees on the sidewalk edge: a trunk and a crown.
        let n = rng.poisson(cfg.trees_per_100m * (s_max - s_min) / 100.0);
        for _ in 0..n {
            let s = rng.uniform(s_min, s_max);
            if near(&intersections, s, 2.0) {
                continue;
            }
            let p = route.offset(s, side * (rw + rng.uniform(0.7, 1.1)));
            let trunk = rng.uniform(2.2, 3.2);
            let crown = rng.uniform(1.2, 2.2);
            b.push(
                Shape::Cylinder {
                    x: p.x,
                    y: p.y,
                    radius: 0.15,
                    z0: 0.0,
                    z1: trunk,
                },
                Material::Bark,
            );
            b.push(
                Shape::Sphere {
                    centre: Vec3::new(p.x, p.y, trunk + crown * 0.8),
                    radius: crown,
                },
                Material::Vegetation,
            );
        }
    }
    Street {
        prims: b.prims,
        intersections,
    }
}

/// A uniform grid over the ground plane for finding the static primitives near the ego.
#[derive(Clone, Debug)]
pub struct StaticGrid {
    cell: f64,
    x0: f64,
    y0: f64,
    nx: usize,
    ny: usize,
    cells: Vec<Vec<u32>>,
}

impl StaticGrid {
    pub fn new(prims: &[Prim], cell: f64) -> Self {
        let mut bounds = [f64::INFINITY, f64::INFINITY, f64::NEG_INFINITY, f64::NEG_INFINITY];
        for p in prims {
            let (x, y, r, _, _) = p.shape.footprint();
            bounds[0] = bounds[0].min(x - r);
            bounds[1] = bounds[1].min(y - r);
            bounds[2] = bounds[2].max(x + r);
            bounds[3] = bounds[3].max(y + r);
        }
        if prims.is_empty() {
            bounds = [0.0, 0.0, 1.0, 1.0];
        }
        let nx = (((bounds[2] - bounds[0]) / cell).ceil() as usize).max(1);
        let ny = (((bounds[3] - bounds[1]) / cell).ceil() as usize).max(1);
        let mut cells = vec![Vec::new(); nx * ny];
        for (i, p) in prims.iter().enumerate() {
            let (x, y, r, _, _) = p.shape.footprint();
            let cx0 = (((x - r - bounds[0]) / cell).floor() as usize).min(nx - 1);
            let cx1 = (((x + r - bounds[0]) / cell).floor() as usize).min(nx - 1);
            let cy0 = (((y - r - bounds[1]) / cell).floor() as usize).min(ny - 1);
            let cy1 = (((y + r - bounds[1]) / cell).floor() as usize).min(ny - 1);
            for cy in cy0..=cy1 {
                for cx in cx0..=cx1 {
                    cells[cy * nx + cx].push(i as u32);
                }
            }
        }
        Self {
            cell,
            x0: bounds[0],
            y0: bounds[1],
            nx,
            ny,
            cells,
        }
    }

    /// Indices (ascending, unique) of primitives whose footprint may come within `radius`
    /// of `(x, y)`.
    pub fn query(&self, x: f64, y: f64, radius: f64) -> Vec<u32> {
        let clamp = |v: f64, n: usize| (v.floor().max(0.0) as usize).min(n - 1);
        let cx0 = clamp((x - radius - self.x0) / self.cell, self.nx);
        let cx1 = clamp((x + radius - self.x0) / self.cell, self.nx);
        let cy0 = clamp((y - radius - self.y0) / self.cell, self.ny);
        let cy1 = clamp((y + radius - self.y0) / self.cell, self.ny);
        let mut out = Vec::new();
        for cy in cy0..=cy1 {
            for cx in cx0..=cx1 {
                out.extend_from_slice(&self.cells[cy * self.nx + cx]);
            }
        }
        out.sort_unstable();
        out.dedup();
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::rng::{Stream, clip_stream};

    #[test]
    fn street_keeps_the_carriageway_and_intersections_clear() {
        let cfg = StreetConfig::default();
        let route = Route::straight(600.0);
        let street = build_street(&cfg, &route, 0.0, 600.0, &mut clip_stream(2, 0, Stream::Street));
        assert!(!street.intersections.is_empty());
        assert!(street.prims.len() > 100);
        for p in &street.prims {
            let (x, y, r, _, z1) = p.shape.footprint();
            // Nothing on the carriageway taller than a kerb.
            if z1 > 0.2 {
                assert!(y.abs() + r.min(0.6) > cfg.road_half_width_m, "{p:?}");
            }
            let _ = x;
        }
        let grid = StaticGrid::new(&street.prims, 20.0);
        let near = grid.query(300.0, 0.0, 50.0);
        for (i, p) in street.prims.iter().enumerate() {
            let (x, y, r, _, _) = p.shape.footprint();
            let dist = ((x - 300.0).powi(2) + y * y).sqrt() - r;
            if dist < 50.0 {
                assert!(near.binary_search(&(i as u32)).is_ok());
            }
        }
    }
}
