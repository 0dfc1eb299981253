//! The README's main job (`cmflow demo`): simulate a preset, prepare its samples with every
//! cross-modal label, train CMFlow (small) with the cross-modal losses and the RaFlow baseline
//! (self-supervised losses only), score both (CMFlow also with the radar's Doppler ego motion),
//! ICP, Graph Prior, the Doppler baseline and the ego-motion oracle on the test split, and write
//! a report with the table, the loss curves and pictures. Every stage reuses its finished work
//! (`cmflow_sim::simulate_once`, the store's own resume, `cmflow_nn::train::train_once`).

use std::path::{Path, PathBuf};
use std::time::Instant;

use cmflow_eval::{DemoReport, DemoResults, MethodResult};
use cmflow_nn::error::NnError;
use cmflow_nn::scoring::{Method, ScoreError, Scored};
use cmflow_nn::train::{EpochLog, TrainConfig, TrainProgress};
use cmflow_nn::{ModelKind, SizePreset};
use cmflow_samples::{
    FlowSource, PrepareConfig, PrepareError, PrepareOptions, PrepareReport, Progress, Sample, SampleStore, TrackSource,
};
use cmflow_sim::{Preset, SimConfig, SimError, SimSummary};
use cmflow_vod::{ClipSet, Split, VodError, write_atomic};

use crate::pictures::{PictureError, sample_picture};

/// What to run.
#[derive(Clone, Debug)]
pub struct DemoConfig {
    /// Output folder: sim/ (the simulated log), store/ (samples), runs/, pictures/, report.md.
    pub out: PathBuf,
    /// Seed of the simulated drive and of training.
    pub seed: u64,
    pub preset: Preset,
    /// Training epochs of each model.
    pub epochs: usize,
}

/// Why the demo stopped.
#[derive(Debug, thiserror::Error)]
pub enum DemoError {
    #[error("simulate into {path}: {source}")]
    Simulate { path: PathBuf, source: SimError },
    #[error("prepare {path}: {source}")]
    Prepare { path: PathBuf, source: PrepareError },
    #[error("train {name}: {source}")]
    Train { name: &'static str, source: NnError },
    #[error("{0}")]
    Score(#[from] ScoreError),
    #[error("{path}: the {split} split has no samples")]
    EmptySplit { path: PathBuf, split: Split },
    #[error("{0}")]
    Eval(#[from] cmflow_eval::EvalError),
    #[error("{0}")]
    Picture(#[from] PictureError),
    #[error("{0}")]
    Viz(#[from] cmflow_viz::VizError),
    #[error("{0}")]
    Vod(#[from] VodError),
    #[error("{path}: {source}")]
    Io { path: PathBuf, source: std::io::Error },
}

/// What the demo reports while it runs (the CLI draws bars and lines from it).
pub trait DemoProgress: Sync {
    /// A line for the user ("reusing the simulated log in …").
    fn note(&self, text: &str);
    /// Simulated frames done of `total`.
    fn simulate(&self, done: usize, total: usize);
    /// `prepare`'s progress.
    fn prepare(&self, event: Progress);
    /// The store is ready: what `prepare` did.
    fn prepared(&self, store: &Path, report: &PrepareReport);
    /// Training progress of the model called `model`.
    fn train(&self, model: &str, event: TrainProgress);
    /// One more test pair scored by `method`, of `total`.
    fn score(&self, method: &str, total: usize);
    /// A stage with a progress bar has ended.
    fn stage_done(&self);
}

/// What the demo wrote.
#[derive(Clone, Debug)]
pub struct DemoOutcome {
    pub report: PathBuf,
    /// The test table (markdown) and the number of test pairs it is over.
    pub table: String,
    pub test_pairs: usize,
    pub seconds: f64,
}

/// What changed in the simulated radar, for readers of earlier reports.
const RADAR_MODEL_NOTE: &str = "Radar Doppler model: precise on clean returns (0.01 m/s) with a heavy tail \
(Doppler outliers, multipath ghosts with their path's Doppler, clutter with its own, micro-Doppler of wheels \
and limbs), calibrated against real VoD frames (crates/sim/README.md). It replaced a Gaussian 0.06 m/s model \
on 2026-12-17; since then the odometer label S^v errs as on real data (moving IoU about 60 % instead of 91 %) \
and the demo's numbers differ from earlier reports.";

/// The demo's methods, as named in its tables.
const CROSS_MODAL: &str = "CMFlow (o,l,c)";
const RAFLOW: &str = "RaFlow";
const ICP: &str = "ICP";
const ORACLE: &str = "ego-motion oracle";
const GRAPH_PRIOR: &str = "Graph Prior";
const CROSS_MODAL_DOPPLER: &str = "CMFlow (o,l,c) + Doppler ego";
const DOPPLER: &str = "Doppler";

/// The folders of one demo run.
struct Folders {
    sim: PathBuf,
    store: PathBuf,
    runs: PathBuf,
    pictures: PathBuf,
}

impl Folders {
    fn of(out: &Path) -> Self {
        Self {
            sim: out.join("sim"),
            store: out.join("store"),
            runs: out.join("runs"),
            pictures: out.join("pictures"),
        }
    }
}

/// Runs the whole demo into `cfg.out`, reusing what an earlier run there finished.
pub fn run_demo(cfg: &DemoConfig, progress: &dyn DemoProgress) -> Result<DemoOutcome, DemoError> {
    let started = Instant::now();
    let dirs = Folders::of(&cfg.out);
    let summary = simulate_once(cfg, &dirs.sim, progress)?;
    let prepared = prepare_store(&dirs, progress)?;
    progress.prepared(&dirs.store, &prepared);

    let mut logs = Vec::new();
    let mut trained = |name: &'static str, dir: &str, model| -> Result<Method, DemoError> {
        let run = dirs.runs.join(dir);
        logs.push((
            name,
            train_once(name, &train_config(cfg, model), &dirs.store, &run, progress)?,
        ));
        Ok(Method::Model {
            run,
            checkpoint: None,
            doppler_ego: None,
        })
    };
    let cross_modal = trained(CROSS_MODAL, "cmflow", ModelKind::Cmflow)?;
    let raflow = trained(RAFLOW, "raflow", ModelKind::Raflow)?;

    let test = load_split(&dirs.store, Split::Test)?;
    let scores = DemoScores::score(&dirs, cross_modal, raflow, &test, progress)?;
    let results = scores.results();
    let rows: Vec<(&str, &cmflow_eval::Summary)> = results.all().iter().map(|m| (m.name, m.summary)).collect();
    let table = cmflow_eval::markdown_table(&rows);

    let log_refs: Vec<(&str, &[EpochLog])> = logs.iter().map(|(n, l)| (*n, l.as_slice())).collect();
    let (loss_png, val_png) = (dirs.pictures.join("loss.png"), dirs.pictures.join("val_epe.png"));
    crate::curves::write_curves(&log_refs, &loss_png, &val_png)?;
    let shown = pictures_of(&dirs.sim, &test, &scores.cross_modal, &dirs.pictures, 3)?;
    let trajectories = cmflow_eval::clip_trajectories(&test, &scores.cross_modal.predictions)?;
    let icp_trajectories = cmflow_eval::clip_trajectories(&test, &scores.icp.predictions)?;
    let clip_runs: Vec<cmflow_viz::ClipRuns> = trajectories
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
    let trajectory_pictures = cmflow_viz::trajectory_pictures(&dirs.pictures, &clip_runs)?;

    let rel = |path: &Path| relative(&cfg.out, path);
    let preset = cfg.preset.to_string();
    let md = cmflow_eval::render_demo_report(&DemoReport {
        preset: &preset,
        seed: cfg.seed,
        epochs: cfg.epochs,
        seconds: started.elapsed().as_secs_f64(),
        results,
        trajectory_table: &cmflow_eval::trajectory_table(&trajectories),
        trajectory_pictures: &trajectory_pictures.iter().map(|p| rel(p)).collect::<Vec<_>>(),
        loss_png: &rel(&loss_png),
        val_png: &rel(&val_png),
        legend: cmflow_viz::LEGEND,
        pictures: &shown.iter().map(|(id, p)| (id.clone(), rel(p))).collect::<Vec<_>>(),
        label_quality: prepared.quality.as_ref().map(ToString::to_string),
        store: &dirs.store.display().to_string(),
        store_summaries: &prepared.summaries.iter().map(ToString::to_string).collect::<Vec<_>>(),
        sim_dir: &dirs.sim.display().to_string(),
        sim_summary: format!(
            // The report fences this text; the note is prose between two fenced blocks.
            "{summary}\n```\n\n{RADAR_MODEL_NOTE}\n\n`cmflow radar-stats` of the log:\n\n```\n{}",
            radar_stats_text(&dirs.sim)
        ),
    });
    let report = cfg.out.join("report.md");
    write_atomic(&report, md.as_bytes())?;
    Ok(DemoOutcome {
        report,
        table,
        test_pairs: test.len(),
        seconds: started.elapsed().as_secs_f64(),
    })
}

fn simulate_once(cfg: &DemoConfig, sim_dir: &Path, progress: &dyn DemoProgress) -> Result<SimSummary, DemoError> {
    let config = SimConfig::preset(cfg.preset, cfg.seed);
    let total = config.total_frames();
    let result = cmflow_sim::simulate_once(&config, sim_dir, &|done, _| progress.simulate(done, total));
    progress.stage_done();
    let (summary, reused) = result.map_err(|source| DemoError::Simulate {
        path: sim_dir.to_owned(),
        source,
    })?;
    if reused {
        progress.note(&format!("reusing the simulated log in {}", sim_dir.display()));
    }
    Ok(summary)
}

/// Prepares the store with every cross-modal label, resuming an interrupted run. The demo owns
/// its folder: a store from another cmflow version is rebuilt, and the runs trained on it go
/// with it.
fn prepare_store(dirs: &Folders, progress: &dyn DemoProgress) -> Result<PrepareReport, DemoError> {
    let config = PrepareConfig::default();
    let options = PrepareOptions {
        root: dirs.sim.clone(),
        store: dirs.store.clone(),
        splits: Split::ALL.to_vec(),
        clips: ClipSet::read(&dirs.sim.join(cmflow_sim::SPLIT_FILE))?,
        tracks: Some(TrackSource::Detector(config.detector.clone())),
        flow: Some(FlowSource::Estimate(config.optical_flow.clone())),
        config,
    };
    let prepare = || {
        let result = cmflow_samples::prepare(&options, &|event| progress.prepare(event));
        progress.stage_done();
        result
    };
    let mut result = prepare();
    if let Err(PrepareError::ConfigMismatch { .. }) = &result {
        progress.note(&format!(
            "{} was prepared by another cmflow version; rebuilding it (and retraining)",
            dirs.store.display()
        ));
        for dir in [&dirs.store, &dirs.runs] {
            if dir.is_dir() {
                std::fs::remove_dir_all(dir).map_err(|source| DemoError::Io {
                    path: dir.to_path_buf(),
                    source,
                })?;
            }
        }
        result = prepare();
    }
    result.map_err(|source| DemoError::Prepare {
        path: dirs.sim.clone(),
        source,
    })
}

/// The config of one of the two trained models: each model's default supervision (CMFlow with
/// every cross-modal loss, RaFlow self-supervised only), small, the demo's epochs and seed.
fn train_config(cfg: &DemoConfig, model: ModelKind) -> TrainConfig {
    TrainConfig {
        size: SizePreset::Small,
        epochs: cfg.epochs,
        seed: cfg.seed,
        ..TrainConfig::default().with_model(model)
    }
}

/// Trains one model, or reuses the finished run of the same config in `run`.
fn train_once(
    name: &'static str,
    cfg: &TrainConfig,
    store: &Path,
    run: &Path,
    progress: &dyn DemoProgress,
) -> Result<Vec<EpochLog>, DemoError> {
    if cmflow_nn::train::finished_run(cfg, store, run).is_none() {
        progress.note(&format!(
            "training {name} ({} epochs) into {}",
            cfg.epochs,
            run.display()
        ));
    }
    let result = cmflow_nn::train::train_once(cfg, store, run, &|event| progress.train(name, event));
    progress.stage_done();
    let (report, reused) = result.map_err(|source| DemoError::Train { name, source })?;
    if reused {
        progress.note(&format!("reusing the trained {name} in {}", run.display()));
    }
    Ok(report.epochs)
}

/// Every sample of `split`, in manifest order.
fn load_split(store: &Path, split: Split) -> Result<Vec<Sample>, DemoError> {
    let samples = SampleStore::new(store)
        .load_split(split, None)
        .map_err(ScoreError::from)?;
    if samples.is_empty() {
        return Err(DemoError::EmptySplit {
            path: store.to_owned(),
            split,
        });
    }
    Ok(samples)
}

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
        prepare: PrepareConfig::default(),
        params: cmflow_samples::RadarStatsParams::default(),
    };
    match cmflow_samples::radar_stats(&request) {
        Ok(stats) => stats.to_string(),
        Err(e) => format!("not available: {e}"),
    }
}

/// `count` pictures spread over the test split.
fn pictures_of(
    source: &Path,
    samples: &[Sample],
    scored: &Scored,
    pictures: &Path,
    count: usize,
) -> Result<Vec<(String, PathBuf)>, DemoError> {
    let step = (samples.len() / count.max(1)).max(1);
    let mut out = Vec::new();
    for i in (step / 2..samples.len()).step_by(step).take(count) {
        let path = pictures.join(format!("cmflow_{}.png", samples[i].info.id.replace('/', "_")));
        sample_picture(source, &samples[i], &scored.predictions[i], &path)?;
        out.push((samples[i].info.id.clone(), path));
    }
    Ok(out)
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
    fn score(
        dirs: &Folders,
        cross_modal: Method,
        raflow: Method,
        test: &[Sample],
        progress: &dyn DemoProgress,
    ) -> Result<Self, DemoError> {
        let score = |method: &Method, name: &str| -> Result<Scored, DemoError> {
            let scored = cmflow_nn::scoring::score(method, test, &|| progress.score(name, test.len()));
            progress.stage_done();
            Ok(scored?)
        };
        // The radar's mounting for the Doppler rotation, calibrated once on the train split.
        let mounting = cmflow_eval::calibrate_yaw_rate_on_store(&dirs.store)?.model;
        let doppler_ego = cmflow_eval::DopplerEgoConfig::yaw_rate(mounting);
        let cross_modal_doppler = Method::Model {
            run: dirs.runs.join("cmflow"),
            checkpoint: None,
            doppler_ego: Some(doppler_ego),
        };
        Ok(Self {
            cross_modal: score(&cross_modal, CROSS_MODAL)?,
            cross_modal_doppler: score(&cross_modal_doppler, CROSS_MODAL_DOPPLER)?,
            doppler: score(&Method::Doppler(doppler_ego), DOPPLER)?,
            raflow: score(&raflow, RAFLOW)?,
            icp: score(&Method::Icp(cmflow_eval::IcpConfig::default()), ICP)?,
            graph_prior: score(
                &Method::GraphPrior(cmflow_eval::GraphPriorConfig::default()),
                GRAPH_PRIOR,
            )?,
            oracle: score(&Method::EgoOracle, ORACLE)?,
        })
    }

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
