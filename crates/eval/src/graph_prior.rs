//! The Graph Prior baseline (Pontes, Hays and Lucey, "Scene flow from point clouds with or
//! without learning", 3DV 2020), written from the paper's description: a non-learned, per-pair
//! optimisation of the flow `f_i` of every source point that minimises
//!
//! `E(F) = C(P + F, Q) + (λ / N) · Σ_{(i,j) ∈ G} w_ij ‖f_i − f_j‖²`
//!
//! where `C` is the symmetric Chamfer distance (mean squared distance of each warped source
//! point to its nearest target point, plus of each target point to its nearest warped source
//! point) and `G` the k-nearest-neighbour graph of the source points with weights
//! `w_ij = exp(−‖p_i − p_j‖² / σ²)`: the graph Laplacian prior, which asks nearby points to move
//! alike. Gradient descent with a backtracking step: a step is taken only when it lowers `E`
//! (else the step halves), so `E` never increases. The flow starts at zero; the ego motion is
//! the rigid transform fitted to the final flow (Kabsch), for the odometry columns. Graph Prior
//! predicts no motion mask.

use cmflow_geometry::{PointIndex, Vec3, weighted_kabsch};
use cmflow_samples::Sample;

use crate::EvalError;
use crate::prediction::{Prediction, sample_points};

/// Settings of [`graph_prior`]. Defaults: see each field; the smoothness weight and the
/// iteration count were chosen on the `demo` preset's **val** split (docs/results.md), never
/// on test, from λ ∈ {0.1, 1, 10, 100, 300, 1000, 10⁴} × {50, 150, 400} steps. Every setting
/// scored worse than no flow at all on that split (val EPE 0.33 m): on sparse radar the Chamfer
/// term pulls points to wrong nearest neighbours, and the val split prefers the stiffest prior
/// and the fewest steps (larger λ only tends to the zero flow).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct GraphPriorConfig {
    /// Optimisation steps (accepted or not); 50 was best on val (150 and 400 fit the Chamfer
    /// term further and score worse).
    pub iterations: usize,
    /// Neighbours per point in the graph (the paper's choice is a small k; 8 matches the
    /// smoothness loss of the learned models).
    pub k: usize,
    /// λ, the weight of the graph prior against the Chamfer term (per point, see the module
    /// docs); 10⁴ was best on val.
    pub lambda: f64,
    /// σ of the edge weights (m): neighbours farther than ~2σ barely constrain each other.
    pub sigma_m: f64,
    /// The first step, as a fraction of the per-point Newton step (gradient over the diagonal
    /// of the Hessian); halved on a rejected step, grown by 1.5 (up to 1) on an accepted one.
    pub step: f64,
}

impl Default for GraphPriorConfig {
    fn default() -> Self {
        Self {
            iterations: 50,
            k: 8,
            lambda: 1e4,
            sigma_m: 1.0,
            step: 0.5,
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

/// An edge of the source graph.
struct Edge {
    i: usize,
    j: usize,
    w: f64,
}

fn to_vec3(cloud: &'static str, points: &[[f32; 3]]) -> Result<Vec<Vec3>, EvalError> {
    crate::baseline::finite_points("Graph Prior", cloud, points)
}

fn graph(src: &[Vec3], k: usize, sigma: f64) -> Result<Vec<Edge>, EvalError> {
    let index = PointIndex::new(src)?;
    let mut edges = Vec::new();
    for (i, p) in src.iter().enumerate() {
        // k + 1: the point itself is its own nearest neighbour.
        for nb in index.k_nearest(p, k + 1).into_iter().filter(|nb| nb.index != i).take(k) {
            let w = (-(nb.distance * nb.distance) / (sigma * sigma)).exp();
            edges.push(Edge { i, j: nb.index, w });
        }
    }
    Ok(edges)
}

/// The objective, its gradient with respect to each flow vector, and the diagonal of its
/// Hessian for the current nearest-neighbour assignment (the step's preconditioner).
struct Evaluation {
    energy: f64,
    grad: Vec<Vec3>,
    curvature: Vec<f64>,
}

fn objective(
    src: &[Vec3],
    dst: &[Vec3],
    dst_index: &PointIndex,
    flow: &[Vec3],
    edges: &[Edge],
    lambda: f64,
) -> Evaluation {
    let n = src.len() as f64;
    let m = dst.len() as f64;
    let warped: Vec<Vec3> = src.iter().zip(flow).map(|(p, f)| p + f).collect();
    let mut grad = vec![Vec3::zeros(); src.len()];
    let mut curvature = vec![0.0; src.len()];
    let mut energy = 0.0;
    // Source → target: each warped point to its nearest target.
    for (i, w) in warped.iter().enumerate() {
        if let Some(nb) = dst_index.nearest(w) {
            let d = w - dst[nb.index];
            energy += d.norm_squared() / n;
            grad[i] += 2.0 * d / n;
            curvature[i] += 2.0 / n;
        }
    }
    // Target → source: each target to its nearest warped point (which gets the gradient).
    if let Ok(warped_index) = PointIndex::new(&warped) {
        for q in dst {
            if let Some(nb) = warped_index.nearest(q) {
                let d = warped[nb.index] - q;
                energy += d.norm_squared() / m;
                grad[nb.index] += 2.0 * d / m;
                curvature[nb.index] += 2.0 / m;
            }
        }
    }
    // The graph prior, per source point like the Chamfer terms (so λ weighs like against
    // like whatever the cloud's size).
    let l = lambda / n;
    for e in edges {
        let d = flow[e.i] - flow[e.j];
        energy += l * e.w * d.norm_squared();
        grad[e.i] += 2.0 * l * e.w * d;
        grad[e.j] -= 2.0 * l * e.w * d;
        curvature[e.i] += 2.0 * l * e.w;
        curvature[e.j] += 2.0 * l * e.w;
    }
    Evaluation {
        energy,
        grad,
        curvature,
    }
}

fn check_config(config: &GraphPriorConfig) -> Result<(), EvalError> {
    let ok = config.iterations > 0
        && config.k > 0
        && config.lambda.is_finite()
        && config.lambda >= 0.0
        && config.sigma_m.is_finite()
        && config.sigma_m > 0.0
        && config.step.is_finite()
        && config.step > 0.0;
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
    let edges = graph(&src, config.k, config.sigma_m)?;
    let mut flow = vec![Vec3::zeros(); src.len()];
    let mut current = objective(&src, &dst, &dst_index, &flow, &edges, config.lambda);
    let mut history = vec![current.energy];
    let mut step = config.step;
    for _ in 0..config.iterations {
        // A Newton step per point on the diagonal of the Hessian (the Chamfer and prior terms
        // differ in stiffness by two orders of magnitude), scaled by `step`.
        let trial: Vec<Vec3> = flow
            .iter()
            .zip(current.grad.iter().zip(&current.curvature))
            .map(|(f, (g, c))| f - step * g / c.max(1e-12))
            .collect();
        let next = objective(&src, &dst, &dst_index, &trial, &edges, config.lambda);
        if next.energy < current.energy {
            (flow, current) = (trial, next);
            history.push(current.energy);
            step = (step * 1.5).min(1.0);
        } else {
            step *= 0.5;
        }
        if step < 1e-9 {
            break;
        }
    }
    Ok(GraphPriorResult {
        flow: flow.iter().map(|f| [f.x as f32, f.y as f32, f.z as f32]).collect(),
        objective: history,
    })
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

    #[test]
    fn recovers_a_rigid_translation_to_a_centimetre() {
        let src = cloud();
        let t = [0.12f32, -0.08, 0.03];
        let dst: Vec<[f32; 3]> = src.iter().map(|p| [p[0] + t[0], p[1] + t[1], p[2] + t[2]]).collect();
        let config = GraphPriorConfig {
            iterations: 400,
            lambda: 1.0,
            ..GraphPriorConfig::default()
        };
        let r = graph_prior(&src, &dst, &config).unwrap();
        for (i, f) in r.flow.iter().enumerate() {
            let err = ((f[0] - t[0]).powi(2) + (f[1] - t[1]).powi(2) + (f[2] - t[2]).powi(2)).sqrt();
            assert!(err < 0.01, "point {i}: flow {f:?}, error {err} m");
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
        let config = GraphPriorConfig {
            iterations: 150,
            lambda: 1.0,
            ..GraphPriorConfig::default()
        };
        let r = graph_prior(&src, &dst, &config).unwrap();
        assert!(r.objective.len() > 10, "{} accepted steps", r.objective.len());
        assert!(r.objective.windows(2).all(|w| w[1] <= w[0]), "{:?}", r.objective);
        assert!(
            r.objective.last().unwrap() < &(0.9 * r.objective[0]),
            "{:?}",
            r.objective
        );
        assert!(r.flow.iter().flatten().all(|v| v.is_finite()));
    }

    #[test]
    fn bad_input_is_an_error() {
        let src = cloud();
        assert!(graph_prior(&[], &src, &GraphPriorConfig::default()).is_err());
        let mut nan = src.clone();
        nan[3][1] = f32::NAN;
        let err = graph_prior(&nan, &src, &GraphPriorConfig::default()).unwrap_err();
        assert!(err.to_string().contains("source point 3"), "{err}");
        let bad = GraphPriorConfig {
            lambda: -1.0,
            ..GraphPriorConfig::default()
        };
        assert!(graph_prior(&src, &src, &bad).is_err());
    }
}
