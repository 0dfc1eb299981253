//! `cmflow demo`: the README's main job. Simulate the `demo` preset, prepare its samples with
//! every cross-modal label, train CMFlow (small) with the cross-modal losses and the RaFlow
//! baseline (self-supervised losses only), evaluate both and ICP on the test split, and write a
//! report with the table, the loss curves and pictures. Each stage reuses its finished work.

use std::fmt::Write as _;
use std::path::{Path, PathBuf};
use std::time::Instant;

use anyhow::Context;

use cmflow_nn::error::NnError;
use cmflow_nn::loss::Supervision;
use cmflow_nn::train::{EpochLog, TrainConfig, TrainOptions, train_with_options};
use cmflow_nn::{ModelKind, SizePreset};
use cmflow_samples::{
    FlowSource, PrepareConfig, PrepareError, PrepareOptions, PrepareReport, Progress, Sample, TrackSource, prepare,
};
use cmflow_sim::{Preset, SimSummary};
use cmflow_vod::{ClipSet, Split, write_atomic};

use super::scoring::{self, Method, Scored};
use super::simulate::{resolve_config, run_simulation};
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

/// Marks a finished simulation with the config that made it, so a rerun can reuse it.
const DONE_MARKER: &str = "simulation-complete.toml";
const SUMMARY_FILE: &str = "sim_summary.json";

fn simulate_once(args: &Args, sim_dir: &Path) -> anyhow::Result<SimSummary> {
    let config = resolve_config(args.preset, args.seed, None)?;
    let marker = sim_dir.join(DONE_MARKER);
    let summary_path = sim_dir.join(SUMMARY_FILE);
    if std::fs::read_to_string(&marker).ok().as_deref() == Some(config.to_toml().as_str())
        && let Ok(text) = std::fs::read_to_string(&summary_path)
        && let Ok(summary) = serde_json::from_str::<SimSummary>(&text)
    {
        println!("reusing the simulated log in {}", sim_dir.display());
        return Ok(summary);
    }
    let summary = run_simulation(&config, sim_dir)?;
    write_atomic(&summary_path, serde_json::to_string_pretty(&summary)?.as_bytes())?;
    write_atomic(&marker, config.to_toml().as_bytes())?;
    Ok(summary)
}

fn prepare_store(sim_dir: &Path, store: &Path, runs: &Path) -> anyhow::Result<PrepareReport> {
    let config = PrepareConfig::default();
    let options = PrepareOptions {
        root: sim_dir.to_owned(),
        store: store.to_owned(),
        splits: Split::ALL.to_vec(),
        clips: ClipSet::read(&sim_dir.join(cmflow_sim::SPLIT_FILE))?,
        tracks: Some(TrackSource::Detector(config.detector.clone())),
        flow: Some(FlowSource::Estimate(config.optical_flow.clone())),
        config,
    };
    let mut result = prepare_with_bar(&options);
    if let Err(PrepareError::ConfigMismatch { .. }) = &result {
        // The demo owns its folder: a store from another cmflow version is rebuilt, and the
        // runs trained on it go with it.
        println!(
            "{} was prepared by another cmflow version; rebuilding it (and retraining)",
            store.display()
        );
        std::fs::remove_dir_all(store).with_context(|| format!("remove {}", store.display()))?;
        if runs.is_dir() {
            std::fs::remove_dir_all(runs).with_context(|| format!("remove {}", runs.display()))?;
        }
        result = prepare_with_bar(&options);
    }
    result.with_context(|| format!("prepare {}", sim_dir.display()))
}

fn prepare_with_bar(options: &PrepareOptions) -> Result<PrepareReport, PrepareError> {
    let bar = std::sync::OnceLock::new();
    let result = prepare(options, &|event| match event {
        Progress::Start { pairs } => {
            let _ = bar.set(logging::progress_bar(pairs as u64, "prepare"));
        }
        Progress::Pair => {
            if let Some(b) = bar.get() {
                b.inc(1);
            }
        }
    });
    logging::clear_progress();
    result
}

/// The two trained models of the demo: CMFlow with every cross-modal loss, and RaFlow.
fn train_configs(args: &Args, store: &Path) -> Vec<(&'static str, &'static str, TrainConfig)> {
    let base = TrainConfig {
        size: SizePreset::Small,
        epochs: args.epochs,
        seed: args.seed,
        camera: super::train::store_camera(store).unwrap_or_default(),
        ..TrainConfig::default()
    };
    vec![
        (
            "CMFlow (o,l,c)",
            "cmflow",
            TrainConfig {
                model: ModelKind::Cmflow,
                supervision: Supervision::ALL,
                ..base.clone()
            },
        ),
        (
            "RaFlow",
            "raflow",
            TrainConfig {
                model: ModelKind::Raflow,
                supervision: Supervision::NONE,
                ..base
            },
        ),
    ]
}

/// Trains one model unless the run folder already holds a finished run of the same config.
fn train_once(name: &str, cfg: &TrainConfig, store: &Path, run: &Path) -> anyhow::Result<Vec<EpochLog>> {
    let done = std::fs::read_to_string(run.join("config.json"))
        .ok()
        .and_then(|t| serde_json::from_str::<TrainConfig>(&t).ok())
        .is_some_and(|c| &c == cfg)
        && run.join("best.safetensors").is_file();
    if done
        && let Ok(log) = cmflow_nn::train::read_metrics_log(run)
        && log.len() == cfg.epochs
    {
        println!("reusing the trained {name} in {}", run.display());
        return Ok(log);
    }
    println!("training {name} ({} epochs) into {}", cfg.epochs, run.display());
    let printer = super::train::EpochPrinter::new(name);
    let on_progress = |event| printer.handle(event);
    // An interrupted run of the same configuration continues where it stopped.
    let resumable = run.join("train_state.json").is_file();
    let mut report = train_with_options(cfg, store, run, &TrainOptions { resume: resumable }, &on_progress);
    if resumable && let Err(NnError::Resume(why)) = &report {
        println!("  not resuming ({why}); training afresh");
        report = train_with_options(cfg, store, run, &TrainOptions::default(), &on_progress);
    }
    logging::clear_progress();
    Ok(report.with_context(|| format!("train {name}"))?.epochs)
}

fn pictures_of(
    source: &Path,
    samples: &[Sample],
    scored: &Scored,
    pictures: &Path,
    count: usize,
) -> anyhow::Result<Vec<(String, PathBuf)>> {
    let step = (samples.len() / count.max(1)).max(1);
    let mut out = Vec::new();
    for i in (step / 2..samples.len()).step_by(step).take(count) {
        let path = pictures.join(format!("cmflow_{}.png", samples[i].info.id.replace('/', "_")));
        super::viz::sample_picture(source, &samples[i], &scored.predictions[i], &path)?;
        out.push((samples[i].info.id.clone(), path));
    }
    Ok(out)
}

pub fn run(args: Args) -> anyhow::Result<()> {
    let started = Instant::now();
    let sim_dir = args.out.join("sim");
    let store = args.out.join("store");
    let pictures = args.out.join("pictures");
    let summary = simulate_once(&args, &sim_dir)?;
    let runs = args.out.join("runs");
    let report = prepare_store(&sim_dir, &store, &runs)?;
    super::prepare::print_report(&store, &report);

    let mut logs = Vec::new();
    let mut methods = Vec::new();
    for (name, dir, cfg) in train_configs(&args, &store) {
        let run = runs.join(dir);
        logs.push((name, train_once(name, &cfg, &store, &run)?));
        methods.push((name, Method::Model { run, checkpoint: None }));
    }
    methods.push(("ICP", Method::Icp(cmflow_eval::IcpConfig::default())));
    methods.push(("ego-motion oracle", Method::EgoOracle));

    let test = scoring::load_split(&store, Split::Test)?;
    let mut scored = Vec::new();
    for (name, method) in &methods {
        scored.push((*name, scoring::score(method, &test, name)?));
    }
    let rows: Vec<(&str, &cmflow_eval::Summary)> = scored.iter().map(|(n, s)| (*n, &s.summary)).collect();
    let table = cmflow_eval::markdown_table(&rows);
    println!("\nTest split ({} frame pairs):\n\n{table}", test.len());

    let log_refs: Vec<(&str, &[EpochLog])> = logs.iter().map(|(n, l)| (*n, l.as_slice())).collect();
    let (loss_png, val_png) = (pictures.join("loss.png"), pictures.join("val_epe.png"));
    super::curves::write_curves(&log_refs, &loss_png, &val_png)?;
    let shown = pictures_of(&sim_dir, &test, &scored[0].1, &pictures, 3)?;
    let trajectories = scoring::clip_trajectories(&test, &scored[0].1.predictions)?;
    let icp_trajectories = scoring::clip_trajectories(&test, &scored[2].1.predictions)?;
    let mut trajectory_pictures = Vec::new();
    for (t, icp) in trajectories.iter().zip(&icp_trajectories) {
        let path = pictures.join(format!("trajectory_{}.png", t.clip));
        let series = [
            ("recorded", t.recorded.as_slice()),
            (scored[0].0, t.predicted.as_slice()),
            ("ICP", icp.predicted.as_slice()),
        ];
        scoring::plot_trajectory(&path, &t.clip, &series)?;
        trajectory_pictures.push(path);
    }

    let md = render_report(&ReportParts {
        args: &args,
        sim_dir: &sim_dir,
        store: &store,
        summary: &summary,
        prepare: &report,
        table: &table,
        scored: &scored,
        trajectories: &scoring::trajectory_lines(&trajectories),
        loss_png: &loss_png,
        val_png: &val_png,
        shown: &shown,
        trajectory_pictures: &trajectory_pictures,
        seconds: started.elapsed().as_secs_f64(),
    })?;
    let report_path = args.out.join("report.md");
    write_atomic(&report_path, md.as_bytes())?;
    println!(
        "report: {} ({:.0} s)",
        report_path.display(),
        started.elapsed().as_secs_f64()
    );
    Ok(())
}

struct ReportParts<'a> {
    args: &'a Args,
    sim_dir: &'a Path,
    store: &'a Path,
    summary: &'a SimSummary,
    prepare: &'a PrepareReport,
    table: &'a str,
    scored: &'a [(&'a str, Scored)],
    trajectories: &'a str,
    loss_png: &'a Path,
    val_png: &'a Path,
    shown: &'a [(String, PathBuf)],
    trajectory_pictures: &'a [PathBuf],
    seconds: f64,
}

/// Whether the cross-modal model beats the others on EPE, said plainly either way.
fn verdict(scored: &[(&str, Scored)]) -> String {
    let epe = |i: usize| scored[i].1.summary.epe;
    let (cm, ra, icp) = (epe(0), epe(1), epe(2));
    let ahead = cm < ra && cm < icp;
    format!(
        "{}: {} EPE {cm:.4} m, {} {ra:.4} m, ICP {icp:.4} m.",
        if ahead {
            "The cross-modal model is ahead of RaFlow and ICP on EPE"
        } else {
            "Finding: the cross-modal model is NOT ahead of both RaFlow and ICP on EPE in this run"
        },
        scored[0].0,
        scored[1].0,
    )
}

fn render_report(p: &ReportParts) -> anyhow::Result<String> {
    let rel = |path: &Path| relative(&p.args.out, path);
    let mut md = String::new();
    writeln!(md, "# cmflow demo\n")?;
    writeln!(
        md,
        "Simulated `{}` drive (seed {}) → samples with cross-modal pseudo labels → CMFlow (small, \
         losses o,l,c) and RaFlow (small, self-supervised losses) trained {} epochs each → scored on \
         the test split against ICP. This invocation took {:.0} s (stages finished by an earlier run \
         are reused).\n",
        p.args.preset, p.args.seed, p.args.epochs, p.seconds
    )?;
    writeln!(md, "## Test split results\n\n{}\n", verdict(p.scored))?;
    writeln!(md, "{}\n", p.table)?;
    writeln!(
        md,
        "Metrics as SPEC §5 (per frame, averaged over frames); RNE divides each error by the radar/LiDAR \
         resolution ratio; segmentation's positive class is static. The ego-motion oracle uses the recorded \
         ego motion as every point's flow: what a method that only gets the static world right can reach.\n"
    )?;
    for (name, s) in p.scored {
        writeln!(md, "- {name}: {:.1} ms per frame pair", 1e3 * s.seconds_per_frame)?;
    }
    writeln!(md, "\n## Long-term odometry ({})\n\n{}", p.scored[0].0, p.trajectories)?;
    for path in p.trajectory_pictures {
        writeln!(md, "![trajectory]({})\n", rel(path))?;
    }
    writeln!(
        md,
        "## Training\n\n![loss]({})\n\n![val EPE]({})\n",
        rel(p.loss_png),
        rel(p.val_png)
    )?;
    writeln!(
        md,
        "## Predictions of {} on test pairs\n\n{}\n",
        p.scored[0].0,
        super::viz::LEGEND
    )?;
    for (id, path) in p.shown {
        writeln!(md, "### {id}\n\n![{id}]({})\n", rel(path))?;
    }
    if let Some(q) = &p.prepare.quality {
        writeln!(
            md,
            "## Cross-modal supervision on the train split\n\nPseudo labels from the recorded poses (S^v), \
             cmflow's LiDAR detector + tracker (S^l, S^fg, F^fg) and optical flow, scored against the \
             simulator's annotations.\n\n{q}"
        )?;
    }
    writeln!(md, "## Sample store (`{}`)\n\n```", p.store.display())?;
    for s in &p.prepare.summaries {
        writeln!(md, "{s}")?;
    }
    writeln!(md, "```\n")?;
    writeln!(
        md,
        "## Simulated log (`{}`)\n\n```\n{}\n```",
        p.sim_dir.display(),
        p.summary
    )?;
    Ok(md)
}

fn relative(base: &Path, path: &Path) -> String {
    path.strip_prefix(base).unwrap_or(path).display().to_string()
}
