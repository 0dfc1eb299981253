//! `cmflow baseline icp|graph-prior|ego-oracle`: the non-learned references, scored exactly
//! like a model.

use std::path::PathBuf;

use cmflow_eval::{GraphPriorConfig, IcpConfig};
use cmflow_vod::Split;

use super::scoring::{self, Method};

#[derive(Clone, Copy, Debug, clap::ValueEnum)]
pub enum Which {
    /// Point-to-point ICP between pc1 and pc2; flow = the rigid flow of its transform.
    Icp,
    /// Graph Prior (Pontes et al., 3DV 2020): per-pair optimisation of every point's flow,
    /// Chamfer distance plus a graph-Laplacian smoothness prior; ego motion fitted to the flow.
    GraphPrior,
    /// The recorded ego motion as every point's flow: the bound of static-point accuracy.
    EgoOracle,
}

#[derive(clap::Args)]
pub struct Args {
    which: Which,
    #[arg(long)]
    store: PathBuf,
    #[arg(long, default_value = "test")]
    split: Split,
    /// ICP: largest correspondence distance, metres.
    #[arg(long, default_value_t = IcpConfig::default().max_correspondence_m)]
    max_distance: f64,
    /// ICP: most iterations (default 50); Graph Prior: optimisation steps (default 50).
    #[arg(long)]
    iterations: Option<usize>,
    /// Graph Prior: neighbours per point in the graph.
    #[arg(long, default_value_t = GraphPriorConfig::default().k)]
    k: usize,
    /// Graph Prior: weight λ of the smoothness prior.
    #[arg(long, default_value_t = GraphPriorConfig::default().lambda)]
    lambda: f64,
    #[command(flatten)]
    outputs: super::eval::Outputs,
}

pub fn run(args: Args) -> anyhow::Result<()> {
    let (method, name) = match args.which {
        Which::Icp => (
            Method::Icp(IcpConfig {
                max_correspondence_m: args.max_distance,
                max_iterations: args.iterations.unwrap_or(IcpConfig::default().max_iterations),
                ..IcpConfig::default()
            }),
            "ICP",
        ),
        Which::GraphPrior => (
            Method::GraphPrior(GraphPriorConfig {
                iterations: args.iterations.unwrap_or(GraphPriorConfig::default().iterations),
                k: args.k,
                lambda: args.lambda,
                ..GraphPriorConfig::default()
            }),
            "Graph Prior",
        ),
        Which::EgoOracle => (Method::EgoOracle, "ego-motion oracle"),
    };
    let samples = scoring::load_split(&args.store, args.split)?;
    let scored = scoring::score(&method, &samples, name)?;
    super::eval::report(name, &scored, &samples, &args.outputs)
}
