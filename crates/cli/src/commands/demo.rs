//! `cmflow demo`: the README's main job. Simulate the `demo` preset, prepare its samples with
//! every cross-modal label, train CMFlow (small) with the cross-modal losses and the RaFlow
//! baseline (self-supervised losses only), evaluate both (CMFlow also with the radar's Doppler ego
//! motion), ICP, Graph Prior and the Doppler baseline on the test split, and write a
//! report with the table, the loss curves and pictures. Each stage reuses its finished work.

use std::path::{Path, PathBuf};
use std::time::Instant;

use anyhow::Context;

use cmflow_nn::train::{EpochLog, TrainConfig};
use cmflow_nn::{ModelKind, SizePreset};
use cmflow_samples::{FlowSource, PrepareConfig, PrepareError, PrepareOptions, PrepareReport, Sample, TrackSource};
use cmflow_sim::{Preset, SimSummary};
use cmflow_vod::{ClipSet, Split, write_atomic};

use super::scoring::{self, Method, Scored};
use super::simulate::{resolve_config, simulate_once_with_bar};
use crate::logging;
use cmflow_eval::{DemoReport, DemoResults, MethodResult};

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

/// What changed in the simulated radar, for readers of earlier reports.
const RADAR_MODEL_NOTE: &str = "Radar Doppler model: precise on clean returns (0.01 m/s) with a heavy tail \
(Doppler outliers, multipath ghosts with their path's Doppler, clutter with its own, micro-Doppler of wheels \
and limbs), calibrated against real VoD frames (crates/sim/README.md). It replaced a Gaussian 0.06 m/s model \
on 2026-12-17; since then the odometer label S^v errs as on real data (moving IoU about 60 % instead of 91 %) \
and the demo's numbers differ from earlier reports.";

/// `cmflow radar-stats` of the simulated log, or why it could not be computed (the report is
/// still written).
fn radar_stats_text(sim_dir: &Path) -> String {
    let clips = match cmflow_samples::log_clips(sim_dir, None) {
        Ok(clips) => clips,
        Err(e) => return format!("not available: {e}"),
    };
    let request = cmflow_samples::RadarStatsRequest {
        root: sim_dir.to_path_buf(),
        clips,
        split: None,
        frames: None,
        prepare: cmflow_samples::PrepareConfig::default(),
        params: cmflow_samples::RadarStatsParams::default(),
    };
    match cmflow_samples::radar_stats(&request) {
        Ok(stats) => super::radar_stats::render(&stats),
        Err(e) => format!("not available: {e}"),
    }
}

fn simulate_once(args: &Args, sim_dir: &Path) -> anyhow::Result<SimSummary> {
    let config = resolve_config(args.preset, args.seed, None)?;
    let (summary, reused) = simulate_once_with_bar(&config, sim_dir)?;
    if reused {
        println!("reusing the simulated log in {}", sim_dir.display());
    }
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
    let mut result = super::prepare::prepare_with_bar(&options);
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
        result = super::prepare::prepare_with_bar(&options);
    }
    result.with_context(|| format!("prepare {}", sim_dir.display()))
}

/// The demo's methods, as named in its tables.
const CROSS_MODAL: &str = "CMFlow (o,l,c)";
const RAFLOW: &str = "RaFlow";
const ICP: &str = "ICP";
const ORACLE: &str = "ego-motion oracle";
const GRAPH_PRIOR: &str = "Graph Prior";
const CROSS_MODAL_DOPPLER: &str = "CMFlow (o,l,c) + Doppler ego";
const DOPPLER: &str = "Doppler";

/// The config of one of the two trained models: CMFlow with every cross-modal loss, or RaFlow
/// (self-supervised losses only): each model's default supervision.
fn train_config(args: &Args, model: ModelKind) -> TrainConfig {
    TrainConfig {
        size: SizePreset::Small,
        epochs: args.epochs,
        seed: args.seed,
        ..TrainConfig::default().with_model(model)
    }
}

/// Trains one model, or reuses the finished run of the same config in `run`.
fn train_once(name: &str, cfg: &TrainConfig, store: &Path, run: &Path) -> anyhow::Result<Vec<EpochLog>> {
    if cmflow_nn::train::finished_run(cfg, store, run).is_none() {
        println!("training {name} ({} epochs) into {}", cfg.epochs, run.display());
    }
    let printer = super::train::EpochPrinter::new(name);
    let on_progress = |event| printer.handle(event);
    let result = cmflow_nn::train::train_once(cfg, store, run, &on_progress);
    logging::clear_progress();
    let (report, reused) = result.with_context(|| format!("train {name}"))?;
    if reused {
        println!("reusing the trained {name} in {}", run.display());
    }
    Ok(report.epochs)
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
    let mut trained = |name: &'static str, dir: &str, model| -> anyhow::Result<Method> {
        let run = runs.join(dir);
        logs.push((name, train_once(name, &train_config(&args, model), &store, &run)?));
        Ok(Method::Model {
            run,
            checkpoint: None,
            doppler_ego: None,
        })
    };
    let cross_modal = trained(CROSS_MODAL, "cmflow", ModelKind::Cmflow)?;
    let raflow = trained(RAFLOW, "raflow", ModelKind::Raflow)?;

    let test = scoring::load_split(&store, Split::Test)?;
    // The radar's mounting for the Doppler rotation, calibrated once on the train split.
    let doppler_ego = cmflow_eval::DopplerEgoConfig::yaw_rate(cmflow_eval::calibrate_yaw_rate_on_store(&store)?.model);
    let cross_modal_doppler = Method::Model {
        run: runs.join("cmflow"),
        checkpoint: None,
        doppler_ego: Some(doppler_ego),
    };
    let scores = DemoScores {
        cross_modal: scoring::score(&cross_modal, &test, CROSS_MODAL)?,
        cross_modal_doppler: scoring::score(&cross_modal_doppler, &test, CROSS_MODAL_DOPPLER)?,
        doppler: scoring::score(&Method::Doppler(doppler_ego), &test, DOPPLER)?,
        raflow: scoring::score(&raflow, &test, RAFLOW)?,
        icp: scoring::score(&Method::Icp(cmflow_eval::IcpConfig::default()), &test, ICP)?,
        graph_prior: scoring::score(
            &Method::GraphPrior(cmflow_eval::GraphPriorConfig::default()),
            &test,
            GRAPH_PRIOR,
        )?,
        oracle: scoring::score(&Method::EgoOracle, &test, ORACLE)?,
    };
    let results = scores.results();
    let rows: Vec<(&str, &cmflow_eval::Summary)> = results.all().iter().map(|m| (m.name, m.summary)).collect();
    println!(
        "\nTest split ({} frame pairs):\n\n{}",
        test.len(),
        cmflow_eval::markdown_table(&rows)
    );

    let log_refs: Vec<(&str, &[EpochLog])> = logs.iter().map(|(n, l)| (*n, l.as_slice())).collect();
    let (loss_png, val_png) = (pictures.join("loss.png"), pictures.join("val_epe.png"));
    super::curves::write_curves(&log_refs, &loss_png, &val_png)?;
    let shown = pictures_of(&sim_dir, &test, &scores.cross_modal, &pictures, 3)?;
    let trajectories = cmflow_eval::clip_trajectories(&test, &scores.cross_modal.predictions)?;
    let icp_trajectories = cmflow_eval::clip_trajectories(&test, &scores.icp.predictions)?;
    let runs: Vec<cmflow_viz::ClipRuns> = trajectories
        .iter()
        .zip(&icp_trajectories)
        .map(|(t, icp)| cmflow_viz::ClipRuns {
            clip: &t.clip,
            runs: vec![
                ("recorded", &t.recorded),
                (CROSS_MODAL, &t.predicted),
                (ICP, &icp.predicted),
            ],
        })
        .collect();
    let trajectory_pictures = cmflow_viz::trajectory_pictures(&pictures, &runs)?;

    let rel = |path: &Path| relative(&args.out, path);
    let preset = args.preset.to_string();
    let md = cmflow_eval::render_demo_report(&DemoReport {
        preset: &preset,
        seed: args.seed,
        epochs: args.epochs,
        seconds: started.elapsed().as_secs_f64(),
        results,
        trajectory_table: &cmflow_eval::trajectory_table(&trajectories),
        trajectory_pictures: &trajectory_pictures.iter().map(|p| rel(p)).collect::<Vec<_>>(),
        loss_png: &rel(&loss_png),
        val_png: &rel(&val_png),
        legend: cmflow_viz::LEGEND,
        pictures: &shown.iter().map(|(id, p)| (id.clone(), rel(p))).collect::<Vec<_>>(),
        label_quality: report.quality.as_ref().map(ToString::to_string),
        store: &store.display().to_string(),
        store_summaries: &report.summaries.iter().map(ToString::to_string).collect::<Vec<_>>(),
        sim_dir: &sim_dir.display().to_string(),
        sim_summary: format!(
            // The report fences this text; the note is prose between two fenced blocks.
            "{summary}\n```\n\n{RADAR_MODEL_NOTE}\n\n`cmflow radar-stats` of the log:\n\n```\n{}",
            radar_stats_text(&sim_dir)
        ),
    });
    let report_path = args.out.join("report.md");
    write_atomic(&report_path, md.as_bytes())?;
    println!(
        "report: {} ({:.0} s)",
        report_path.display(),
        started.elapsed().as_secs_f64()
    );
    Ok(())
}

/// The demo's methods by role (not by position).
struct DemoScores {
    cross_modal: Scored,
    cross_modal_doppler: Scored,
    raflow: Scored,
    icp: Scored,
    graph_prior: Scored,
    doppler: Scored,
    oracle: Scored,
}

impl DemoScores {
    fn results(&self) -> DemoResults<'_> {
        fn result<'a>(name: &'a str, s: &'a Scored) -> MethodResult<'a> {
            MethodResult {
                name,
                summary: &s.summary,
                ms_per_pair: 1e3 * s.seconds_per_frame,
            }
        }
        DemoResults {
            cross_modal: result(CROSS_MODAL, &self.cross_modal),
            cross_modal_doppler: result(CROSS_MODAL_DOPPLER, &self.cross_modal_doppler),
            raflow: result(RAFLOW, &self.raflow),
            icp: result(ICP, &self.icp),
            graph_prior: result(GRAPH_PRIOR, &self.graph_prior),
            doppler: result(DOPPLER, &self.doppler),
            oracle: result(ORACLE, &self.oracle),
        }
    }
}

fn relative(base: &Path, path: &Path) -> String {
    path.strip_prefix(base).unwrap_or(path).display().to_string()
}
