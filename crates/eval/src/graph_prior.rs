//! The Graph Prior baseline (Pontes, Hays and Lucey, "Scene flow from point clouds with or
//! without learning", 3DV 2020), written from the paper's description: a non-learned, per-pair
//! optimisation of the flow `f_i` of every source point that minimises
//!
//! `E(F) = C(P + F, Q) + (λ / N) · Σ_{{i,j} ∈ G} w_ij ‖f_i − f_j‖²`
//!
//! where `C` is the symmetric Chamfer distance (mean squared distance of each warped source
//! point to its nearest target point, plus of each target point to its nearest warped source
//! point) and `G` the symmetric k-nearest-neighbour graph of the source points (an edge wherever
//! one point is among the other's `k` nearest, counted once) with weights
//! `w_ij = exp(−‖p_i − p_j‖² / σ²)`: the graph Laplacian prior, which asks nearby points to move
//! alike. The prior's null space is the flow that is constant on each connected component of
//! `G`, so as λ grows the minimiser tends to one translation per component (the one that best
//! fits the Chamfer term), not to the zero flow.
//!
//! The solver minimises the whole objective over all `N` flow vectors at once, by
//! majorisation–minimisation (the scheme of ICP): with every nearest-neighbour assignment of `C`
//! frozen at the current flow, `E` becomes a convex quadratic `Q` that lies on or above `E`
//! everywhere (a frozen neighbour is never nearer than the nearest one) and equals it at the
//! current flow. Each iteration minimises `Q` — a sparse `N × N` positive-definite system
//! `(D + (λ/N) L) F = R` (`D` the Chamfer term's diagonal, `L` the weighted graph Laplacian), one
//! for all three coordinates — by conjugate gradients warm-started at the current flow, so the
//! common mode of each component moves as far as the Chamfer term asks in one step. Every CG
//! iterate lowers `Q`, hence `E(F_new) ≤ Q(F_new) ≤ Q(F) = E(F)`: the objective never increases
//! (a step that would raise it in floating point is refused and the solver stops). It stops after
//! `iterations` steps, or when a step lowers `E` by less than `tolerance` of its value (a
//! fixed point of the assignment gives zero decrease). The flow starts at zero; the ego motion
//! is the rigid transform fitted to the final flow (Kabsch), for the odometry columns. Graph
//! Prior predicts no motion mask.

use cmflow_geometry::{PointIndex, Vec3, weighted_kabsch};
use cmflow_samples::Sample;

use crate::EvalError;
use crate::prediction::{Prediction, sample_points};

/// The most conjugate-gradient iterations per step: enough for the stiffest prior tuned on val
/// (the system's condition number grows like λ·k), and every iterate already lowers `E`.
const MAX_CG_ITERATIONS: usize = 2000;
/// CG stops when the residual has fallen by this factor.
const CG_RELATIVE_RESIDUAL: f64 = 1e-10;

/// The σ of the edge weights `exp(−d² / σ²)`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum EdgeSigma {
    /// A fixed σ in metres (`f64::INFINITY`: every edge weighs 1).
    Metres(f64),
    /// σ = this factor × the median edge length of the pair's own source graph, so the weights
    /// keep a sparse radar cloud connected whatever its density (`f64::INFINITY`: every edge
    /// weighs 1).
    MedianEdge(f64),
}

/// Settings of [`graph_prior`]. The defaults of λ, k and σ were chosen on the `demo` preset's
/// **val** split (seed 1) only, never on test, from λ ∈ {10², …, 10⁶} × k ∈ {4, 8, 16, 32} ×
/// σ ∈ {1 m, 1, 2, 4 × the median edge, ∞} (`crates/eval/examples/graph_prior_grid.rs`). Val
/// EPE fell with every step towards a stiffer, better connected graph and levelled off at
/// 0.297 m once the whole cloud moves as one translation (λ ≥ 10⁴ with k = 16 and unit
/// weights): still worse than the zero flow (0.260 m) on val, whose ego motion is slow. The
/// solver is not what holds it back: on every val pair its output has a lower objective than
/// the ground-truth flow, whose Chamfer term is barely below the zero flow's (mean 10.63 vs
/// 10.67 m²: consecutive radar scans hit different scatterers ~2 m apart). Scored once on
/// test with these defaults: EPE 0.281 m, against 0.558 m for the zero flow.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct GraphPriorConfig {
    /// The most majorisation–minimisation steps (each one a CG solve over all flow vectors).
    pub iterations: usize,
    /// Neighbours per point in the graph, before it is made symmetric; 16 was best on val.
    pub k: usize,
    /// λ, the weight of the graph prior against the Chamfer term (per point, see the module
    /// docs); 10⁵ was best on val (10⁴ to 10⁶ score alike there).
    pub lambda: f64,
    /// σ of the edge weights; ∞ (every edge weighs 1) was best on val.
    pub sigma: EdgeSigma,
    /// Stop when a step lowers the objective by less than this fraction of its value.
    pub tolerance: f64,
}

impl Default for GraphPriorConfig {
    fn default() -> Self {
        Self {
            iterations: 50,
            k: 16,
            lambda: 1e5,
            sigma: EdgeSigma::Metres(f64::INFINITY),
            tolerance: 1e-6,
        }
    }
}

/// The outcome of [`graph_prior`].
#[derive(Clone, Debug, PartialEq)]
pub struct GraphPriorResult {
    /// `[N, 3]` flow of the source points.
    pub flow: Vec<[f32; 3]>,
    /// The objective after each accepted step, starting with the zero flow's.
    pub objective: Vec<f64>,
}

/// An undirected edge of the source graph (`i < j`).
#[derive(Clone, Copy, Debug)]
struct Edge {
    i: usize,
    j: usize,
    w: f64,
}

fn to_vec3(cloud: &'static str, points: &[[f32; 3]]) -> Result<Vec<Vec3>, EvalError> {
    crate::baseline::finite_points("Graph Prior", cloud, points)
}

/// The symmetric k-NN graph of `src`: `{i, j}` is an edge when either point is among the
/// other's `k` nearest, listed once.
fn graph(src: &[Vec3], k: usize, sigma: EdgeSigma) -> Result<Vec<Edge>, EvalError> {
    let index = PointIndex::new(src)?;
    let mut pairs: Vec<(usize, usize, f64)> = Vec::with_capacity(src.len() * k);
    for (i, p) in src.iter().enumerate() {
        // k + 1: the point itself is its own nearest neighbour (a duplicate point may come
        // first instead, which is why the filter is on the index).
        for nb in index.k_nearest(p, k + 1).into_iter().filter(|nb| nb.index != i).take(k) {
            pairs.push((i.min(nb.index), i.max(nb.index), nb.distance));
        }
    }
    pairs.sort_by_key(|a| (a.0, a.1));
    pairs.dedup_by_key(|a| (a.0, a.1));
    let sigma = match sigma {
        EdgeSigma::Metres(s) => s,
        EdgeSigma::MedianEdge(factor) => {
            let mut lengths: Vec<f64> = pairs.iter().map(|p| p.2).collect();
            lengths.sort_by(f64::total_cmp);
            // All points equal (or one point): any positive σ gives weight 1.
            let median = lengths.get(lengths.len() / 2).copied().unwrap_or(1.0);
            factor * if median > 0.0 { median } else { 1.0 }
        }
    };
    Ok(pairs
        .into_iter()
        .map(|(i, j, d)| Edge {
            i,
            j,
            w: if sigma.is_infinite() {
                1.0
            } else {
                (-(d * d) / (sigma * sigma)).exp()
            },
        })
        .collect())
}

/// The objective at a flow, and the nearest-neighbour assignments that define its quadratic
/// majoriser there.
struct Evaluation {
    energy: f64,
    /// Per source point, the index of the target nearest to its warped position.
    to_target: Vec<usize>,
    /// Per target point, the index of the nearest warped source point.
    to_source: Vec<usize>,
}

/// One pair's problem: the clouds, the target's index and the graph.
struct Problem {
    src: Vec<Vec3>,
    dst: Vec<Vec3>,
    dst_index: PointIndex,
    edges: Vec<Edge>,
    /// λ / N, the weight of each edge term.
    edge_weight: f64,
}

impl Problem {
    fn new(source: &[[f32; 3]], target: &[[f32; 3]], config: &GraphPriorConfig) -> Result<Self, EvalError> {
        check_config(config)?;
        if source.is_empty() || target.is_empty() {
            return Err(EvalError::BaselineEmpty {
                method: "Graph Prior",
                source_points: source.len(),
                target_points: target.len(),
            });
        }
        let (src, dst) = (to_vec3("source", source)?, to_vec3("target", target)?);
        let dst_index = PointIndex::new(&dst)?;
        let edges = graph(&src, config.k, config.sigma)?;
        let edge_weight = config.lambda / src.len() as f64;
        Ok(Self {
            src,
            dst,
            dst_index,
            edges,
            edge_weight,
        })
    }

    fn evaluate(&self, flow: &[Vec3]) -> Result<Evaluation, EvalError> {
        let (n, m) = (self.src.len() as f64, self.dst.len() as f64);
        let warped: Vec<Vec3> = self.src.iter().zip(flow).map(|(p, f)| p + f).collect();
        let mut energy = 0.0;
        let mut to_target = Vec::with_capacity(warped.len());
        for w in &warped {
            // The index holds at least one point (checked in `new`).
            let nb = self.dst_index.nearest(w).map_or(0, |nb| nb.index);
            energy += (w - self.dst[nb]).norm_squared() / n;
            to_target.push(nb);
        }
        let warped_index = PointIndex::new(&warped)?;
        let mut to_source = Vec::with_capacity(self.dst.len());
        for q in &self.dst {
            let nb = warped_index.nearest(q).map_or(0, |nb| nb.index);
            energy += (warped[nb] - q).norm_squared() / m;
            to_source.push(nb);
        }
        energy += self.prior(flow);
        Ok(Evaluation {
            energy,
            to_target,
            to_source,
        })
    }

    fn prior(&self, flow: &[Vec3]) -> f64 {
        self.edges
            .iter()
            .map(|e| self.edge_weight * e.w * (flow[e.i] - flow[e.j]).norm_squared())
            .sum()
    }

    /// `y = (D + (λ/N) L) x`.
    fn apply(&self, diag: &[f64], x: &[Vec3], y: &mut [Vec3]) {
        for ((y, d), x) in y.iter_mut().zip(diag).zip(x) {
            *y = *d * x;
        }
        for e in &self.edges {
            let d = self.edge_weight * e.w * (x[e.i] - x[e.j]);
            y[e.i] += d;
            y[e.j] -= d;
        }
    }

    /// The minimiser of the quadratic majoriser at `flow` (assignments of `at`), by
    /// Jacobi-preconditioned conjugate gradients started at `flow`.
    fn minimise_majoriser(&self, flow: &[Vec3], at: &Evaluation) -> Vec<Vec3> {
        let (n, m) = (self.src.len() as f64, self.dst.len() as f64);
        // Half the gradient of Q is D F − R + (λ/N) L F, with D and R from the two Chamfer
        // directions.
        let mut diag = vec![1.0 / n; self.src.len()];
        let mut rhs: Vec<Vec3> = self
            .src
            .iter()
            .zip(&at.to_target)
            .map(|(p, &t)| (self.dst[t] - p) / n)
            .collect();
        for (q, &s) in self.dst.iter().zip(&at.to_source) {
            diag[s] += 1.0 / m;
            rhs[s] += (q - self.src[s]) / m;
        }
        let mut precond = diag.clone();
        for e in &self.edges {
            precond[e.i] += self.edge_weight * e.w;
            precond[e.j] += self.edge_weight * e.w;
        }
        let dot = |a: &[Vec3], b: &[Vec3]| a.iter().zip(b).map(|(a, b)| a.dot(b)).sum::<f64>();
        let mut x = flow.to_vec();
        let mut ax = vec![Vec3::zeros(); x.len()];
        self.apply(&diag, &x, &mut ax);
        let mut r: Vec<Vec3> = rhs.iter().zip(&ax).map(|(b, a)| b - a).collect();
        let mut z: Vec<Vec3> = r.iter().zip(&precond).map(|(r, p)| r / *p).collect();
        let mut p = z.clone();
        let mut rz = dot(&r, &z);
        let stop = CG_RELATIVE_RESIDUAL * dot(&r, &r).sqrt();
        let mut ap = ax;
        for _ in 0..MAX_CG_ITERATIONS {
            if dot(&r, &r).sqrt() <= stop || rz <= 0.0 {
                break;
            }
            self.apply(&diag, &p, &mut ap);
            let pap = dot(&p, &ap);
            if pap <= 0.0 || !pap.is_finite() {
                break;
            }
            let alpha = rz / pap;
            for ((x, r), (p, ap)) in x.iter_mut().zip(r.iter_mut()).zip(p.iter().zip(&ap)) {
                *x += alpha * p;
                *r -= alpha * ap;
            }
            for ((z, r), c) in z.iter_mut().zip(&r).zip(&precond) {
                *z = r / *c;
            }
            let rz_next = dot(&r, &z);
            let beta = rz_next / rz;
            rz = rz_next;
            for (p, z) in p.iter_mut().zip(&z) {
                *p = z + beta * *p;
            }
        }
        x
    }
}

fn check_config(config: &GraphPriorConfig) -> Result<(), EvalError> {
    // σ may be infinite (unit weights), never NaN, zero or negative.
    let sigma_ok = match config.sigma {
        EdgeSigma::Metres(s) | EdgeSigma::MedianEdge(s) => s > 0.0,
    };
    let ok = config.iterations > 0
        && config.k > 0
        && config.lambda.is_finite()
        && config.lambda >= 0.0
        && sigma_ok
        && config.tolerance.is_finite()
        && config.tolerance >= 0.0;
    if ok {
        Ok(())
    } else {
        Err(EvalError::BaselineConfig {
            method: "Graph Prior",
            config: format!("{config:?}"),
        })
    }
}

/// Optimises the flow of `source` towards `target` (see the module docs).
pub fn graph_prior(
    source: &[[f32; 3]],
    target: &[[f32; 3]],
    config: &GraphPriorConfig,
) -> Result<GraphPriorResult, EvalError> {
    let problem = Problem::new(source, target, config)?;
    let mut flow = vec![Vec3::zeros(); problem.src.len()];
    let mut current = problem.evaluate(&flow)?;
    let mut history = vec![current.energy];
    for _ in 0..config.iterations {
        let trial = problem.minimise_majoriser(&flow, &current);
        let next = problem.evaluate(&trial)?;
        // The majoriser guarantees `next ≤ current` in exact arithmetic; refuse a rounding
        // increase (or a non-finite result) and stop there.
        if next.energy.is_nan() || next.energy > current.energy {
            break;
        }
        let decrease = current.energy - next.energy;
        (flow, current) = (trial, next);
        history.push(current.energy);
        if decrease <= config.tolerance * history[history.len() - 2] {
            break;
        }
    }
    Ok(GraphPriorResult {
        flow: flow.iter().map(|f| [f.x as f32, f.y as f32, f.z as f32]).collect(),
        objective: history,
    })
}

/// The objective `E` (module docs) of `flow` (`[N, 3]`, one vector per source point) under
/// `config`: what [`graph_prior`] lowers, for checking a solution against another flow (the
/// ground truth, say).
pub fn graph_prior_objective(
    source: &[[f32; 3]],
    target: &[[f32; 3]],
    flow: &[[f32; 3]],
    config: &GraphPriorConfig,
) -> Result<f64, EvalError> {
    let problem = Problem::new(source, target, config)?;
    if flow.len() != source.len() {
        return Err(EvalError::BaselineConfig {
            method: "Graph Prior",
            config: format!("{} flow vectors for {} source points", flow.len(), source.len()),
        });
    }
    let flow = to_vec3("flow", flow)?;
    Ok(problem.evaluate(&flow)?.energy)
}

/// The Graph Prior baseline on a sample: its flow, no mask, and the rigid transform fitted to
/// the flow (for RTE/RAE and odometry).
pub fn graph_prior_baseline(sample: &Sample, config: &GraphPriorConfig) -> Result<Prediction, EvalError> {
    let p1 = sample_points(sample);
    let p2 = cmflow_samples::cloud_xyz(&sample.pc2);
    let result = graph_prior(&p1, &p2, config)?;
    let src = to_vec3("source", &p1)?;
    let dst: Vec<Vec3> = src
        .iter()
        .zip(&result.flow)
        .map(|(p, f)| p + Vec3::new(f[0].into(), f[1].into(), f[2].into()))
        .collect();
    let transform = weighted_kabsch(&src, &dst, &vec![1.0; src.len()])
        .ok()
        .map(|t| t.to_row_major().map(|v| v as f32));
    Ok(Prediction {
        flow: result.flow,
        pred_static: None,
        transform,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A small structured cloud (a grid on two planes), so nearest neighbours are unambiguous.
    fn cloud() -> Vec<[f32; 3]> {
        let mut v = Vec::new();
        for i in 0..6 {
            for j in 0..5 {
                v.push([10.0 + i as f32 * 0.8, -2.0 + j as f32 * 0.9, 0.0]);
                v.push([12.0 + j as f32 * 0.7, 3.0, 0.5 + i as f32 * 0.6]);
            }
        }
        v
    }

    /// A radar-like sparse cloud: `n` points spread over 60 m × 60 m ahead of the sensor, 3 m
    /// high (a fixed xorshift sequence, so the test is deterministic).
    fn sparse_cloud(n: usize, seed: u64) -> Vec<[f32; 3]> {
        let mut s = seed;
        let mut uniform = move || {
            s ^= s << 13;
            s ^= s >> 7;
            s ^= s << 17;
            (s >> 11) as f64 / (1u64 << 53) as f64
        };
        (0..n)
            .map(|_| {
                [
                    (5.0 + 60.0 * uniform()) as f32,
                    (-30.0 + 60.0 * uniform()) as f32,
                    (-1.0 + 3.0 * uniform()) as f32,
                ]
            })
            .collect()
    }

    /// `p ↦ R_z(yaw) p + t`.
    fn rigid(points: &[[f32; 3]], yaw: f64, t: [f64; 3]) -> Vec<[f32; 3]> {
        let (s, c) = yaw.sin_cos();
        points
            .iter()
            .map(|p| {
                let (x, y, z) = (f64::from(p[0]), f64::from(p[1]), f64::from(p[2]));
                [
                    (c * x - s * y + t[0]) as f32,
                    (s * x + c * y + t[1]) as f32,
                    (z + t[2]) as f32,
                ]
            })
            .collect()
    }

    fn energy(src: &[[f32; 3]], dst: &[[f32; 3]], flow: &[[f32; 3]], config: &GraphPriorConfig) -> f64 {
        graph_prior_objective(src, dst, flow, config).unwrap()
    }

    fn difference(a: &[[f32; 3]], b: &[[f32; 3]]) -> Vec<[f32; 3]> {
        a.iter()
            .zip(b)
            .map(|(a, b)| [a[0] - b[0], a[1] - b[1], a[2] - b[2]])
            .collect()
    }

    #[test]
    fn recovers_a_rigid_translation_to_a_centimetre() {
        let src = cloud();
        let t = [0.12f32, -0.08, 0.03];
        let dst: Vec<[f32; 3]> = src.iter().map(|p| [p[0] + t[0], p[1] + t[1], p[2] + t[2]]).collect();
        for lambda in [1.0, 1e4] {
            let config = GraphPriorConfig {
                lambda,
                ..GraphPriorConfig::default()
            };
            let r = graph_prior(&src, &dst, &config).unwrap();
            for (i, f) in r.flow.iter().enumerate() {
                let err = ((f[0] - t[0]).powi(2) + (f[1] - t[1]).powi(2) + (f[2] - t[2]).powi(2)).sqrt();
                assert!(err < 0.01, "λ {lambda}, point {i}: flow {f:?}, error {err} m");
            }
        }
    }

    /// The regression of the issue: with a stiff prior on a sparse cloud the solver must still
    /// move the common mode (the old per-point diagonal step could not), reaching an objective
    /// no higher than the true flow's.
    #[test]
    fn a_stiff_prior_on_a_sparse_cloud_reaches_the_true_flows_objective() {
        for (seed, n) in [(7u64, 60usize), (11, 100), (23, 150)] {
            let src = sparse_cloud(n, seed);
            for (yaw, t) in [(0.0, [0.9, -0.4, 0.05]), (0.4f64.to_radians(), [1.1, 0.3, -0.02])] {
                let dst = rigid(&src, yaw, t);
                let truth = difference(&dst, &src);
                for (lambda, k, sigma) in [
                    (1e4, 8, EdgeSigma::MedianEdge(1.0)),
                    (1e6, 8, EdgeSigma::MedianEdge(1.0)),
                    (1e5, 16, EdgeSigma::Metres(f64::INFINITY)),
                ] {
                    let config = GraphPriorConfig {
                        lambda,
                        k,
                        sigma,
                        ..GraphPriorConfig::default()
                    };
                    let r = graph_prior(&src, &dst, &config).unwrap();
                    let (found, true_energy) = (
                        energy(&src, &dst, &r.flow, &config),
                        energy(&src, &dst, &truth, &config),
                    );
                    assert!(
                        found <= true_energy + 1e-9,
                        "seed {seed}, yaw {yaw}, λ {lambda}: E(solver) {found} > E(truth) {true_energy}; {:?}",
                        r.objective
                    );
                    assert!((found - r.objective.last().unwrap()).abs() <= 1e-6 * (1.0 + found));
                    // Far from the zero flow (EPE ~1 m): the flow is the motion, to a centimetre
                    // for a translation; the yaw's share (up to 0.45 m here) is what a stiff
                    // prior smooths away.
                    let mean_error = r
                        .flow
                        .iter()
                        .zip(&truth)
                        .map(|(f, g)| {
                            let d = [f[0] - g[0], f[1] - g[1], f[2] - g[2]];
                            (d[0] * d[0] + d[1] * d[1] + d[2] * d[2]).sqrt()
                        })
                        .sum::<f32>()
                        / n as f32;
                    let bound = if yaw == 0.0 { 0.01 } else { 0.3 };
                    assert!(
                        mean_error < bound,
                        "seed {seed}, yaw {yaw}, λ {lambda}: EPE {mean_error} m"
                    );
                }
            }
        }
    }

    /// A huge λ gives one translation per connected component of the graph, not zero flow.
    #[test]
    fn a_huge_lambda_gives_a_translation_per_component() {
        let a = cloud();
        let b: Vec<[f32; 3]> = a.iter().map(|p| [p[0] + 40.0, p[1], p[2]]).collect();
        let (ta, tb) = ([0.25f32, 0.0, 0.0], [0.0f32, -0.3, 0.1]);
        let src: Vec<[f32; 3]> = a.iter().chain(&b).copied().collect();
        let dst: Vec<[f32; 3]> = a
            .iter()
            .map(|p| [p[0] + ta[0], p[1] + ta[1], p[2] + ta[2]])
            .chain(b.iter().map(|p| [p[0] + tb[0], p[1] + tb[1], p[2] + tb[2]]))
            .collect();
        let config = GraphPriorConfig {
            lambda: 1e8,
            k: 4,
            ..GraphPriorConfig::default()
        };
        let r = graph_prior(&src, &dst, &config).unwrap();
        for (i, f) in r.flow.iter().enumerate() {
            let t = if i < a.len() { ta } else { tb };
            let err = ((f[0] - t[0]).powi(2) + (f[1] - t[1]).powi(2) + (f[2] - t[2]).powi(2)).sqrt();
            assert!(err < 0.01, "point {i}: flow {f:?}, expected {t:?}");
        }
    }

    #[test]
    fn the_objective_never_increases() {
        let src = cloud();
        // Two groups moving differently, plus a target point nobody matches.
        let mut dst: Vec<[f32; 3]> = src
            .iter()
            .map(|p| {
                if p[2] == 0.0 {
                    [p[0] + 0.3, p[1], p[2]]
                } else {
                    [p[0], p[1] - 0.2, p[2]]
                }
            })
            .collect();
        dst.push([30.0, 0.0, 0.0]);
        for lambda in [1.0, 1e4] {
            let config = GraphPriorConfig {
                lambda,
                tolerance: 0.0,
                ..GraphPriorConfig::default()
            };
            let r = graph_prior(&src, &dst, &config).unwrap();
            assert!(r.objective.len() > 1, "{} accepted steps", r.objective.len());
            assert!(r.objective.windows(2).all(|w| w[1] <= w[0]), "{:?}", r.objective);
            // Lower, and no higher than at the two groups' own motions (the unmatched target
            // point's term dominates the objective either way).
            let truth = difference(&dst[..src.len()], &src);
            let true_energy = energy(&src, &dst, &truth, &config);
            assert!(r.objective.last().unwrap() < &r.objective[0], "{:?}", r.objective);
            assert!(
                *r.objective.last().unwrap() <= true_energy + 1e-9,
                "{:?} vs {true_energy}",
                r.objective
            );
            assert!(r.flow.iter().flatten().all(|v| v.is_finite()));
        }
        // And on noisy sparse clouds whose points do not correspond one to one.
        for seed in [3u64, 5, 9] {
            let src = sparse_cloud(120, seed);
            let mut dst = rigid(&sparse_cloud(120, seed), 0.01, [0.8, 0.2, 0.0]);
            dst.truncate(100);
            dst.extend(sparse_cloud(30, seed + 100));
            for (k, lambda, sigma) in [
                (4, 1.0, EdgeSigma::Metres(1.0)),
                (8, 1e3, EdgeSigma::MedianEdge(1.0)),
                (16, 1e5, EdgeSigma::MedianEdge(f64::INFINITY)),
            ] {
                let config = GraphPriorConfig {
                    k,
                    lambda,
                    sigma,
                    tolerance: 0.0,
                    ..GraphPriorConfig::default()
                };
                let r = graph_prior(&src, &dst, &config).unwrap();
                assert!(r.objective.len() > 1, "{:?}", r.objective);
                assert!(r.objective.windows(2).all(|w| w[1] <= w[0]), "{:?}", r.objective);
            }
        }
    }

    #[test]
    fn the_graph_is_symmetric_and_listed_once() {
        let src: Vec<Vec3> = sparse_cloud(80, 13)
            .iter()
            .map(|p| Vec3::new(p[0].into(), p[1].into(), p[2].into()))
            .collect();
        let k = 3;
        let edges = graph(&src, k, EdgeSigma::MedianEdge(1.0)).unwrap();
        let mut pairs: Vec<(usize, usize)> = edges.iter().map(|e| (e.i, e.j)).collect();
        assert!(pairs.iter().all(|&(i, j)| i < j));
        let len = pairs.len();
        pairs.sort_unstable();
        pairs.dedup();
        assert_eq!(pairs.len(), len, "an edge listed twice");
        // Every point keeps its k nearest, whichever side of the edge it is on.
        let index = PointIndex::new(&src).unwrap();
        for (i, p) in src.iter().enumerate() {
            for nb in index.k_nearest(p, k + 1).into_iter().filter(|nb| nb.index != i).take(k) {
                assert!(pairs.binary_search(&(i.min(nb.index), i.max(nb.index))).is_ok());
            }
        }
        // σ at the median edge length: the median edge weighs e⁻¹, none vanishes at k = 3.
        let mut w: Vec<f64> = edges.iter().map(|e| e.w).collect();
        w.sort_by(f64::total_cmp);
        assert!((w[w.len() / 2] - (-1.0f64).exp()).abs() < 0.05, "{}", w[w.len() / 2]);
    }

    #[test]
    fn bad_input_is_an_error() {
        let src = cloud();
        assert!(graph_prior(&[], &src, &GraphPriorConfig::default()).is_err());
        let mut nan = src.clone();
        nan[3][1] = f32::NAN;
        let err = graph_prior(&nan, &src, &GraphPriorConfig::default()).unwrap_err();
        assert!(err.to_string().contains("source point 3"), "{err}");
        for bad in [
            GraphPriorConfig {
                lambda: -1.0,
                ..GraphPriorConfig::default()
            },
            GraphPriorConfig {
                sigma: EdgeSigma::Metres(0.0),
                ..GraphPriorConfig::default()
            },
            GraphPriorConfig {
                sigma: EdgeSigma::MedianEdge(f64::NAN),
                ..GraphPriorConfig::default()
            },
        ] {
            assert!(graph_prior(&src, &src, &bad).is_err(), "{bad:?}");
        }
        // One point and no edges is fine.
        let r = graph_prior(&src[..1], &src[..1], &GraphPriorConfig::default()).unwrap();
        assert_eq!(r.flow, vec![[0.0; 3]]);
    }
}
