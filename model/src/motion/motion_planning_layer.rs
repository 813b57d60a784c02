//! One decoder layer of the motion–planning head (spec §1.6 step 6), op order
//! `temp_gnn, gnn, norm, cross_gnn, norm, ffn, norm`:
//!
//! - `temp_gnn`: decoupled attention of every instance (agents and the ego) to its own memory
//!   queue (each instance is its own batch item with 1 query and L keys, padding masked);
//! - `gnn`: decoupled attention of every instance to the top-k detections and the ego;
//! - `cross_gnn`: plain D-wide attention to the top-k map elements (positions added to query
//!   and key, value the raw map feature, residual the raw query);
//! - `ffn`: the asymmetric FFN.
//!
//! Dimension legend: B batch, N = A + 1 instances (agents, then the ego), L queue length,
//! Kd + 1 agent context tokens, Km map context tokens, D embedding.

use burn::nn::attention::{MhaInput, MultiHeadAttention, MultiHeadAttentionConfig};
use burn::nn::{Initializer, LayerNorm, LayerNormConfig};
use burn::prelude::*;

use crate::head::{DecoupledAttention, DecoupledAttentionConfig};
use crate::nn::{AsymmetricFfn, AsymmetricFfnConfig};
use crate::planner::QueueValues;

/// The values of the `temp_gnn` attention for `kind`.
///
/// # Shapes
/// - feature, pos: `[B·N, L, D]` → `[B·N, L, D]`
pub fn queue_values(kind: QueueValues, feature: &Tensor<3>, pos: &Tensor<3>) -> Tensor<3> {
    match kind {
        QueueValues::Feature => feature.clone(),
        QueueValues::FeatureAndAnchor => feature.clone() + pos.clone(),
    }
}

/// Configuration of a [`MotionPlanningLayer`].
#[derive(Config, Debug)]
pub struct MotionPlanningLayerConfig {
    /// Embedding width D.
    pub embed_dims: usize,
    /// Attention heads.
    pub num_heads: usize,
    /// Hidden width of the FFN.
    pub ffn_dims: usize,
    /// Attention dropout (Burn's global RNG when non-zero).
    #[config(default = 0.0)]
    pub dropout: f64,
}

/// The keys of one layer's attention ops (fixed across layers).
#[derive(Debug, Clone)]
pub struct MotionPlanningContext {
    /// Queue features `[B·N, L, D]`.
    pub queue_feature: Tensor<3>,
    /// Queue anchor embeddings `[B·N, L, D]`.
    pub queue_pos: Tensor<3>,
    /// Queue attention values `[B·N, L, D]` (see [`crate::planner::QueueValues`]).
    pub queue_value: Tensor<3>,
    /// Queue padding (`true` = ignored) `[B·N, L]`.
    pub queue_padding: Tensor<2, Bool>,
    /// Agent context features `[B, Kd + 1, D]`.
    pub agent_feature: Tensor<3>,
    /// Agent context positions `[B, Kd + 1, D]`.
    pub agent_pos: Tensor<3>,
    /// Map context features `[B, Km, D]`.
    pub map_feature: Tensor<3>,
    /// Map context positions `[B, Km, D]`.
    pub map_pos: Tensor<3>,
}

/// The layer.
#[derive(Module, Debug)]
pub struct MotionPlanningLayer {
    /// `temp_gnn`.
    pub temp_attention: DecoupledAttention,
    /// `gnn`.
    pub agent_attention: DecoupledAttention,
    /// The `norm` after the instance attentions.
    pub agent_norm: LayerNorm,
    /// `cross_gnn` (D wide).
    pub map_attention: MultiHeadAttention,
    /// The `norm` after the map attention.
    pub map_norm: LayerNorm,
    /// `ffn` (D → D).
    pub ffn: AsymmetricFfn,
    /// The `norm` after the FFN.
    pub ffn_norm: LayerNorm,
}

impl MotionPlanningLayerConfig {
    /// Builds the layer.
    pub fn init(&self, device: &Device) -> MotionPlanningLayer {
        let d = self.embed_dims;
        let decoupled = || {
            DecoupledAttentionConfig::new(d, self.num_heads)
                .with_dropout(self.dropout)
                .init(device)
        };
        MotionPlanningLayer {
            temp_attention: decoupled(),
            agent_attention: decoupled(),
            agent_norm: LayerNormConfig::new(d).init(device),
            map_attention: MultiHeadAttentionConfig::new(d, self.num_heads)
                .with_dropout(self.dropout)
                .with_initializer(Initializer::XavierUniform { gain: 1.0 })
                .init(device),
            map_norm: LayerNormConfig::new(d).init(device),
            ffn: AsymmetricFfnConfig::new(d, self.ffn_dims, d).init(device),
            ffn_norm: LayerNormConfig::new(d).init(device),
        }
    }
}

/// Decoupled cross-attention: `fc_after(q̃ + MHA(q̃, cat(k, k_pos), fc_before(v)))` with
/// `q̃ = cat(q, q_pos)`.
///
/// # Shapes
/// - query, query_pos: `[B, Q, D]`; key, key_pos, value: `[B, K, D]`; padding `[B, K]`
/// - output: `[B, Q, D]`
pub fn decoupled_cross_attention(
    attn: &DecoupledAttention,
    query: Tensor<3>,
    query_pos: Tensor<3>,
    key: Tensor<3>,
    key_pos: Tensor<3>,
    value: Tensor<3>,
    padding: Option<Tensor<2, Bool>>,
) -> Tensor<3> {
    let q = Tensor::cat(vec![query, query_pos], 2);
    let k = Tensor::cat(vec![key, key_pos], 2);
    let v = attn.fc_before.forward(value);
    let mut input = MhaInput::new(q.clone(), k, v);
    if let Some(p) = padding {
        input = input.mask_pad(p);
    }
    attn.fc_after
        .forward(q + attn.attention.forward(input).context)
}

impl MotionPlanningLayer {
    /// # Shapes
    /// - feature, pos: `[B, N, D]` → `[B, N, D]`
    /// - context: see [`MotionPlanningContext`]
    pub fn forward(
        &self,
        feature: Tensor<3>,
        pos: Tensor<3>,
        context: &MotionPlanningContext,
    ) -> Tensor<3> {
        let [b, n, d] = feature.dims();
        // temp_gnn: every instance alone with its queue
        let f = decoupled_cross_attention(
            &self.temp_attention,
            feature.reshape([b * n, 1, d]),
            pos.clone().reshape([b * n, 1, d]),
            context.queue_feature.clone(),
            context.queue_pos.clone(),
            context.queue_value.clone(),
            Some(context.queue_padding.clone()),
        )
        .reshape([b, n, d]);
        // gnn: to the top-k agents and the ego
        let f = decoupled_cross_attention(
            &self.agent_attention,
            f,
            pos.clone(),
            context.agent_feature.clone(),
            context.agent_pos.clone(),
            context.agent_feature.clone(),
            None,
        );
        let f = self.agent_norm.forward(f);
        // cross_gnn: to the top-k map elements
        let ctx = self
            .map_attention
            .forward(MhaInput::new(
                f.clone() + pos,
                context.map_feature.clone() + context.map_pos.clone(),
                context.map_feature.clone(),
            ))
            .context;
        let f = self.map_norm.forward(f + ctx);
        self.ffn_norm.forward(self.ffn.forward(f))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::host::to_f32;
    use burn::tensor::Distribution;

    fn context(device: &Device, kind: QueueValues, queue_pos: Tensor<3>) -> MotionPlanningContext {
        let [bn, l, d] = queue_pos.dims();
        let row = Tensor::<3>::random([bn, 1, d], Distribution::Normal(0.0, 1.0), device);
        // every queue entry carries the same feature (an instance that looks alike each frame)
        let queue_feature = row.repeat_dim(1, l);
        let normal =
            |shape: [usize; 3]| Tensor::<3>::random(shape, Distribution::Normal(0.0, 1.0), device);
        MotionPlanningContext {
            queue_value: queue_values(kind, &queue_feature, &queue_pos),
            queue_feature,
            queue_pos,
            queue_padding: Tensor::<2, Int>::zeros([bn, l], device).equal_elem(1),
            agent_feature: normal([1, 3, d]),
            agent_pos: normal([1, 3, d]),
            map_feature: normal([1, 2, d]),
            map_pos: normal([1, 2, d]),
        }
    }

    /// Where an instance's queue features are alike (the ego's front-camera feature frame to
    /// frame), positions that enter only the keys cannot change the output: a convex
    /// combination of equal values. This is why the published head cannot read the ego's speed
    /// from its aligned queue, and what [`QueueValues::FeatureAndAnchor`] changes.
    #[test]
    fn queue_positions_reach_the_output_only_through_the_values() {
        let _rng = crate::rng_lock();
        let device = Device::flex();
        let (n, l, d) = (2, 3, 16);
        for kind in [QueueValues::Feature, QueueValues::FeatureAndAnchor] {
            device.seed(3);
            let layer = MotionPlanningLayerConfig::new(d, 4, 32).init(&device);
            let feature = Tensor::<3>::random([1, n, d], Distribution::Normal(0.0, 1.0), &device);
            let pos = Tensor::<3>::random([1, n, d], Distribution::Normal(0.0, 1.0), &device);
            let pos_a = Tensor::<3>::random([n, l, d], Distribution::Normal(0.0, 1.0), &device);
            let pos_b = Tensor::<3>::random([n, l, d], Distribution::Normal(0.0, 1.0), &device);
            device.seed(4);
            let ctx_a = context(&device, kind, pos_a);
            device.seed(4);
            let ctx_b = context(&device, kind, pos_b);
            let out_a = to_f32(layer.forward(feature.clone(), pos.clone(), &ctx_a));
            let out_b = to_f32(layer.forward(feature, pos, &ctx_b));
            let diff = out_a
                .iter()
                .zip(&out_b)
                .map(|(a, b)| (a - b).abs())
                .fold(0.0f32, f32::max);
            match kind {
                QueueValues::Feature => {
                    assert!(diff < 1e-5, "keys alone moved the output by {diff}")
                }
                QueueValues::FeatureAndAnchor => {
                    assert!(diff > 1e-2, "positions did not reach the output: {diff}")
                }
            }
        }
    }
}
