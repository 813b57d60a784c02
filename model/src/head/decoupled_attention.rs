//! Decoupled attention of the detection head (the reference's `graph_model` with
//! `decouple_attn=True`): query and key are `cat(feature, position)` (2D wide), the value is
//! `fc_before(feature)`, the residual is the 2D query, and `fc_after` maps back to D.
//!
//! Dimension legend: B batch, A instances, T cached instances, D embedding.

use burn::nn::attention::{MhaInput, MultiHeadAttention, MultiHeadAttentionConfig};
use burn::nn::{Initializer, Linear};
use burn::prelude::*;

use super::temporal_keys::per_slot_keys;
use crate::nn::xavier_linear;

/// Configuration of a [`DecoupledAttention`].
#[derive(Config, Debug)]
pub struct DecoupledAttentionConfig {
    /// Embedding width D.
    pub embed_dims: usize,
    /// Heads.
    pub num_heads: usize,
    /// Attention dropout (Burn's global RNG when non-zero).
    #[config(default = 0.0)]
    pub dropout: f64,
}

/// `fc_after(q̃ + MHA(q̃, k̃, ṽ))` with `q̃ = cat(q, q_pos)`.
#[derive(Module, Debug)]
pub struct DecoupledAttention {
    /// `D → 2D` value projection, no bias.
    pub fc_before: Linear,
    /// The attention, 2D wide.
    pub attention: MultiHeadAttention,
    /// `2D → D`, no bias.
    pub fc_after: Linear,
}

impl DecoupledAttentionConfig {
    /// Builds the layer.
    pub fn init(&self, device: &Device) -> DecoupledAttention {
        let d = self.embed_dims;
        DecoupledAttention {
            fc_before: xavier_linear(d, 2 * d, false, device),
            attention: MultiHeadAttentionConfig::new(2 * d, self.num_heads)
                .with_dropout(self.dropout)
                .with_initializer(Initializer::XavierUniform { gain: 1.0 })
                .init(device),
            fc_after: xavier_linear(2 * d, d, false, device),
        }
    }
}

impl DecoupledAttention {
    /// Self-attention over the instances (`gnn`).
    ///
    /// # Shapes
    /// - feature, pos: `[B, A, D]` → `[B, A, D]`
    pub fn self_attention(&self, feature: Tensor<3>, pos: Tensor<3>) -> Tensor<3> {
        let query = Tensor::cat(vec![feature.clone(), pos], 2);
        let value = self.fc_before.forward(feature);
        let ctx = self
            .attention
            .forward(MhaInput::new(query.clone(), query.clone(), value))
            .context;
        self.fc_after.forward(query + ctx)
    }

    /// Cross-attention to the cached instances (`temp_gnn`); slots without a cache attend to
    /// themselves with value = key = the 2D query (the reference's fallback).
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
        let query = Tensor::cat(vec![feature, pos], 2);
        let cached = cached.map(|(f, p)| {
            (
                Tensor::cat(vec![f.clone(), p], 2),
                self.fc_before.forward(f),
            )
        });
        let keys = per_slot_keys(query.clone(), query.clone(), cached, has_cache);
        let mut input = MhaInput::new(query.clone(), keys.key, keys.value);
        if let Some(pad) = keys.padding {
            input = input.mask_pad(pad);
        }
        let ctx = self.attention.forward(input).context;
        self.fc_after.forward(query + ctx)
    }
}
