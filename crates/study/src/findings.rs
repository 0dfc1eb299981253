//! Pre-registered findings: a TOML file, written before any test number is looked at, that
//! names each claim of a paper as "config A is better than config B on metric M", and the
//! verdict table the study's results give each one (`cmflow study --findings FILE`).
//!
//! ```toml
//! [[finding]]
//! claim = "Cross-modal training beats RaFlow on EPE"
//! paper = "−37.6 % (Table 1)"   # what the paper reports, shown beside our number
//! candidate = "cmflow-olc"       # the config the paper says is better
//! reference = "raflow"
//! metric = "EPE [m]"             # a column of report.md
//! split = "test"                 # default test
//! delta_relative = 0.05          # the equivalence margin δ as a share of the reference's
//!                                # mean (default 0.05), or
//! # delta = 0.01                 # δ in the metric's units
//! ```
//!
//! A verdict is **reproduced** when the 95 % interval of the paired per-seed difference
//! (candidate − reference) excludes zero in the better direction, **contradicted** when it
//! excludes zero the other way, **absent** when it contains zero and lies wholly within ±δ
//! (the effect, if any, is smaller than δ), **inconclusive** otherwise; a finding whose
//! configs have no results yet says so. Each finding also gets its power calculation: the
//! seeds that would give a 95 % half-width ≤ δ at the paired standard deviation observed.

use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use cmflow_eval::{Verdict, paired_difference, seeds_for_half_width, verdict_with_margin};
use cmflow_vod::Split;
use serde::{Deserialize, Serialize};

use crate::report::{Metric, metric, metric_names, pairs, rows_of};
use crate::runner::ResultRow;
use crate::{Plan, StudyError};

/// The findings file as written.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct FindingsFile {
    #[serde(rename = "finding")]
    pub findings: Vec<FindingSpec>,
}

/// One finding as written.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct FindingSpec {
    pub claim: String,
    #[serde(default)]
    pub paper: String,
    pub candidate: String,
    pub reference: String,
    pub metric: String,
    pub split: Option<String>,
    /// The equivalence margin δ in the metric's units ...
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub delta: Option<f64>,
    /// ... or as a share of the reference's mean (default [`DEFAULT_DELTA_RELATIVE`]).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub delta_relative: Option<f64>,
}

/// δ when a finding gives none: 5 % of the reference's mean.
pub const DEFAULT_DELTA_RELATIVE: f64 = 0.05;
/// The power calculation looks no further than this many seeds.
pub const MAX_SEEDS: usize = 100;

impl FindingSpec {
    /// δ for a reference mean of `reference_mean`.
    pub fn delta_for(&self, reference_mean: f64) -> f64 {
        self.delta
            .unwrap_or_else(|| self.delta_relative.unwrap_or(DEFAULT_DELTA_RELATIVE) * reference_mean.abs())
    }
}

/// A checked finding.
pub struct Finding {
    pub spec: FindingSpec,
    pub split: Split,
    metric: &'static Metric,
}

/// The outcome of one finding on a study's rows.
#[derive(Clone, Debug, PartialEq)]
pub struct Outcome {
    /// Seeds paired.
    pub pairs: usize,
    /// Mean, sd and 95 % interval of candidate − reference; `None` without pairs.
    pub difference: Option<cmflow_eval::SeedStats>,
    /// Mean of the reference (for the relative change).
    pub reference_mean: Option<f64>,
    /// The equivalence margin δ (metric units).
    pub delta: Option<f64>,
    pub verdict: Option<Verdict>,
    /// Seeds for a 95 % half-width ≤ δ at the observed paired sd (`None`: no sd yet, or more
    /// than [`MAX_SEEDS`]).
    pub seeds_needed: Option<usize>,
}

/// Reads a findings file and checks it against `plan`: every config must be one of the plan's
/// and every metric a column of the report.
pub fn read_findings(path: &Path, plan: &Plan) -> Result<Vec<Finding>, StudyError> {
    let bad = |message: String| StudyError::Plan {
        path: PathBuf::from(path),
        message,
    };
    let text = std::fs::read_to_string(path).map_err(|e| bad(e.to_string()))?;
    let file: FindingsFile = toml::from_str(&text).map_err(|e| bad(e.to_string()))?;
    file.findings
        .into_iter()
        .map(|spec| check(spec, plan).map_err(&bad))
        .collect()
}

fn check(spec: FindingSpec, plan: &Plan) -> Result<Finding, String> {
    for name in [&spec.candidate, &spec.reference] {
        if !plan.configs.iter().any(|c| &c.name == name) {
            return Err(format!(
                "finding {:?}: {name:?} is not a config of the plan",
                spec.claim
            ));
        }
    }
    let metric = metric(&spec.metric).ok_or_else(|| {
        format!(
            "finding {:?}: unknown metric {:?} (one of {})",
            spec.claim,
            spec.metric,
            metric_names().join(", ")
        )
    })?;
    let split = match &spec.split {
        Some(s) => s
            .parse::<Split>()
            .map_err(|e| format!("finding {:?}: {e}", spec.claim))?,
        None => Split::Test,
    };
    Ok(Finding { spec, split, metric })
}

/// The outcome of `finding` on `rows`.
pub fn outcome(finding: &Finding, rows: &[ResultRow]) -> Outcome {
    let cand = rows_of(rows, &finding.spec.candidate, finding.split);
    let base = rows_of(rows, &finding.spec.reference, finding.split);
    let paired = pairs(&cand, &base, finding.metric);
    let difference = paired_difference(&paired);
    let reference_mean = (!paired.is_empty()).then(|| paired.iter().map(|p| p.2).sum::<f64>() / paired.len() as f64);
    let delta = reference_mean.map(|m| finding.spec.delta_for(m));
    let verdict = difference
        .as_ref()
        .zip(delta)
        .map(|(d, delta)| verdict_with_margin(d, finding.metric.lower_is_better, delta));
    let seeds_needed = difference
        .as_ref()
        .and_then(|d| d.sd)
        .zip(delta)
        .and_then(|(sd, delta)| seeds_for_half_width(sd, delta, MAX_SEEDS));
    Outcome {
        pairs: paired.len(),
        verdict,
        difference,
        reference_mean,
        delta,
        seeds_needed,
    }
}

/// The findings table (Markdown).
pub fn render_findings(findings: &[Finding], rows: &[ResultRow]) -> String {
    let mut md = String::new();
    // Writing into a String cannot fail.
    let _ = write_findings(&mut md, findings, rows);
    md
}

fn write_findings(md: &mut String, findings: &[Finding], rows: &[ResultRow]) -> std::fmt::Result {
    writeln!(md, "## Findings\n")?;
    writeln!(
        md,
        "Each claim as candidate − reference on one metric, paired per seed: mean ± sd [95 % \
         interval] and the change relative to the reference's mean. Reproduced = the interval \
         excludes zero in the paper's direction; contradicted = it excludes zero the other way; \
         absent = it contains zero and lies within ±δ (the effect is smaller than δ); inconclusive \
         = none of these. Seeds for ±δ: the seeds a 95 % half-width ≤ δ needs at the paired sd \
         observed (the power calculation for the next study).\n"
    )?;
    writeln!(
        md,
        "| claim | paper | candidate − reference | metric (split) | pairs | difference | relative | δ | verdict | seeds for ±δ |"
    )?;
    writeln!(md, "| --- | --- | --- | --- | ---: | --- | ---: | ---: | --- | ---: |")?;
    for f in findings {
        let o = outcome(f, rows);
        let (difference, relative, verdict) = match &o.difference {
            Some(d) => (
                d.display(f.metric.decimals),
                o.reference_mean
                    .filter(|m| m.abs() > 1e-12)
                    .map_or("–".into(), |m| format!("{:+.1} %", 100.0 * d.mean / m)),
                o.verdict.map_or("–".into(), |v| format!("**{v}**")),
            ),
            None => ("–".into(), "–".into(), "not run yet".into()),
        };
        let delta = o
            .delta
            .map_or("–".into(), |d| format!("{d:.prec$}", prec = f.metric.decimals));
        let seeds = match (&o.difference, o.seeds_needed) {
            (_, Some(n)) => n.to_string(),
            (Some(d), None) if d.sd.is_some() => format!("> {MAX_SEEDS}"),
            _ => "–".into(),
        };
        writeln!(
            md,
            "| {} | {} | {} − {} | {} ({}) | {} | {difference} | {relative} | {delta} | {verdict} | {seeds} |",
            f.spec.claim, f.spec.paper, f.spec.candidate, f.spec.reference, f.spec.metric, f.split, o.pairs
        )?;
    }
    writeln!(md)
}

/// The power calculation of every finding as a table: seeds paired so far, the paired sd,
/// δ, the current 95 % half-width, and the seeds a half-width ≤ δ needs at that sd.
pub fn render_power(findings: &[Finding], rows: &[ResultRow]) -> String {
    let mut md = String::from(
        "| claim | candidate − reference | metric | pairs | paired sd | δ | half-width now | seeds for ±δ |\n\
         | --- | --- | --- | ---: | ---: | ---: | ---: | ---: |\n",
    );
    for f in findings {
        let o = outcome(f, rows);
        let d = f.metric.decimals + 1;
        let sd = o.difference.as_ref().and_then(|x| x.sd);
        let half = o
            .difference
            .as_ref()
            .and_then(|x| x.ci95)
            .map(|(lo, hi)| (hi - lo) / 2.0);
        let num = |v: Option<f64>| v.map_or("–".into(), |v| format!("{v:.d$}"));
        let seeds = match (sd, o.seeds_needed) {
            (_, Some(n)) => n.to_string(),
            (Some(_), None) => format!("> {MAX_SEEDS}"),
            (None, None) => "–".into(),
        };
        let _ = writeln!(
            md,
            "| {} | {} − {} | {} ({}) | {} | {} | {} | {} | {seeds} |",
            f.spec.claim,
            f.spec.candidate,
            f.spec.reference,
            f.spec.metric,
            f.split,
            o.pairs,
            num(sd),
            num(o.delta),
            num(half)
        );
    }
    md
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_shipped_findings_match_their_plans() {
        let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../studies");
        for (plan, findings, count) in [
            ("paper.toml", "paper-findings.toml", 18),
            ("paper-fig6.toml", "paper-fig6-findings.toml", 4),
            ("baselines.toml", "baselines-findings.toml", 4),
            ("paper-v2.toml", "paper-v2-findings.toml", 23),
        ] {
            let plan = Plan::read(&dir.join(plan)).unwrap();
            let read = read_findings(&dir.join(findings), &plan).unwrap_or_else(|e| panic!("{findings}: {e}"));
            assert_eq!(read.len(), count, "{findings}");
            assert!(
                read.iter().all(|f| f.split == Split::Test),
                "{findings}: every finding is judged on test"
            );
        }
    }

    #[test]
    fn the_fig6_findings_are_the_paper_findings_fig6_part() {
        let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../studies");
        let specs = |name: &str| {
            let plan = Plan::read(&dir.join(name.replace("-findings", ""))).unwrap();
            read_findings(&dir.join(name), &plan)
                .unwrap()
                .into_iter()
                .map(|f| f.spec)
                .collect::<Vec<_>>()
        };
        let paper = specs("paper-findings.toml");
        let fig6 = specs("paper-fig6-findings.toml");
        assert_eq!(fig6[..], paper[paper.len() - fig6.len()..]);
    }

    /// Study v2 judges v1's 18 claims again (the same configs and metrics; only δ is new),
    /// then five of its own.
    #[test]
    fn the_v2_findings_repeat_the_v1_claims() {
        let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../studies");
        let specs = |plan: &str, findings: &str| {
            let plan = Plan::read(&dir.join(plan)).unwrap();
            read_findings(&dir.join(findings), &plan)
                .unwrap()
                .into_iter()
                .map(|f| (f.spec.claim, f.spec.candidate, f.spec.reference, f.spec.metric))
                .collect::<Vec<_>>()
        };
        let v1 = specs("paper.toml", "paper-findings.toml");
        let v2 = specs("paper-v2.toml", "paper-v2-findings.toml");
        assert_eq!(v2[..v1.len()], v1[..]);
        let v2_plan = Plan::read(&dir.join("paper-v2.toml")).unwrap();
        for c in v2_plan.configs.iter().filter_map(|c| c.recipe.train_config()) {
            assert_eq!((c.epochs, c.patience), (40, Some(4)));
        }
    }

    #[test]
    fn a_finding_without_results_says_so() {
        let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../studies");
        let plan = Plan::read(&dir.join("baselines.toml")).unwrap();
        let findings = read_findings(&dir.join("baselines-findings.toml"), &plan).unwrap();
        let md = render_findings(&findings, &[]);
        assert_eq!(md.matches("not run yet").count(), findings.len(), "{md}");
        assert_eq!(outcome(&findings[0], &[]).pairs, 0);
    }
}
