//! Thin wrapper around [`cmflow_nn::bench::run_bench`].
//!
//! `cargo run --release -p cmflow-nn --example bench -- [--size paper|small] [--model cmflow]
//! [--batch 16] [--points 256] [--iters 5] [--warmup 1] [--json]`

use cmflow_nn::bench::{BenchConfig, run_bench};

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let args: Vec<String> = std::env::args().collect();
    let get = |name: &str| {
        args.iter()
            .position(|a| a == name)
            .and_then(|i| args.get(i + 1))
            .cloned()
    };
    let d = BenchConfig::default();
    let num = |name: &str, def: usize| -> Result<usize, String> {
        get(name).map_or(Ok(def), |s| s.parse().map_err(|e| format!("{name}: {e}")))
    };
    let cfg = BenchConfig {
        size: get("--size").map_or(Ok(d.size), |s| s.parse())?,
        model: get("--model").map_or(Ok(d.model), |s| s.parse())?,
        points: num("--points", d.points)?,
        batch: num("--batch", d.batch)?,
        iters: num("--iters", d.iters)?,
        warmup: num("--warmup", d.warmup)?,
    };
    let json = args.iter().any(|a| a == "--json");
    let report = run_bench(&cfg, &|line| {
        if !json {
            println!("{line}");
        }
    })?;
    if json {
        println!("{}", serde_json::to_string(&report)?);
    } else {
        println!(
            "{} MMAC/pair; inference {:.1} GFLOP/s, training {:.1} GFLOP/s, {} threads",
            report.macs_per_pair / 1_000_000,
            report.infer_gflops,
            report.train_gflops,
            report.threads
        );
    }
    Ok(())
}
