//! An auxiliary dense 2D centre heatmap (`model.center`; not part of SparseDrive or MomAD): per
//! supervised FPN level, `3×3 conv → ReLU → 1×1 conv` predicts one logit per class and cell, the
//! target being a Gaussian around the projected centre of every GT box (CenterNet). Trained only:
//! it gives the backbone and FPN dense per-pixel object supervision; no head reads its output.
//!
//! Dimension legend: B batch, N cameras, D channels, C = 10 classes, H_l × W_l level size.

use burn::module::Param;
use burn::nn::PaddingConfig2d;
use burn::nn::conv::{Conv2d, Conv2dConfig};
use burn::prelude::*;
use burn::tensor::activation::relu;

use crate::config::NUM_DET_CLASSES;

/// Logit bias of the class convolution: CenterNet's prior probability 0.1, `−ln(0.9 / 0.1)`.
pub const HEATMAP_BIAS_PRIOR: f32 = -2.197_225;

/// Configuration of a [`CenterHeatmapHead`].
#[derive(Config, Debug)]
pub struct CenterHeatmapHeadConfig {
    /// FPN channels D.
    pub embed_dims: usize,
    /// Supervised levels (the finest first).
    pub levels: usize,
}

/// The heatmap branch of one level.
#[derive(Module, Debug)]
pub struct CenterHeatmapLevel {
    /// `D → D` 3×3 conv.
    pub conv: Conv2d,
    /// `D → C` 1×1 conv, bias at the 0.1 prior.
    pub cls: Conv2d,
}

/// The heatmap head: one branch per supervised level.
#[derive(Module, Debug)]
pub struct CenterHeatmapHead {
    /// Branches, the finest level first.
    pub levels: Vec<CenterHeatmapLevel>,
}

impl CenterHeatmapHeadConfig {
    /// Builds the head.
    pub fn init(&self, device: &Device) -> CenterHeatmapHead {
        let d = self.embed_dims;
        CenterHeatmapHead {
            levels: (0..self.levels)
                .map(|_| {
                    let mut cls = Conv2dConfig::new([d, NUM_DET_CLASSES], [1, 1]).init(device);
                    cls.bias = Some(Param::from_tensor(Tensor::full(
                        [NUM_DET_CLASSES],
                        HEATMAP_BIAS_PRIOR,
                        device,
                    )));
                    CenterHeatmapLevel {
                        conv: Conv2dConfig::new([d, d], [3, 3])
                            .with_padding(PaddingConfig2d::Explicit(1, 1, 1, 1))
                            .init(device),
                        cls,
                    }
                })
                .collect(),
        }
    }
}

impl CenterHeatmapHead {
    /// Heatmap logits of the finest levels.
    ///
    /// # Shapes
    /// - levels `l`: `[B·N, D, H_l, W_l]` (at least as many as branches)
    /// - output `l`: `[B·N, C, H_l, W_l]`
    pub fn forward(&self, levels: &[Tensor<4>]) -> Vec<Tensor<4>> {
        self.levels
            .iter()
            .zip(levels)
            .map(|(branch, x)| branch.cls.forward(relu(branch.conv.forward(x.clone()))))
            .collect()
    }
}

#[cfg(test)]
mod tests {
    use burn::tensor::Distribution;

    use super::*;
    use crate::host::to_f32;

    #[test]
    fn one_map_per_class_and_level_starting_at_the_prior() {
        let device = Device::flex();
        let mut head = CenterHeatmapHeadConfig::new(8, 2).init(&device);
        let x = Tensor::<4>::random([2, 8, 3, 4], Distribution::Default, &device);
        let y = Tensor::<4>::random([2, 8, 2, 2], Distribution::Default, &device);
        let extra = Tensor::<4>::zeros([2, 8, 1, 1], &device);
        let out = head.forward(&[x.clone(), y.clone(), extra]);
        assert_eq!(out.len(), 2, "one output per branch, extra levels ignored");
        assert_eq!(out[0].dims(), [2, NUM_DET_CLASSES, 3, 4]);
        assert_eq!(out[1].dims(), [2, NUM_DET_CLASSES, 2, 2]);
        assert!(
            to_f32(out[0].clone())
                .iter()
                .any(|v| (v - HEATMAP_BIAS_PRIOR).abs() > 1e-4)
        );
        // with the class conv's weights at zero, every logit is the prior's
        for level in &mut head.levels {
            let shape = level.cls.weight.val().dims();
            level.cls.weight = Param::from_tensor(Tensor::zeros(shape, &device));
        }
        for o in head.forward(&[x, y]) {
            assert!(
                to_f32(o)
                    .iter()
                    .all(|v| (v - HEATMAP_BIAS_PRIOR).abs() < 1e-6)
            );
        }
    }
}
