//! Per-slot keys and values for the temporal cross-attention (`temp_gnn`): a slot with cached
//! instances attends to them, a slot without attends to its own instances (the reference's
//! fallback when no cache exists), in one batched attention call.
//!
//! Dimension legend: B batch, A current instances, T cached instances, E attention width.

use burn::prelude::*;

use crate::host::from_f32;

/// Keys, values and key-padding mask (`true` = ignored) of one attention call.
#[derive(Debug, Clone)]
pub struct AttentionKeys {
    /// `[B, K, E]`.
    pub key: Tensor<3>,
    /// `[B, K, E]`.
    pub value: Tensor<3>,
    /// `[B, K]`, present only when some keys are padding.
    pub padding: Option<Tensor<2, Bool>>,
}

/// Chooses, per slot, the cached keys (`has_cache`) or the self keys. Cached keys are padded to
/// A with masked positions when the batch mixes both kinds, so each slot's result equals what it
/// would get alone.
///
/// # Shapes
/// - self_key, self_value: `[B, A, E]`
/// - cached_key, cached_value: `[B, T, E]` (T ≤ A)
/// - output: keys and values `[B, T, E]` (all cached), `[B, A, E]` (none or mixed)
pub fn per_slot_keys(
    self_key: Tensor<3>,
    self_value: Tensor<3>,
    cached: Option<(Tensor<3>, Tensor<3>)>,
    has_cache: &[bool],
) -> AttentionKeys {
    let Some((cached_key, cached_value)) = cached else {
        return AttentionKeys {
            key: self_key,
            value: self_value,
            padding: None,
        };
    };
    if has_cache.iter().all(|h| *h) {
        return AttentionKeys {
            key: cached_key,
            value: cached_value,
            padding: None,
        };
    }
    if !has_cache.iter().any(|h| *h) {
        return AttentionKeys {
            key: self_key,
            value: self_value,
            padding: None,
        };
    }
    let [b, a, e] = self_key.dims();
    let [_, t, _] = cached_key.dims();
    let device = self_key.device();
    let pad = |x: Tensor<3>| {
        if t < a {
            Tensor::cat(vec![x, Tensor::zeros([b, a - t, e], &device)], 1)
        } else {
            x
        }
    };
    let flags: Vec<f32> = has_cache.iter().map(|h| f32::from(u8::from(*h))).collect();
    let use_cache = from_f32(flags, [b, 1, 1], &device)
        .equal_elem(1.0)
        .expand([b, a, e]);
    let key = self_key.mask_where(use_cache.clone(), pad(cached_key));
    let value = self_value.mask_where(use_cache, pad(cached_value));
    let mut padding = Vec::with_capacity(b * a);
    for h in has_cache {
        padding.extend((0..a).map(|j| f32::from(u8::from(*h && j >= t))));
    }
    let padding = from_f32(padding, [b, a], &device).equal_elem(1.0);
    AttentionKeys {
        key,
        value,
        padding: Some(padding),
    }
}
