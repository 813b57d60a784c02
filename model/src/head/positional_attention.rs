//! Plain attention of the map head (mmcv `MultiheadAttention` semantics): positions are added to
//! query and key, the value is the raw feature, the residual is the raw query.
//!
//! Dimension legend: B batch, A instances, T cached instances, D embedding.

use burn::nn::Initializer;
use burn::nn::attention::{MhaInput, MultiHeadAttention, MultiHeadAttentionConfig};
use burn::prelude::*;

use super::temporal_keys::per_slot_keys;

/// Configuration of a [`PositionalAttention`].
#[derive(Config, Debug)]
pub struct PositionalAttentionConfig {
    /// Embedding width D.
    pub embed_dims: usize,
    /// Heads.
    pub num_heads: usize,
    /// Attention dropout (Burn's global RNG when non-zero).
    #[config(default = 0.0)]
    pub dropout: f64,
}

/// `q + MHA(q + q_pos, k + k_pos, v)`.
#[derive(Module, Debug)]
pub struct PositionalAttention {
    /// The attention, D wide.
    pub attention: MultiHeadAttention,
}

impl PositionalAttentionConfig {
    /// Builds the layer.
    pub fn init(&self, device: &Device) -> PositionalAttention {
        PositionalAttention {
            attention: MultiHeadAttentionConfig::new(self.embed_dims, self.num_heads)
                .with_dropout(self.dropout)
                .with_initializer(Initializer::XavierUniform { gain: 1.0 })
                .init(device),
        }
    }
}

impl PositionalAttention {
    /// Self-attention (`gnn`).
    ///
    /// # Shapes
    /// - feature, pos: `[B, A, D]` → `[B, A, D]`
    pub fn self_attention(&self, feature: Tensor<3>, pos: Tensor<3>) -> Tensor<3> {
        let q = feature.clone() + pos;
        let ctx = self
            .attention
            .forward(MhaInput::new(q.clone(), q, feature.clone()))
            .context;
        feature + ctx
    }

    /// Cross-attention to the cached instances (`temp_gnn`); slots without a cache attend to
    /// themselves.
    ///
    /// # Shapes
    /// - feature, pos: `[B, A, D]`
    /// - cached: (features `[B, T, D]`, positions `[B, T, D]`)
    /// - output: `[B, A, D]`
    pub fn temporal_attention(
        &self,
        feature: Tensor<3>,
        pos: Tensor<3>,
        cached: Option<(Tensor<3>, Tensor<3>)>,
        has_cache: &[bool],
    ) -> Tensor<3> {
        let q = feature.clone() + pos;
        let cached = cached.map(|(f, p)| (f.clone() + p, f));
        let keys = per_slot_keys(q.clone(), feature.clone(), cached, has_cache);
        let mut input = MhaInput::new(q, keys.key, keys.value);
        if let Some(pad) = keys.padding {
            input = input.mask_pad(pad);
        }
        feature + self.attention.forward(input).context
    }
}
