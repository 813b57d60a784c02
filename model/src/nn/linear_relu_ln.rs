//! The reference's `linear_relu_ln` stack: `out_loops × [in_loops × (Linear, ReLU), LayerNorm]`.
//!
//! Dimension legend: `…` any leading dimensions, I input width, E embedding width.

use burn::nn::{Initializer, LayerNorm, LayerNormConfig, Linear, LinearConfig};
use burn::prelude::*;
use burn::tensor::activation::relu;

/// Configuration of a [`LinearReluLn`] stack.
#[derive(Config, Debug)]
pub struct LinearReluLnConfig {
    /// Input width I.
    pub input_dims: usize,
    /// Width E of every layer.
    pub embed_dims: usize,
    /// (Linear, ReLU) pairs before each LayerNorm.
    pub in_loops: usize,
    /// Number of LayerNorm-terminated groups.
    pub out_loops: usize,
}

/// One group: `in_loops × (Linear, ReLU)` then LayerNorm.
#[derive(Module, Debug)]
pub struct LinearReluLnGroup {
    /// The linear layers.
    pub linears: Vec<Linear>,
    /// The closing LayerNorm.
    pub norm: LayerNorm,
}

/// A stack of [`LinearReluLnGroup`]s.
#[derive(Module, Debug)]
pub struct LinearReluLn {
    /// The groups, applied in order.
    pub groups: Vec<LinearReluLnGroup>,
}

/// A Xavier-uniform initialised linear layer (the reference's init for non-refine layers).
pub fn xavier_linear(input: usize, output: usize, bias: bool, device: &Device) -> Linear {
    LinearConfig::new(input, output)
        .with_bias(bias)
        .with_initializer(Initializer::XavierUniform { gain: 1.0 })
        .init(device)
}

impl LinearReluLnConfig {
    /// Builds the stack.
    pub fn init(&self, device: &Device) -> LinearReluLn {
        let mut width = self.input_dims;
        let groups = (0..self.out_loops)
            .map(|_| {
                let linears = (0..self.in_loops)
                    .map(|_| {
                        let l = xavier_linear(width, self.embed_dims, true, device);
                        width = self.embed_dims;
                        l
                    })
                    .collect();
                LinearReluLnGroup {
                    linears,
                    norm: LayerNormConfig::new(self.embed_dims).init(device),
                }
            })
            .collect();
        LinearReluLn { groups }
    }
}

impl LinearReluLn {
    /// # Shapes
    /// - x: `[…, I]` → `[…, E]`
    pub fn forward<const D: usize>(&self, x: Tensor<D>) -> Tensor<D> {
        let mut x = x;
        for group in &self.groups {
            for linear in &group.linears {
                x = relu(linear.forward(x));
            }
            x = group.norm.forward(x);
        }
        x
    }
}
