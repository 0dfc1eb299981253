//! `cmflow baseline icp|graph-prior|ego-oracle|doppler`: the non-learned references, scored exactly
//! like a model.

use std::path::PathBuf;

use cmflow_eval::{DopplerEgoConfig, DopplerRotation, GraphPriorConfig, IcpConfig};

/// `--rotation` of the Doppler baseline.
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum RotationArg {
    YawRate,
    Registration,
    None,
}

impl From<RotationArg> for DopplerRotation {
    fn from(r: RotationArg) -> Self {
        match r {
            RotationArg::YawRate => DopplerRotation::YawRate,
            RotationArg::Registration => DopplerRotation::Registration,
            RotationArg::None => DopplerRotation::None,
        }
    }
}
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
    /// The radar's own Doppler: each frame's velocity fitted to its radial velocities, the
    /// pair's ego motion from the two (rotation by the yaw-rate model, its mounting calibrated
    /// on the store's train split); every point's flow is that motion's, the fit's inliers
    /// are static. Learning-free, radar only.
    Doppler,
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
    /// Doppler: where the rotation comes from (yaw-rate: from the lateral velocity and the
    /// mounting calibrated on the train split; registration: the yaw that aligns the two
    /// frames' static returns, translation fixed; none: the translation alone).
    #[arg(long, value_enum, default_value_t = RotationArg::YawRate)]
    rotation: RotationArg,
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
        Which::Doppler => (
            Method::Doppler(DopplerEgoConfig {
                rotation: args.rotation.into(),
                ..DopplerEgoConfig::default()
            })
            .calibrated_on(&args.store)?,
            "Doppler",
        ),
    };
    let samples = scoring::load_split(&args.store, args.split)?;
    let scored = scoring::score(&method, &samples, name)?;
    super::eval::report(name, &scored, &samples, &args.outputs)
}
