//! The reference's `AsymmetricFFN`: pre-LayerNorm, `Linear → ReLU → Linear`, plus a linear
//! identity branch on the pre-normed input (so input and output widths may differ).
//!
//! Dimension legend: B batch, A instances, I input width, F hidden width, O output width.

use burn::nn::{LayerNorm, LayerNormConfig, Linear};
use burn::prelude::*;
use burn::tensor::activation::relu;

use super::linear_relu_ln::xavier_linear;

/// Configuration of an [`AsymmetricFfn`].
#[derive(Config, Debug)]
pub struct AsymmetricFfnConfig {
    /// Input width I.
    pub in_dims: usize,
    /// Hidden width F.
    pub hidden_dims: usize,
    /// Output width O.
    pub out_dims: usize,
}

/// `identity_fc(ln(x)) + fc2(relu(fc1(ln(x))))`. Dropout is omitted (the reference's 0.1 would
/// need Burn's global RNG).
#[derive(Module, Debug)]
pub struct AsymmetricFfn {
    /// Pre-normalisation.
    pub pre_norm: LayerNorm,
    /// `I → F`.
    pub fc1: Linear,
    /// `F → O`.
    pub fc2: Linear,
    /// `I → O` identity branch.
    pub identity_fc: Linear,
}

impl AsymmetricFfnConfig {
    /// Builds the block.
    pub fn init(&self, device: &Device) -> AsymmetricFfn {
        AsymmetricFfn {
            pre_norm: LayerNormConfig::new(self.in_dims).init(device),
            fc1: xavier_linear(self.in_dims, self.hidden_dims, true, device),
            fc2: xavier_linear(self.hidden_dims, self.out_dims, true, device),
            identity_fc: xavier_linear(self.in_dims, self.out_dims, true, device),
        }
    }
}

impl AsymmetricFfn {
    /// # Shapes
    /// - x: `[B, A, I]` → `[B, A, O]`
    pub fn forward(&self, x: Tensor<3>) -> Tensor<3> {
        let x = self.pre_norm.forward(x);
        self.identity_fc.forward(x.clone()) + self.fc2.forward(relu(self.fc1.forward(x)))
    }
}
