//! [`RunDir`]: the one place that knows a run directory's layout, for the coordinator that writes
//! most of it and the workers that read their inputs and write checkpoints.
//!
//! | path | content | written by |
//! |---|---|---|
//! | `config.toml` | the resolved config | coordinator |
//! | `worker.json` | the workers' config ([`crate::config::WorkerConfig`]) | coordinator |
//! | `plan.json` | the shard plan ([`crate::plan::ShardPlan`]) | coordinator |
//! | `anchors.json` | the anchor set, when the model needs one | coordinator |
//! | `metrics.jsonl` | one JSON object per step (`step`, `loss`, every loss term, `lr`, timings…) | coordinator |
//! | `events.jsonl` | launches, failures, restarts, the final result | coordinator (of host 0 across hosts) |
//! | `logs/host-H-events.jsonl` | the same, of host H > 0 of a multi-host job | its coordinator |
//! | `logs/rank-R.log` | each worker's log (stderr) | worker |
//! | `checkpoints/step-NNNNNN/` | checkpoints (see [`crate::checkpoint`]) | workers |
//! | `eval/` | evaluation plan, predictions and `results.json` | `momad eval` |
//! | `report.md`, `loss.png` | the run's report | `momad eval` / `momad report` |

use std::path::{Path, PathBuf};

/// Paths of a run directory.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct RunDir {
    root: PathBuf,
    /// The host whose coordinator writes through this value (0 on one host).
    host: usize,
}

impl RunDir {
    /// File name of the run's report.
    pub const REPORT: &'static str = "report.md";
    /// File name of the loss curve the report embeds.
    pub const LOSS_PNG: &'static str = "loss.png";
    /// File name of the evaluation results inside `eval/`.
    pub const EVAL_RESULTS: &'static str = "results.json";

    /// A run directory at `root` (not created).
    pub fn new(root: impl Into<PathBuf>) -> Self {
        Self::for_host(root, 0)
    }

    /// A run directory at `root` as the coordinator of host `host` of a multi-host job sees
    /// it: the same files, except that a host other than 0 keeps its own events file.
    pub fn for_host(root: impl Into<PathBuf>, host: usize) -> Self {
        Self {
            root: root.into(),
            host,
        }
    }

    /// The directory.
    pub fn root(&self) -> &Path {
        &self.root
    }

    /// `config.toml`.
    pub fn config(&self) -> PathBuf {
        self.root.join("config.toml")
    }

    /// `worker.json`.
    pub fn worker_config(&self) -> PathBuf {
        self.root.join("worker.json")
    }

    /// `plan.json`.
    pub fn plan(&self) -> PathBuf {
        self.root.join("plan.json")
    }

    /// `anchors.json`.
    pub fn anchors(&self) -> PathBuf {
        self.root.join("anchors.json")
    }

    /// `metrics.jsonl`.
    pub fn metrics(&self) -> PathBuf {
        self.root.join("metrics.jsonl")
    }

    /// `events.jsonl` (`logs/host-H-events.jsonl` for host H > 0).
    pub fn events(&self) -> PathBuf {
        if self.host == 0 {
            self.root.join("events.jsonl")
        } else {
            self.logs().join(format!("host-{}-events.jsonl", self.host))
        }
    }

    /// The lock file of the coordinator (`.lock`; `.lock-host-H` for host H > 0).
    pub fn lock_file(&self) -> PathBuf {
        if self.host == 0 {
            self.root.join(".lock")
        } else {
            self.root.join(format!(".lock-host-{}", self.host))
        }
    }

    /// `logs/`.
    pub fn logs(&self) -> PathBuf {
        self.root.join("logs")
    }

    /// `logs/rank-R.log`.
    pub fn rank_log(&self, rank: usize) -> PathBuf {
        self.logs().join(format!("rank-{rank}.log"))
    }

    /// `checkpoints/`.
    pub fn checkpoints(&self) -> PathBuf {
        self.root.join("checkpoints")
    }

    /// `eval/`.
    pub fn eval(&self) -> PathBuf {
        self.root.join("eval")
    }

    /// `eval/results.json`.
    pub fn eval_results(&self) -> PathBuf {
        self.eval().join(Self::EVAL_RESULTS)
    }

    /// `report.md`.
    pub fn report(&self) -> PathBuf {
        self.root.join(Self::REPORT)
    }

    /// `loss.png`.
    pub fn loss_png(&self) -> PathBuf {
        self.root.join(Self::LOSS_PNG)
    }

    /// Whether the directory already holds a run (a config or checkpoints).
    pub fn has_run(&self) -> bool {
        self.config().exists() || !crate::checkpoint::list(&self.root).is_empty()
    }

    /// Creates the directory tree.
    ///
    /// # Errors
    /// When a folder cannot be created.
    pub fn create(&self) -> std::io::Result<()> {
        std::fs::create_dir_all(self.logs())?;
        std::fs::create_dir_all(self.checkpoints())
    }
}
