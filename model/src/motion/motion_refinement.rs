//! The motion half of the reference's `MotionPlanningRefinementModule`: per agent and mode a
//! classification logit (`[Lin, ReLU, LN] × 2 → Linear D→1`, prior bias) and per-step offsets
//! (`Lin-ReLU-Lin-ReLU-Linear D→2·Tm`).
//!
//! Dimension legend: B batch, A agents, M modes, Tm steps, D embedding.

use burn::nn::Linear;
use burn::prelude::*;

use super::regression_branch::{RegressionBranch, RegressionBranchConfig};
use crate::head::box_refinement::prior_classifier;
use crate::nn::{LinearReluLn, LinearReluLnConfig};

/// Configuration of a [`MotionRefinement`].
#[derive(Config, Debug)]
pub struct MotionRefinementConfig {
    /// Embedding width D.
    pub embed_dims: usize,
    /// Future steps Tm.
    pub steps: usize,
}

/// Motion predictions of one refinement.
#[derive(Debug, Clone)]
pub struct MotionPrediction {
    /// Mode logits `[B, A, M]`.
    pub cls: Tensor<3>,
    /// Per-step offsets `[B, A, M, Tm, 2]` (lidar frame, relative to the box centre).
    pub reg: Tensor<5>,
}

/// The motion refinement.
#[derive(Module, Debug)]
pub struct MotionRefinement {
    /// Classification trunk.
    pub cls_layers: LinearReluLn,
    /// `D → 1`, bias at the 0.01 prior.
    pub cls_fc: Linear,
    /// Regression branch `D → 2·Tm`.
    pub reg: RegressionBranch,
    steps: usize,
}

impl MotionRefinementConfig {
    /// Builds the layer.
    pub fn init(&self, device: &Device) -> MotionRefinement {
        let d = self.embed_dims;
        MotionRefinement {
            cls_layers: LinearReluLnConfig::new(d, d, 1, 2).init(device),
            cls_fc: prior_classifier(d, 1, device),
            reg: RegressionBranchConfig::new(d, 2 * self.steps).init(device),
            steps: self.steps,
        }
    }
}

impl MotionRefinement {
    /// # Shapes
    /// - query: `[B, A, M, D]`
    /// - output: see [`MotionPrediction`]
    pub fn forward(&self, query: Tensor<4>) -> MotionPrediction {
        let [b, a, m, _] = query.dims();
        let cls = self
            .cls_fc
            .forward(self.cls_layers.forward(query.clone()))
            .reshape([b, a, m]);
        let reg = self.reg.forward(query).reshape([b, a, m, self.steps, 2]);
        MotionPrediction { cls, reg }
    }
}
