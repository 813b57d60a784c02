//! The reference's regression branch: `Linear, ReLU, Linear, ReLU, Linear` (D → D → D → O).
//!
//! Dimension legend: `…` any leading dimensions, D embedding, O outputs.

use burn::nn::Linear;
use burn::prelude::*;
use burn::tensor::activation::relu;

use crate::nn::xavier_linear;

/// Configuration of a [`RegressionBranch`].
#[derive(Config, Debug)]
pub struct RegressionBranchConfig {
    /// Embedding width D.
    pub embed_dims: usize,
    /// Outputs O.
    pub outputs: usize,
}

/// Two hidden `D → D` layers with ReLU, then `D → O`.
#[derive(Module, Debug)]
pub struct RegressionBranch {
    /// The hidden layers.
    pub hidden: Vec<Linear>,
    /// The output layer.
    pub output: Linear,
}

impl RegressionBranchConfig {
    /// Builds the branch.
    pub fn init(&self, device: &Device) -> RegressionBranch {
        let d = self.embed_dims;
        RegressionBranch {
            hidden: (0..2).map(|_| xavier_linear(d, d, true, device)).collect(),
            output: xavier_linear(d, self.outputs, true, device),
        }
    }
}

impl RegressionBranch {
    /// # Shapes
    /// - x: `[…, D]` → `[…, O]`
    pub fn forward<const N: usize>(&self, x: Tensor<N>) -> Tensor<N> {
        let mut x = x;
        for l in &self.hidden {
            x = relu(l.forward(x));
        }
        self.output.forward(x)
    }
}
