//! The online-mapping head (spec §1.4): the same decoder over polyline anchors with learnable
//! instance features, plain (non-decoupled) attention, polyline key points at several heights,
//! and fully residual polyline refinement.
//!
//! Op order: single-frame layers `gnn, norm, deformable, ffn, norm, refine`; temporal layers
//! `temp_gnn, gnn, norm, deformable, ffn, norm, refine`. The bank merges after the last
//! single-frame refine, followed by the denoiser when enabled for map.
//!
//! Dimension legend: B batch, A anchors, T temporal instances, D embedding, M points per
//! polyline, C = 3 classes.

use burn::nn::{LayerNorm, LayerNormConfig};
use burn::prelude::*;

use super::det_head::temporal_keys;
use super::polyline_encoder::{PolylineAnchorEncoder, PolylineAnchorEncoderConfig};
use super::polyline_refinement::{
    PolylinePrediction, PolylineRefinement, PolylineRefinementConfig,
};
use super::positional_attention::{PositionalAttention, PositionalAttentionConfig};
use crate::config::{DenoiseTarget, ModelConfig};
use crate::denoise::{InstanceDenoiser, InstanceDenoiserConfig};
use crate::dfa::{
    CameraGeometry, DeformableAggregation, DeformableAggregationConfig, DeformableAggregationInput,
    FeatureMaps, PolylineKeyPoints, PolylineKeyPointsConfig,
};
use crate::error::InputError;
use crate::frame_meta::FrameMeta;
use crate::nn::{AsymmetricFfn, AsymmetricFfnConfig};
use crate::temporal::{AnchorKind, InstanceBank, InstanceBankConfig, InstanceBankState};

/// Noise stream id of the map denoiser.
pub const MAP_NOISE_STREAM: u64 = 2;

/// Configuration of a [`MapHead`].
#[derive(Debug, Clone)]
pub struct MapHeadConfig {
    /// The model section.
    pub model: ModelConfig,
    /// Initial polyline anchors `[A, 2M]` row-major (m).
    pub anchors: Vec<f32>,
}

/// One decoder layer.
#[derive(Module, Debug)]
pub struct MapLayer {
    /// `temp_gnn` (temporal layers only).
    pub temp_attention: Option<PositionalAttention>,
    /// `gnn`.
    pub self_attention: PositionalAttention,
    /// The `norm` after the attention ops.
    pub attention_norm: LayerNorm,
    /// Key points along the polylines.
    pub key_points: PolylineKeyPoints,
    /// `deformable`.
    pub aggregation: DeformableAggregation,
    /// `ffn` (2D → D).
    pub ffn: AsymmetricFfn,
    /// The `norm` after the FFN.
    pub ffn_norm: LayerNorm,
    /// `refine`.
    pub refine: PolylineRefinement,
}

/// The map head.
#[derive(Module, Debug)]
pub struct MapHead {
    /// Learnable anchors and instance features, and the temporal bank.
    pub bank: InstanceBank,
    /// Anchor encoder.
    pub anchor_encoder: PolylineAnchorEncoder,
    /// Decoder layers.
    pub layers: Vec<MapLayer>,
    /// Robust instance denoiser (when enabled for map).
    pub denoiser: Option<InstanceDenoiser>,
    num_single_frame: usize,
}

/// Inputs of [`MapHead::forward`].
#[derive(Debug, Clone)]
pub struct MapHeadInput<'a> {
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

/// Outputs of [`MapHead::forward`].
#[derive(Debug, Clone)]
pub struct MapHeadOutput {
    /// One prediction per decoder layer.
    pub layers: Vec<PolylinePrediction>,
    /// Final instance features `[B, A, D]`.
    pub instance_feature: Tensor<3>,
    /// Anchor embedding used by the last layer `[B, A, D]`.
    pub anchor_embed: Tensor<3>,
    /// New bank state per slot.
    pub states: Vec<InstanceBankState>,
}

impl MapHeadConfig {
    /// Builds the head.
    ///
    /// # Panics
    /// If `anchors` is not `num_anchors · 2 · num_points` long.
    pub fn init(&self, device: &Device) -> MapHead {
        let m = &self.model;
        let d = m.embed_dims;
        let attention = || {
            PositionalAttentionConfig::new(d, m.num_heads)
                .with_dropout(m.attention_dropout)
                .init(device)
        };
        let layers = (0..m.map.num_layers)
            .map(|i| MapLayer {
                temp_attention: (i >= m.map.num_single_frame_layers && m.map.num_temporal > 0)
                    .then(attention),
                self_attention: attention(),
                attention_norm: LayerNormConfig::new(d).init(device),
                key_points: PolylineKeyPointsConfig::new(
                    d,
                    m.map.num_points,
                    m.map.num_learnable_points,
                    m.map.heights.clone(),
                    m.map.ground_height,
                )
                .init(device),
                aggregation: DeformableAggregationConfig::new(
                    d,
                    m.num_heads,
                    m.num_levels(),
                    m.map_key_points(),
                )
                .with_dropout(m.dfa_dropout)
                .init(device),
                ffn: AsymmetricFfnConfig::new(2 * d, m.map.ffn_dims, d).init(device),
                ffn_norm: LayerNormConfig::new(d).init(device),
                refine: PolylineRefinementConfig::new(d, m.map.num_points).init(device),
            })
            .collect();
        MapHead {
            bank: InstanceBankConfig::new(
                m.map.num_anchors,
                m.map.num_temporal,
                2 * m.map.num_points,
                d,
                AnchorKind::Polyline,
                self.anchors.clone(),
            )
            .with_learnable_features(true)
            .with_confidence_decay(m.map.confidence_decay)
            .with_max_time_interval_s(m.map.max_time_interval_s)
            .with_name("map".into())
            .init(device),
            anchor_encoder: PolylineAnchorEncoderConfig::new(m.map.num_points, d).init(device),
            layers,
            denoiser: (m.denoise.enabled && m.denoise.targets.contains(&DenoiseTarget::Map)).then(
                || {
                    InstanceDenoiserConfig::new(d)
                        .with_noise_scale(m.denoise.noise_scale)
                        .init(device)
                },
            ),
            num_single_frame: m.map.num_single_frame_layers,
        }
    }
}

impl MapHead {
    /// Runs the decoder.
    ///
    /// # Shapes
    /// - input: see [`MapHeadInput`] (B slots)
    /// - output: per layer `cls [B, A, 3]`, `points [B, A, 2M]`
    ///
    /// # Errors
    /// [`InputError`] when the states do not match the batch or this bank.
    pub fn forward(&self, input: MapHeadInput<'_>) -> Result<MapHeadOutput, InputError> {
        let b = input.frames.len();
        let device = input.features.flat.device();
        let temporal = self.bank.temporal(input.states, input.frames, &device)?;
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
            feature = layer
                .self_attention
                .self_attention(feature, anchor_embed.clone());
            feature = layer.attention_norm.forward(feature);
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
                        .map(|s| s ^ (0x5DFA_0002 + i as u64).wrapping_mul(0x9E37_79B9_7F4A_7C15))
                        .collect()
                }),
            });
            feature = layer.ffn_norm.forward(layer.ffn.forward(aggregated));
            let pred = layer
                .refine
                .forward(feature.clone(), anchor, anchor_embed.clone());
            anchor = pred.points.clone();
            if i + 1 == self.num_single_frame {
                let (f, a, ids) = self
                    .bank
                    .merge(feature, anchor, pred.cls.clone(), &temporal);
                feature = f;
                anchor = a;
                merged_ids = ids;
                if let Some(den) = &self.denoiser {
                    feature = den.forward(feature, input.noise_seeds, MAP_NOISE_STREAM);
                }
            }
            if i + 1 != self.layers.len() {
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
        let (states, _) = self.bank.cache(
            feature.clone(),
            anchor,
            last_cls,
            &temporal,
            &merged_ids,
            input.frames,
        );
        Ok(MapHeadOutput {
            layers: predictions,
            instance_feature: feature,
            anchor_embed,
            states,
        })
    }
}
