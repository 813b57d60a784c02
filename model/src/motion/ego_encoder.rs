//! The ego instance feature (spec §1.6 step 2, the reference's `ego_feature_encoder`): the front
//! camera's stride-32 FPN level through `Conv3×3 → norm → Conv3×3 (stride 2) → norm → ReLU →
//! global average pool`.
//!
//! Dimension legend: B batch, D channels, h×w the stride-32 map.

use burn::nn::PaddingConfig2d;
use burn::nn::conv::{Conv2d, Conv2dConfig};
use burn::prelude::*;
use burn::tensor::activation::relu;

use crate::backbone::{Norm, NormConfig};
use crate::config::NormKind;

/// Configuration of an [`EgoFeatureEncoder`].
#[derive(Config, Debug)]
pub struct EgoFeatureEncoderConfig {
    /// Channels D.
    pub channels: usize,
    /// Normalisation kind (the backbone's).
    pub norm: NormKind,
    /// GroupNorm groups bound.
    #[config(default = 32)]
    pub norm_groups: usize,
}

/// Two convolutions and a global average pool.
#[derive(Module, Debug)]
pub struct EgoFeatureEncoder {
    /// `3×3`, stride 1, no bias.
    pub conv1: Conv2d,
    /// Norm after `conv1`.
    pub norm1: Norm,
    /// `3×3`, stride 2, no bias.
    pub conv2: Conv2d,
    /// Norm after `conv2`.
    pub norm2: Norm,
}

impl EgoFeatureEncoderConfig {
    /// Builds the encoder.
    pub fn init(&self, device: &Device) -> EgoFeatureEncoder {
        let c = self.channels;
        let conv = |stride: usize| {
            Conv2dConfig::new([c, c], [3, 3])
                .with_stride([stride, stride])
                .with_padding(PaddingConfig2d::Explicit(1, 1, 1, 1))
                .with_bias(false)
                .init(device)
        };
        let norm = || {
            NormConfig::new(self.norm, c)
                .with_max_groups(self.norm_groups)
                .init(device)
        };
        EgoFeatureEncoder {
            conv1: conv(1),
            norm1: norm(),
            conv2: conv(2),
            norm2: norm(),
        }
    }
}

impl EgoFeatureEncoder {
    /// # Shapes
    /// - front: `[B, D, h, w]` → `[B, D]`
    pub fn forward(&self, front: Tensor<4>) -> Tensor<2> {
        let x = self.norm1.forward(self.conv1.forward(front));
        let x = relu(self.norm2.forward(self.conv2.forward(x)));
        let [b, d, h, w] = x.dims();
        x.reshape([b, d, h * w]).mean_dim(2).reshape([b, d])
    }
}
