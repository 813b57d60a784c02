//! The results `momad eval` writes (`<run>/eval/results.json`) and the report and sweep summary
//! are built from.

use serde::{Deserialize, Serialize};

use crate::metrics::{DetectionMetrics, MapMetrics, MotionMetrics, PlanningMetrics};

/// Metrics of one evaluation split.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SplitResults {
    /// `val` or `turning`.
    pub split: String,
    /// Scenes evaluated.
    pub scenes: usize,
    /// Samples evaluated.
    pub samples: usize,
    /// Planning L2 / collision / TPC (absent for stage-1 models).
    pub planning: Option<PlanningMetrics>,
    /// Detection mAP / NDS.
    pub detection: Option<DetectionMetrics>,
    /// Map AP.
    pub map: Option<MapMetrics>,
    /// Motion minADE / minFDE / MR / EPA (stage 2).
    pub motion: Option<MotionMetrics>,
    /// Planning metrics of the constant-velocity reference planner (the ego status held for the
    /// horizon; [`crate::metrics::constant_velocity`]) on the same samples: the yardstick a
    /// learned planner has to beat.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub constant_velocity: Option<PlanningMetrics>,
}

/// Everything `momad eval` computed for one run.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct EvalResults {
    /// Run directory.
    pub run: String,
    /// Training stage of the evaluated model.
    pub stage: u8,
    /// `momad` or `sparsedrive`.
    pub variant: String,
    /// Planning horizon in seconds (3 or 6).
    pub horizon_s: usize,
    /// Step of the evaluated checkpoint.
    pub checkpoint_step: u64,
    /// Per split.
    pub splits: Vec<SplitResults>,
}

impl EvalResults {
    /// The results of `split`.
    pub fn split(&self, split: &str) -> Option<&SplitResults> {
        self.splits.iter().find(|s| s.split == split)
    }
}
