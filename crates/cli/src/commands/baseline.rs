//! `cmflow baseline icp|ego-oracle`: the non-learned references, scored exactly like a model.

use std::path::PathBuf;

use cmflow_eval::IcpConfig;
use cmflow_vod::Split;

use super::scoring::{self, Method};

#[derive(Clone, Copy, Debug, clap::ValueEnum)]
pub enum Which {
    /// Point-to-point ICP between pc1 and pc2; flow = the rigid flow of its transform.
    Icp,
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
    /// ICP: most iterations.
    #[arg(long, default_value_t = IcpConfig::default().max_iterations)]
    iterations: usize,
    #[command(flatten)]
    outputs: super::eval::Outputs,
}

pub fn run(args: Args) -> anyhow::Result<()> {
    let (method, name) = match args.which {
        Which::Icp => (
            Method::Icp(IcpConfig {
                max_correspondence_m: args.max_distance,
                max_iterations: args.iterations,
                ..IcpConfig::default()
            }),
            "ICP",
        ),
        Which::EgoOracle => (Method::EgoOracle, "ego-motion oracle"),
    };
    let samples = scoring::load_split(&args.store, args.split)?;
    let scored = scoring::score(&method, &samples, name)?;
    super::eval::report(name, &scored, &samples, &args.outputs)
}
