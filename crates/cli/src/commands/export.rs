//! `cmflow export`: a sample store in another toolkit's layout ([`cmflow_export`]).

use std::path::PathBuf;

use anyhow::Context;
use cmflow_vod::Split;

/// The layouts `export` writes.
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum Format {
    /// OpenSceneFlow's per-scene HDF5 files (`lidar`, `pose`, `flow`, `flow_is_valid`, …).
    Opensceneflow,
}

#[derive(clap::Args)]
pub struct Args {
    /// The sample store (`cmflow prepare`'s output).
    #[arg(long)]
    store: PathBuf,
    /// Output folder: one subfolder per split, one file per scene.
    #[arg(long)]
    out: PathBuf,
    #[arg(long, value_enum, default_value = "opensceneflow")]
    format: Format,
    /// Splits to export (default: every split the store has).
    #[arg(long, value_delimiter = ',')]
    split: Vec<Split>,
}

pub fn run(args: Args) -> anyhow::Result<()> {
    let splits = if args.split.is_empty() {
        cmflow_samples::SampleStore::new(&args.store).splits()
    } else {
        args.split.clone()
    };
    anyhow::ensure!(
        !splits.is_empty(),
        "{}: no split manifest found (is this a sample store made by `cmflow prepare`?)",
        args.store.display()
    );
    let report = match args.format {
        Format::Opensceneflow => cmflow_export::export_opensceneflow(&args.store, &args.out, &splits),
    }
    .with_context(|| format!("export {}", args.store.display()))?;
    println!(
        "{} scene file(s), {} frames, {} frame pairs with flow, in {}",
        report.files.len(),
        report.frames,
        report.pairs,
        args.out.display()
    );
    Ok(())
}
