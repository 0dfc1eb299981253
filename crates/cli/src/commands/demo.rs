//! `cmflow demo`: the README's main job, [`cmflow_study::demo::run_demo`] with progress bars.

use std::collections::HashMap;
use std::path::{Path, PathBuf};
use std::sync::Mutex;

use cmflow_nn::train::TrainProgress;
use cmflow_samples::{PrepareReport, Progress};
use cmflow_sim::Preset;
use cmflow_study::demo::{DemoConfig, DemoProgress, run_demo};
use indicatif::ProgressBar;

use crate::logging;

#[derive(clap::Args)]
pub struct Args {
    /// Output folder: sim/ (the simulated log), store/ (samples), runs/, pictures/, report.md.
    #[arg(long, default_value = "runs/demo")]
    out: PathBuf,
    /// Seed of the simulated drive (and of training).
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// Simulator preset (tiny for a quick look).
    #[arg(long, default_value = "demo")]
    preset: Preset,
    /// Training epochs of each model (16 keeps the whole demo under 15 minutes on 2 cores).
    #[arg(long, default_value_t = 16)]
    epochs: usize,
}

/// The terminal's view of the demo: one progress bar per stage, lines for the rest.
#[derive(Default)]
struct Bars {
    /// The bar of the stage running now (simulate, prepare, a scoring pass).
    bar: Mutex<Option<ProgressBar>>,
    trainers: Mutex<HashMap<String, super::train::EpochPrinter>>,
}

impl Bars {
    /// Runs `f` on the stage's bar, made with `total` and `label` on first use.
    fn with_bar(&self, total: usize, label: &str, f: impl FnOnce(&ProgressBar)) {
        if let Ok(mut bar) = self.bar.lock() {
            f(bar.get_or_insert_with(|| logging::progress_bar(total as u64, label)));
        }
    }
}

impl DemoProgress for Bars {
    fn note(&self, text: &str) {
        println!("{text}");
    }

    fn simulate(&self, done: usize, total: usize) {
        self.with_bar(total, "simulate", |b| b.set_position(done as u64));
    }

    fn prepare(&self, event: Progress) {
        match event {
            Progress::Start { pairs } => self.with_bar(pairs, "prepare", |_| {}),
            Progress::Pair => self.with_bar(0, "prepare", |b| b.inc(1)),
        }
    }

    fn prepared(&self, store: &Path, report: &PrepareReport) {
        super::prepare::print_report(store, report);
    }

    fn train(&self, model: &str, event: TrainProgress) {
        let Ok(mut trainers) = self.trainers.lock() else { return };
        trainers
            .entry(model.to_owned())
            .or_insert_with(|| super::train::EpochPrinter::new(model))
            .handle(event);
    }

    fn score(&self, method: &str, total: usize) {
        self.with_bar(total, method, |b| b.inc(1));
    }

    fn stage_done(&self) {
        if let Ok(mut bar) = self.bar.lock() {
            *bar = None;
        }
        logging::clear_progress();
    }
}

pub fn run(args: Args) -> anyhow::Result<()> {
    let config = DemoConfig {
        out: args.out,
        seed: args.seed,
        preset: args.preset,
        epochs: args.epochs,
    };
    let progress = Bars::default();
    let outcome = run_demo(&config, &progress)?;
    println!(
        "\nTest split ({} frame pairs):\n\n{}",
        outcome.test_pairs, outcome.table
    );
    println!("report: {} ({:.0} s)", outcome.report.display(), outcome.seconds);
    Ok(())
}
