//! SparseDrive's auxiliary dense depth branch (spec §5.3): one 1×1 convolution per supervised
//! FPN level, `depth = exp(conv(feature)) · f_x / 100` with `f_x` the camera's focal length in
//! input pixels (so a resize of the image does not change the metric depth the conv must
//! produce). Trained only; it shapes the backbone and FPN features, no head reads its output.
//!
//! Dimension legend: B batch, N cameras, D channels, H_l × W_l level size.

use burn::nn::conv::{Conv2d, Conv2dConfig};
use burn::prelude::*;

use crate::host::from_f32;

/// Configuration of a [`DenseDepthHead`].
#[derive(Config, Debug)]
pub struct DenseDepthHeadConfig {
    /// FPN channels D.
    pub embed_dims: usize,
    /// Supervised levels (the finest first).
    pub levels: usize,
}

/// The depth branch.
#[derive(Module, Debug)]
pub struct DenseDepthHead {
    /// One `D → 1` 1×1 conv per level.
    pub convs: Vec<Conv2d>,
}

impl DenseDepthHeadConfig {
    /// Builds the branch.
    pub fn init(&self, device: &Device) -> DenseDepthHead {
        DenseDepthHead {
            convs: (0..self.levels)
                .map(|_| Conv2dConfig::new([self.embed_dims, 1], [1, 1]).init(device))
                .collect(),
        }
    }
}

impl DenseDepthHead {
    /// Predicted depth (m) of the finest levels.
    ///
    /// # Shapes
    /// - levels `l`: `[B·N, D, H_l, W_l]` (at least as many as convs)
    /// - focal: `B·N` values (px)
    /// - output `l`: `[B·N, 1, H_l, W_l]`
    pub fn forward(&self, levels: &[Tensor<4>], focal: &[f32]) -> Vec<Tensor<4>> {
        self.convs
            .iter()
            .zip(levels)
            .map(|(conv, x)| {
                let [bn, _, _, _] = x.dims();
                let scale: Vec<f32> = focal.iter().take(bn).map(|f| f / 100.0).collect();
                let scale = from_f32(scale, [bn, 1, 1, 1], &x.device());
                conv.forward(x.clone()).exp() * scale
            })
            .collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::host::to_f32;

    #[test]
    fn depth_scales_with_the_focal_length() {
        let device = Device::flex();
        let head = DenseDepthHeadConfig::new(8, 2).init(&device);
        let x = Tensor::<4>::ones([2, 8, 3, 4], &device);
        let y = Tensor::<4>::ones([2, 8, 2, 2], &device);
        let out = head.forward(&[x, y], &[100.0, 200.0]);
        assert_eq!(out.len(), 2);
        assert_eq!(out[0].dims(), [2, 1, 3, 4]);
        assert_eq!(out[1].dims(), [2, 1, 2, 2]);
        let v = to_f32(out[0].clone());
        assert!(v.iter().all(|d| *d > 0.0));
        // same features, twice the focal length: twice the depth
        for i in 0..12 {
            assert!((v[12 + i] - 2.0 * v[i]).abs() < 1e-5 * v[i].abs().max(1.0));
        }
    }
}
