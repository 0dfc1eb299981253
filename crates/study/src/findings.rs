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
//! ```
//!
//! A verdict is **reproduced** when the 95 % interval of the paired per-seed difference
//! (candidate − reference) excludes zero in the better direction, **contradicted** when it
//! excludes zero the other way, **inconclusive** otherwise; a finding whose configs have no
//! results yet says so.

use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use cmflow_eval::{Verdict, paired_difference, verdict};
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
    pub verdict: Option<Verdict>,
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
    Outcome {
        pairs: paired.len(),
        verdict: difference.as_ref().map(|d| verdict(d, finding.metric.lower_is_better)),
        difference,
        reference_mean,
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
         excludes zero in the paper's direction; contradicted = it excludes zero the other way.\n"
    )?;
    writeln!(
        md,
        "| claim | paper | candidate − reference | metric (split) | pairs | difference | relative | verdict |"
    )?;
    writeln!(md, "| --- | --- | --- | --- | ---: | --- | ---: | --- |")?;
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
        writeln!(
            md,
            "| {} | {} | {} − {} | {} ({}) | {} | {difference} | {relative} | {verdict} |",
            f.spec.claim, f.spec.paper, f.spec.candidate, f.spec.reference, f.spec.metric, f.split, o.pairs
        )?;
    }
    writeln!(md)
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
