//! What a generation run reports: progress while it runs and a summary of the written dataset.

use std::collections::BTreeMap;

use serde::{Deserialize, Serialize};

/// Progress of [`generate`](super::generate): `done` of `total` units of the current `stage`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct SynthProgress {
    /// Units finished in this stage.
    pub done: usize,
    /// Units in this stage.
    pub total: usize,
    /// Stage name: `towns`, `simulate`, `sensors`, `tables`, `maps`, `can_bus`, `done`.
    pub stage: &'static str,
}

/// Figures of a generated dataset, all computed from what was written.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SynthSummary {
    /// Scenes.
    pub scenes: usize,
    /// Samples (keyframes).
    pub samples: usize,
    /// Files written (excluding the `.momad_synth` marker).
    pub files: usize,
    /// Bytes written (excluding the marker).
    pub bytes: u64,
    /// `sample_data` records.
    pub sample_data: usize,
    /// `sample_annotation` records.
    pub annotations: usize,
    /// `instance` records.
    pub instances: usize,
    /// Keyframes with a full 3 s (6-step) future inside their scene.
    pub future_keyframes: usize,
    /// Share of those keyframes whose VAD command is left or right.
    pub turning_share: f64,
    /// VAD commands of those keyframes: `right`, `left`, `straight`.
    pub command_histogram: BTreeMap<String, usize>,
    /// Annotations with at least one lidar point, per detection class name.
    pub class_histogram: BTreeMap<String, usize>,
    /// Annotations per nuScenes category name.
    pub category_histogram: BTreeMap<String, usize>,
    /// Scenes per location.
    pub scenes_per_location: BTreeMap<String, usize>,
    /// Scene names of the `synth_train` split.
    pub train_scenes: Vec<String>,
    /// Scene names of the `synth_val` split.
    pub val_scenes: Vec<String>,
    /// Scenes with at least one turning sample (frames.md rule, 2.5 m), in `synth_val`.
    pub val_turning_scenes: usize,
    /// Agents removed from scenes because they would have touched the ego or another agent.
    pub removed_agents: usize,
    /// Largest ego speed over all scenes (m/s).
    pub max_ego_speed: f64,
    /// Largest |longitudinal acceleration| of the ego (m/s²).
    pub max_ego_accel: f64,
    /// Largest |lateral acceleration| of the ego (m/s²).
    pub max_ego_lateral_accel: f64,
    /// Share of keyframes in which the ego stands still (< 0.2 m/s).
    pub ego_stopped_share: f64,
}
