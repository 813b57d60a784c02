//! Anchor encoder of the map head: `[Linear 2M→D, ReLU, LN, Linear D→D, ReLU, LN]`.
//!
//! Dimension legend: B batch, A anchors, M points per polyline, D embedding.

use burn::prelude::*;

use crate::nn::{LinearReluLn, LinearReluLnConfig};

/// Configuration of a [`PolylineAnchorEncoder`].
#[derive(Config, Debug)]
pub struct PolylineAnchorEncoderConfig {
    /// Points per polyline M.
    pub num_points: usize,
    /// Embedding width D.
    pub embed_dims: usize,
}

/// Embeds flattened polylines.
#[derive(Module, Debug)]
pub struct PolylineAnchorEncoder {
    /// The MLP.
    pub mlp: LinearReluLn,
}

impl PolylineAnchorEncoderConfig {
    /// Builds the encoder.
    pub fn init(&self, device: &Device) -> PolylineAnchorEncoder {
        PolylineAnchorEncoder {
            mlp: LinearReluLnConfig::new(self.num_points * 2, self.embed_dims, 1, 2).init(device),
        }
    }
}

impl PolylineAnchorEncoder {
    /// # Shapes
    /// - anchor: `[B, A, 2M]` → `[B, A, D]`
    pub fn forward(&self, anchor: Tensor<3>) -> Tensor<3> {
        self.mlp.forward(anchor)
    }
}
