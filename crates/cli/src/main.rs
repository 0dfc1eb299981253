//! `cmflow`: learn 4D-radar scene flow from the sensors that ride along. This binary only
//! parses flags and calls the library crates.

mod commands;
mod logging;

use clap::{Parser, Subcommand};

#[derive(Parser)]
#[command(
    name = "cmflow",
    version,
    about = "4D radar scene flow with cross-modal supervision (CMFlow)"
)]
struct Cli {
    /// Worker threads (default: all cores).
    #[arg(long, global = true)]
    threads: Option<usize>,
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// The whole chain on simulated data: simulate, prepare, train CMFlow and RaFlow, evaluate (with ICP), report.
    Demo(commands::demo::Args),
    /// Simulate a multi-sensor drive and write it in the View-of-Delft layout with exact ground truth.
    Simulate(commands::simulate::Args),
    /// Turn a View-of-Delft log into a store of frame-pair samples.
    Prepare(commands::prepare::Args),
    /// Print the statistics of a sample store.
    Inspect(commands::inspect::Args),
    /// Statistics of a radar log (Doppler spread, off-box movers, points per frame), real or simulated.
    RadarStats(commands::radar_stats::Args),
    /// Train CMFlow, CMFlow(T) or RaFlow on a sample store (best-on-val checkpoint).
    Train(commands::train::Args),
    /// Score a trained model on a split of a sample store (the paper's metrics, odometry).
    Eval(commands::eval::Args),
    /// Score a non-learned baseline (ICP, or the recorded ego motion) like a model.
    Baseline(commands::baseline::Args),
    /// Radar-only inference on one clip of a log: flow, motion mask, ego motion, trajectory.
    Infer(commands::infer::Args),
    /// Pictures of a model's predictions: bird's-eye flow, motion vs truth, points on the image.
    Viz(commands::viz::Args),
    /// Run a study plan (configs × seeds), resumably; report means with 95 % intervals.
    Study(commands::study::Args),
    /// Time the network: inference per pair and one training step, factorised vs direct.
    Bench(commands::bench::Args),
    /// Track 3D detections of one sequence (AB3DMOT-class tracker); KITTI tracking output.
    Track(commands::track::Args),
    /// Dense optical flow between two images (pure-Rust DIS + variational refinement).
    Optflow(commands::optflow::Args),
}

fn main() -> std::process::ExitCode {
    let cli = Cli::parse();
    logging::init();
    if let Some(n) = cli.threads
        && let Err(e) = rayon::ThreadPoolBuilder::new().num_threads(n).build_global()
    {
        tracing::warn!("cannot set {n} threads: {e}");
    }
    let result = match cli.command {
        Command::Demo(args) => commands::demo::run(args),
        Command::Simulate(args) => commands::simulate::run(args),
        Command::Prepare(args) => commands::prepare::run(args),
        Command::Inspect(args) => commands::inspect::run(args),
        Command::RadarStats(args) => commands::radar_stats::run(args),
        Command::Train(args) => commands::train::run(args),
        Command::Eval(args) => commands::eval::run(args),
        Command::Baseline(args) => commands::baseline::run(args),
        Command::Infer(args) => commands::infer::run(args),
        Command::Viz(args) => commands::viz::run(args),
        Command::Study(args) => commands::study::run(args),
        Command::Bench(args) => commands::bench::run(args),
        Command::Track(args) => commands::track::run(args),
        Command::Optflow(args) => commands::optflow::run(args),
    };
    match result {
        Ok(()) => std::process::ExitCode::SUCCESS,
        Err(e) => {
            logging::clear_progress();
            eprintln!("error: {e:#}");
            std::process::ExitCode::FAILURE
        }
    }
}
