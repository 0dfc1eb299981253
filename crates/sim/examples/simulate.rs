//! Runs the simulator from the command line and prints the statistics:
//!
//! ```text
//! cargo run --release -p cmflow-sim --example simulate -- PRESET SEED OUT [CONFIG.toml] [--preview]
//! ```

use std::path::PathBuf;

use cmflow_sim::{Preset, SimConfig, simulate, write_preview};

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let positional: Vec<&String> = args.iter().filter(|a| !a.starts_with("--")).collect();
    let [preset, seed, out, rest @ ..] = positional.as_slice() else {
        return Err("usage: simulate PRESET SEED OUT [CONFIG.toml] [--preview]".into());
    };
    let preset: Preset = preset.parse()?;
    let mut config = SimConfig::preset(preset, seed.parse()?);
    if let Some(file) = rest.first() {
        config = config.merged_with_file(&PathBuf::from(file))?;
    }
    let out = PathBuf::from(out);
    let summary = simulate(&config, &out, &|done, total| {
        if done % 50 == 0 || done == total {
            eprintln!("{done}/{total} frames");
        }
    })?;
    println!("{summary}");
    if args.iter().any(|a| a == "--preview") {
        let frame = config.clips.first_frame + (config.clips.lengths[0] / 2) as u32;
        let files = write_preview(&out, frame, &out.join("preview"))?;
        println!("{files:?}");
    }
    Ok(())
}
