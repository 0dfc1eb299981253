//! `cmflow demo`: the README's main job. Today: simulate the `demo` preset, prepare its samples
//! with ground truth, and write a report with statistics and pictures. Training and evaluation
//! join the chain as they land.

use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use anyhow::Context;

use cmflow_samples::{FlowSource, PrepareConfig, PrepareOptions, PrepareReport, Progress, TrackSource, prepare};
use cmflow_sim::{Preset, SimSummary};
use cmflow_vod::{ClipSet, Split, write_atomic};

use super::simulate::{resolve_config, run_simulation};
use crate::logging;

#[derive(clap::Args)]
pub struct Args {
    /// Output folder: sim/ (the simulated log), store/ (samples), pictures/, report.md.
    #[arg(long, default_value = "runs/demo")]
    out: PathBuf,
    /// Seed of the simulated drive.
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// Simulator preset (tiny for a quick look).
    #[arg(long, default_value = "demo")]
    preset: Preset,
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

fn prepare_store(sim_dir: &Path, store: &Path) -> anyhow::Result<PrepareReport> {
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
    let bar = std::sync::OnceLock::new();
    let result = prepare(&options, &|event| match event {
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
    result.with_context(|| format!("prepare {}", sim_dir.display()))
}

pub fn run(args: Args) -> anyhow::Result<()> {
    let sim_dir = args.out.join("sim");
    let store = args.out.join("store");
    let pictures = args.out.join("pictures");
    let summary = simulate_once(&args, &sim_dir)?;
    let report = prepare_store(&sim_dir, &store)?;

    let clips = ClipSet::read(&sim_dir.join(cmflow_sim::SPLIT_FILE))?;
    let mut shown = Vec::new();
    for (name, range) in clips.clips_of(Split::Test).into_iter().take(1) {
        let frame = range.first + (range.last - range.first) / 2;
        let files = cmflow_sim::write_preview(&sim_dir, frame, &pictures)?;
        shown.push((name, frame, files));
    }

    let mut md = String::new();
    writeln!(md, "# cmflow demo\n")?;
    writeln!(
        md,
        "Simulated `{}` drive (seed {}), prepared into frame-pair samples with ground truth from the \
         written boxes and poses.\n",
        args.preset, args.seed
    )?;
    writeln!(
        md,
        "## Simulated log (`{}`)\n\n```\n{summary}\n```\n",
        sim_dir.display()
    )?;
    writeln!(md, "## Sample store (`{}`)\n\n```", store.display())?;
    for s in &report.summaries {
        writeln!(md, "{s}")?;
    }
    writeln!(md, "```\n")?;
    if let Some(q) = &report.quality {
        writeln!(
            md,
            "## Cross-modal supervision on the train split\n\nPseudo labels from the recorded poses (S^v), \
             cmflow's LiDAR detector + tracker (S^l, S^fg, F^fg) and optical flow, scored against the \
             simulator's annotations.\n\n{q}"
        )?;
    }
    for (clip, frame, files) in &shown {
        writeln!(md, "## Test clip {clip}, frame {frame:05}\n")?;
        writeln!(
            md,
            "Bird's-eye view: radar points coloured moving / static / ghost, with flow arrows, over the LiDAR.\n"
        )?;
        writeln!(md, "![BEV]({})\n", relative(&args.out, &files.bev))?;
        if let Some(camera) = &files.camera {
            writeln!(
                md,
                "Camera image with the radar points projected.\n\n![camera]({})\n",
                relative(&args.out, camera)
            )?;
        }
        if let Some(flow) = &files.optical_flow {
            writeln!(
                md,
                "Ground-truth optical flow to the next frame (colour wheel).\n\n![flow]({})\n",
                relative(&args.out, flow)
            )?;
        }
    }
    writeln!(
        md,
        "Not yet in the demo: training CMFlow and RaFlow, and evaluation against ICP. They join as \
         the network and evaluation land."
    )?;
    let report_path = args.out.join("report.md");
    write_atomic(&report_path, md.as_bytes())?;
    super::prepare::print_report(&store, &report);
    println!("report: {}", report_path.display());
    Ok(())
}

fn relative(base: &Path, path: &Path) -> String {
    path.strip_prefix(base).unwrap_or(path).display().to_string()
}
