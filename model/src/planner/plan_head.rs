//! A planning head: per plan candidate a classification logit and per-step offsets, and the
//! 10-d ego status. The base head is the plan half of the reference's
//! `MotionPlanningRefinementModule` (classification trunk `[Lin, ReLU, LN] × 2`); the MPI's head
//! (`MotionPlanning2thRefinementModule`) has a single `[Lin, ReLU, LN]` group.
//!
//! Dimension legend: B batch, K plan candidates, T ego steps, D embedding, S = 10 status values.

use burn::nn::Linear;
use burn::prelude::*;

use crate::head::box_refinement::prior_classifier;
use crate::motion::regression_branch::{RegressionBranch, RegressionBranchConfig};
use crate::nn::{LinearReluLn, LinearReluLnConfig};

/// Width of the ego status (`accel[3], rotation_rate[3], vel[3], steering`).
pub const EGO_STATUS_DIMS: usize = 10;

/// Configuration of a [`PlanHead`].
#[derive(Config, Debug)]
pub struct PlanHeadConfig {
    /// Embedding width D.
    pub embed_dims: usize,
    /// Ego steps T.
    pub steps: usize,
    /// `[Lin, ReLU, LN]` groups of the classification trunk.
    #[config(default = 2)]
    pub cls_groups: usize,
}

/// Outputs of a plan head.
#[derive(Debug, Clone)]
pub struct PlanHeadOutput {
    /// Candidate logits `[B, K]` (command-major: index `command · modes + mode`).
    pub cls: Tensor<2>,
    /// Per-step offsets `[B, K, T, 2]` (lidar frame; step 0 from the ego origin).
    pub reg: Tensor<4>,
    /// Ego status `[B, 10]`.
    pub status: Tensor<2>,
    /// Cumulative anchor positions `[K, T, 2]` (row-major) when `reg` is anchor + residual
    /// ([`crate::PlanAnchoring::Residual`]): the loss picks its positive mode against these.
    pub anchor_positions: Option<Vec<f32>>,
}

impl PlanHeadOutput {
    /// The candidates as `anchor + residual`: adds the per-step anchor offsets `[K, T, 2]`
    /// (broadcast over the batch) to `reg` and records the anchors' cumulative positions.
    pub fn anchored(mut self, offsets: &[f32], positions: &[f32]) -> Self {
        let [b, k, t, _] = self.reg.dims();
        let device = self.reg.device();
        let anchor = crate::host::from_f32(offsets.to_vec(), [1, k, t, 2], &device);
        self.reg = self.reg + anchor.expand([b, k, t, 2]);
        self.anchor_positions = Some(positions.to_vec());
        self
    }
}

/// The head.
#[derive(Module, Debug)]
pub struct PlanHead {
    /// Classification trunk.
    pub cls_layers: LinearReluLn,
    /// `D → 1`, bias at the 0.01 prior.
    pub cls_fc: Linear,
    /// `D → 2T`.
    pub reg: RegressionBranch,
    /// `D → 10`.
    pub status: RegressionBranch,
    steps: usize,
}

impl PlanHeadConfig {
    /// Builds the head.
    pub fn init(&self, device: &Device) -> PlanHead {
        let d = self.embed_dims;
        PlanHead {
            cls_layers: LinearReluLnConfig::new(d, d, 1, self.cls_groups).init(device),
            cls_fc: prior_classifier(d, 1, device),
            reg: RegressionBranchConfig::new(d, 2 * self.steps).init(device),
            status: RegressionBranchConfig::new(d, EGO_STATUS_DIMS).init(device),
            steps: self.steps,
        }
    }
}

impl PlanHead {
    /// # Shapes
    /// - query: `[B, K, D]` (one query per candidate)
    /// - ego: `[B, D]` (what the ego status is read from)
    /// - output: see [`PlanHeadOutput`]
    pub fn forward(&self, query: Tensor<3>, ego: Tensor<2>) -> PlanHeadOutput {
        let [b, k, _] = query.dims();
        let cls = self
            .cls_fc
            .forward(self.cls_layers.forward(query.clone()))
            .reshape([b, k]);
        let reg = self.reg.forward(query).reshape([b, k, self.steps, 2]);
        PlanHeadOutput {
            cls,
            reg,
            status: self.status.forward(ego),
            anchor_positions: None,
        }
    }
}
