//! `cmflow study`: runs a plan of configs × seeds (see `studies/`), resumably, and writes
//! `results.jsonl`, `report.md` and bar charts into `--out`.

use std::io::Write as _;
use std::path::PathBuf;

use anyhow::Context;

use cmflow_study::{Plan, StudyOptions, StudyProgress, read_findings, run_study, write_study_report};

use super::train::EpochPrinter;

#[derive(clap::Args)]
pub struct Args {
    /// The plan (TOML; `studies/smoke.toml`, `studies/paper.toml`).
    #[arg(long)]
    plan: PathBuf,
    /// Study folder: runs/CONFIG/seed-SEED/, results.jsonl, report.md, epe_SPLIT.png. Rerun
    /// the same command to continue an interrupted study.
    #[arg(long)]
    out: PathBuf,
    /// Use this sample store instead of the plan's.
    #[arg(long)]
    store: Option<PathBuf>,
    /// Train this many runs at the same time, with the same numbers as one at a time. One
    /// training keeps about 1.7 of 2 cores busy, so on 2 cores `--jobs 2` is no faster
    /// (measured: 53–57 s a parallel epoch against 23–27 s alone); it pays with more cores
    /// than one training uses. With more than one, each epoch prints one line and there are
    /// no progress bars.
    #[arg(long, default_value_t = 1)]
    jobs: usize,
    /// Pre-registered findings (TOML, e.g. `studies/paper-findings.toml`): the report ends with
    /// a verdict per finding (reproduced, contradicted, absent, inconclusive) from the paired
    /// intervals, and each finding's power calculation (seeds for a half-width ≤ δ).
    #[arg(long)]
    findings: Option<PathBuf>,
    /// Write `report.md` from the results so far without running anything (safe while the
    /// same study runs in another process: both write the report atomically). Rows of other
    /// machines, copied into the folder as `results-NAME.jsonl`, are merged in.
    #[arg(long)]
    report_only: bool,
    /// Print the plan's run ids (`CONFIG/seed-N`), one per line, with `done` or `pending`,
    /// and run nothing: the task list of a cluster's job array.
    #[arg(long)]
    list: bool,
    /// Run only this run id (from `--list`). Several processes with different ids may share
    /// one `--out`: each merges its rows into `results.jsonl` under a file lock.
    #[arg(long)]
    only: Option<String>,
    /// A results file kept beside the code (e.g. `docs/study-v2/results.jsonl`, committed as
    /// rows arrive): its rows count as done, so a new machine trains only what is missing,
    /// and every new row is merged into it too.
    #[arg(long)]
    committed: Option<PathBuf>,
    /// Print each finding's power calculation (paired sd so far, δ, seeds for a 95 %
    /// half-width ≤ δ) from the results so far, and run nothing. Needs `--findings`.
    #[arg(long, requires = "findings")]
    power: bool,
}

fn minutes(seconds: f64) -> String {
    if seconds < 90.0 {
        format!("{seconds:.0} s")
    } else {
        format!("{:.0} min", seconds / 60.0)
    }
}

pub fn run(args: Args) -> anyhow::Result<()> {
    let mut plan = Plan::read(&args.plan)?;
    if let Some(store) = args.store {
        plan.store = store;
    }
    let findings = match &args.findings {
        Some(path) => read_findings(path, &plan)?,
        None => Vec::new(),
    };
    let rows_so_far = || -> anyhow::Result<Vec<cmflow_study::ResultRow>> {
        let mut rows = cmflow_study::read_results(&args.out)?;
        if let Some(path) = &args.committed {
            rows.extend(cmflow_study::read_results_file(path)?);
        }
        Ok(rows)
    };
    if args.list {
        let rows = rows_so_far()?;
        let mut out = std::io::stdout().lock();
        for (config, seed) in plan.runs() {
            let done = plan.splits.iter().all(|split| {
                rows.iter()
                    .any(|r| r.config == config.name && r.seed == seed && r.split == *split)
            });
            let line = format!(
                "{} {}",
                cmflow_study::run_id(&config.name, seed),
                if done { "done" } else { "pending" }
            );
            // A closed pipe (`| head`) ends the listing quietly.
            if writeln!(out, "{line}").is_err() {
                break;
            }
        }
        return Ok(());
    }
    if args.power {
        let rows = rows_so_far()?;
        print!("{}", cmflow_study::render_power(&findings, &rows));
        return Ok(());
    }
    if args.report_only {
        let rows = cmflow_study::read_results(&args.out)?;
        write_study_report(&plan, &rows, &findings, &args.out)?;
        println!(
            "{} result rows; report: {}",
            rows.len(),
            args.out.join("report.md").display()
        );
        return Ok(());
    }
    let printer = std::sync::Mutex::new(EpochPrinter::new(""));
    let on_progress = |event: StudyProgress| match event {
        StudyProgress::RunStart {
            index,
            total,
            config,
            seed,
            eta_seconds,
        } => {
            if let (Ok(mut p), 1) = (printer.lock(), args.jobs) {
                *p = EpochPrinter::new(&format!("{config}/{seed}"));
            }
            let eta = eta_seconds.map_or(String::new(), |s| format!(", about {} left", minutes(s)));
            println!("run {}/{total}: {config}, seed {seed}{eta}", index + 1);
        }
        StudyProgress::Skipped { config, seed } => println!("done before: {config}, seed {seed}"),
        StudyProgress::Training { config, seed, event } if args.jobs > 1 => {
            if let cmflow_nn::train::TrainProgress::EpochEnd(log) = event {
                let val = log
                    .val
                    .map_or("no validation".into(), |v| format!("val RNE {:.4} m", v.rne));
                println!(
                    "{config}/{seed} epoch {:>3}  train loss {:.4}  {val}  ({:.1} s)",
                    log.epoch, log.train.total, log.seconds
                );
            }
        }
        StudyProgress::Training { event, .. } => {
            if let Ok(printer) = printer.lock() {
                printer.handle(event);
            }
        }
    };
    let options = StudyOptions {
        max_runs: None,
        jobs: args.jobs,
        only: args.only.clone(),
        committed: args.committed.clone(),
    };
    let rows = run_study(&plan, &args.out, &options, &on_progress);
    crate::logging::clear_progress();
    let rows = rows.with_context(|| format!("study {}", args.plan.display()))?;
    write_study_report(&plan, &rows, &findings, &args.out)?;
    println!(
        "{} result rows; report: {}",
        rows.len(),
        args.out.join("report.md").display()
    );
    Ok(())
}
