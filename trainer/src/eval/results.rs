//! The results `momad eval` writes (`<run>/eval/results.json`) and the report and sweep summary
//! are built from.

use serde::{Deserialize, Serialize};

use crate::metrics::{
    DetectionBand, DetectionMetrics, MapMetrics, MotionMetrics, PlanDiagnostics, PlanningIntervals,
    PlanningMetrics, ScenePlanningSums,
};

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
    /// horizon; [`crate::metrics::constant_velocity`]) on the same samples. Privileged: it reads
    /// the GT ego status.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub constant_velocity: Option<PlanningMetrics>,
    /// Planning metrics of the input-blind reference planner (the per-command mean GT trajectory
    /// of the training split; [`crate::metrics::command_mean`]) on the same samples.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub input_blind: Option<PlanningMetrics>,
    /// 95 % bootstrap intervals over scenes of the planner's Avg values.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub planning_intervals: Option<PlanningIntervals>,
    /// The same for the input-blind reference.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub input_blind_intervals: Option<PlanningIntervals>,
    /// The same for the constant-velocity reference.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub constant_velocity_intervals: Option<PlanningIntervals>,
    /// Per-scene totals of the planner's planning metrics, for paired comparisons of runs.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub planning_scenes: Vec<ScenePlanningSums>,
    /// Oracle selection, mode histogram and speed R² of the multi-mode planner.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub plan_diagnostics: Option<PlanDiagnostics>,
    /// Detection AP by ego-distance band ([`crate::metrics::DISTANCE_BANDS_M`]).
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub detection_bands: Vec<DetectionBand>,
}

impl SplitResults {
    /// A split with no results.
    pub fn empty(split: &str) -> Self {
        Self {
            split: split.into(),
            scenes: 0,
            samples: 0,
            planning: None,
            detection: None,
            map: None,
            motion: None,
            constant_velocity: None,
            input_blind: None,
            planning_intervals: None,
            input_blind_intervals: None,
            constant_velocity_intervals: None,
            planning_scenes: vec![],
            plan_diagnostics: None,
            detection_bands: vec![],
        }
    }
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

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn results_without_the_newer_fields_still_load() {
        let old = r#"{"split":"val","scenes":1,"samples":2,"planning":null,"detection":null,
            "map":null,"motion":null}"#;
        let s: SplitResults = serde_json::from_str(old).unwrap_or_else(|e| panic!("{e}"));
        assert_eq!(
            s,
            SplitResults {
                scenes: 1,
                samples: 2,
                ..SplitResults::empty("val")
            }
        );
        // Empty new fields are not written, so the file stays as before.
        let text = serde_json::to_string(&SplitResults::empty("val")).unwrap_or_default();
        assert!(
            !text.contains("input_blind") && !text.contains("detection_bands"),
            "{text}"
        );
    }
}
