//! Writes a small hand-made VoD layout (for trying `cmflow prepare` without real data):
//! `cargo run -p cmflow-samples --example write_fixture -- OUT_DIR`.

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let out = std::env::args().nth(1).ok_or("usage: write_fixture OUT_DIR")?;
    let root = std::path::Path::new(&out);
    cmflow_samples::fixture::write_layout(root, &cmflow_samples::fixture::drive(0, 30, 4, 200, 1), true)?;
    cmflow_samples::fixture::split_file(
        root,
        &[("a", 0, 9, "train"), ("b", 10, 19, "val"), ("c", 20, 29, "test")],
    )?;
    println!("wrote {}", root.display());
    Ok(())
}
