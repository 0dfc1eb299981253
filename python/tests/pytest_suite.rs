//! Runs the Python package's pytest suite (`python/tests/*.py`) against the extension and the
//! `cmflow` binary that this same `cargo test` invocation built, so CI tests the package without
//! a second, differently featured build (a maturin wheel build would compile burn again).
//!
//! The package is assembled in a temporary folder as `pip install` lays it out: `cmflow/` with
//! the Python sources and the extension as `_native.abi3.so`. The interpreter is
//! `CMFLOW_PYTHON`, else `python3`; it needs numpy and pytest. Where `CMFLOW_PYTHON` is unset and
//! `python3` lacks them, or the binary was not built (`cargo test -p cmflow-python` alone), the
//! test says in one line that it skipped. With `CMFLOW_PYTHON` set (as `.ci/run` does) every
//! missing piece is a failure instead.
//!
//! The binary is `target/<profile>/cmflow`: current under `cargo test --workspace` (cargo builds
//! every target before it runs a test), possibly stale under `cargo test -p cmflow-python`.

use std::path::{Path, PathBuf};
use std::process::Command;

const TEST: &str = "pytest_suite_passes";

/// Where cargo put this test's executable: `target/<profile>/deps`.
fn deps_dir() -> PathBuf {
    let exe = std::env::current_exe().expect("the test executable's path");
    exe.parent().expect("the test executable lies in deps/").to_path_buf()
}

/// The interpreter to use and whether the user named it (then nothing may be skipped).
fn python() -> (String, bool) {
    match std::env::var("CMFLOW_PYTHON") {
        Ok(p) if !p.is_empty() => (p, true),
        _ => ("python3".into(), false),
    }
}

fn imports_numpy_and_pytest(python: &str) -> bool {
    Command::new(python)
        .args(["-c", "import numpy, pytest"])
        .output()
        .is_ok_and(|o| o.status.success())
}

/// Skips (one line) or, where the user asked for the suite, fails.
fn skip_or_fail(required: bool, why: &str) {
    assert!(!required, "{TEST}: CMFLOW_PYTHON is set but {why}");
    eprintln!("skipped {TEST}: {why} (set CMFLOW_PYTHON=/path/to/python with numpy and pytest)");
}

/// The package folder: `<dir>/cmflow/{__init__.py, __init__.pyi, py.typed, _native.abi3.so}`.
fn assemble_package(dir: &Path, extension: &Path) {
    let sources = Path::new(env!("CARGO_MANIFEST_DIR")).join("pysrc/cmflow");
    let package = dir.join("cmflow");
    std::fs::create_dir_all(&package).unwrap();
    for entry in std::fs::read_dir(&sources).unwrap() {
        let path = entry.unwrap().path();
        if path.is_file() {
            std::fs::copy(&path, package.join(path.file_name().unwrap())).unwrap();
        }
    }
    std::fs::copy(extension, package.join("_native.abi3.so")).unwrap();
}

#[test]
fn pytest_suite_passes() {
    let (python, required) = python();
    if !imports_numpy_and_pytest(&python) {
        return skip_or_fail(required, &format!("`{python}` cannot import numpy and pytest"));
    }
    let deps = deps_dir();
    let lib = format!(
        "{}cmflow_native{}",
        std::env::consts::DLL_PREFIX,
        std::env::consts::DLL_SUFFIX
    );
    let extension = deps.join(&lib);
    let binary = deps
        .parent()
        .unwrap()
        .join(format!("cmflow{}", std::env::consts::EXE_SUFFIX));
    for (what, path) in [("the extension", &extension), ("the cmflow binary", &binary)] {
        if !path.is_file() {
            let why = format!("{what} is not at {} (run `cargo test --workspace`)", path.display());
            return skip_or_fail(required, &why);
        }
    }
    let dir = tempfile::tempdir().unwrap();
    assemble_package(dir.path(), &extension);
    let tests = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests");
    let out = Command::new(&python)
        .args(["-m", "pytest", "-q", "-p", "no:cacheprovider"])
        .arg(&tests)
        .env("PYTHONPATH", dir.path())
        .env("CMFLOW_BIN", &binary)
        .env("PYTHONDONTWRITEBYTECODE", "1")
        .output()
        .expect("pytest runs");
    let report = format!(
        "{}{}",
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
    eprintln!("{report}");
    assert!(out.status.success(), "the pytest suite failed:\n{report}");
    // Every test ran: none was skipped for want of the binary.
    assert!(!report.contains("skipped"), "some pytest tests skipped:\n{report}");
}
