//! Box refinement of the detection head (`SparseBox3DRefinementModule`, `refine_yaw`, with
//! quality estimation): residual regression of the box state, classification on the feature
//! only, and (centerness, yawness) quality logits.
//!
//! Dimension legend: B batch, A anchors, D embedding, C = 10 classes, S = 11 box state.

use burn::module::Param;
use burn::nn::Linear;
use burn::prelude::*;

use crate::config::{BOX_STATE_DIMS, NUM_DET_CLASSES};
use crate::nn::{LinearReluLn, LinearReluLnConfig, xavier_linear};

/// Classification bias for a prior probability of 0.01: `−ln((1 − 0.01)/0.01)`.
pub const CLS_BIAS_PRIOR: f32 = -4.595_12;

/// Configuration of a [`BoxRefinement`].
#[derive(Config, Debug)]
pub struct BoxRefinementConfig {
    /// Embedding width D.
    pub embed_dims: usize,
}

/// Predictions of one refinement step.
#[derive(Debug, Clone)]
pub struct BoxPrediction {
    /// Refined box states `[B, A, 11]`.
    pub boxes: Tensor<3>,
    /// Class logits `[B, A, 10]`.
    pub cls: Tensor<3>,
    /// (centerness, yawness) logits `[B, A, 2]`.
    pub quality: Tensor<3>,
}

/// The refinement layer.
#[derive(Module, Debug)]
pub struct BoxRefinement {
    /// Regression trunk `[Lin, ReLU, Lin, ReLU, LN] × 2`.
    pub reg_layers: LinearReluLn,
    /// `D → 11`.
    pub reg_fc: Linear,
    /// Per-output learnable scale (init 1).
    pub reg_scale: Param<Tensor<1>>,
    /// Classification trunk `[Lin, ReLU, LN] × 2`.
    pub cls_layers: LinearReluLn,
    /// `D → 10`, bias at the 0.01 prior.
    pub cls_fc: Linear,
    /// Quality trunk `[Lin, ReLU, LN] × 2`.
    pub quality_layers: LinearReluLn,
    /// `D → 2`.
    pub quality_fc: Linear,
}

/// A linear classifier whose bias starts at the 0.01 prior.
pub fn prior_classifier(embed_dims: usize, classes: usize, device: &Device) -> Linear {
    let mut fc = xavier_linear(embed_dims, classes, true, device);
    fc.bias = Some(Param::from_tensor(Tensor::full(
        [classes],
        CLS_BIAS_PRIOR,
        device,
    )));
    fc
}

impl BoxRefinementConfig {
    /// Builds the layer.
    pub fn init(&self, device: &Device) -> BoxRefinement {
        let d = self.embed_dims;
        BoxRefinement {
            reg_layers: LinearReluLnConfig::new(d, d, 2, 2).init(device),
            reg_fc: xavier_linear(d, BOX_STATE_DIMS, true, device),
            reg_scale: Param::from_tensor(Tensor::ones([BOX_STATE_DIMS], device)),
            cls_layers: LinearReluLnConfig::new(d, d, 1, 2).init(device),
            cls_fc: prior_classifier(d, NUM_DET_CLASSES, device),
            quality_layers: LinearReluLnConfig::new(d, d, 1, 2).init(device),
            quality_fc: xavier_linear(d, 2, true, device),
        }
    }
}

impl BoxRefinement {
    /// Refines the anchors: `x, y, z, sizes, sin, cos` are residual; velocity is a displacement
    /// divided by Δt plus the anchor velocity.
    ///
    /// # Shapes
    /// - feature, anchor_embed: `[B, A, D]`
    /// - anchor: `[B, A, 11]`
    /// - time_interval: `[B, 1, 1]` seconds
    /// - output: see [`BoxPrediction`]
    pub fn forward(
        &self,
        feature: Tensor<3>,
        anchor: Tensor<3>,
        anchor_embed: Tensor<3>,
        time_interval: Tensor<3>,
    ) -> BoxPrediction {
        let [b, a, _] = anchor.dims();
        let f = feature.clone() + anchor_embed;
        let out = self.reg_fc.forward(self.reg_layers.forward(f.clone()))
            * self.reg_scale.val().reshape([1, 1, BOX_STATE_DIMS]);
        let state =
            out.clone().slice([0..b, 0..a, 0..8]) + anchor.clone().slice([0..b, 0..a, 0..8]);
        let vel =
            out.slice([0..b, 0..a, 8..11]) / time_interval + anchor.slice([0..b, 0..a, 8..11]);
        BoxPrediction {
            boxes: Tensor::cat(vec![state, vel], 2),
            cls: self.cls_fc.forward(self.cls_layers.forward(feature)),
            quality: self.quality_fc.forward(self.quality_layers.forward(f)),
        }
    }
}
