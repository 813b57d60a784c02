//! The detection head (spec §1.3): Sparse4D-style decoder over box anchors with a temporal
//! instance bank, decoupled attention, deformable aggregation, asymmetric FFN and box refinement.
//!
//! Op order (the reference's stage layout): layer 0 `deformable, ffn, norm, refine`; further
//! single-frame layers `gnn, norm, deformable, ffn, norm, refine`; temporal layers
//! `temp_gnn, gnn, norm, deformable, ffn, norm, refine`. After the last single-frame refine the
//! bank merges the cached instances and, if enabled, the denoiser runs.
//!
//! Dimension legend: B batch, A anchors, T temporal instances, D embedding, P key points,
//! C = 10 classes.

use burn::nn::{LayerNorm, LayerNormConfig};
use burn::prelude::*;

use super::box_encoder::{BoxAnchorEncoder, BoxAnchorEncoderConfig};
use super::box_refinement::{BoxPrediction, BoxRefinement, BoxRefinementConfig};
use super::decoupled_attention::{DecoupledAttention, DecoupledAttentionConfig};
use crate::config::{BOX_STATE_DIMS, DenoiseTarget, ModelConfig};
use crate::denoise::{InstanceDenoiser, InstanceDenoiserConfig};
use crate::dfa::{
    BoxKeyPoints, BoxKeyPointsConfig, CameraGeometry, DeformableAggregation,
    DeformableAggregationConfig, DeformableAggregationInput, FeatureMaps,
};
use crate::error::InputError;
use crate::frame_meta::FrameMeta;
use crate::nn::{AsymmetricFfn, AsymmetricFfnConfig};
use crate::temporal::{
    AnchorKind, InstanceBank, InstanceBankConfig, InstanceBankState, TemporalInstances,
};

/// Noise stream id of the detection denoiser.
pub const DET_NOISE_STREAM: u64 = 1;

/// Configuration of a [`DetHead`].
#[derive(Debug, Clone)]
pub struct DetHeadConfig {
    /// The model section (sizes, layers, bank settings, denoiser).
    pub model: ModelConfig,
    /// Initial anchors `[A, 11]` row-major.
    pub anchors: Vec<f32>,
}

/// One decoder layer.
#[derive(Module, Debug)]
pub struct DetLayer {
    /// `temp_gnn` (temporal layers only).
    pub temp_attention: Option<DecoupledAttention>,
    /// `gnn` (all layers but the first).
    pub self_attention: Option<DecoupledAttention>,
    /// The `norm` after the attention ops.
    pub attention_norm: Option<LayerNorm>,
    /// Key points around the boxes.
    pub key_points: BoxKeyPoints,
    /// `deformable`.
    pub aggregation: DeformableAggregation,
    /// `ffn` (2D → D).
    pub ffn: AsymmetricFfn,
    /// The `norm` after the FFN.
    pub ffn_norm: LayerNorm,
    /// `refine`.
    pub refine: BoxRefinement,
}

/// The detection head.
#[derive(Module, Debug)]
pub struct DetHead {
    /// Learnable anchors and the temporal bank.
    pub bank: InstanceBank,
    /// Anchor encoder (shared with stage 2's motion head).
    pub anchor_encoder: BoxAnchorEncoder,
    /// Decoder layers.
    pub layers: Vec<DetLayer>,
    /// Robust instance denoiser (when enabled for det).
    pub denoiser: Option<InstanceDenoiser>,
    num_single_frame: usize,
}

/// Inputs of [`DetHead::forward`].
#[derive(Debug, Clone)]
pub struct DetHeadInput<'a> {
    /// Packed image features.
    pub features: &'a FeatureMaps,
    /// Camera geometry.
    pub cameras: &'a CameraGeometry,
    /// Bank state per slot.
    pub states: &'a [InstanceBankState],
    /// Time and pose per slot.
    pub frames: &'a [FrameMeta],
    /// Per-slot seeds of the training noise; `None` in evaluation.
    pub noise_seeds: Option<&'a [u64]>,
}

/// Outputs of [`DetHead::forward`].
#[derive(Debug, Clone)]
pub struct DetHeadOutput {
    /// One prediction per decoder layer.
    pub layers: Vec<BoxPrediction>,
    /// Final instance features `[B, A, D]`.
    pub instance_feature: Tensor<3>,
    /// Anchor embedding used by the last layer `[B, A, D]` (as the reference returns it).
    pub anchor_embed: Tensor<3>,
    /// Track id of every final instance, per slot.
    pub instance_ids: Vec<Vec<i64>>,
    /// Per slot: the cached instances were merged (|Δt| within the limit).
    pub temporal_mask: Vec<bool>,
    /// Per slot Δt used for velocities (s).
    pub time_interval: Vec<f32>,
    /// New bank state per slot.
    pub states: Vec<InstanceBankState>,
}

impl DetHeadConfig {
    /// Builds the head.
    ///
    /// # Panics
    /// If `anchors` is not `num_anchors · 11` long.
    pub fn init(&self, device: &Device) -> DetHead {
        let m = &self.model;
        let d = m.embed_dims;
        let attention = || {
            DecoupledAttentionConfig::new(d, m.num_heads)
                .with_dropout(m.attention_dropout)
                .init(device)
        };
        let layers = (0..m.det.num_layers)
            .map(|i| DetLayer {
                temp_attention: (i >= m.det.num_single_frame_layers && m.det.num_temporal > 0)
                    .then(attention),
                self_attention: (i > 0).then(attention),
                attention_norm: (i > 0).then(|| LayerNormConfig::new(d).init(device)),
                key_points: BoxKeyPointsConfig::new(d, m.det.num_learnable_points).init(device),
                aggregation: DeformableAggregationConfig::new(
                    d,
                    m.num_heads,
                    m.num_levels(),
                    m.det_key_points(),
                )
                .with_dropout(m.dfa_dropout)
                .init(device),
                ffn: AsymmetricFfnConfig::new(2 * d, m.det.ffn_dims, d).init(device),
                ffn_norm: LayerNormConfig::new(d).init(device),
                refine: BoxRefinementConfig::new(d).init(device),
            })
            .collect();
        DetHead {
            bank: InstanceBankConfig::new(
                m.det.num_anchors,
                m.det.num_temporal,
                BOX_STATE_DIMS,
                d,
                AnchorKind::Box,
                self.anchors.clone(),
            )
            .with_confidence_decay(m.det.confidence_decay)
            .with_max_time_interval_s(m.det.max_time_interval_s)
            .with_name("det".into())
            .init(device),
            anchor_encoder: BoxAnchorEncoderConfig::new(d).init(device),
            layers,
            denoiser: (m.denoise.enabled && m.denoise.targets.contains(&DenoiseTarget::Det)).then(
                || {
                    InstanceDenoiserConfig::new(d)
                        .with_noise_scale(m.denoise.noise_scale)
                        .init(device)
                },
            ),
            num_single_frame: m.det.num_single_frame_layers,
        }
    }
}

impl DetHead {
    /// Runs the decoder.
    ///
    /// # Shapes
    /// - input: see [`DetHeadInput`] (B slots)
    /// - output: per layer `cls [B, A, 10]`, `boxes [B, A, 11]`, `quality [B, A, 2]`
    ///
    /// # Errors
    /// [`InputError`] when the states do not match the batch or this bank.
    pub fn forward(&self, input: DetHeadInput<'_>) -> Result<DetHeadOutput, InputError> {
        let b = input.frames.len();
        let device = input.features.flat.device();
        let temporal = self.bank.temporal(input.states, input.frames, &device)?;
        let dt = InstanceBank::time_interval_tensor(&temporal, &device);
        let (mut feature, mut anchor) = self.bank.initial(b);
        let mut anchor_embed = self.anchor_encoder.forward(anchor.clone());
        let mut temp_embed = temporal
            .anchor
            .clone()
            .map(|a| self.anchor_encoder.forward(a));
        let mut merged_ids = vec![vec![-1i64; self.bank.num_anchors()]; b];
        let mut predictions = Vec::with_capacity(self.layers.len());
        let t = self.bank.num_temporal();
        for (i, layer) in self.layers.iter().enumerate() {
            if let Some(attn) = &layer.temp_attention {
                let cached = temporal_keys(&temporal, &temp_embed);
                feature = attn.temporal_attention(
                    feature,
                    anchor_embed.clone(),
                    cached,
                    &temporal.has_cache,
                );
            }
            if let Some(attn) = &layer.self_attention {
                feature = attn.self_attention(feature, anchor_embed.clone());
            }
            if let Some(norm) = &layer.attention_norm {
                feature = norm.forward(feature);
            }
            let key_points = layer.key_points.forward(anchor.clone(), feature.clone());
            let aggregated = layer.aggregation.forward(DeformableAggregationInput {
                instance_feature: feature,
                anchor_embed: anchor_embed.clone(),
                key_points,
                features: input.features,
                cameras: input.cameras,
                dropout_seeds: input.noise_seeds.map(|seeds| {
                    seeds
                        .iter()
                        .map(|s| s ^ (0x5DFA_0001 + i as u64).wrapping_mul(0x9E37_79B9_7F4A_7C15))
                        .collect()
                }),
            });
            feature = layer.ffn_norm.forward(layer.ffn.forward(aggregated));
            let pred =
                layer
                    .refine
                    .forward(feature.clone(), anchor, anchor_embed.clone(), dt.clone());
            anchor = pred.boxes.clone();
            if i + 1 == self.num_single_frame {
                let (f, a, ids) = self
                    .bank
                    .merge(feature, anchor, pred.cls.clone(), &temporal);
                feature = f;
                anchor = a;
                merged_ids = ids;
                if let Some(den) = &self.denoiser {
                    feature = den.forward(feature, input.noise_seeds, DET_NOISE_STREAM);
                }
            }
            let last = i + 1 == self.layers.len();
            if !last {
                anchor_embed = self.anchor_encoder.forward(anchor.clone());
                if i + 1 > self.num_single_frame && temp_embed.is_some() {
                    let [_, _, d] = anchor_embed.dims();
                    temp_embed = Some(anchor_embed.clone().slice([0..b, 0..t, 0..d]));
                }
            }
            predictions.push(pred);
        }
        let last_cls = predictions
            .last()
            .map(|p| p.cls.clone())
            .unwrap_or_else(|| Tensor::zeros([b, 1, 1], &device));
        let (states, instance_ids) = self.bank.cache(
            feature.clone(),
            anchor,
            last_cls,
            &temporal,
            &merged_ids,
            input.frames,
        );
        Ok(DetHeadOutput {
            layers: predictions,
            instance_feature: feature,
            anchor_embed,
            instance_ids,
            temporal_mask: temporal.merge.clone(),
            time_interval: temporal.time_interval.clone(),
            states,
        })
    }
}

/// Cached features and their positional embedding for `temp_gnn`, if any slot has a cache.
pub fn temporal_keys(
    temporal: &TemporalInstances,
    temp_embed: &Option<Tensor<3>>,
) -> Option<(Tensor<3>, Tensor<3>)> {
    match (&temporal.feature, temp_embed) {
        (Some(f), Some(e)) => Some((f.clone(), e.clone())),
        _ => None,
    }
}
