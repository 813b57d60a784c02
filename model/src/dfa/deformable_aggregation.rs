//! The deformable feature aggregation layer (spec §2.4–2.5): camera-aware attention weights over
//! (camera, level, point), sparse bilinear sampling, output projection and `cat` residual. In
//! training, SparseDrive's attention dropout (`attn_drop`) zeroes weights with probability `p`
//! and scales the rest by `1 / (1 − p)`; its mask comes from a ChaCha8 stream seeded per slot by
//! the caller (never Burn's global RNG), so runs stay reproducible and independent of batch
//! neighbours.
//!
//! Dimension legend: B batch, A anchors, P key points, N cameras, L levels, G groups (heads),
//! D embedding.

use burn::nn::{Initializer, Linear, LinearConfig};
use burn::prelude::*;
use burn::tensor::activation::softmax;

use super::feature_maps::FeatureMaps;
use super::key_points::project_points;
use super::sampling_plan::aggregate_sparse;
use crate::nn::{LinearReluLn, LinearReluLnConfig, xavier_linear};

/// Configuration of a [`DeformableAggregation`].
#[derive(Config, Debug)]
pub struct DeformableAggregationConfig {
    /// Embedding width D.
    pub embed_dims: usize,
    /// Channel groups G (each with its own attention weights).
    pub num_groups: usize,
    /// FPN levels L.
    pub num_levels: usize,
    /// Key points per instance P.
    pub num_points: usize,
    /// Dropout probability of the attention weights in training.
    #[config(default = 0.0)]
    pub dropout: f64,
}

/// Camera geometry of a batch, shared by every aggregation layer of a forward pass.
#[derive(Debug, Clone)]
pub struct CameraGeometry {
    /// Lidar → input-image pixel projection, `[B, N, 4, 4]`.
    pub projection: Tensor<4>,
    /// Input image `[width, height]` (px), the normaliser of projected coordinates.
    pub image_wh: [f32; 2],
}

/// Inputs of [`DeformableAggregation::forward`].
#[derive(Debug, Clone)]
pub struct DeformableAggregationInput<'a> {
    /// Instance features, `[B, A, D]`.
    pub instance_feature: Tensor<3>,
    /// Anchor embeddings, `[B, A, D]`.
    pub anchor_embed: Tensor<3>,
    /// Key points in the lidar frame, `[B, A, P, 3]`.
    pub key_points: Tensor<4>,
    /// Packed image features.
    pub features: &'a FeatureMaps,
    /// Cameras.
    pub cameras: &'a CameraGeometry,
    /// Per-slot seeds of the attention dropout mask; `None` (evaluation) disables dropout.
    pub dropout_seeds: Option<Vec<u64>>,
}

/// One aggregation layer.
#[derive(Module, Debug)]
pub struct DeformableAggregation {
    /// Embeds the 12 raw numbers of each camera's `projection[:3, :]`.
    pub camera_encoder: LinearReluLn,
    /// `D → L·P·G` attention logits (zero-initialised: uniform weights at start).
    pub weights_fc: Linear,
    /// `D → D` output projection.
    pub output_proj: Linear,
    num_groups: usize,
    num_levels: usize,
    num_points: usize,
    dropout: f64,
}

impl DeformableAggregationConfig {
    /// Builds the layer.
    pub fn init(&self, device: &Device) -> DeformableAggregation {
        DeformableAggregation {
            camera_encoder: LinearReluLnConfig::new(12, self.embed_dims, 1, 2).init(device),
            weights_fc: LinearConfig::new(
                self.embed_dims,
                self.num_groups * self.num_levels * self.num_points,
            )
            .with_initializer(Initializer::Zeros)
            .init(device),
            output_proj: xavier_linear(self.embed_dims, self.embed_dims, true, device),
            num_groups: self.num_groups,
            num_levels: self.num_levels,
            num_points: self.num_points,
            dropout: self.dropout,
        }
    }
}

/// Keep-mask of dropout with probability `p`, already scaled by `1 / (1 − p)`: `count` values per
/// seed, from a ChaCha8 stream.
pub fn dropout_mask(seeds: &[u64], count: usize, p: f64) -> Vec<f32> {
    use rand::{Rng, SeedableRng};
    let keep = (1.0 / (1.0 - p)) as f32;
    let mut out = Vec::with_capacity(seeds.len() * count);
    for &seed in seeds {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
        out.extend((0..count).map(|_| if rng.random::<f64>() < p { 0.0 } else { keep }));
    }
    out
}

impl DeformableAggregation {
    /// Attention weights, softmax over the joint (camera, level, point) axis per group.
    ///
    /// # Shapes
    /// - instance_feature, anchor_embed: `[B, A, D]`
    /// - projection: `[B, N, 4, 4]`
    /// - output: `[B, A, P, N, L, G]`
    pub fn attention_weights(
        &self,
        instance_feature: Tensor<3>,
        anchor_embed: Tensor<3>,
        projection: Tensor<4>,
    ) -> Tensor<6> {
        let [b, a, _] = instance_feature.dims();
        let [_, n, _, _] = projection.dims();
        let (l, p, g) = (self.num_levels, self.num_points, self.num_groups);
        let cam = projection
            .slice([0..b, 0..n, 0..3, 0..4])
            .reshape([b, n, 12]);
        let cam = self.camera_encoder.forward(cam); // [B, N, D]
        let f = (instance_feature + anchor_embed).unsqueeze_dim::<4>(2) + cam.unsqueeze_dim::<4>(1); // [B, A, N, D]
        let logits = self.weights_fc.forward(f).reshape([b, a, n * l * p, g]);
        softmax(logits, 2)
            .reshape([b, a, n, l, p, g])
            .permute([0, 1, 4, 2, 3, 5])
    }

    /// # Shapes
    /// - input: see [`DeformableAggregationInput`]
    /// - output: `[B, A, 2D]` = `cat(output_proj(aggregated), instance_feature)`
    pub fn forward(&self, input: DeformableAggregationInput<'_>) -> Tensor<3> {
        let mut weights = self.attention_weights(
            input.instance_feature.clone(),
            input.anchor_embed,
            input.cameras.projection.clone(),
        );
        if let Some(seeds) = &input.dropout_seeds
            && self.dropout > 0.0
        {
            let dims = weights.dims();
            let per_slot = dims[1..].iter().product();
            let mask = dropout_mask(&seeds[..dims[0]], per_slot, self.dropout);
            let mask = crate::host::from_f32(mask, dims, &weights.device());
            weights = weights * mask;
        }
        let uv = project_points(
            input.key_points,
            input.cameras.projection.clone(),
            input.cameras.image_wh,
        );
        let sampled = aggregate_sparse(input.features, uv, weights);
        Tensor::cat(
            vec![self.output_proj.forward(sampled), input.instance_feature],
            2,
        )
    }
}

#[cfg(test)]
mod tests {
    use super::dropout_mask;

    #[test]
    fn dropout_mask_is_seeded_scaled_and_per_slot() {
        let m = dropout_mask(&[3, 4], 20_000, 0.15);
        assert_eq!(m, dropout_mask(&[3, 4], 20_000, 0.15));
        assert_ne!(m[..20_000], m[20_000..], "slots draw their own masks");
        assert_eq!(m[..20_000], dropout_mask(&[3], 20_000, 0.15)[..]);
        let dropped = m.iter().filter(|v| **v == 0.0).count() as f64 / m.len() as f64;
        assert!((dropped - 0.15).abs() < 0.01, "{dropped}");
        let keep = 1.0 / 0.85f32;
        assert!(m.iter().all(|v| *v == 0.0 || (*v - keep).abs() < 1e-6));
        let mean = m.iter().map(|v| *v as f64).sum::<f64>() / m.len() as f64;
        assert!((mean - 1.0).abs() < 0.02, "{mean}");
    }
}
