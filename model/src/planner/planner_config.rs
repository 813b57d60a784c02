//! The user-facing `[planner]` section of a job config ([`PlannerConfig`]): the sizes of the
//! motion–planning head and the variants of the paper's comparisons, each one switch.
//!
//! Every field has a serde default (the `tiny` preset), unknown keys are rejected, and
//! [`PlannerConfig::validate`] checks ranges once after merging, naming the full key and the bad
//! value. Stage 1 ignores the section.

use serde::{Deserialize, Serialize};

use crate::anchor_set::{MOTION_MODES, MOTION_STEPS, PLAN_COMMANDS, PLAN_MODES};
use crate::config::{ModelConfig, Preset, invalid_in};
use crate::error::ConfigValueError;

/// Which planner reports the plan.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum PlannerVariant {
    /// MomAD: TTM selects a query, the MPI enriches it, and the MPI plan head's output is the
    /// reported plan (paper §3).
    Momad,
    /// SparseDrive: TTM and MPI off; the base plan head's output is reported.
    Sparsedrive,
}

/// Trajectory distance of Topological Trajectory Matching.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum TtmDistance {
    /// Symmetric Hausdorff distance between the two point sets (paper Eq. 2).
    Hausdorff,
    /// Mean pointwise distance over the overlapping steps (the paper's Bench2Drive ablation).
    Euclidean,
}

/// How the Momentum Planning Interactor fuses the history into the selected query.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum MpiFusion {
    /// The long-horizon query mixer: MLP, score weighting, LSTM over time, cross-attention
    /// (paper Eq. 4–5).
    QueryMixer,
    /// `Q̃* = Q*_t + Q_{t−1}[k*]` (the paper's Table 9 "Add" row).
    Add,
}

/// How plan candidates relate to the fixed plan anchors (k-means of the training split's ego
/// futures per command).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum PlanAnchoring {
    /// Every candidate is its anchor plus regressed per-step residuals, and the positive mode of
    /// the classification and regression losses is the mode whose *anchor* is nearest to the GT
    /// (masked ADE). Positives follow the data, not the head's own moving outputs, so one mode
    /// cannot win every frame by regressing to the mean.
    Residual,
    /// SparseDrive's published head: free regression (anchors only enter the mode queries) and
    /// the positive is the *predicted* candidate nearest to the GT.
    Free,
}

/// Where the velocity of the ego anchor (embedded into the ego instance's position and from
/// there into every plan query) comes from.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum EgoVelocity {
    /// The paper's setting (spec §1.6): `vy` is the previous frame's *predicted* forward speed,
    /// the ego status never enters the network.
    Predicted,
    /// `(vx, vy)` is the ego's displacement over the last frame from the localisation poses the
    /// instance bank already aligns with (`−t(prev → cur) / Δt`); no CAN-bus status. Not the
    /// paper's setting: results with it are reported separately.
    EgoMotion,
}

/// What the values of the `temp_gnn` attention (every instance to its own memory queue) carry.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum QueueValues {
    /// The published head (spec §1.6 step 6): the queue features only; the queue's anchors,
    /// moved into the current frame by the ego motion, enter the keys alone, so their positions
    /// (for the ego: where it was, i.e. its speed) reach the output only through attention
    /// weights over near-identical features.
    Feature,
    /// Features plus the queue's anchor embeddings: the ego-motion-aligned past positions of
    /// every instance (the ego's past positions give its speed) reach the plan and motion
    /// queries directly. No input beyond the published model's (the poses the queue is
    /// aligned with).
    FeatureAndAnchor,
}

/// `planner.loss`: motion and planning loss weights (reference values by default).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct PlannerLossSection {
    /// Weight of the motion focal classification loss.
    pub motion_cls_weight: f64,
    /// Weight of the motion L1 regression loss (cumulative positions).
    pub motion_reg_weight: f64,
    /// Weight of the planning focal classification loss.
    pub plan_cls_weight: f64,
    /// Weight of the planning L1 regression loss (per-step offsets).
    pub plan_reg_weight: f64,
    /// Weight of the ego-status L1 loss.
    pub plan_status_weight: f64,
}

impl Default for PlannerLossSection {
    fn default() -> Self {
        Self {
            motion_cls_weight: 0.2,
            motion_reg_weight: 0.2,
            plan_cls_weight: 0.5,
            plan_reg_weight: 1.0,
            plan_status_weight: 1.0,
        }
    }
}

/// The `[planner]` section.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct PlannerConfig {
    /// Which head reports the plan.
    pub variant: PlannerVariant,
    /// TTM distance.
    pub ttm_distance: TtmDistance,
    /// MPI fusion.
    pub mpi: MpiFusion,
    /// Plan candidates as residuals to the anchors (positives by anchor) or free (SparseDrive).
    pub plan_anchoring: PlanAnchoring,
    /// Velocity of the ego anchor: the previous prediction (paper) or the pose displacement.
    pub ego_velocity: EgoVelocity,
    /// What the memory-queue attention's values carry.
    pub queue_values: QueueValues,
    /// The paper's `t`: the MPI sees `history_frames − 1` previous frames of plan queries and
    /// scores (1 = none, only zeros; 2 = the previous frame; 3 = the two previous frames).
    pub history_frames: usize,
    /// SparseDrive's collision-aware rescoring when the plan is selected in `forward` (the
    /// selection stored for the next frame's TTM); evaluation sets its own option.
    pub collision_rescore: bool,
    /// Motion modes per agent (the anchor file's 6).
    pub motion_modes: usize,
    /// Plan modes per command (the anchor file's 6).
    pub plan_modes: usize,
    /// Driving commands (right, left, straight).
    pub num_commands: usize,
    /// Ego future steps at 2 Hz: 6 (3 s model) or 12 (6 s model).
    pub ego_future_steps: usize,
    /// Agent future steps at 2 Hz (the anchor file's 12).
    pub agent_future_steps: usize,
    /// Top-k detections (by confidence) the agents and the ego attend to.
    pub num_det_context: usize,
    /// Top-k map elements (by confidence) the agents and the ego attend to.
    pub num_map_context: usize,
    /// Instance memory queue length H + 1 (history frames plus the current one).
    pub queue_length: usize,
    /// Decoder layers before the refinement.
    pub num_layers: usize,
    /// Hidden width of the asymmetric FFN of each layer.
    pub ffn_dims: usize,
    /// Previous instances count as tracked (their queue is carried) above this confidence.
    pub tracking_threshold: f64,
    /// Loss weights.
    pub loss: PlannerLossSection,
}

impl Default for PlannerConfig {
    fn default() -> Self {
        Self::preset(Preset::Tiny)
    }
}

impl PlannerConfig {
    /// The configuration of a named preset (the reference numbers for `paper`).
    pub fn preset(preset: Preset) -> Self {
        let (num_det_context, num_map_context, num_layers, ffn_dims) = match preset {
            Preset::Tiny => (16, 6, 2, 128),
            Preset::Paper => (50, 10, 3, 512),
        };
        Self {
            variant: PlannerVariant::Momad,
            ttm_distance: TtmDistance::Hausdorff,
            mpi: MpiFusion::QueryMixer,
            plan_anchoring: PlanAnchoring::Residual,
            ego_velocity: EgoVelocity::Predicted,
            queue_values: QueueValues::Feature,
            history_frames: 2,
            collision_rescore: false,
            motion_modes: MOTION_MODES,
            plan_modes: PLAN_MODES,
            num_commands: PLAN_COMMANDS,
            ego_future_steps: 6,
            agent_future_steps: MOTION_STEPS,
            num_det_context,
            num_map_context,
            queue_length: 4,
            num_layers,
            ffn_dims,
            tracking_threshold: 0.2,
            loss: PlannerLossSection::default(),
        }
    }

    /// The planner preset of the same name when `model` is exactly a model preset, the tiny
    /// planner otherwise (for callers that only know the model section).
    pub fn for_model(model: &ModelConfig) -> Self {
        if *model == ModelConfig::preset(Preset::Paper) {
            Self::preset(Preset::Paper)
        } else {
            Self::preset(Preset::Tiny)
        }
    }

    /// Plan candidates K = commands × modes (command-major).
    pub fn num_plan_candidates(&self) -> usize {
        self.num_commands * self.plan_modes
    }

    /// Stored frames of plan queries the MPI reads (`history_frames − 1`).
    pub fn stored_plan_frames(&self) -> usize {
        self.history_frames.saturating_sub(1)
    }

    /// Checks ranges.
    ///
    /// # Errors
    /// [`ConfigValueError`] naming the full key (`planner.history_frames`) and the bad value.
    pub fn validate(&self) -> Result<(), ConfigValueError> {
        if !(1..=3).contains(&self.history_frames) {
            return invalid_in(
                "planner",
                "history_frames",
                "must be 1, 2 or 3",
                self.history_frames,
            );
        }
        for (key, v, fixed) in [
            ("motion_modes", self.motion_modes, MOTION_MODES),
            ("plan_modes", self.plan_modes, PLAN_MODES),
            ("num_commands", self.num_commands, PLAN_COMMANDS),
            ("agent_future_steps", self.agent_future_steps, MOTION_STEPS),
        ] {
            if v != fixed {
                return invalid_in(
                    "planner",
                    key,
                    format!("must be {fixed} (the anchor file's shape)"),
                    v,
                );
            }
        }
        if ![6, 12].contains(&self.ego_future_steps) {
            return invalid_in(
                "planner",
                "ego_future_steps",
                "must be 6 or 12",
                self.ego_future_steps,
            );
        }
        for (key, v) in [
            ("num_det_context", self.num_det_context),
            ("num_map_context", self.num_map_context),
            ("queue_length", self.queue_length),
            ("num_layers", self.num_layers),
            ("ffn_dims", self.ffn_dims),
        ] {
            if v == 0 {
                return invalid_in("planner", key, "must be ≥ 1", "0");
            }
        }
        if !(0.0..1.0).contains(&self.tracking_threshold) {
            return invalid_in(
                "planner",
                "tracking_threshold",
                "must be in [0, 1)",
                self.tracking_threshold,
            );
        }
        let l = &self.loss;
        for (key, v) in [
            ("loss.motion_cls_weight", l.motion_cls_weight),
            ("loss.motion_reg_weight", l.motion_reg_weight),
            ("loss.plan_cls_weight", l.plan_cls_weight),
            ("loss.plan_reg_weight", l.plan_reg_weight),
            ("loss.plan_status_weight", l.plan_status_weight),
        ] {
            if !(v.is_finite() && v >= 0.0) {
                return invalid_in("planner", key, "must be ≥ 0", v);
            }
        }
        Ok(())
    }

    /// Checks the sizes that depend on the model section (stage 2 only).
    ///
    /// # Errors
    /// [`ConfigValueError`] naming the planner key and both numbers.
    pub fn check_fits(&self, model: &ModelConfig) -> Result<(), ConfigValueError> {
        if self.num_det_context > model.det.num_anchors {
            return Err(ConfigValueError::new(
                "planner.num_det_context",
                format!(
                    "must be ≤ model.det.num_anchors ({})",
                    model.det.num_anchors
                ),
                self.num_det_context,
            ));
        }
        if self.num_map_context > model.map.num_anchors {
            return Err(ConfigValueError::new(
                "planner.num_map_context",
                format!(
                    "must be ≤ model.map.num_anchors ({})",
                    model.map.num_anchors
                ),
                self.num_map_context,
            ));
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn presets_validate_and_fit() {
        for p in [Preset::Tiny, Preset::Paper] {
            let c = PlannerConfig::preset(p);
            c.validate().unwrap();
            c.check_fits(&ModelConfig::preset(p)).unwrap();
        }
        assert_eq!(
            PlannerConfig::default(),
            PlannerConfig::preset(Preset::Tiny)
        );
        assert_eq!(
            PlannerConfig::for_model(&ModelConfig::preset(Preset::Paper)),
            PlannerConfig::preset(Preset::Paper)
        );
        assert_eq!(PlannerConfig::default().num_plan_candidates(), 18);
    }

    #[test]
    fn toml_variants_are_snake_case_and_unknown_keys_fail() {
        let c: PlannerConfig = toml::from_str(
            "variant = \"sparsedrive\"\nttm_distance = \"euclidean\"\nmpi = \"add\"\nhistory_frames = 3\n[loss]\nplan_cls_weight = 0.25\n",
        )
        .unwrap();
        assert_eq!(c.variant, PlannerVariant::Sparsedrive);
        assert_eq!(c.ttm_distance, TtmDistance::Euclidean);
        assert_eq!(c.mpi, MpiFusion::Add);
        assert_eq!(c.plan_anchoring, PlanAnchoring::Residual);
        assert_eq!(c.history_frames, 3);
        let f: PlannerConfig =
            toml::from_str("plan_anchoring = \"free\"\nego_velocity = \"ego_motion\"\n").unwrap();
        assert_eq!(f.plan_anchoring, PlanAnchoring::Free);
        assert_eq!(f.ego_velocity, EgoVelocity::EgoMotion);
        assert_eq!(c.ego_velocity, EgoVelocity::Predicted);
        assert_eq!(c.loss.plan_cls_weight, 0.25);
        assert_eq!(c.loss.plan_reg_weight, 1.0);
        assert_eq!(c.num_layers, PlannerConfig::default().num_layers);
        let e = toml::from_str::<PlannerConfig>("history_frame = 2\n").unwrap_err();
        assert!(e.to_string().contains("history_frame"), "{e}");
        let e = toml::from_str::<PlannerConfig>("mpi = \"lstm\"\n").unwrap_err();
        assert!(e.to_string().contains("lstm"), "{e}");
    }

    #[test]
    fn validate_names_key_and_value() {
        let c = PlannerConfig {
            history_frames: 4,
            ..PlannerConfig::default()
        };
        assert_eq!(
            c.validate().unwrap_err().to_string(),
            "planner.history_frames must be 1, 2 or 3, got 4"
        );
        let c = PlannerConfig {
            ego_future_steps: 8,
            ..PlannerConfig::default()
        };
        assert_eq!(
            c.validate().unwrap_err().to_string(),
            "planner.ego_future_steps must be 6 or 12, got 8"
        );
        let c = PlannerConfig {
            motion_modes: 5,
            ..PlannerConfig::default()
        };
        assert!(
            c.validate()
                .unwrap_err()
                .to_string()
                .starts_with("planner.motion_modes must be 6")
        );
        let mut model = ModelConfig::default();
        model.det.num_anchors = 10;
        model.det.num_temporal = 4;
        assert_eq!(
            PlannerConfig::default()
                .check_fits(&model)
                .unwrap_err()
                .to_string(),
            "planner.num_det_context must be ≤ model.det.num_anchors (10), got 16"
        );
    }
}
