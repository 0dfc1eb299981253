use std::path::{Path, PathBuf};

use anyhow::Context;

use cmflow_sim::{Preset, SimConfig, SimSummary, simulate};

use crate::logging;

#[derive(clap::Args)]
pub struct Args {
    /// Size of the log: tiny (seconds, for tests), demo (minutes of training data), vod-like (full rig), study (ranks methods: 14 clips, 1,032 train pairs), tj4d-like (a dense 4D radar, ~2,500 returns a frame).
    #[arg(long, default_value = "demo")]
    preset: Preset,
    /// Seed of every random choice; the same seed gives byte-identical output.
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// Output folder (the VoD root to give `cmflow prepare --root`).
    #[arg(long, required_unless_present = "print_config")]
    out: Option<PathBuf>,
    /// Print the resolved configuration (every knob with its value) as TOML and exit.
    #[arg(long)]
    print_config: bool,
    /// TOML overriding any knob of the preset (see crates/sim/README.md); the resolved config
    /// is written to OUT/sim_config.toml.
    #[arg(long)]
    config: Option<PathBuf>,
    /// Print the radar statistics (points per frame, range histogram, moving and ghost fractions).
    #[arg(long)]
    stats: bool,
    /// Also draw the pictures of this frame (BEV, camera with radar points, optical flow) into OUT/preview.
    #[arg(long)]
    preview: Option<u32>,
    /// The layout written: vod, or tj4d (TJ4DRadSet's: radar in its 8 columns, PNG images, KITTI
    /// object labels, ImageSets/; no LiDAR, poses or timestamps, as in its public sample).
    #[arg(long, value_enum, default_value_t = LayoutArg::Vod, conflicts_with = "preview")]
    layout: LayoutArg,
}

/// `--layout`.
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
enum LayoutArg {
    Vod,
    Tj4d,
}

/// Resolves the preset and an optional override file.
pub fn resolve_config(preset: Preset, seed: u64, config: Option<&Path>) -> anyhow::Result<SimConfig> {
    let base = SimConfig::preset(preset, seed);
    Ok(match config {
        Some(path) => base.merged_with_file(path)?,
        None => base,
    })
}

/// Runs the simulator (VoD layout) with a progress bar.
pub fn run_simulation(config: &SimConfig, out: &Path) -> anyhow::Result<SimSummary> {
    with_bar(config, out, |progress| simulate(config, out, progress))
}

/// `simulate` under a progress bar of the config's frames.
fn with_bar<T>(
    config: &SimConfig,
    out: &Path,
    simulate: impl FnOnce(&(dyn Fn(usize, usize) + Sync)) -> Result<T, cmflow_sim::SimError>,
) -> anyhow::Result<T> {
    let bar = logging::progress_bar(config.total_frames() as u64, "simulate");
    let result = simulate(&|done: usize, _| bar.set_position(done as u64));
    logging::clear_progress();
    result.with_context(|| format!("simulate into {}", out.display()))
}

pub fn run(args: Args) -> anyhow::Result<()> {
    let config = resolve_config(args.preset, args.seed, args.config.as_deref())?;
    let Some(out) = args.out.as_deref().filter(|_| !args.print_config) else {
        print!("{}", config.to_toml());
        return Ok(());
    };
    let summary = match args.layout {
        LayoutArg::Vod => run_simulation(&config, out)?,
        LayoutArg::Tj4d => with_bar(&config, out, |progress| {
            cmflow_sim::simulate_into(&config, out, cmflow_sim::OutputLayout::Tj4d, progress)
        })?,
    };
    if args.stats {
        println!("{summary}");
    } else {
        println!(
            "{}: {} clips, {} frames in {:.1} s (split file {}; `--stats` for radar statistics)",
            out.display(),
            summary.clips,
            summary.frames,
            summary.seconds,
            out.join(cmflow_sim::SPLIT_FILE).display()
        );
    }
    if let Some(frame) = args.preview {
        let files = cmflow_sim::write_preview(out, frame, &out.join("preview"))?;
        println!("pictures: {}", files.bev.display());
    }
    Ok(())
}
