//! The `cmflow` binary as the CLI's integration tests call it, written once.

use std::process::{Command, Output};

/// Runs `cmflow ARGS` and returns what it did, success or not.
pub fn cmflow(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_cmflow"))
        .args(args)
        .output()
        .expect("start the cmflow binary")
}

/// Runs `cmflow ARGS` and fails the test, with its stderr, unless it succeeds.
#[allow(dead_code)] // not every test binary that shares this module needs it
pub fn cmflow_ok(args: &[&str]) -> Output {
    let out = cmflow(args);
    assert!(
        out.status.success(),
        "cmflow {}: {}",
        args.join(" "),
        String::from_utf8_lossy(&out.stderr)
    );
    out
}
