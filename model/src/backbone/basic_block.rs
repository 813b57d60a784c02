//! ResNet basic block (two 3×3 convolutions), used by ResNet-18/34.
//!
//! Dimension legend: N images, C channels, H×W spatial.

use burn::nn::PaddingConfig2d;
use burn::nn::conv::{Conv2d, Conv2dConfig};
use burn::prelude::*;
use burn::tensor::activation::relu;

use super::norm::{Norm, NormConfig};
use crate::config::NormKind;

/// Configuration of a [`BasicBlock`].
#[derive(Config, Debug)]
pub struct BasicBlockConfig {
    /// Input channels.
    pub in_channels: usize,
    /// Output channels.
    pub out_channels: usize,
    /// Stride of the first convolution (1 or 2).
    pub stride: usize,
    /// Normalisation.
    pub norm: NormKind,
    /// GroupNorm group bound.
    pub norm_groups: usize,
}

/// `relu(norm(conv(relu(norm(conv(x))))) + shortcut(x))`.
#[derive(Module, Debug)]
pub struct BasicBlock {
    conv1: Conv2d,
    norm1: Norm,
    conv2: Conv2d,
    norm2: Norm,
    downsample: Option<Downsample>,
}

/// The projection shortcut of a residual block: 1×1 convolution (strided) + norm.
#[derive(Module, Debug)]
pub struct Downsample {
    conv: Conv2d,
    norm: Norm,
}

impl Downsample {
    /// Builds the shortcut when the shape changes, `None` otherwise.
    pub fn maybe_new(
        in_channels: usize,
        out_channels: usize,
        stride: usize,
        norm: NormKind,
        norm_groups: usize,
        device: &Device,
    ) -> Option<Self> {
        (stride != 1 || in_channels != out_channels).then(|| Self {
            conv: Conv2dConfig::new([in_channels, out_channels], [1, 1])
                .with_stride([stride, stride])
                .with_bias(false)
                .init(device),
            norm: NormConfig::new(norm, out_channels)
                .with_max_groups(norm_groups)
                .init(device),
        })
    }

    /// # Shapes
    /// - x: `[N, C_in, H, W]` → `[N, C_out, H/stride, W/stride]`
    pub fn forward(&self, x: Tensor<4>) -> Tensor<4> {
        self.norm.forward(self.conv.forward(x))
    }
}

/// A 3×3 convolution with padding 1 and no bias.
pub fn conv3x3(in_channels: usize, out_channels: usize, stride: usize, device: &Device) -> Conv2d {
    Conv2dConfig::new([in_channels, out_channels], [3, 3])
        .with_stride([stride, stride])
        .with_padding(PaddingConfig2d::Explicit(1, 1, 1, 1))
        .with_bias(false)
        .init(device)
}

impl BasicBlockConfig {
    /// Builds the block.
    pub fn init(&self, device: &Device) -> BasicBlock {
        let norm = |c| {
            NormConfig::new(self.norm, c)
                .with_max_groups(self.norm_groups)
                .init(device)
        };
        BasicBlock {
            conv1: conv3x3(self.in_channels, self.out_channels, self.stride, device),
            norm1: norm(self.out_channels),
            conv2: conv3x3(self.out_channels, self.out_channels, 1, device),
            norm2: norm(self.out_channels),
            downsample: Downsample::maybe_new(
                self.in_channels,
                self.out_channels,
                self.stride,
                self.norm,
                self.norm_groups,
                device,
            ),
        }
    }
}

impl BasicBlock {
    /// # Shapes
    /// - x: `[N, C_in, H, W]` → `[N, C_out, ⌈H/stride⌉, ⌈W/stride⌉]`
    pub fn forward(&self, x: Tensor<4>) -> Tensor<4> {
        let identity = match &self.downsample {
            Some(d) => d.forward(x.clone()),
            None => x.clone(),
        };
        let y = relu(self.norm1.forward(self.conv1.forward(x)));
        let y = self.norm2.forward(self.conv2.forward(y));
        relu(y + identity)
    }
}
