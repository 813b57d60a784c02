//! Polyline refinement of the map head: every coordinate is residual to the anchor;
//! classification on the feature only.
//!
//! Dimension legend: B batch, A anchors, D embedding, M points, C = 3 classes.

use burn::module::Param;
use burn::nn::Linear;
use burn::prelude::*;

use super::box_refinement::prior_classifier;
use crate::config::NUM_MAP_CLASSES;
use crate::nn::{LinearReluLn, LinearReluLnConfig, xavier_linear};

/// Configuration of a [`PolylineRefinement`].
#[derive(Config, Debug)]
pub struct PolylineRefinementConfig {
    /// Embedding width D.
    pub embed_dims: usize,
    /// Points per polyline M.
    pub num_points: usize,
}

/// Predictions of one refinement step.
#[derive(Debug, Clone)]
pub struct PolylinePrediction {
    /// Refined polylines `[B, A, 2M]` (m, lidar frame).
    pub points: Tensor<3>,
    /// Class logits `[B, A, 3]`.
    pub cls: Tensor<3>,
}

/// The refinement layer.
#[derive(Module, Debug)]
pub struct PolylineRefinement {
    /// Regression trunk `[Lin, ReLU, Lin, ReLU, LN] × 2`.
    pub reg_layers: LinearReluLn,
    /// `D → 2M`.
    pub reg_fc: Linear,
    /// Per-output learnable scale (init 1).
    pub reg_scale: Param<Tensor<1>>,
    /// Classification trunk `[Lin, ReLU, LN] × 2`.
    pub cls_layers: LinearReluLn,
    /// `D → 3`, bias at the 0.01 prior.
    pub cls_fc: Linear,
}

impl PolylineRefinementConfig {
    /// Builds the layer.
    pub fn init(&self, device: &Device) -> PolylineRefinement {
        let d = self.embed_dims;
        let s = 2 * self.num_points;
        PolylineRefinement {
            reg_layers: LinearReluLnConfig::new(d, d, 2, 2).init(device),
            reg_fc: xavier_linear(d, s, true, device),
            reg_scale: Param::from_tensor(Tensor::ones([s], device)),
            cls_layers: LinearReluLnConfig::new(d, d, 1, 2).init(device),
            cls_fc: prior_classifier(d, NUM_MAP_CLASSES, device),
        }
    }
}

impl PolylineRefinement {
    /// # Shapes
    /// - feature, anchor_embed: `[B, A, D]`
    /// - anchor: `[B, A, 2M]`
    /// - output: see [`PolylinePrediction`]
    pub fn forward(
        &self,
        feature: Tensor<3>,
        anchor: Tensor<3>,
        anchor_embed: Tensor<3>,
    ) -> PolylinePrediction {
        let [_, _, s] = anchor.dims();
        let out = self
            .reg_fc
            .forward(self.reg_layers.forward(feature.clone() + anchor_embed))
            * self.reg_scale.val().reshape([1, 1, s]);
        PolylinePrediction {
            points: out + anchor,
            cls: self.cls_fc.forward(self.cls_layers.forward(feature)),
        }
    }
}
