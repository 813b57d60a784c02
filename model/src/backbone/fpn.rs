//! Feature pyramid network (mmdet style): lateral 1×1 convolutions, top-down nearest upsampling
//! with addition, 3×3 output convolutions; one output per input level, no extra levels.
//!
//! Dimension legend: N images, C_l input channels of level l, D output channels, H_l×W_l sizes.

use burn::nn::PaddingConfig2d;
use burn::nn::conv::{Conv2d, Conv2dConfig};
use burn::prelude::*;
use burn::tensor::module::interpolate;
use burn::tensor::ops::{InterpolateMode, InterpolateOptions};

/// Configuration of an [`Fpn`].
#[derive(Config, Debug)]
pub struct FpnConfig {
    /// Input channels per level (finest first).
    pub in_channels: Vec<usize>,
    /// Output channels D of every level.
    pub out_channels: usize,
}

/// The neck.
#[derive(Module, Debug)]
pub struct Fpn {
    /// 1×1 lateral convolutions, finest first.
    pub lateral: Vec<Conv2d>,
    /// 3×3 output convolutions, finest first.
    pub output: Vec<Conv2d>,
}

impl FpnConfig {
    /// Builds the neck.
    pub fn init(&self, device: &Device) -> Fpn {
        Fpn {
            lateral: self
                .in_channels
                .iter()
                .map(|&c| Conv2dConfig::new([c, self.out_channels], [1, 1]).init(device))
                .collect(),
            output: self
                .in_channels
                .iter()
                .map(|_| {
                    Conv2dConfig::new([self.out_channels, self.out_channels], [3, 3])
                        .with_padding(PaddingConfig2d::Explicit(1, 1, 1, 1))
                        .init(device)
                })
                .collect(),
        }
    }
}

impl Fpn {
    /// # Shapes
    /// - inputs `l`: `[N, C_l, H_l, W_l]` (finest first)
    /// - output `l`: `[N, D, H_l, W_l]`
    pub fn forward(&self, inputs: Vec<Tensor<4>>) -> Vec<Tensor<4>> {
        let mut lat: Vec<Tensor<4>> = inputs
            .into_iter()
            .zip(&self.lateral)
            .map(|(x, c)| c.forward(x))
            .collect();
        for i in (1..lat.len()).rev() {
            let [_, _, h, w] = lat[i - 1].dims();
            let up = interpolate(
                lat[i].clone(),
                InterpolateOptions::new(InterpolateMode::Nearest).with_output_size([h, w]),
            );
            lat[i - 1] = lat[i - 1].clone() + up;
        }
        lat.into_iter()
            .zip(&self.output)
            .map(|(x, c)| c.forward(x))
            .collect()
    }
}
