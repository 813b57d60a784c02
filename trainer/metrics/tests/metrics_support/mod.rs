//! Shared helpers of the metrics integration tests: finding the oracle Python, scratch
//! directories, and a small devkit-loadable nuScenes tree written from Rust.

#![allow(dead_code)]

pub mod devkit_tree;

use std::path::{Path, PathBuf};
use std::process::Command;

use momad_testkit::oracles;
pub use oracles::{oracle_python, oracle_script};

/// Runs `python script args…`, panicking with its stderr when it fails.
pub fn run_oracle(script: &str, args: &[&std::ffi::OsStr]) {
    let out = Command::new(oracle_python())
        .arg(oracle_script(script))
        .args(args)
        .output()
        .unwrap_or_else(|e| panic!("cannot run the oracle {script}: {e}"));
    assert!(
        out.status.success(),
        "oracle {script} failed ({}):\n{}",
        out.status,
        String::from_utf8_lossy(&out.stderr)
    );
}

/// Runs an oracle that reads one JSON file and writes one (`script IN.json OUT.json`), in a
/// scratch directory named `name`, and returns what it wrote.
pub fn oracle_json(script: &str, name: &str, input: &serde_json::Value) -> serde_json::Value {
    let scratch = ScratchDir::new(name);
    let in_path = scratch.path().join("in.json");
    let out_path = scratch.path().join("out.json");
    std::fs::write(&in_path, input.to_string())
        .unwrap_or_else(|e| panic!("cannot write {}: {e}", in_path.display()));
    run_oracle(script, &[in_path.as_os_str(), out_path.as_os_str()]);
    let text = std::fs::read_to_string(&out_path)
        .unwrap_or_else(|e| panic!("cannot read {}: {e}", out_path.display()));
    serde_json::from_str(&text).unwrap_or_else(|e| panic!("bad output of the oracle {script}: {e}"))
}

/// A standard normal draw (Box–Muller), for random test cases.
pub fn gauss(rng: &mut rand_chacha::ChaCha8Rng) -> f64 {
    use rand::Rng;
    let u1: f64 = rng.random_range(f64::EPSILON..1.0);
    let u2: f64 = rng.random();
    (-2.0 * u1.ln()).sqrt() * (2.0 * std::f64::consts::PI * u2).cos()
}

/// A fresh scratch directory, removed on drop.
pub struct ScratchDir(pub PathBuf);

impl ScratchDir {
    /// Creates `<tmp>/momad-<name>-<pid>`, emptied first.
    pub fn new(name: &str) -> Self {
        let p = std::env::temp_dir().join(format!("momad-{name}-{}", std::process::id()));
        if p.exists() {
            std::fs::remove_dir_all(&p)
                .unwrap_or_else(|e| panic!("cannot clear {}: {e}", p.display()));
        }
        std::fs::create_dir_all(&p)
            .unwrap_or_else(|e| panic!("cannot create {}: {e}", p.display()));
        Self(p)
    }

    /// The directory.
    pub fn path(&self) -> &Path {
        &self.0
    }
}

impl Drop for ScratchDir {
    fn drop(&mut self) {
        let _ = std::fs::remove_dir_all(&self.0);
    }
}
