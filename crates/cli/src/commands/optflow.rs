use std::path::PathBuf;
use std::time::Instant;

use anyhow::Context;

use cmflow_optflow::{FlowParams, border_mask, estimate_flow, flow_metrics, load_gray, read_flow_any, write_flow_any};

#[derive(Clone, Copy, clap::ValueEnum)]
enum FlowPreset {
    Fast,
    Default,
    Accurate,
}

#[derive(clap::Args)]
pub struct Args {
    /// First image (JPEG or PNG).
    #[arg(long)]
    from: PathBuf,
    /// Second image, same size.
    #[arg(long)]
    to: PathBuf,
    /// Output flow: `.flo` (Middlebury) or `.png` (KITTI 16-bit).
    #[arg(long)]
    out: PathBuf,
    /// Also write a colour-wheel picture of the flow.
    #[arg(long)]
    png: Option<PathBuf>,
    /// Ground-truth flow (`.flo` or KITTI `.png`): print AEPE and outlier rates against it.
    #[arg(long)]
    gt: Option<PathBuf>,
    /// Speed/accuracy preset of the estimator.
    #[arg(long, value_enum, default_value = "default")]
    preset: FlowPreset,
    /// Estimator parameters (TOML, keys of `FlowParams`); overrides the preset.
    #[arg(long)]
    config: Option<PathBuf>,
}

pub fn run(args: Args) -> anyhow::Result<()> {
    let params = match &args.config {
        Some(path) => super::read_config::<FlowParams>(path)?,
        None => match args.preset {
            FlowPreset::Fast => FlowParams::fast(),
            FlowPreset::Default => FlowParams::default(),
            FlowPreset::Accurate => FlowParams::accurate(),
        },
    };
    let (a, b) = (load_gray(&args.from)?, load_gray(&args.to)?);
    let start = Instant::now();
    let flow = estimate_flow(&a, &b, &params).context("optical flow")?;
    let seconds = start.elapsed().as_secs_f64();
    write_flow_any(&args.out, &flow)?;
    println!(
        "{}: {}×{} flow in {seconds:.2} s",
        args.out.display(),
        flow.width,
        flow.height
    );
    if let Some(png) = &args.png {
        let rgb = cmflow_viz::flow_to_rgb(&flow.data, flow.width, flow.height, None);
        cmflow_viz::write_png(png, flow.width, flow.height, &rgb)?;
        println!("picture: {}", png.display());
    }
    if let Some(gt) = &args.gt {
        let truth = read_flow_any(gt)?;
        // Ignore a thin border, where no estimator has the context to see the motion.
        let border = border_mask(truth.flow.width, truth.flow.height, 8);
        let valid: Vec<bool> = truth.valid.iter().zip(&border).map(|(a, b)| *a && *b).collect();
        let m = flow_metrics(&flow, &truth.flow, Some(&valid))?;
        println!(
            "against {}: AEPE {:.3} px, {:.2} % over 3 px, Fl {:.2} % ({} pixels)",
            gt.display(),
            m.aepe,
            100.0 * m.outliers_3px,
            100.0 * m.fl,
            m.count
        );
    }
    Ok(())
}
