//! `cmflow bench`: inference and training-step time of the network on random clouds, for the
//! factorised and the direct (unfactorised) formulation in the same run (medians).

use cmflow_nn::bench::{BenchConfig, run_bench};
use cmflow_nn::{ModelKind, SizePreset};

#[derive(clap::Args)]
pub struct Args {
    /// paper (SPEC's widths) or small.
    #[arg(long, default_value = "paper")]
    size: SizePreset,
    /// cmflow, cmflow-t or raflow.
    #[arg(long, default_value = "cmflow")]
    model: ModelKind,
    /// Points per cloud.
    #[arg(long, default_value_t = 256)]
    points: usize,
    /// Training batch size (inference is timed at batch 1).
    #[arg(long, default_value_t = 16)]
    batch: usize,
    /// Timed iterations (the median is reported).
    #[arg(long, default_value_t = 5)]
    iters: usize,
    /// Untimed iterations first.
    #[arg(long, default_value_t = 1)]
    warmup: usize,
    /// cpu, or gpu (burn's wgpu backend: needs a build with `--features gpu`). The report names
    /// the device (the GPU adapter's name).
    #[arg(long, value_enum, default_value_t)]
    device: super::DeviceArg,
    /// Time the factorised formulation only (the direct one's fields are null in --json).
    #[arg(long)]
    factorised_only: bool,
    /// Print one JSON object instead of the table.
    #[arg(long)]
    json: bool,
}

pub fn run(args: Args) -> anyhow::Result<()> {
    let cfg = BenchConfig {
        size: args.size,
        points: args.points,
        batch: args.batch,
        iters: args.iters.max(1),
        warmup: args.warmup,
        model: args.model,
        device: args.device.into(),
        factorised_only: args.factorised_only,
    };
    let quiet = args.json;
    let report = run_bench(&cfg, &|msg: &str| {
        if !quiet {
            eprintln!("{msg}");
        }
    })?;
    if args.json {
        println!("{}", serde_json::to_string(&report)?);
        return Ok(());
    }
    println!(
        "{:?} {:?} on {}, N = {}, {} threads, median of {} iterations",
        report.model, report.size, report.device, report.points, report.threads, report.iters
    );
    let or_dash = |v: Option<f64>, digits: usize| v.map_or("–".to_owned(), |v| format!("{v:.digits$}"));
    println!("| | factorised | direct |\n| --- | ---: | ---: |");
    println!(
        "| inference, batch 1 [ms] | {:.1} | {} |",
        report.infer_ms,
        or_dash(report.infer_direct_ms, 1)
    );
    println!(
        "| training step, batch {} [ms] | {:.0} | {} |",
        report.batch,
        report.train_step_ms,
        or_dash(report.train_step_direct_ms, 0)
    );
    println!(
        "\n{:.2} GMAC per pair; achieved {:.1} GFLOP/s in inference, {:.1} GFLOP/s in training",
        report.macs_per_pair as f64 / 1e9,
        report.infer_gflops,
        report.train_gflops
    );
    if let Some(peak) = report.train_peak_mib {
        println!("training step: peak resident memory {peak:.0} MiB (the process's, after the factorised steps)");
    }
    if let Some(cores) = report.train_cores_used {
        println!(
            "training step: {cores:.2} of {} cores busy (process CPU time / wall time)",
            report.threads
        );
    }
    Ok(())
}
