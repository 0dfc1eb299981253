//! Tuning driver of the Graph Prior baseline: scores a grid of λ, k and σ on a store's **val**
//! split (with the zero flow for reference), or, with `test`, the defaults and the zero flow on
//! the test split once.
//!
//! ```text
//! cargo run --release -p cmflow-eval --example graph_prior_grid -- STORE val
//! cargo run --release -p cmflow-eval --example graph_prior_grid -- STORE val objective
//! cargo run --release -p cmflow-eval --example graph_prior_grid -- STORE test
//! ```

use std::time::Instant;

use cmflow_eval::graph_prior::{EdgeSigma, graph_prior, graph_prior_objective};
use cmflow_eval::{GraphPriorConfig, Prediction, Summary, evaluate_sample, graph_prior_baseline};
use cmflow_samples::{Sample, SampleStore};
use cmflow_vod::Split;

type Result<T> = std::result::Result<T, Box<dyn std::error::Error>>;

const IDENTITY: [f32; 16] = [
    1.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 1.0,
];

/// The metrics of the library (`evaluate_sample`, `Summary`), as `cmflow eval` scores.
fn summarise(samples: &[Sample], predictions: &[Prediction]) -> Result<Summary> {
    let frames = samples
        .iter()
        .zip(predictions)
        .map(|(s, p)| evaluate_sample(s, p))
        .collect::<std::result::Result<Vec<_>, _>>()?;
    Ok(Summary::from_frames(&frames)?)
}

fn zero_flow(s: &Sample) -> Prediction {
    Prediction {
        flow: vec![[0.0; 3]; s.pc1.len()],
        pred_static: None,
        transform: Some(IDENTITY),
    }
}

fn opt(v: Option<f64>) -> String {
    v.map_or("–".into(), |v| format!("{v:.4}"))
}

fn line(label: &str, s: &Summary, seconds_per_pair: f64) {
    println!(
        "{label:<44} EPE {:.5}  AccS {:.3}  AccR {:.3}  RNE {:.4}  MRNE {}  SRNE {}  RTE {}  RAE {}  {:.1} ms/pair",
        s.epe,
        s.acc_s,
        s.acc_r,
        s.rne,
        opt(s.mrne),
        opt(s.srne),
        opt(s.rte_m),
        opt(s.rae_deg),
        seconds_per_pair * 1e3
    );
}

fn score(samples: &[Sample], config: &GraphPriorConfig) -> Result<(Summary, f64)> {
    let start = Instant::now();
    let predictions = samples
        .iter()
        .map(|s| graph_prior_baseline(s, config))
        .collect::<std::result::Result<Vec<_>, _>>()?;
    let seconds = start.elapsed().as_secs_f64() / samples.len() as f64;
    Ok((summarise(samples, &predictions)?, seconds))
}

/// Per configuration, the mean objective at the zero flow, at the solver's output and at the
/// ground-truth flow, and on how many pairs the solver got no higher than the ground truth.
fn objectives(samples: &[Sample]) -> Result<()> {
    for (lambda, k, sigma) in [
        (1e2, 8, EdgeSigma::MedianEdge(1.0)),
        (1e4, 8, EdgeSigma::MedianEdge(1.0)),
        (1e4, 16, EdgeSigma::MedianEdge(f64::INFINITY)),
        (1e6, 16, EdgeSigma::MedianEdge(f64::INFINITY)),
    ] {
        let config = GraphPriorConfig {
            lambda,
            k,
            sigma,
            ..GraphPriorConfig::default()
        };
        let (mut zero, mut found, mut truth, mut no_higher, mut steps) = (0.0, 0.0, 0.0, 0, 0);
        for s in samples {
            let p1 = cmflow_samples::cloud_xyz(&s.pc1);
            let p2 = cmflow_samples::cloud_xyz(&s.pc2);
            let gt = s.gt_flow.as_ref().ok_or("no ground-truth flow")?;
            let r = graph_prior(&p1, &p2, &config)?;
            let e_gt = graph_prior_objective(&p1, &p2, gt, &config)?;
            let e = *r.objective.last().ok_or("empty history")?;
            zero += r.objective[0];
            found += e;
            truth += e_gt;
            no_higher += usize::from(e <= e_gt + 1e-9);
            steps += r.objective.len() - 1;
        }
        let n = samples.len() as f64;
        println!(
            "λ {lambda:e} k {k} σ {sigma:?}: mean E(0) {:.4}  E(solver) {:.4}  E(gt) {:.4}  solver ≤ gt on {no_higher}/{} pairs, {:.1} steps",
            zero / n,
            found / n,
            truth / n,
            samples.len(),
            steps as f64 / n
        );
    }
    Ok(())
}

fn main() -> Result<()> {
    let args: Vec<String> = std::env::args().collect();
    let (store, split, objective) = match args.as_slice() {
        [_, store, split] => (store, split, false),
        [_, store, split, o] if o == "objective" => (store, split, true),
        _ => return Err("usage: graph_prior_grid STORE val|test [objective]".into()),
    };
    let split = match split.as_str() {
        "val" => Split::Val,
        "test" => Split::Test,
        other => return Err(format!("split {other}: val or test").into()),
    };
    let samples = SampleStore::new(store).load_split(split, None)?;
    if samples.is_empty() {
        return Err(format!("{store}: no {split:?} samples").into());
    }
    let points: usize = samples.iter().map(|s| s.pc1.len()).sum();
    println!(
        "{split:?}: {} pairs, {:.0} source points per pair",
        samples.len(),
        points as f64 / samples.len() as f64
    );
    if objective {
        return objectives(&samples);
    }
    let zero: Vec<Prediction> = samples.iter().map(zero_flow).collect();
    line("zero flow", &summarise(&samples, &zero)?, 0.0);
    if split == Split::Test {
        // Test is scored once, with the defaults chosen on val.
        let config = GraphPriorConfig::default();
        let (summary, seconds) = score(&samples, &config)?;
        line(&format!("Graph Prior default {config:?}"), &summary, seconds);
        return Ok(());
    }
    let sigmas = [
        EdgeSigma::Metres(1.0),
        EdgeSigma::MedianEdge(1.0),
        EdgeSigma::MedianEdge(2.0),
        EdgeSigma::MedianEdge(4.0),
        EdgeSigma::MedianEdge(f64::INFINITY),
    ];
    for lambda in [1e2, 1e3, 1e4, 1e5, 1e6] {
        for k in [4, 8, 16, 32] {
            for sigma in sigmas {
                let config = GraphPriorConfig {
                    lambda,
                    k,
                    sigma,
                    ..GraphPriorConfig::default()
                };
                let (summary, seconds) = score(&samples, &config)?;
                line(&format!("λ {lambda:e} k {k} σ {sigma:?}"), &summary, seconds);
            }
        }
    }
    Ok(())
}
