//! ResNet bottleneck block (1×1 → 3×3 → 1×1, expansion 4), used by ResNet-50. PyTorch style:
//! the stride sits on the 3×3 convolution.
//!
//! Dimension legend: N images, C channels, H×W spatial.

use burn::nn::conv::{Conv2d, Conv2dConfig};
use burn::prelude::*;
use burn::tensor::activation::relu;

use super::basic_block::{Downsample, conv3x3};
use super::norm::{Norm, NormConfig};
use crate::config::NormKind;

/// Channel expansion of the bottleneck's last convolution.
pub const BOTTLENECK_EXPANSION: usize = 4;

/// Configuration of a [`Bottleneck`].
#[derive(Config, Debug)]
pub struct BottleneckConfig {
    /// Input channels.
    pub in_channels: usize,
    /// Inner width ("planes"); the output has `planes · 4` channels.
    pub planes: usize,
    /// Stride of the 3×3 convolution.
    pub stride: usize,
    /// Normalisation.
    pub norm: NormKind,
    /// GroupNorm group bound.
    pub norm_groups: usize,
}

/// `relu(norm(conv1x1(relu(norm(conv3x3(relu(norm(conv1x1(x)))))))) + shortcut(x))`.
#[derive(Module, Debug)]
pub struct Bottleneck {
    conv1: Conv2d,
    norm1: Norm,
    conv2: Conv2d,
    norm2: Norm,
    conv3: Conv2d,
    norm3: Norm,
    downsample: Option<Downsample>,
}

impl BottleneckConfig {
    /// Builds the block.
    pub fn init(&self, device: &Device) -> Bottleneck {
        let norm = |c| {
            NormConfig::new(self.norm, c)
                .with_max_groups(self.norm_groups)
                .init(device)
        };
        let out = self.planes * BOTTLENECK_EXPANSION;
        Bottleneck {
            conv1: Conv2dConfig::new([self.in_channels, self.planes], [1, 1])
                .with_bias(false)
                .init(device),
            norm1: norm(self.planes),
            conv2: conv3x3(self.planes, self.planes, self.stride, device),
            norm2: norm(self.planes),
            conv3: Conv2dConfig::new([self.planes, out], [1, 1])
                .with_bias(false)
                .init(device),
            norm3: norm(out),
            downsample: Downsample::maybe_new(
                self.in_channels,
                out,
                self.stride,
                self.norm,
                self.norm_groups,
                device,
            ),
        }
    }
}

impl Bottleneck {
    /// # Shapes
    /// - x: `[N, C_in, H, W]` → `[N, 4·planes, ⌈H/stride⌉, ⌈W/stride⌉]`
    pub fn forward(&self, x: Tensor<4>) -> Tensor<4> {
        let identity = match &self.downsample {
            Some(d) => d.forward(x.clone()),
            None => x.clone(),
        };
        let y = relu(self.norm1.forward(self.conv1.forward(x)));
        let y = relu(self.norm2.forward(self.conv2.forward(y)));
        let y = self.norm3.forward(self.conv3.forward(y));
        relu(y + identity)
    }
}
