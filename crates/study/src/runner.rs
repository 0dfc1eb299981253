//! Runs a plan's (config, seed) runs, one after another or `jobs` at a time, resumably: every
//! finished run's rows are in `results.jsonl` (rewritten atomically after each run, in plan
//! order), an interrupted training continues from its last epoch (`cmflow_nn::train`
//! resume), so a killed study rerun with the same command ends with the same numbers as an
//! uninterrupted one (CPU). Runs are independent and each is deterministic, so running two
//! at once changes no number (it pays only with more cores than one training keeps busy,
//! about 1.7 since the training-speed work).

use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};

use std::time::Instant;

use cmflow_eval::{Summary, TrajectoryMetrics};
use cmflow_nn::loss::doppler_cue::YawRateModel;
use cmflow_nn::scoring::{Method, score};
use cmflow_nn::train::{TrainProgress, train_once};
use cmflow_samples::{Sample, SampleStore};
use cmflow_vod::Split;
use serde::{Deserialize, Serialize};

use crate::StudyError;
use crate::plan::{Plan, Recipe, StudyConfig};

/// One run scored on one split: a line of `results.jsonl`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ResultRow {
    pub config: String,
    pub seed: u64,
    pub split: Split,
    pub summary: Summary,
    /// Chained odometry per unbroken clip of the split.
    pub trajectories: Vec<(String, TrajectoryMetrics)>,
    /// Epoch with the best validation RNE and the number trained (learned methods).
    pub best_epoch: Option<usize>,
    pub epochs: Option<usize>,
    /// Seconds of training, summed over the run's epochs from its log, so a run resumed over
    /// several sittings counts them all (0 for a baseline), and wall seconds of scoring this
    /// split.
    pub train_seconds: f64,
    pub score_seconds: f64,
}

/// Progress of a study, for a progress line.
#[derive(Clone, Debug)]
pub enum StudyProgress<'a> {
    /// Run `index` (0-based) of `total` starts; `eta_seconds` from the runs done in this call.
    RunStart {
        index: usize,
        total: usize,
        config: &'a str,
        seed: u64,
        eta_seconds: Option<f64>,
    },
    /// A finished run found in `results.jsonl`.
    Skipped { config: &'a str, seed: u64 },
    /// A training event of one run (runs may train side by side with `jobs` > 1).
    Training {
        config: &'a str,
        seed: u64,
        event: TrainProgress,
    },
}

/// Options of a study call that are not part of the study.
#[derive(Clone, Debug, Default)]
pub struct StudyOptions {
    /// Stop after this many runs of this call (tests use it to interrupt a study).
    pub max_runs: Option<usize>,
    /// Runs trained at the same time (0 and 1: one after another).
    pub jobs: usize,
    /// Only this run ([`run_id`], `CONFIG/seed-N`): one task of a cluster's job array.
    pub only: Option<String>,
    /// A results file kept beside the code (committed as rows arrive): its rows count as done,
    /// and every new row is merged into it as well as into the study folder's.
    pub committed: Option<PathBuf>,
}

/// The id of a run, as `--list` prints it and `--only` takes it.
pub fn run_id(config: &str, seed: u64) -> String {
    format!("{config}/seed-{seed}")
}

/// Every run id of the plan, in plan order.
pub fn run_ids(plan: &Plan) -> Vec<String> {
    plan.runs().iter().map(|(c, s)| run_id(&c.name, *s)).collect()
}

/// File names inside a study folder.
pub const RESULTS_FILE: &str = "results.jsonl";
const PLAN_COPY: &str = "plan.json";

/// The rows of one results file (none when it does not exist).
pub fn read_results_file(path: &Path) -> Result<Vec<ResultRow>, StudyError> {
    if !path.is_file() {
        return Ok(Vec::new());
    }
    cmflow_nn::train::checkpoint::read_jsonl(path).map_err(|e| StudyError::Results {
        path: path.to_owned(),
        message: e.to_string(),
    })
}

/// Rows of `more` whose (config, seed, split) `rows` lacks, appended: no row twice.
fn merge_missing(rows: &mut Vec<ResultRow>, more: Vec<ResultRow>) {
    for row in more {
        if !has_row(rows, &row.config, row.seed, row.split) {
            rows.push(row);
        }
    }
}

/// The result rows a study folder holds so far: `results.jsonl`, then the rows it lacks from
/// any `results-*.jsonl` beside it (other machines' results files, copied in by name), in
/// file-name order; none when there are none.
pub fn read_results(out: &Path) -> Result<Vec<ResultRow>, StudyError> {
    let mut rows = read_results_file(&out.join(RESULTS_FILE))?;
    let mut parts: Vec<PathBuf> = match std::fs::read_dir(out) {
        Ok(entries) => entries
            .filter_map(|e| e.ok().map(|e| e.path()))
            .filter(|p| {
                p.file_name()
                    .and_then(|n| n.to_str())
                    .is_some_and(|n| n.starts_with("results-") && n.ends_with(".jsonl"))
            })
            .collect(),
        Err(_) => Vec::new(),
    };
    parts.sort();
    for part in parts {
        merge_missing(&mut rows, read_results_file(&part)?);
    }
    Ok(rows)
}

/// Merges `new` rows into the results file at `path` under an exclusive lock on a `.lock`
/// file beside it: re-reads the file, replaces the rows of the same runs, keeps every other
/// process's rows, sorts in plan order and writes atomically. Two processes (or two jobs) that
/// finish at once therefore lose and duplicate no row. Returns the merged rows.
fn merge_into(
    path: &Path,
    new: &[ResultRow],
    runs: &[(&StudyConfig, u64)],
    splits: &[Split],
) -> Result<Vec<ResultRow>, StudyError> {
    let _lock = exclusive_lock(&lock_path(path))?;
    let mut rows = read_results_file(path)?;
    rows.retain(|r| !new.iter().any(|n| n.config == r.config && n.seed == r.seed));
    rows.extend(new.iter().cloned());
    sort_in_plan_order(&mut rows, runs, splits);
    let written = cmflow_nn::train::checkpoint::write_jsonl(path, &rows).map_err(|e| StudyError::Results {
        path: path.to_owned(),
        message: e.to_string(),
    });
    // Unlocked when `_lock` drops, after the rename.
    written.map(|()| rows)
}

/// The lock file of a results file: hidden, beside it (`.results.jsonl.lock`).
fn lock_path(results: &Path) -> PathBuf {
    let name = results.file_name().and_then(|n| n.to_str()).unwrap_or(RESULTS_FILE);
    results.with_file_name(format!(".{name}.lock"))
}

/// An exclusive lock on the file `path` (created if needed), held until the returned file
/// drops: what keeps processes sharing one study folder from writing over each other.
fn exclusive_lock(path: &Path) -> Result<std::fs::File, StudyError> {
    let file = std::fs::OpenOptions::new()
        .create(true)
        .truncate(false)
        .write(true)
        .open(path)
        .map_err(|e| StudyError::io(path, e))?;
    file.lock().map_err(|e| StudyError::io(path, e))?;
    Ok(file)
}

/// Runs (or completes) the study of `plan` in `out` and returns every result row.
pub fn run_study(
    plan: &Plan,
    out: &Path,
    options: &StudyOptions,
    progress: &(dyn Fn(StudyProgress) + Sync),
) -> Result<Vec<ResultRow>, StudyError> {
    std::fs::create_dir_all(out).map_err(|e| StudyError::io(out, e))?;
    check_same_plan(plan, out)?;
    let results_path = out.join(RESULTS_FILE);
    let runs = plan.runs();
    if let Some(only) = &options.only
        && !run_ids(plan).contains(only)
    {
        return Err(StudyError::Results {
            path: results_path,
            message: format!("--only {only:?} is not a run of the plan (`--list` prints them)"),
        });
    }
    // Rows committed beside the code count as done: a new machine does not train them again.
    let committed = match &options.committed {
        Some(path) => read_results_file(path)?,
        None => Vec::new(),
    };
    let mut rows = read_results(out)?;
    let missing: Vec<ResultRow> = committed
        .into_iter()
        .filter(|r| !has_row(&rows, &r.config, r.seed, r.split))
        .collect();
    if !missing.is_empty() {
        rows = merge_into(&results_path, &missing, &[], &plan.splits)?;
        sort_in_plan_order(&mut rows, &runs, &plan.splits);
    }
    let splits = load_splits(&plan.store, &plan.splits)?;
    let mut pending = Vec::new();
    for (index, (config, seed)) in runs.iter().enumerate() {
        if options
            .only
            .as_ref()
            .is_some_and(|only| *only != run_id(&config.name, *seed))
        {
            continue;
        }
        if plan
            .splits
            .iter()
            .all(|split| has_row(&rows, &config.name, *seed, *split))
        {
            progress(StudyProgress::Skipped {
                config: &config.name,
                seed: *seed,
            });
        } else {
            pending.push(index);
        }
    }
    pending.truncate(options.max_runs.unwrap_or(usize::MAX));
    let started = Instant::now();
    let done = AtomicUsize::new(0);
    let next = AtomicUsize::new(0);
    let failed = AtomicBool::new(false);
    let mounting = MountingCache::default();
    let worker = || -> Result<(), StudyError> {
        while !failed.load(Ordering::Relaxed) {
            let Some(&index) = pending.get(next.fetch_add(1, Ordering::Relaxed)) else {
                return Ok(());
            };
            let (config, seed) = &runs[index];
            let finished = done.load(Ordering::Relaxed);
            let left = pending.len() - finished;
            progress(StudyProgress::RunStart {
                index,
                total: runs.len(),
                config: &config.name,
                seed: *seed,
                eta_seconds: (finished > 0).then(|| started.elapsed().as_secs_f64() / finished as f64 * left as f64),
            });
            let new = run_one(plan, (config, *seed), &splits, out, &mounting, progress).inspect_err(|_| {
                failed.store(true, Ordering::Relaxed);
            })?;
            merge_into(&results_path, &new, &runs, &plan.splits)?;
            if let Some(path) = &options.committed {
                merge_into(path, &new, &runs, &plan.splits)?;
            }
            done.fetch_add(1, Ordering::Relaxed);
        }
        Ok(())
    };
    let jobs = options.jobs.clamp(1, pending.len().max(1));
    std::thread::scope(|scope| {
        let handles: Vec<_> = (0..jobs).map(|_| scope.spawn(worker)).collect();
        handles
            .into_iter()
            .map(|h| h.join().unwrap_or_else(|panic| std::panic::resume_unwind(panic)))
            .collect::<Result<Vec<()>, StudyError>>()
    })?;
    let mut rows = read_results(out)?;
    sort_in_plan_order(&mut rows, &runs, &plan.splits);
    Ok(rows)
}

/// Rows in the order of the plan's runs and splits (runs finish in any order with `jobs` > 1;
/// rows of runs the plan no longer lists go last, as they were).
fn sort_in_plan_order(rows: &mut [ResultRow], runs: &[(&StudyConfig, u64)], splits: &[Split]) {
    let key = |r: &ResultRow| {
        let run = runs
            .iter()
            .position(|(c, s)| c.name == r.config && *s == r.seed)
            .unwrap_or(usize::MAX);
        let split = splits.iter().position(|s| *s == r.split).unwrap_or(usize::MAX);
        (run, split)
    };
    rows.sort_by_key(key);
}

fn has_row(rows: &[ResultRow], config: &str, seed: u64, split: Split) -> bool {
    rows.iter()
        .any(|r| r.config == config && r.seed == seed && r.split == split)
}

/// A study folder belongs to one plan: rerunning it with another plan would mix results.
/// Checked (and the copy written) under the folder's lock, as processes may start together.
fn check_same_plan(plan: &Plan, out: &Path) -> Result<(), StudyError> {
    let _lock = exclusive_lock(&lock_path(&out.join(RESULTS_FILE)))?;
    let path = out.join(PLAN_COPY);
    let text = serde_json::to_string_pretty(&plan.file).map_err(|e| StudyError::Results {
        path: path.clone(),
        message: e.to_string(),
    })?;
    match std::fs::read_to_string(&path) {
        Ok(old) if old == text => Ok(()),
        Ok(_) => Err(StudyError::OtherPlan { out: out.to_owned() }),
        Err(_) => cmflow_vod::write_atomic(&path, text.as_bytes()).map_err(|e| StudyError::Results {
            path,
            message: e.to_string(),
        }),
    }
}

fn load_splits(store: &Path, splits: &[Split]) -> Result<Vec<(Split, Vec<Sample>)>, StudyError> {
    let store_ = SampleStore::new(store);
    splits
        .iter()
        .map(|&split| {
            let samples = store_.load_split(split, None).map_err(|e| StudyError::Store {
                path: store.to_owned(),
                message: e.to_string(),
            })?;
            if samples.is_empty() {
                return Err(StudyError::Store {
                    path: store.to_owned(),
                    message: format!("the {split} split has no samples"),
                });
            }
            Ok((split, samples))
        })
        .collect()
}

/// The run folder of a learned config's seed.
pub fn run_dir(out: &Path, config: &str, seed: u64) -> PathBuf {
    out.join("runs").join(config).join(format!("seed-{seed}"))
}

/// The radar's mounting for the Doppler rotation, calibrated once per study when a run needs it.
type MountingCache = std::sync::Mutex<Option<YawRateModel>>;

fn run_one(
    plan: &Plan,
    (config, seed): (&StudyConfig, u64),
    splits: &[(Split, Vec<Sample>)],
    out: &Path,
    mounting: &MountingCache,
    progress: &(dyn Fn(StudyProgress) + Sync),
) -> Result<Vec<ResultRow>, StudyError> {
    let (method, best_epoch, epochs, train_seconds) = match &config.recipe {
        Recipe::Baseline(method) => (method.clone(), None, None, 0.0),
        Recipe::Train(base) => {
            let cfg = cmflow_nn::train::TrainConfig {
                seed,
                ..(**base).clone()
            };
            let run = run_dir(out, &config.trains_as, seed);
            // A re-scoring config and its trained config share the run folder: one trains it
            // while the other waits (another job or another process), then finds it finished.
            std::fs::create_dir_all(&run).map_err(|e| StudyError::io(&run, e))?;
            let _training = exclusive_lock(&run.join(".training.lock"))?;
            let on_train = |event| {
                progress(StudyProgress::Training {
                    config: &config.name,
                    seed,
                    event,
                })
            };
            let (report, _reused) = train_once(&cfg, &plan.store, &run, &on_train).map_err(|e| StudyError::Train {
                run: run.clone(),
                message: e.to_string(),
            })?;
            (
                Method::Model {
                    run,
                    checkpoint: None,
                    doppler_ego: config.doppler_ego,
                },
                report.best_epoch,
                Some(report.epochs.len()),
                report.epochs.iter().map(|e| e.seconds).sum(),
            )
        }
    };
    let method = method
        .calibrated_with(|| {
            // One calibration on the store's train split for every run of the study.
            let mut cached = mounting.lock().unwrap_or_else(std::sync::PoisonError::into_inner);
            match *cached {
                Some(model) => Ok(model),
                None => {
                    let model = cmflow_eval::calibrate_yaw_rate_on_store(&plan.store)?.model;
                    *cached = Some(model);
                    Ok(model)
                }
            }
        })
        .map_err(|e| StudyError::Score {
            config: config.name.clone(),
            seed,
            message: e.to_string(),
        })?;
    let mut rows = Vec::new();
    for (split, samples) in splits {
        let t1 = Instant::now();
        let scored = score(&method, samples, &|| {}).map_err(|e| StudyError::Score {
            config: config.name.clone(),
            seed,
            message: e.to_string(),
        })?;
        let trajectories = cmflow_eval::clip_trajectories(samples, &scored.predictions)
            .map_err(|e| StudyError::Score {
                config: config.name.clone(),
                seed,
                message: e.to_string(),
            })?
            .into_iter()
            .map(|t| (t.clip, t.metrics))
            .collect();
        rows.push(ResultRow {
            config: config.name.clone(),
            seed,
            split: *split,
            summary: scored.summary,
            trajectories,
            best_epoch,
            epochs,
            train_seconds,
            score_seconds: t1.elapsed().as_secs_f64(),
        });
    }
    Ok(rows)
}
