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
    /// Write a sample store in another toolkit's layout (OpenSceneFlow's HDF5).
    Export(commands::export::Args),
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
        Command::Export(args) => commands::export::run(args),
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
            eprintln!("error: {}", error_chain(&e));
            std::process::ExitCode::FAILURE
        }
    }
}

/// The error and its causes, `: `-joined, leaving out a cause whose text the message so far
/// already ends with (many library errors print their source in their own message, and
/// anyhow's `{:#}` would print it twice).
fn error_chain(e: &anyhow::Error) -> String {
    let mut text = String::new();
    for cause in e.chain() {
        let part = cause.to_string();
        if text.ends_with(&part) {
            continue;
        }
        if !text.is_empty() {
            text.push_str(": ");
        }
        text.push_str(&part);
    }
    text
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_cause_already_in_the_message_is_said_once() {
        let io = std::io::Error::other("No space left on device");
        /// Prints its source in its own message, as thiserror's `"{path}: {source}"` does.
        #[derive(Debug)]
        struct Wrapped(std::io::Error);
        impl std::fmt::Display for Wrapped {
            fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
                write!(f, "run/last.safetensors: {}", self.0)
            }
        }
        impl std::error::Error for Wrapped {
            fn source(&self) -> Option<&(dyn std::error::Error + 'static)> {
                Some(&self.0)
            }
        }
        let e = anyhow::Error::new(Wrapped(io)).context("train on store");
        assert_eq!(
            error_chain(&e),
            "train on store: run/last.safetensors: No space left on device"
        );
        let plain = anyhow::anyhow!("inner").context("outer");
        assert_eq!(error_chain(&plain), "outer: inner");
    }
}
