use std::path::PathBuf;

use cmflow_samples::{SampleStore, SplitSummary};

#[derive(clap::Args)]
pub struct Args {
    /// The sample store.
    store: PathBuf,
    /// Also read every sample file and check it against the manifest.
    #[arg(long)]
    verify: bool,
    /// Print the summaries as JSON.
    #[arg(long)]
    json: bool,
}

pub fn run(args: Args) -> anyhow::Result<()> {
    let store = SampleStore::new(&args.store);
    let splits = store.splits();
    if splits.is_empty() {
        anyhow::bail!(
            "{}: no split manifest found (is this a sample store made by `cmflow prepare`?)",
            args.store.display()
        );
    }
    let mut summaries: Vec<SplitSummary> = Vec::new();
    for split in splits {
        let manifest = store.read_manifest(split)?;
        if args.verify {
            for entry in &manifest.samples {
                let sample = store.load(split, entry)?;
                let expected = cmflow_samples::ManifestEntry::of(&sample, entry.file.clone());
                if &expected != entry {
                    anyhow::bail!(
                        "{}: sample {} does not match its manifest entry",
                        args.store.display(),
                        entry.id
                    );
                }
            }
        }
        summaries.push(SplitSummary::from_entries(
            split,
            &manifest.samples,
            manifest.skipped.len(),
        ));
    }
    if args.json {
        println!("{}", serde_json::to_string_pretty(&summaries)?);
    } else {
        for s in &summaries {
            println!("{s}");
        }
        if args.verify {
            println!("every sample file matches the manifest");
        }
    }
    Ok(())
}
