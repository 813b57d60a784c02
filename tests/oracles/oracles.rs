//! Where the tests find their oracles (the Python venv `.ci/run` installs, the Foxglove schemas,
//! the scripts in `tests/oracles/`). Included by the crates' integration tests with
//! `#[path = "../../tests/oracles/oracles.rs"] mod oracles;`.
#![allow(dead_code)]

use std::path::PathBuf;

/// The workspace root (the including crate's parent folder).
pub fn workspace() -> PathBuf {
    let crate_dir = PathBuf::from(env!("CARGO_MANIFEST_DIR"));
    crate_dir.parent().map(PathBuf::from).unwrap_or(crate_dir)
}

/// The path in environment variable `var`, else `<workspace>/<default>`; fails the test naming
/// both when it does not exist.
pub fn oracle(var: &str, default: &str, what: &str) -> PathBuf {
    let p = std::env::var(var)
        .map(PathBuf::from)
        .unwrap_or_else(|_| workspace().join(default));
    assert!(
        p.exists(),
        "{what} not found at {}: set {var} or run .ci/run's setup",
        p.display()
    );
    p
}

/// The oracle venv's Python (`MOMAD_ORACLE_PYTHON`, else `target/oracle-venv/bin/python`).
pub fn oracle_python() -> PathBuf {
    oracle(
        "MOMAD_ORACLE_PYTHON",
        "target/oracle-venv/bin/python",
        "the oracle Python (a venv with nuscenes-devkit 1.2.0, mcap 1.6.0, jsonschema)",
    )
}

/// An oracle script under `tests/oracles/`.
pub fn oracle_script(name: &str) -> PathBuf {
    let p = workspace().join("tests/oracles").join(name);
    assert!(p.exists(), "oracle script {} is missing", p.display());
    p
}
