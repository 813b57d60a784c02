//! The run directory: what a training run writes and where.
//!
//! | path | content |
//! |---|---|
//! | `config.toml` | the resolved config |
//! | `plan.json` | the shard plan handed to the workers |
//! | `metrics.jsonl` | one JSON object per step (`step`, `loss`, every loss term, `lr`, timings…) |
//! | `checkpoints/step-NNNNNN/` | checkpoints (see `momad_worker::checkpoint`) |
//! | `logs/rank-R.log` | each worker's log (stderr) |
//! | `events.jsonl` | coordinator events: launches, failures, restarts, the final result |
//! | `eval/` | evaluation results and the report |

use std::path::{Path, PathBuf};

/// Paths of a run directory.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct RunDir {
    root: PathBuf,
}

impl RunDir {
    /// A run directory at `root` (not created).
    pub fn new(root: impl Into<PathBuf>) -> Self {
        Self { root: root.into() }
    }

    /// The directory.
    pub fn root(&self) -> &Path {
        &self.root
    }

    /// `config.toml`.
    pub fn config(&self) -> PathBuf {
        self.root.join("config.toml")
    }

    /// `metrics.jsonl`.
    pub fn metrics(&self) -> PathBuf {
        self.root.join("metrics.jsonl")
    }

    /// `events.jsonl`.
    pub fn events(&self) -> PathBuf {
        self.root.join("events.jsonl")
    }

    /// `logs/`.
    pub fn logs(&self) -> PathBuf {
        self.root.join("logs")
    }

    /// `logs/rank-R.log`.
    pub fn rank_log(&self, rank: usize) -> PathBuf {
        self.logs().join(format!("rank-{rank}.log"))
    }

    /// `eval/`.
    pub fn eval(&self) -> PathBuf {
        self.root.join("eval")
    }

    /// Whether the directory already holds a run (a config or checkpoints).
    pub fn has_run(&self) -> bool {
        self.config().exists() || !momad_worker::checkpoint::list(&self.root).is_empty()
    }

    /// Creates the directory tree.
    ///
    /// # Errors
    /// When a folder cannot be created.
    pub fn create(&self) -> std::io::Result<()> {
        std::fs::create_dir_all(self.logs())?;
        std::fs::create_dir_all(momad_worker::checkpoint::checkpoints_dir(&self.root))
    }
}
