//! ResNet-18/34/50 with a width multiplier and BatchNorm or GroupNorm. No pretrained weights.
//!
//! Dimension legend: N images (B·cameras), C channels, H×W input size; stage `s` (0..4) has
//! stride `4·2^s`.

use burn::nn::PaddingConfig2d;
use burn::nn::conv::{Conv2d, Conv2dConfig};
use burn::nn::pool::{MaxPool2d, MaxPool2dConfig};
use burn::prelude::*;
use burn::tensor::activation::relu;

use super::basic_block::{BasicBlock, BasicBlockConfig};
use super::bottleneck::{BOTTLENECK_EXPANSION, Bottleneck, BottleneckConfig};
use super::norm::{Norm, NormConfig};
use crate::config::NormKind;

/// Standard ResNet stage widths at multiplier 1.
pub const STAGE_WIDTHS: [usize; 4] = [64, 128, 256, 512];

/// Configuration of a [`ResNet`].
#[derive(Config, Debug)]
pub struct ResNetConfig {
    /// 18, 34 or 50.
    pub depth: u32,
    /// Multiplier on [`STAGE_WIDTHS`] and the 64-channel stem.
    #[config(default = 1.0)]
    pub width_multiplier: f64,
    /// Normalisation.
    pub norm: NormKind,
    /// GroupNorm group bound.
    #[config(default = 32)]
    pub norm_groups: usize,
}

/// One residual block of either kind.
// The variants differ in size by one conv + norm; boxing a module is not supported by the derive.
#[allow(clippy::large_enum_variant)]
#[derive(Module, Debug)]
pub enum ResidualBlock {
    /// Two 3×3 convolutions.
    Basic(BasicBlock),
    /// 1×1 → 3×3 → 1×1.
    Bottleneck(Bottleneck),
}

impl ResidualBlock {
    /// # Shapes
    /// - x: `[N, C_in, H, W]` → `[N, C_out, H', W']`
    pub fn forward(&self, x: Tensor<4>) -> Tensor<4> {
        match self {
            ResidualBlock::Basic(b) => b.forward(x),
            ResidualBlock::Bottleneck(b) => b.forward(x),
        }
    }
}

/// The backbone: stem (7×7/2 conv, norm, ReLU, 3×3/2 max-pool) and four stages.
#[derive(Module, Debug)]
pub struct ResNet {
    /// Stem convolution.
    pub stem_conv: Conv2d,
    /// Stem normalisation.
    pub stem_norm: Norm,
    stem_pool: MaxPool2d,
    /// Blocks of each stage.
    pub stages: Vec<Vec<ResidualBlock>>,
}

impl ResNetConfig {
    /// Blocks per stage and whether they are bottlenecks.
    fn layout(&self) -> ([usize; 4], bool) {
        match self.depth {
            18 => ([2, 2, 2, 2], false),
            34 => ([3, 4, 6, 3], false),
            _ => ([3, 4, 6, 3], true),
        }
    }

    fn scaled(&self, width: usize) -> usize {
        ((width as f64 * self.width_multiplier).round() as usize).max(4)
    }

    /// Output channels of the four stages (C2..C5).
    pub fn stage_channels(&self) -> [usize; 4] {
        let (_, bottleneck) = self.layout();
        let expansion = if bottleneck { BOTTLENECK_EXPANSION } else { 1 };
        STAGE_WIDTHS.map(|w| self.scaled(w) * expansion)
    }

    /// Builds the network.
    ///
    /// # Panics
    /// If `depth` is not 18, 34 or 50 (validated by [`crate::ModelConfig::validate`]).
    pub fn init(&self, device: &Device) -> ResNet {
        assert!(
            [18, 34, 50].contains(&self.depth),
            "resnet depth must be 18, 34 or 50, got {}",
            self.depth
        );
        let (blocks, bottleneck) = self.layout();
        let stem = self.scaled(64);
        let mut in_c = stem;
        let mut stages = Vec::with_capacity(4);
        for (s, &n) in blocks.iter().enumerate() {
            let planes = self.scaled(STAGE_WIDTHS[s]);
            let mut stage = Vec::with_capacity(n);
            for b in 0..n {
                let stride = if s > 0 && b == 0 { 2 } else { 1 };
                let block = if bottleneck {
                    let blk =
                        BottleneckConfig::new(in_c, planes, stride, self.norm, self.norm_groups)
                            .init(device);
                    in_c = planes * BOTTLENECK_EXPANSION;
                    ResidualBlock::Bottleneck(blk)
                } else {
                    let blk =
                        BasicBlockConfig::new(in_c, planes, stride, self.norm, self.norm_groups)
                            .init(device);
                    in_c = planes;
                    ResidualBlock::Basic(blk)
                };
                stage.push(block);
            }
            stages.push(stage);
        }
        ResNet {
            stem_conv: Conv2dConfig::new([3, stem], [7, 7])
                .with_stride([2, 2])
                .with_padding(PaddingConfig2d::Explicit(3, 3, 3, 3))
                .with_bias(false)
                .init(device),
            stem_norm: NormConfig::new(self.norm, stem)
                .with_max_groups(self.norm_groups)
                .init(device),
            stem_pool: MaxPool2dConfig::new([3, 3])
                .with_strides([2, 2])
                .with_padding(PaddingConfig2d::Explicit(1, 1, 1, 1))
                .init(),
            stages,
        }
    }
}

impl ResNet {
    /// Runs the network and returns the outputs of stages `first_stage..4`.
    ///
    /// # Shapes
    /// - images: `[N, 3, H, W]`
    /// - output `s`: `[N, C_s, ⌈H/2^(s+2)⌉, ⌈W/2^(s+2)⌉]` for `s` in `first_stage..4`
    pub fn forward(&self, images: Tensor<4>, first_stage: usize) -> Vec<Tensor<4>> {
        let mut x = self
            .stem_pool
            .forward(relu(self.stem_norm.forward(self.stem_conv.forward(images))));
        let mut out = Vec::with_capacity(4 - first_stage.min(4));
        for (s, stage) in self.stages.iter().enumerate() {
            for block in stage {
                x = block.forward(x);
            }
            if s >= first_stage {
                out.push(x.clone());
            }
        }
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn stage_shapes_and_channels() {
        let device = Device::flex();
        for (depth, w, expect) in [
            (18, 0.25, [16, 32, 64, 128]),
            (50, 0.125, [32, 64, 128, 256]),
        ] {
            let cfg = ResNetConfig::new(depth, NormKind::GroupNorm)
                .with_width_multiplier(w)
                .with_norm_groups(4);
            assert_eq!(cfg.stage_channels(), expect);
            let net = cfg.init(&device);
            let x = Tensor::<4>::zeros([2, 3, 64, 176], &device);
            let outs = net.forward(x, 0);
            let dims: Vec<[usize; 4]> = outs.iter().map(|t| t.dims()).collect();
            assert_eq!(
                dims,
                vec![
                    [2, expect[0], 16, 44],
                    [2, expect[1], 8, 22],
                    [2, expect[2], 4, 11],
                    [2, expect[3], 2, 6]
                ]
            );
        }
    }
}
