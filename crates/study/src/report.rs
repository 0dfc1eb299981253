//! The study's `report.md` and bar charts: per config and split the mean ± sd and 95 %
//! interval over seeds of each headline metric, the paired per-seed differences against the
//! reference config, and whether each run converged.

use std::fmt::Write as _;
use std::path::Path;

use cmflow_eval::{SeedStats, paired_difference, verdict};
use cmflow_viz::{Bar, PlotSpec, bar_chart};
use cmflow_vod::Split;

use crate::runner::ResultRow;
use crate::{Plan, StudyError};

/// A headline metric: its column name, how to read it from a result row, decimals, and whether
/// lower is better.
pub(crate) struct Metric {
    pub name: &'static str,
    pub get: fn(&ResultRow) -> Option<f64>,
    pub decimals: usize,
    pub lower_is_better: bool,
}

/// The mean over a row's clips of one chained-odometry figure (`None` without clips).
fn clip_mean(row: &ResultRow, get: fn(&cmflow_eval::TrajectoryMetrics) -> Option<f64>) -> Option<f64> {
    let values: Vec<f64> = row
        .trajectories
        .iter()
        .filter_map(|(_, t)| get(t))
        .filter(|v| v.is_finite())
        .collect();
    (!values.is_empty()).then(|| values.iter().sum::<f64>() / values.len() as f64)
}

/// The metric called `name` (a column of the report's tables).
pub(crate) fn metric(name: &str) -> Option<&'static Metric> {
    METRICS.iter().chain(&BUCKETED_METRICS).find(|m| m.name == name)
}

/// The report's column names, for error messages.
pub(crate) fn metric_names() -> Vec<&'static str> {
    METRICS.iter().chain(&BUCKETED_METRICS).map(|m| m.name).collect()
}

/// The bucketed EPE's overall figures (`cmflow_eval::bucketed`), a table of their own: only
/// stores prepared with `gt_class` have them.
pub(crate) const BUCKETED_METRICS: [Metric; 2] = [
    Metric {
        name: "bucketed static EPE [m]",
        get: |r| r.summary.bucketed.as_ref().and_then(|b| b.mean_static_epe),
        decimals: 4,
        lower_is_better: true,
    },
    Metric {
        name: "bucketed dynamic norm. EPE",
        get: |r| r.summary.bucketed.as_ref().and_then(|b| b.mean_dynamic_normalised),
        decimals: 3,
        lower_is_better: true,
    },
];

pub(crate) const METRICS: [Metric; 10] = [
    Metric {
        name: "EPE [m]",
        get: |r| Some(r.summary.epe),
        decimals: 4,
        lower_is_better: true,
    },
    Metric {
        name: "AccS",
        get: |r| Some(r.summary.acc_s),
        decimals: 3,
        lower_is_better: false,
    },
    Metric {
        name: "AccR",
        get: |r| Some(r.summary.acc_r),
        decimals: 3,
        lower_is_better: false,
    },
    Metric {
        name: "RNE [m]",
        get: |r| Some(r.summary.rne),
        decimals: 4,
        lower_is_better: true,
    },
    Metric {
        name: "MRNE [m]",
        get: |r| r.summary.mrne,
        decimals: 4,
        lower_is_better: true,
    },
    Metric {
        name: "mIoU",
        get: |r| r.summary.miou,
        decimals: 3,
        lower_is_better: false,
    },
    Metric {
        name: "RTE [m]",
        get: |r| r.summary.rte_m,
        decimals: 4,
        lower_is_better: true,
    },
    Metric {
        name: "RAE [°]",
        get: |r| r.summary.rae_deg,
        decimals: 3,
        lower_is_better: true,
    },
    Metric {
        name: "ATE [m]",
        get: |r| clip_mean(r, |t| Some(t.ate_rmse_m)),
        decimals: 3,
        lower_is_better: true,
    },
    Metric {
        name: "drift [%/100 m]",
        get: |r| clip_mean(r, |t| t.drift_percent_per_100m),
        decimals: 2,
        lower_is_better: true,
    },
];

pub(crate) fn rows_of<'a>(rows: &'a [ResultRow], config: &str, split: Split) -> Vec<&'a ResultRow> {
    rows.iter().filter(|r| r.config == config && r.split == split).collect()
}

fn stats(rows: &[&ResultRow], metric: &Metric) -> Option<SeedStats> {
    let values: Option<Vec<f64>> = rows.iter().map(|r| (metric.get)(r)).collect();
    SeedStats::of(&values?)
}

/// `(seed, candidate, reference)` for every seed of the candidate; a side with a single run (a
/// baseline) pairs with every seed of the other.
pub(crate) fn pairs(cand: &[&ResultRow], reference: &[&ResultRow], metric: &Metric) -> Vec<(u64, f64, f64)> {
    if let ([single], [_, _, ..]) = (cand, reference) {
        return reference
            .iter()
            .filter_map(|r| Some((r.seed, (metric.get)(single)?, (metric.get)(r)?)))
            .collect();
    }
    cand.iter()
        .filter_map(|c| {
            let r = if reference.len() == 1 {
                reference[0]
            } else {
                reference.iter().find(|r| r.seed == c.seed)?
            };
            Some((c.seed, (metric.get)(c)?, (metric.get)(r)?))
        })
        .collect()
}

/// The report as Markdown.
pub fn render_study_report(plan: &Plan, rows: &[ResultRow]) -> String {
    let mut md = String::new();
    // Writing into a String cannot fail.
    let _ = write_report(&mut md, plan, rows);
    md
}

fn write_report(md: &mut String, plan: &Plan, rows: &[ResultRow]) -> std::fmt::Result {
    writeln!(md, "# cmflow study\n")?;
    writeln!(
        md,
        "Store `{}`; {} configs, {} runs finished of {}. Each cell: mean ± sample sd over seeds [95 % \
         Student-t interval of the mean]; a baseline is one run.\n",
        plan.store.display(),
        plan.configs.len(),
        rows.iter()
            .map(|r| (&r.config, r.seed))
            .collect::<std::collections::BTreeSet<_>>()
            .len(),
        plan.runs().len()
    )?;
    for &split in &plan.splits {
        writeln!(md, "## {split} split\n")?;
        let header: Vec<&str> = METRICS.iter().map(|m| m.name).collect();
        writeln!(md, "| config | seeds | {} |", header.join(" | "))?;
        writeln!(md, "| --- | ---: |{}", " ---: |".repeat(METRICS.len()))?;
        write_config_rows(md, plan, rows, split, &METRICS)?;
        writeln!(md)?;
        if rows.iter().any(|r| r.split == split && r.summary.bucketed.is_some()) {
            writeln!(
                md,
                "Bucketed EPE (Argoverse 2, 2024; means over classes, `cmflow_eval::bucketed`):\n"
            )?;
            let header: Vec<&str> = BUCKETED_METRICS.iter().map(|m| m.name).collect();
            writeln!(md, "| config | seeds | {} |", header.join(" | "))?;
            writeln!(md, "| --- | ---: |{}", " ---: |".repeat(BUCKETED_METRICS.len()))?;
            write_config_rows(md, plan, rows, split, &BUCKETED_METRICS)?;
            writeln!(md)?;
        }
        if let Some(reference) = &plan.reference {
            write_paired(md, plan, rows, split, reference)?;
        }
    }
    write_convergence(md, plan, rows)
}

/// One row per config with runs on `split`: each metric's mean ± sd [interval] over seeds.
fn write_config_rows(
    md: &mut String,
    plan: &Plan,
    rows: &[ResultRow],
    split: Split,
    metrics: &[Metric],
) -> std::fmt::Result {
    for c in &plan.configs {
        let rs = rows_of(rows, &c.name, split);
        if rs.is_empty() {
            continue;
        }
        let cells: Vec<String> = metrics
            .iter()
            .map(|m| stats(&rs, m).map_or("–".into(), |s| s.display(m.decimals)))
            .collect();
        writeln!(md, "| {} | {} | {} |", c.name, rs.len(), cells.join(" | "))?;
    }
    Ok(())
}

fn write_paired(md: &mut String, plan: &Plan, rows: &[ResultRow], split: Split, reference: &str) -> std::fmt::Result {
    let base = rows_of(rows, reference, split);
    if base.is_empty() {
        return Ok(());
    }
    writeln!(
        md,
        "Paired differences against `{reference}` (config − reference, per seed; the verdict says \
         whether the 95 % interval excludes zero in the better direction):\n"
    )?;
    let header: Vec<&str> = METRICS.iter().map(|m| m.name).collect();
    writeln!(md, "| config | pairs | {} |", header.join(" | "))?;
    writeln!(md, "| --- | ---: |{}", " --- |".repeat(METRICS.len()))?;
    for c in plan.configs.iter().filter(|c| c.name != reference) {
        let cand = rows_of(rows, &c.name, split);
        if cand.is_empty() {
            continue;
        }
        let n = pairs(&cand, &base, &METRICS[0]).len();
        let cells: Vec<String> = METRICS
            .iter()
            .map(|m| match paired_difference(&pairs(&cand, &base, m)) {
                Some(d) => {
                    let better = verdict(&d, m.lower_is_better);
                    format!("{} {}", d.display(m.decimals), verdict_word(better))
                }
                None => "–".into(),
            })
            .collect();
        writeln!(md, "| {} | {n} | {} |", c.name, cells.join(" | "))?;
    }
    writeln!(md)
}

fn verdict_word(v: cmflow_eval::Verdict) -> &'static str {
    match v {
        cmflow_eval::Verdict::Reproduced => "**better**",
        cmflow_eval::Verdict::Contradicted => "**worse**",
        cmflow_eval::Verdict::Absent | cmflow_eval::Verdict::Inconclusive => "(no difference shown)",
    }
}

/// Each learned config's best-epoch distribution, and the runs that may not have converged:
/// those that trained every epoch allowed with the best at the last one (said, not hidden),
/// and those that hit the maximum without the stopping rule firing.
fn write_convergence(md: &mut String, plan: &Plan, rows: &[ResultRow]) -> std::fmt::Result {
    writeln!(md, "## Convergence\n")?;
    writeln!(
        md,
        "Per learned config: the epoch of the best validation RNE over its runs (min / median / max), \
         the epochs trained, and the runs that trained the maximum (the stopping rule did not fire).\n"
    )?;
    writeln!(
        md,
        "| config | runs | best epoch min / median / max | epochs trained | hit the maximum |"
    )?;
    writeln!(md, "| --- | ---: | --- | --- | --- |")?;
    let mut unconverged = Vec::new();
    for c in &plan.configs {
        let Some(train) = c.recipe.train_config() else { continue };
        let mut seen = std::collections::BTreeSet::new();
        let runs: Vec<&ResultRow> = rows
            .iter()
            .filter(|r| r.config == c.name && seen.insert(r.seed))
            .collect();
        let mut best: Vec<usize> = runs.iter().filter_map(|r| r.best_epoch).collect();
        best.sort_unstable();
        let mut trained: Vec<usize> = runs.iter().filter_map(|r| r.epochs).collect();
        trained.sort_unstable();
        let at_max: Vec<String> = runs
            .iter()
            .filter(|r| r.epochs == Some(train.epochs))
            .map(|r| format!("seed {}", r.seed))
            .collect();
        unconverged.extend(
            runs.iter()
                .filter(|r| matches!((r.best_epoch, r.epochs), (Some(b), Some(n)) if b + 1 == n))
                .map(|r| format!("{} (seed {})", r.config, r.seed)),
        );
        let spread = |v: &[usize]| match (v.first(), v.get(v.len() / 2), v.last()) {
            (Some(lo), Some(mid), Some(hi)) => format!("{lo} / {mid} / {hi}"),
            _ => "–".into(),
        };
        let trained = match (trained.first(), trained.last()) {
            (Some(lo), Some(hi)) if lo == hi => format!("{lo} of {}", train.epochs),
            (Some(lo), Some(hi)) => format!("{lo}–{hi} of {}", train.epochs),
            _ => "–".into(),
        };
        let at_max = if at_max.is_empty() {
            "none".to_owned()
        } else {
            at_max.join(", ")
        };
        writeln!(
            md,
            "| {} | {} | {} | {trained} | {at_max} |",
            c.name,
            runs.len(),
            spread(&best)
        )?;
    }
    writeln!(md)?;
    if unconverged.is_empty() {
        writeln!(
            md,
            "Every trained run reached its best validation RNE before its last epoch."
        )
    } else {
        writeln!(
            md,
            "Best validation RNE at the last epoch (may not have converged): {}.",
            unconverged.join(", ")
        )
    }
}

/// Writes `report.md` (with the verdict table of `findings` after the tables, when there are
/// any) and one EPE bar chart per split (`epe_<split>.png`) into `out`.
pub fn write_study_report(
    plan: &Plan,
    rows: &[ResultRow],
    findings: &[crate::Finding],
    out: &Path,
) -> Result<(), StudyError> {
    let path = out.join("report.md");
    let mut md = render_study_report(plan, rows);
    if !findings.is_empty() {
        md.push('\n');
        md.push_str(&crate::render_findings(findings, rows));
    }
    cmflow_vod::write_atomic(&path, md.as_bytes()).map_err(|e| StudyError::Results {
        path: path.clone(),
        message: e.to_string(),
    })?;
    for &split in &plan.splits {
        let bars: Vec<Bar> = plan
            .configs
            .iter()
            .filter_map(|c| {
                let s = stats(&rows_of(rows, &c.name, split), &METRICS[0])?;
                Some(Bar {
                    label: c.name.clone(),
                    value: s.mean,
                    interval: s.ci95,
                })
            })
            .collect();
        let png = out.join(format!("epe_{split}.png"));
        let spec = PlotSpec::new(format!("{split} EPE: mean and 95 % interval over seeds"), "", "EPE [m]");
        bar_chart(&png, &spec, &bars).map_err(|e| StudyError::Picture {
            path: png.clone(),
            message: e.to_string(),
        })?;
    }
    Ok(())
}
