//! The `cmflow demo` report (`report.md`): the test-split tables, per-method speed, odometry,
//! training curves, pictures and the pseudo-label quality, from the parts the demo gathered.
//! Everything arrives as names, numbers, text and relative picture paths, so this module knows
//! nothing of the simulator, the store or the networks.

use std::fmt::Write as _;

use crate::Summary;
use crate::report::markdown_table;

/// One method's result on the test split.
#[derive(Clone, Copy, Debug)]
pub struct MethodResult<'a> {
    pub name: &'a str,
    pub summary: &'a Summary,
    /// Milliseconds of prediction per frame pair.
    pub ms_per_pair: f64,
}

/// The demo's seven methods, by role.
#[derive(Clone, Copy, Debug)]
pub struct DemoResults<'a> {
    /// CMFlow trained with the cross-modal losses.
    pub cross_modal: MethodResult<'a>,
    /// The same model with the radar's Doppler ego motion in place of its own (test-time
    /// Doppler ego, [`crate::with_doppler_ego`]).
    pub cross_modal_doppler: MethodResult<'a>,
    /// RaFlow (self-supervised losses only).
    pub raflow: MethodResult<'a>,
    pub icp: MethodResult<'a>,
    /// Graph Prior (per-pair optimisation, [`mod@crate::graph_prior`]).
    pub graph_prior: MethodResult<'a>,
    /// The Doppler baseline (learning-free, radar only, [`mod@crate::doppler`]).
    pub doppler: MethodResult<'a>,
    /// The recorded ego motion as every point's flow.
    pub oracle: MethodResult<'a>,
}

impl<'a> DemoResults<'a> {
    /// In table order.
    pub fn all(&self) -> [MethodResult<'a>; 7] {
        [
            self.cross_modal,
            self.cross_modal_doppler,
            self.raflow,
            self.icp,
            self.graph_prior,
            self.doppler,
            self.oracle,
        ]
    }
}

/// Everything the report shows. Paths are relative to the report's folder.
#[derive(Clone, Debug)]
pub struct DemoReport<'a> {
    pub preset: &'a str,
    pub seed: u64,
    pub epochs: usize,
    /// Wall time of this invocation.
    pub seconds: f64,
    pub results: DemoResults<'a>,
    /// [`crate::trajectory_table`] of the cross-modal model.
    pub trajectory_table: &'a str,
    pub trajectory_pictures: &'a [String],
    pub loss_png: &'a str,
    pub val_png: &'a str,
    /// What the prediction pictures show.
    pub legend: &'a str,
    /// (sample id, picture) of the cross-modal model's predictions.
    pub pictures: &'a [(String, String)],
    /// The pseudo-label quality table of the train split, when the store has ground truth.
    pub label_quality: Option<String>,
    pub store: &'a str,
    pub store_summaries: &'a [String],
    pub sim_dir: &'a str,
    pub sim_summary: String,
}

/// Whether the cross-modal model beats RaFlow and ICP on EPE, said plainly either way.
pub fn verdict(r: &DemoResults) -> String {
    let (cm, ra, icp) = (r.cross_modal.summary.epe, r.raflow.summary.epe, r.icp.summary.epe);
    let ahead = cm < ra && cm < icp;
    format!(
        "{}: {} EPE {cm:.4} m, {} {ra:.4} m, ICP {icp:.4} m.",
        if ahead {
            "The cross-modal model is ahead of RaFlow and ICP on EPE"
        } else {
            "Finding: the cross-modal model is NOT ahead of both RaFlow and ICP on EPE in this run"
        },
        r.cross_modal.name,
        r.raflow.name,
    )
}

/// The whole report as Markdown.
pub fn render_demo_report(p: &DemoReport) -> String {
    let mut md = String::new();
    // Writing into a String cannot fail.
    let _ = write_report(&mut md, p);
    md
}

fn write_report(md: &mut String, p: &DemoReport) -> std::fmt::Result {
    writeln!(md, "# cmflow demo\n")?;
    writeln!(
        md,
        "Simulated `{}` drive (seed {}) → samples with cross-modal pseudo labels → CMFlow (small, \
         losses o,l,c) and RaFlow (small, self-supervised losses) trained {} epochs each → scored on \
         the test split against ICP, Graph Prior and the radar's own Doppler ego motion (alone, and in \
         place of CMFlow's). This invocation took {:.0} s (stages finished by an earlier run are reused).\n",
        p.preset, p.seed, p.epochs, p.seconds
    )?;
    writeln!(md, "## Test split results\n\n{}\n", verdict(&p.results))?;
    let rows: Vec<(&str, &Summary)> = p.results.all().iter().map(|m| (m.name, m.summary)).collect();
    writeln!(md, "{}\n", markdown_table(&rows))?;
    writeln!(
        md,
        "Metrics as SPEC §5 (per frame, averaged over frames); RNE divides each error by the radar/LiDAR \
         resolution ratio; segmentation's positive class is static; mIoU is the official value (a class \
         absent from a frame scores 0), mIoU (present classes) scores it 1. The ego-motion oracle uses the \
         recorded ego motion as every point's flow: what a method that only gets the static world right \
         can reach. Doppler: each frame's velocity fitted to its radial velocities, the pair's motion from \
         the two (rotation from the lateral velocity and the radar's mounting, calibrated once on the train \
         split), every point moved by it, the fit's inliers static; learning-free and radar only. \
         \"+ Doppler ego\": the model's flow and mask with that ego motion on its static points. One run of one seed: it does not rank methods whose scores are within seed noise \
         (docs/results.md).\n"
    )?;
    for m in p.results.all() {
        writeln!(md, "- {}: {:.1} ms per frame pair", m.name, m.ms_per_pair)?;
    }
    writeln!(
        md,
        "\n## Long-term odometry ({})\n\n{}",
        p.results.cross_modal.name, p.trajectory_table
    )?;
    for path in p.trajectory_pictures {
        writeln!(md, "![trajectory]({path})\n")?;
    }
    writeln!(
        md,
        "## Training\n\n![loss]({})\n\n![val EPE]({})\n",
        p.loss_png, p.val_png
    )?;
    writeln!(
        md,
        "## Predictions of {} on test pairs\n\n{}\n",
        p.results.cross_modal.name, p.legend
    )?;
    for (id, path) in p.pictures {
        writeln!(md, "### {id}\n\n![{id}]({path})\n")?;
    }
    if let Some(q) = &p.label_quality {
        writeln!(
            md,
            "## Cross-modal supervision on the train split\n\nPseudo labels from the recorded poses (S^v), \
             cmflow's LiDAR detector + tracker (S^l, S^fg, F^fg) and optical flow, scored against the \
             simulator's annotations.\n\n{q}"
        )?;
    }
    writeln!(md, "## Sample store (`{}`)\n\n```", p.store)?;
    for s in p.store_summaries {
        writeln!(md, "{s}")?;
    }
    writeln!(md, "```\n")?;
    writeln!(md, "## Simulated log (`{}`)\n\n```\n{}\n```", p.sim_dir, p.sim_summary)
}
