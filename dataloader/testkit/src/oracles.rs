//! Where the tests find their oracles (the Python venv `.ci/run` installs, the Foxglove schemas,
//! the scripts in `tests/oracles/`).

use std::path::PathBuf;

/// The workspace root (the nearest folder above this crate that holds `tests/oracles`).
pub fn workspace() -> PathBuf {
    let crate_dir = PathBuf::from(env!("CARGO_MANIFEST_DIR"));
    crate_dir
        .ancestors()
        .find(|d| d.join("tests/oracles/setup.sh").is_file())
        .map_or(crate_dir.clone(), PathBuf::from)
}

/// Runs `tests/oracles/setup.sh` (installs the venv and the Foxglove schemas under `target/`)
/// once per test process, when a default oracle path is missing.
fn install_oracles() {
    static DONE: std::sync::Mutex<bool> = std::sync::Mutex::new(false);
    let mut done = DONE.lock().unwrap_or_else(|e| e.into_inner());
    if *done {
        return;
    }
    *done = true;
    let script = workspace().join("tests/oracles/setup.sh");
    eprintln!("installing the test oracles with {}", script.display());
    let status = std::process::Command::new("bash").arg(&script).status();
    assert!(
        status.as_ref().is_ok_and(|s| s.success()),
        "{} failed ({status:?}); it needs python3 with venv, pip and npm with network access",
        script.display()
    );
}

/// The path in environment variable `var`, else `<workspace>/<default>` (installed by
/// `tests/oracles/setup.sh` on first use); fails the test naming both when it does not exist.
pub fn oracle(var: &str, default: &str, what: &str) -> PathBuf {
    let p = match std::env::var(var) {
        Ok(v) => PathBuf::from(v),
        Err(_) => {
            let p = workspace().join(default);
            if !p.exists() {
                install_oracles();
            }
            p
        }
    };
    assert!(
        p.exists(),
        "{what} not found at {}: set {var} or run .ci/run's setup",
        p.display()
    );
    p
}

/// The oracle venv's Python (`MOMAD_ORACLE_PYTHON`, else `target/oracle-venv/bin/python`,
/// installed on first use).
pub fn oracle_python() -> PathBuf {
    oracle(
        "MOMAD_ORACLE_PYTHON",
        "target/oracle-venv/bin/python",
        "the oracle Python (a venv with nuscenes-devkit 1.2.0, mcap 1.6.0, jsonschema)",
    )
}

/// The official Foxglove JSON schemas (`MOMAD_FOXGLOVE_SCHEMAS`, else
/// `target/foxglove-schemas`, installed on first use).
pub fn foxglove_schemas() -> PathBuf {
    oracle(
        "MOMAD_FOXGLOVE_SCHEMAS",
        "target/foxglove-schemas",
        "the Foxglove JSON schemas (npm @foxglove/schemas 2.1.0)",
    )
}

/// An oracle script under `tests/oracles/`.
pub fn oracle_script(name: &str) -> PathBuf {
    let p = workspace().join("tests/oracles").join(name);
    assert!(p.exists(), "oracle script {} is missing", p.display());
    p
}
