use std::path::PathBuf;

use anyhow::Context;

use cmflow_nn::loss::Supervision;
use cmflow_nn::train::{TrainConfig, TrainOptions, TrainProgress, train_with_options};
use cmflow_nn::{ModelKind, SizePreset};

use crate::logging;

#[derive(clap::Args)]
pub struct Args {
    /// Sample store made by `cmflow prepare` (train split; val split for model selection).
    #[arg(long)]
    store: PathBuf,
    /// Run folder: best.safetensors, last.safetensors, config.json, metrics.jsonl/.csv, loss.png.
    #[arg(long)]
    out: PathBuf,
    /// Training config (TOML, keys of `TrainConfig`); the flags below override it.
    #[arg(long)]
    config: Option<PathBuf>,
    /// cmflow, cmflow-t or raflow.
    #[arg(long)]
    model: Option<ModelKind>,
    /// paper (SPEC's channel widths) or small.
    #[arg(long)]
    size: Option<SizePreset>,
    /// Loss terms: none (RaFlow's self-supervised losses), o, o,l, o,c or o,l,c; gt, a fully
    /// supervised reference trained on the store's ground truth (an upper bound); or jgwtf /
    /// pointpwc, the self-supervised loss sets of Just Go with the Flow and PointPWC-Net in place
    /// of RaFlow's (no cue; e.g. `--model raflow --supervision jgwtf`). Default: o,l,c for
    /// CMFlow and CMFlow(T), none for RaFlow.
    #[arg(long)]
    supervision: Option<Supervision>,
    /// Train on this fraction (0, 1] of the train split's clips (whole clips, shuffled with the
    /// seed; for one seed 0.25 ⊂ 0.5 ⊂ 1).
    #[arg(long)]
    train_fraction: Option<f64>,
    #[arg(long)]
    epochs: Option<usize>,
    #[arg(long)]
    batch_size: Option<usize>,
    #[arg(long)]
    seed: Option<u64>,
    /// cpu (default) or gpu (burn's wgpu backend: needs a build with `--features gpu`).
    #[arg(long, value_enum)]
    device: Option<super::DeviceArg>,
    /// Continue the run in --out after its last finished epoch (a killed run, or more epochs
    /// with --epochs); it reaches the same weights as an uninterrupted run. A folder without a
    /// finished epoch trains from the start.
    #[arg(long)]
    resume: bool,
}

/// A progress bar per epoch and one summary line when it ends (shared by `train` and `demo`).
pub struct EpochPrinter {
    label: String,
    bar: std::sync::Mutex<Option<indicatif::ProgressBar>>,
}

impl EpochPrinter {
    /// `label` prefixes the bar and the lines (empty for a single run).
    pub fn new(label: &str) -> Self {
        Self {
            label: if label.is_empty() {
                String::new()
            } else {
                format!("{label} ")
            },
            bar: std::sync::Mutex::new(None),
        }
    }

    pub fn handle(&self, event: TrainProgress) {
        let Ok(mut bar) = self.bar.lock() else { return };
        match event {
            TrainProgress::EpochStart { epoch, steps } => {
                *bar = Some(logging::progress_bar(
                    steps as u64,
                    &format!("{}epoch {epoch}", self.label),
                ));
            }
            TrainProgress::Step { loss, .. } => {
                if let Some(b) = bar.as_ref() {
                    b.inc(1);
                    b.set_message(format!("loss {:.4}", loss.total));
                }
            }
            TrainProgress::EpochEnd(log) => {
                logging::clear_progress();
                *bar = None;
                let val = log.val.map_or("no validation".into(), |v| {
                    format!(
                        "val EPE {:.4} m, AccS {:.3}, AccR {:.3}, RNE {:.4} m",
                        v.epe, v.acc_s, v.acc_r, v.rne
                    )
                });
                println!(
                    "{}epoch {:>3}  lr {:.2e}  train loss {:.4}  {val}{}  ({:.1} s)",
                    self.label,
                    log.epoch,
                    log.lr,
                    log.train.total,
                    if log.best { "  best" } else { "" },
                    log.seconds
                );
            }
        }
    }
}

/// The paper's name of a model.
pub fn model_name(kind: ModelKind) -> &'static str {
    match kind {
        ModelKind::Cmflow => "CMFlow",
        ModelKind::CmflowT => "CMFlow(T)",
        ModelKind::Raflow => "RaFlow",
    }
}

pub fn run(args: Args) -> anyhow::Result<()> {
    let mut cfg: TrainConfig = match &args.config {
        Some(path) => super::read_config(path)?,
        None => TrainConfig::default(),
    };
    if let Some(m) = args.model {
        cfg = cfg.with_model(m);
    }
    if let Some(s) = args.size {
        cfg.size = s;
    }
    if let Some(s) = args.supervision {
        cfg.supervision = s;
    }
    if let Some(f) = args.train_fraction {
        cfg.train_fraction = Some(f);
    }
    if let Some(e) = args.epochs {
        cfg.epochs = e;
    }
    if let Some(b) = args.batch_size {
        cfg.batch_size = b;
    }
    if let Some(s) = args.seed {
        cfg.seed = s;
    }
    if let Some(device) = args.device {
        cfg.device = device.into();
    }
    let printer = EpochPrinter::new("");
    let on_progress = |event| printer.handle(event);
    // Killed before its first epoch ended, a run has nothing to resume: it starts over.
    let resume = args.resume && cmflow_nn::train::has_resumable_state(&args.out);
    if args.resume && !resume {
        tracing::info!(
            "{}: no finished epoch to resume; training from the start",
            args.out.display()
        );
    }
    let options = TrainOptions { resume };
    let report = train_with_options(&cfg, &args.store, &args.out, &options, &on_progress);
    logging::clear_progress();
    let report = report.with_context(|| format!("train on {}", args.store.display()))?;
    let (loss_png, val_png) = (args.out.join("loss.png"), args.out.join("val_epe.png"));
    cmflow_study::curves::write_curves(&[(model_name(cfg.model), &report.epochs)], &loss_png, &val_png)?;
    println!("loss curves: {} and {}", loss_png.display(), val_png.display());
    match (report.best_epoch, report.best_val_rne) {
        (Some(epoch), Some(rne)) => println!(
            "best checkpoint {} (epoch {epoch}, val RNE {rne:.4} m)",
            report.checkpoint.display()
        ),
        _ => println!("checkpoint {} (no validation split)", report.checkpoint.display()),
    }
    Ok(())
}
