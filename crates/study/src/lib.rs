//! `cmflow study`: the paper's experiments rerun as a plan of configs × seeds on one sample
//! store, resumable at any point, reported with 95 % confidence intervals over seeds and paired
//! differences against a reference config (issue "study"). Also the other multi-stage pipeline,
//! the README's demo ([`demo`]), and the pictures both draw ([`pictures`], [`curves`]).

pub mod curves;
pub mod demo;
pub mod findings;
pub mod pictures;
pub mod plan;
pub mod report;
pub mod runner;

use std::path::PathBuf;

pub use findings::{Finding, FindingsFile, Outcome, outcome, read_findings, render_findings, render_power};
pub use plan::{Plan, PlanFile, Recipe, StudyConfig};
pub use report::{render_study_report, write_study_report};
pub use runner::{
    RESULTS_FILE, ResultRow, StudyOptions, StudyProgress, read_results, read_results_file, run_dir, run_id, run_ids,
    run_study,
};

/// Why a study could not run.
#[derive(Debug, thiserror::Error)]
pub enum StudyError {
    #[error("{path}: bad study plan: {message}")]
    Plan { path: PathBuf, message: String },
    #[error("{path}: {source}")]
    Io { path: PathBuf, source: std::io::Error },
    #[error("{path}: {message}")]
    Results { path: PathBuf, message: String },
    #[error("{out} holds the results of another plan (plan.json differs); use another --out or remove it")]
    OtherPlan { out: PathBuf },
    #[error("store {path}: {message}")]
    Store { path: PathBuf, message: String },
    #[error("train {run}: {message}")]
    Train { run: PathBuf, message: String },
    #[error("score {config} (seed {seed}): {message}")]
    Score { config: String, seed: u64, message: String },
    #[error("{path}: picture: {message}")]
    Picture { path: PathBuf, message: String },
}

impl StudyError {
    fn io(path: &std::path::Path, source: std::io::Error) -> Self {
        Self::Io {
            path: path.to_owned(),
            source,
        }
    }
}
