//! The MLP that turns the sine embedding of a mode anchor's endpoint into a mode query
//! (`Linear, ReLU, LayerNorm, Linear`; spec §1.6 step 4).
//!
//! Dimension legend: `…` any leading dimensions, D embedding.

use burn::nn::{LayerNorm, LayerNormConfig, Linear};
use burn::prelude::*;
use burn::tensor::activation::relu;

use crate::nn::xavier_linear;

/// Configuration of a [`ModeQueryEncoder`].
#[derive(Config, Debug)]
pub struct ModeQueryEncoderConfig {
    /// Embedding width D.
    pub embed_dims: usize,
}

/// `fc2(ln(relu(fc1(x))))`.
#[derive(Module, Debug)]
pub struct ModeQueryEncoder {
    /// `D → D`.
    pub fc1: Linear,
    /// LayerNorm after the ReLU.
    pub norm: LayerNorm,
    /// `D → D`.
    pub fc2: Linear,
}

impl ModeQueryEncoderConfig {
    /// Builds the encoder.
    pub fn init(&self, device: &Device) -> ModeQueryEncoder {
        let d = self.embed_dims;
        ModeQueryEncoder {
            fc1: xavier_linear(d, d, true, device),
            norm: LayerNormConfig::new(d).init(device),
            fc2: xavier_linear(d, d, true, device),
        }
    }
}

impl ModeQueryEncoder {
    /// # Shapes
    /// - embedding: `[…, D]` → `[…, D]`
    pub fn forward<const N: usize>(&self, embedding: Tensor<N>) -> Tensor<N> {
        self.fc2
            .forward(self.norm.forward(relu(self.fc1.forward(embedding))))
    }
}
